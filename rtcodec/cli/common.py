"""What the command-line tools share: error handling, safe output files, a progress bar, formatting.

Exit status of every tool: 0 success; 1 bad data or an input/output file
problem (one line on stderr, ``<prog>: error: <message>``, no traceback); 2 bad
usage (argparse's own, or :class:`UsageError`); 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO, Self, TextIO

from ..errors import RtcodecError
from ..io import atomic_write, give_default_mode

__all__ = [
    "EXIT_OK",
    "EXIT_DATA",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
    "UsageError",
    "run",
    "ProgressBar",
    "atomic_output_file",
    "atomic_output_path",
    "check_output_free",
    "parse_tolerance",
    "format_size",
    "one_line",
]

EXIT_OK = 0
EXIT_DATA = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

STDIO = "-"


class UsageError(Exception):
    """A command line that parses but asks for something impossible (exit 2)."""


def one_line(message: object) -> str:
    return " ".join(str(message).split())


def run(prog: str, parser: argparse.ArgumentParser, body: Callable[[argparse.Namespace], int], argv: list[str] | None) -> int:
    """Parse ``argv`` and run ``body``; turn every expected failure into an exit status.

    ``RtcodecError`` and ``OSError`` print ``<prog>: error: <message>`` and give 1;
    ``UsageError`` prints the usage line and gives 2; ``KeyboardInterrupt`` gives 130;
    a closed output pipe (``BrokenPipeError``) gives 1 silently.
    Anything else is a bug and keeps its traceback.
    """
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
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
        message = exc.strerror if isinstance(exc, OSError) and not isinstance(exc, RtcodecError) and exc.strerror else exc
        where = f" ({exc.filename})" if isinstance(exc, OSError) and not isinstance(exc, RtcodecError) and exc.filename else ""
        print(f"{prog}: error: {one_line(message)}{where}", file=sys.stderr)
        return EXIT_DATA
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def parse_tolerance(text: str) -> tuple[float, bool]:
    """``"0.01"`` -> ``(0.01, False)``; ``"0.5%"`` -> ``(0.005, True)`` (a share of the bbox diagonal)."""
    relative = text.endswith("%")
    try:
        value = float(text[:-1] if relative else text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number or a percentage: {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0: {text!r}")
    return (value / 100.0 if relative else value), relative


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


# --- output files ---------------------------------------------------------------


def check_output_free(path: str, force: bool) -> None:
    """Raise :class:`UsageError` if ``path`` exists and ``force`` is off, or if ``path`` is ``-``
    and standard output is a terminal (binary data would garble it)."""
    if path == STDIO and sys.stdout.isatty():
        raise UsageError("refusing to write binary data to a terminal: redirect standard output or use -o FILE")
    if path != STDIO and os.path.lexists(path) and not force:
        raise UsageError(f"output {path!r} exists (use --force to replace it)")


@contextlib.contextmanager
def atomic_output_file(path: str) -> Iterator[BinaryIO]:
    """A binary file that becomes ``path`` only when the block ends without an exception.

    The bytes go to a hidden temporary file in ``path``'s directory, renamed over
    ``path`` with :func:`os.replace` at the end; on any exception (Ctrl-C included)
    the temporary file is removed and an existing ``path`` is left as it was.
    ``path`` ``-`` yields standard output instead (written as it comes).
    """
    if path == STDIO:
        yield sys.stdout.buffer
        sys.stdout.buffer.flush()
        return
    with atomic_write(Path(path)) as stream:
        yield stream


@contextlib.contextmanager
def atomic_output_path(path: str) -> Iterator[Path]:
    """A path to write (a file or a directory) that becomes ``path`` only on success.

    Yields ``<temporary directory>/<name of path>`` inside ``path``'s parent; the
    caller creates it (file or directory). On success it replaces ``path``: a file
    with :func:`os.replace`, a directory by moving an existing one aside first and
    deleting it after the new one is in place. On any exception the temporary
    directory goes and ``path`` is left as it was.
    """
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    temp_dir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
    try:
        staged = temp_dir / target.name
        yield staged
        give_default_mode(staged)
        if staged.is_dir() and not staged.is_symlink():
            if target.is_dir() and not target.is_symlink():
                aside = temp_dir / ".replaced"
                os.replace(target, aside)
                try:
                    os.replace(staged, target)
                except BaseException:
                    os.replace(aside, target)
                    raise
            else:
                os.replace(staged, target)
        else:
            os.replace(staged, target)
    finally:
        shutil.rmtree(temp_dir, ignore_errors=True)


# --- progress -------------------------------------------------------------------------


class ProgressBar:
    """``label [#####.....] done/total frames  12.3 frames/s`` on one ``\\r``-rewritten line.

    Drawn only when ``enabled`` and ``stream`` is a terminal, first after
    ``delay_s`` (short jobs print nothing), then at most once per
    ``min_interval_s``. ``total`` may be ``None`` (no bar, just the count).
    ``close()`` clears the line. No dependency beyond the standard library.
    """

    WIDTH = 24

    def __init__(self, total: int | None, *, label: str, enabled: bool = True, stream: TextIO | None = None, delay_s: float = 0.5, min_interval_s: float = 0.1, clock: Callable[[], float] = time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        self.total = total
        self.label = label
        self.done = 0
        self._clock = clock
        self._start = clock()
        self._next_draw = self._start + delay_s
        self._min_interval_s = min_interval_s
        self._drawn_width = 0
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(enabled and isatty is not None and isatty())
        self.draw_count = 0

    def update(self, count: int = 1) -> None:
        self.done += count
        if not self.enabled:
            return
        now = self._clock()
        if now < self._next_draw:
            return
        self._next_draw = now + self._min_interval_s
        self._draw(now)

    def line(self, now: float) -> str:
        elapsed = max(now - self._start, 1e-9)
        rate = f"{self.done / elapsed:.1f} frames/s"
        if self.total:
            filled = min(self.WIDTH, self.WIDTH * self.done // self.total)
            bar = "#" * filled + "." * (self.WIDTH - filled)
            return f"{self.label} [{bar}] {self.done}/{self.total} frames  {rate}"
        return f"{self.label} {self.done} frames  {rate}"

    def _draw(self, now: float) -> None:
        text = self.line(now)
        pad = " " * max(0, self._drawn_width - len(text))
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._drawn_width = len(text)
        self.draw_count += 1

    def close(self) -> None:
        if self.enabled and self._drawn_width:
            self.stream.write("\r" + " " * self._drawn_width + "\r")
            self.stream.flush()
            self._drawn_width = 0

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
