"""What the command-line tools share: exit statuses, error handling, a progress bar, formatting.

Exit status of every tool: 0 success; 1 bad data or an input/output file problem (one line on
stderr, ``<prog>: error: <message>``, no traceback); 2 bad usage (argparse's own, or
:class:`UsageError`); ``128 + N`` ended by signal N (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP), with
no temporary file left (:mod:`.signals`, :mod:`.output_files`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Self, TextIO

from ..errors import InvalidArgumentError, RtcodecError
from .output_files import STDIO, UsageError
from .signals import Terminated, handled, received

__all__ = [
    "EXIT_OK",
    "EXIT_DATA",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
    "STDIO",
    "UsageError",
    "run",
    "ProgressBar",
    "add_version",
    "version_text",
    "parse_tolerance",
    "format_size",
    "format_seconds",
    "one_line",
    "warn",
]

EXIT_OK = 0
EXIT_DATA = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 128 + signal.SIGINT


def one_line(message: object) -> str:
    return " ".join(str(message).split())


def warn(prog: str, message: object) -> None:
    """``<prog>: warning: <message>`` on stderr."""
    print(f"{prog}: warning: {one_line(message)}", file=sys.stderr)


def version_text(prog: str) -> str:
    """``rtenc 0.1.0 (rtcodec; .rtb format 1.8, reads 1.0 to 1.8)``: the package version and the
    newest format version, which is the one written."""
    from .. import __version__
    from ..format.constants import VERSION_MAJOR, VERSION_MINOR

    newest = f"{VERSION_MAJOR}.{VERSION_MINOR}"
    return f"{prog} {__version__} (rtcodec; .rtb format {newest}, reads {VERSION_MAJOR}.0 to {newest})"


def add_version(parser: argparse.ArgumentParser, prog: str) -> None:
    parser.add_argument(
        "--version",
        action="version",
        version=version_text(prog),
        help="print the version and the newest .rtb format version written, and exit",
    )


def _signal_exit(prog: str) -> int:
    """The exit of a command that a signal ended, when the code it interrupted raised another
    exception in place of the signal's (:func:`~rtcodec.cli.signals.received`)."""
    signum = received()
    print(f"\n{prog}: {'interrupted' if signum == signal.SIGINT else Terminated(signum)}", file=sys.stderr)
    return 128 + signum


def run(
    prog: str, parser: argparse.ArgumentParser, body: Callable[[argparse.Namespace], int], argv: list[str] | None
) -> int:
    """Parse ``argv`` and run ``body``; turn every expected failure into an exit status.

    ``RtcodecError`` and ``OSError`` print ``<prog>: error: <message>`` and give 1;
    ``UsageError`` prints the usage line and gives 2; SIGINT, SIGTERM and SIGHUP give
    ``128 + signal`` after the temporary files are removed; a closed output pipe
    (``BrokenPipeError``) gives 1 silently. Anything else is a bug and keeps its traceback.
    """
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help/--version (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    with handled():
        try:
            return body(args)
        except BrokenPipeError:
            # the reader of our output went away (e.g. `rtinfo f.rtb | head`): stop quietly
            with contextlib.suppress(OSError):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            return EXIT_DATA
        except UsageError as exc:
            parser.print_usage(sys.stderr)
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            return EXIT_USAGE
        except (RtcodecError, OSError) as exc:
            if received() is not None:
                return _signal_exit(prog)
            plain_os_error = isinstance(exc, OSError) and not isinstance(exc, RtcodecError)
            message = exc.strerror if plain_os_error and exc.strerror else exc
            where = f" ({exc.filename})" if plain_os_error and exc.filename else ""
            print(f"{prog}: error: {one_line(message)}{where}", file=sys.stderr)
            return EXIT_DATA
        except KeyboardInterrupt:
            print(f"\n{prog}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except Terminated as exc:
            print(f"\n{prog}: {exc}", file=sys.stderr)
            return 128 + exc.signum
        except Exception:
            if received() is None:
                raise
            return _signal_exit(prog)


def parse_tolerance(text: str) -> tuple[float, bool]:
    """``"0.01"`` -> ``(0.01, False)``; ``"0.5%"`` -> ``(0.005, True)`` (a share of the bbox diagonal);
    an argparse type (:func:`rtcodec.api.parse_tolerance` with argparse's error)."""
    from ..api import parse_tolerance as parse

    try:
        return parse(text)
    except InvalidArgumentError:
        raise argparse.ArgumentTypeError(f"not a length or a percentage such as 0.5%: {text!r}") from None


def format_size(size: int) -> str:
    """``1234567`` -> ``"1.18 MiB"``; exact bytes below 1 KiB."""
    if size < 1024:
        return f"{size} B"
    value = float(size)
    for unit in ("KiB", "MiB", "GiB", "TiB"):
        value /= 1024.0
        if value < 1024 or unit == "TiB":
            return f"{value:.2f} {unit}"
    raise AssertionError("unreachable")


def format_seconds(seconds: float) -> str:
    """``75.2`` -> ``"1:15"``; ``3725`` -> ``"1:02:05"``."""
    whole = int(round(max(seconds, 0.0)))
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


# --- progress -------------------------------------------------------------------------


class ProgressBar:
    """``label [#####.....] done/total frames  stage  0:12 elapsed, ~0:30 left`` on one
    ``\\r``-rewritten line.

    Drawn only when ``enabled`` and ``stream`` is a terminal, first after ``delay_s`` (short jobs
    print nothing), then at most once per ``min_interval_s``, and once a second by a background
    thread while the bar is open (so the elapsed time moves during a long stage). ``total`` may be ``None`` (no bar,
    just the count). :meth:`update` counts frames; :meth:`stage` names what runs now (a window's
    search: the frames may all be in by then) and :meth:`detail` how far it is; :meth:`finished` counts frames whose
    work is done, from which the estimate of the time left is ``elapsed x (total - finished) / finished``. Before
    any frame is finished (inside the first window), a detail that measures its ``share`` of the
    stage gives the stage's estimate, ``time in stage x (1 - share) / share``.
    ``close()`` clears the line. No dependency beyond the standard library.
    """

    WIDTH = 24
    MIN_SHARE = 0.05  # a stage's estimate is shown from this share of it on

    def __init__(
        self,
        total: int | None,
        *,
        label: str,
        enabled: bool = True,
        stream: TextIO | None = None,
        delay_s: float = 0.5,
        min_interval_s: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.stream = sys.stderr if stream is None else stream
        self.total = total
        self.label = label
        self.done = 0
        self.finished_count = 0
        self.stage_text = ""
        self.detail_text = ""
        self.detail_share: float | None = None
        self._clock = clock
        self._start = clock()
        self._stage_start = self._start
        self._next_draw = self._start + delay_s
        self._min_interval_s = min_interval_s
        self._drawn_width = 0
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(enabled and isatty is not None and isatty())
        self.draw_count = 0
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._ticker: threading.Thread | None = None

    def start_ticking(self, interval_s: float = 1.0) -> None:
        """Redraw every ``interval_s`` from a daemon thread until :meth:`close`."""
        if not self.enabled or self._ticker is not None:
            return

        def tick() -> None:
            while not self._closed.wait(interval_s):
                if self._clock() >= self._next_draw:
                    self._draw(self._clock())

        self._ticker = threading.Thread(target=tick, name="rtcodec-progress", daemon=True)
        self._ticker.start()

    def update(self, count: int = 1) -> None:
        self.done += count
        self._maybe_draw()

    def stage(self, text: str) -> None:
        self.stage_text = text
        self.detail_text = ""
        self.detail_share = None
        self._stage_start = self._clock()
        self._maybe_draw()

    def detail(self, text: str, share: float | None = None) -> None:
        self.detail_text = text
        self.detail_share = share
        self._maybe_draw()

    def finished(self, count: int) -> None:
        self.finished_count = count
        self._maybe_draw()

    def _maybe_draw(self) -> None:
        if not self.enabled:
            return
        now = self._clock()
        if now < self._next_draw:
            return
        self._next_draw = now + self._min_interval_s
        self._draw(now)

    def line(self, now: float) -> str:
        elapsed = max(now - self._start, 1e-9)
        if self.total:
            filled = min(self.WIDTH, self.WIDTH * self.done // self.total)
            bar = "#" * filled + "." * (self.WIDTH - filled)
            text = f"{self.label} [{bar}] {self.done}/{self.total} frames"
        else:
            text = f"{self.label} {self.done} frames"
        if self.stage_text:
            text += f"  {self.stage_text}" + (f" ({self.detail_text})" if self.detail_text else "")
        else:
            text += f"  {self.done / elapsed:.1f} frames/s"
        text += f"  {format_seconds(elapsed)} elapsed"
        if self.total and 0 < self.finished_count < self.total:
            text += f", ~{format_seconds(elapsed * (self.total - self.finished_count) / self.finished_count)} left"
        elif self.stage_text and self.detail_share is not None and self.MIN_SHARE <= self.detail_share < 1:
            in_stage = now - self._stage_start
            text += f", ~{format_seconds(in_stage * (1 - self.detail_share) / self.detail_share)} left in this stage"
        return text

    def _draw(self, now: float) -> None:
        with self._lock:
            if self._closed.is_set():
                return
            text = self.line(now)[: max(20, shutil.get_terminal_size().columns - 1)]
            pad = " " * max(0, self._drawn_width - len(text))
            self.stream.write("\r" + text + pad)
            self.stream.flush()
            self._drawn_width = len(text)
            self.draw_count += 1

    def close(self) -> None:
        with self._lock:
            self._closed.set()
            if self.enabled and self._drawn_width:
                self.stream.write("\r" + " " * self._drawn_width + "\r")
                self.stream.flush()
                self._drawn_width = 0
        if self._ticker is not None and self._ticker is not threading.current_thread():
            self._ticker.join(timeout=2)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
