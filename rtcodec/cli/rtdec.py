"""``rtdec``: decode an .rtb file to a mesh animation file."""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from collections.abc import Iterator

import numpy as np

from ..errors import TruncatedError, describe
from ..io.npz import save_npz
from ..io.obj import frame_file_name
from ..model import Animation
from .common import ProgressBar, add_version, format_size, run
from .output_files import (
    STDIO,
    UsageError,
    check_output_free,
    is_folder_name,
    refuse_inputs,
    refuse_stray_frames,
    staged_frames_folder,
    staged_path,
)

__all__ = ["main", "build_parser", "parse_frame_range"]

PROG = "rtdec"

EPILOG = """\
outputs (by OUTPUT's extension):
  out.npz                  vertices (frames, n, 3) float32, faces, fps, start_time; - writes it to stdout
  out.pc2 / out.mdd        point caches (they hold no faces: decode to .npz or OBJ for those)
  frames/                  a folder (an existing one, a name ending in /, or a name with no
                           extension): one OBJ per frame, frame_0001.obj ...
  Every output keeps the file's frame rate and start time (for --frames A:B:STEP, those of
  the frames chosen: the first at its own time, STEP times the spacing).

smoothing:
  by default the file's recommended smoothing (sigma edge rings, tau frames) is
  applied; --no-smooth gives the raw reconstruction, where with metric max every
  vertex is within the file's tolerance; --sigma/--tau override the recommendation.

frames:
  --frames A:B selects frames A .. B-1 with Python slice rules: either end may be
  left out, negative values count from the end, an optional :STEP follows
  (--frames 10:  --frames :-1  --frames 0:100:2); --frames K is the one frame K.
  A range that starts with a minus needs "=": --frames=-10: (the last 10 frames).
  Frames are read by random access, so only their windows are decoded.

examples:
  rtdec walk.rtb -o walk.npz
  rtdec walk.rtb -o frames/ --no-smooth
  rtdec walk.rtb -o part.pc2 --frames 30:60
  cat walk.rtb | rtdec - -o - > walk.npz

The output is written to a temporary file (or folder) beside it and renamed when
complete; an error or a signal (Ctrl-C, SIGTERM, SIGHUP) leaves no partial output.
An existing output file is replaced only with --force. An existing folder that is
not empty is written into only with --force, and then only the frame files of the
names being written are replaced: a folder holding other frame_*.obj files is
refused, and nothing else in it is moved or deleted. An output that is, or holds,
the input is refused.
Exit status: 0 done, 1 bad input or data, 2 bad usage, 128+N ended by signal N.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Decode an .rtb file to a mesh animation file.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("input", metavar="IN.rtb", help=".rtb file, or - for stdin")
    parser.add_argument(
        "-o",
        "--output",
        metavar="OUTPUT",
        required=True,
        help="output .npz, .pc2, .mdd or OBJ directory; - for .npz on stdout",
    )
    parser.add_argument(
        "--no-smooth", action="store_true", help="no decoder smoothing (the reconstruction the tolerance is about)"
    )
    parser.add_argument("--sigma", type=_byte, metavar="S", help="smoothing edge rings (default: the file's)")
    parser.add_argument("--tau", type=_byte, metavar="T", help="smoothing half window in frames (default: the file's)")
    parser.add_argument(
        "--frames",
        type=parse_frame_range,
        metavar="A:B",
        help="decode only these frames (Python slice rules, see below)",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary")
    parser.add_argument(
        "--force",
        "-f",
        action="store_true",
        help="replace an existing output file, or write frame files into a folder that is not empty",
    )
    add_version(parser, PROG)
    return parser


def _byte(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= value <= 255:
        raise argparse.ArgumentTypeError(f"must be in [0, 255]: {text!r}")
    return value


def parse_frame_range(text: str) -> slice:
    """``"A:B"``, ``"A:B:STEP"`` (parts may be empty) -> ``slice``; ``"K"`` -> ``slice(K, K+1)`` (``-1``: the last)."""
    parts = text.split(":")
    if len(parts) > 3:
        raise argparse.ArgumentTypeError(f"expected A:B or A:B:STEP, got {text!r}")
    try:
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"frame numbers must be integers: {text!r}") from None
    if len(values) == 1:
        if values[0] is None:
            raise argparse.ArgumentTypeError("empty frame range")
        k = values[0]
        return slice(k, k + 1 if k != -1 else None)
    if len(values) == 3 and values[2] == 0:
        raise argparse.ArgumentTypeError("the step must not be 0")
    return slice(*values)


class DecodedFrames:
    """A frame source over a reader: every frame in order, or the ``indices`` by random access.

    ``fps`` and ``start_time`` are those of the frames chosen: ``indices`` ``range(a, b, step)``
    start at frame ``a``'s time, ``step`` frames apart."""

    def __init__(self, reader, indices: range | None, progress: ProgressBar):
        info = reader.info
        self.faces = info.faces
        self.vertex_count = info.vertex_count
        self.fps = info.fps if indices is None else info.fps / abs(indices.step)
        self.start_time = info.start_time if indices is None else info.start_time + indices.start / info.fps
        self.metadata = dict(info.metadata)
        self._reader = reader
        self._indices = indices
        self.frame_count = len(indices) if indices is not None else reader.frame_count
        self._progress = progress
        self.frames_written = 0

    def __iter__(self) -> Iterator[np.ndarray]:
        frames = self._reader if self._indices is None else (self._reader.frame(i) for i in self._indices)
        for frame in frames:
            self.frames_written += 1
            yield frame
            self._progress.update()


def output_kind(path: str) -> str:
    """``"npz"``, ``"pc2"``, ``"mdd"`` or ``"folder"`` (OBJ frames), from the name; UsageError for others."""
    if path == STDIO:
        return "npz"
    if is_folder_name(path):
        return "folder"
    suffix = os.path.splitext(path)[1].lower()
    if suffix == "":
        return "folder"
    if suffix in (".npz", ".pc2", ".mdd"):
        return suffix[1:]
    raise UsageError(
        f"unknown output type {suffix!r} in -o {path}: use .npz, .pc2, .mdd, or a folder for OBJ frames "
        "(end a folder's name with / when it has a dot)"
    )


def decode_main(args: argparse.Namespace) -> int:
    if args.no_smooth and (args.sigma is not None or args.tau is not None):
        raise UsageError("--no-smooth excludes --sigma and --tau")
    kind = output_kind(args.output)
    if kind == "folder" and os.path.lexists(args.output.rstrip("/" + os.sep)) and not os.path.isdir(args.output):
        raise UsageError(
            f"-o {args.output} is a file, and OBJ frames need a folder: choose another name, or give a file name "
            "ending in .npz, .pc2 or .mdd"
        )
    refuse_inputs(args.output, [args.input])
    check_output_free(args.output, args.force)
    if kind != "folder" and args.output != STDIO:
        parent = os.path.dirname(args.output.rstrip("/" + os.sep))
        if parent and not os.path.isdir(parent):
            raise UsageError(f"-o {args.output}: the folder {parent} does not exist")
    started = time.perf_counter()
    from ..api import open as open_rtb

    if args.input == STDIO:
        source = io.BytesIO(sys.stdin.buffer.read())
    else:
        source = args.input
    with open_rtb(source, smooth=not args.no_smooth, sigma=args.sigma, tau=args.tau) as reader:
        indices = None
        if args.frames is not None:
            if reader.frame_count is None:
                raise TruncatedError(
                    describe(
                        "--frames needs the end chunk and frame index, not found at the end of the file",
                        path=args.input,
                    )
                )
            indices = range(reader.frame_count)[args.frames]
            if len(indices) == 0:
                raise UsageError(f"--frames selects no frame of the {reader.frame_count} in the file")
        total = len(indices) if indices is not None else reader.frame_count
        if kind == "folder" and total is not None:
            refuse_stray_frames(args.output, [frame_file_name(i, total) for i in range(total)])
        progress = ProgressBar(total, label=PROG, enabled=not args.quiet)
        frames = DecodedFrames(reader, indices, progress)
        with progress:
            if args.output == STDIO:
                animation = Animation.from_frames(frames)
                buffer = io.BytesIO()
                save_npz(buffer, animation.vertices, animation.faces, animation.fps, start_time=animation.start_time)
                sys.stdout.buffer.write(buffer.getvalue())
                sys.stdout.buffer.flush()
                output_size = len(buffer.getvalue())
            else:
                write_output(args.output, kind, frames)
                output_size = _size_of(args.output, kind, frames)
    if not args.quiet:
        seconds = time.perf_counter() - started
        rate = frames.frames_written / seconds if seconds > 0 else float("inf")
        smoothing = "off" if reader.sigma == 0 and reader.tau == 0 else f"sigma {reader.sigma}, tau {reader.tau}"
        print(
            f"{PROG}: {frames.frames_written} frames x {frames.vertex_count} vertices -> {args.output} "
            f"({format_size(output_size)}), smoothing {smoothing}, {seconds:.2f} s ({rate:.0f} frames/s)",
            file=sys.stderr,
        )
    return 0


def write_output(path: str, kind: str, frames: DecodedFrames) -> None:
    """Write through :func:`rtcodec.io.write_animation` into a staging path committed at the end
    (:mod:`.output_files`)."""
    from ..io import write_animation

    if kind == "folder":
        with staged_frames_folder(path) as staged:
            write_animation(str(staged) + os.sep, frames)
    else:
        with staged_path(path) as staged:
            write_animation(staged, frames)


def _size_of(path: str, kind: str, frames: DecodedFrames) -> int:
    if kind == "folder":
        names = {frame_file_name(i, frames.frame_count) for i in range(frames.frames_written)}
        return sum(entry.stat().st_size for entry in os.scandir(path) if entry.name in names)
    return os.path.getsize(path)


def main(argv: list[str] | None = None) -> int:
    return run(PROG, build_parser(), decode_main, argv)


if __name__ == "__main__":
    sys.exit(main())
