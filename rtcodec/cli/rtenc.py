"""``rtenc``: encode a mesh animation file to .rtb."""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from collections.abc import Iterator

import numpy as np

from ..errors import InputFileError, describe
from ..model import DEFAULT_FPS, Animation, start_time_of
from .common import ProgressBar, add_version, format_size, parse_tolerance, run, warn
from .output_files import STDIO, UsageError, check_output_free, is_folder_name, refuse_inputs, staged_file
from .signals import worker_initializer

__all__ = ["main", "build_parser"]

PROG = "rtenc"

EPILOG = """\
inputs:
  walk.npz                 keys vertices (frames, n, 3), faces (f, 3), optional fps
  frames/  or 'f_*.obj'    an OBJ sequence: a directory or a quoted glob, natural order
  walk.pc2 / walk.mdd      point caches; faces from --mesh BASE (OBJ/PLY/OFF/STL)
  fox.glb / fox.gltf       one clip (--clip NAME or index, default the first) baked at --fps
  -                        .npz bytes on standard input (other formats: give the file's path)

tolerance:
  --tol 0.002              in the animation's units (0: lossless)
  --tol 0.5%               a share of the bounding-box diagonal of the base frame

examples:
  rtenc walk.npz --tol 0.5%                # writes walk.rtb
  rtenc walk.npz -o walk.rtb --tol 0.5%
  rtenc frames/ -o walk.rtb --tol 0.001 --metric l2 --jobs 2
  rtenc long.pc2 --mesh base.obj -o long.rtb --tol 0.01 --window 100 --scheduler tcp://10.0.0.5:8786
  rtenc walk.pc2 --mesh walk_base.obj -o walk.rtb --tol 0.2%
  rtenc fox.glb --list-clips
  rtenc fox.glb --clip Run --fps 30 -o run.rtb --tol 0.5%
  rtenc walk.npz -o walk.rtb --tol 0.5% --no-metadata   # no META: smallest file, no source path
  cat walk.npz | rtenc - -o - --tol 0.01 > walk.rtb

output:
  -o OUT.rtb, or - for standard output; without -o, INPUT's name with .rtb
  (walk.npz -> walk.rtb, frames/ -> frames.rtb; standard input -> standard output).
  The output is written to a temporary file beside it and renamed when complete:
  an error or a signal (Ctrl-C, SIGTERM, SIGHUP) leaves no partial file and an
  existing output untouched. An existing output is replaced only with --force; an
  output that is one of the inputs is refused.
Exit status: 0 done, 1 bad input or data, 2 bad usage, 128+N ended by signal N.
"""

USAGE = """rtenc INPUT --tol TOL [-o OUT.rtb] [options]
       rtenc INPUT --list-clips"""

# metadata of the input copied into META; long per-frame lists (e.g. OBJ file names) stay out
_METADATA_KEYS = (
    "source",
    "format",
    "clip",
    "clip_index",
    "start_time",
    "base_mesh",
    "notes",
    "pc2_start_frame",
    "pc2_sample_rate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        usage=USAGE,
        description="Encode a mesh animation (constant connectivity) to an .rtb file.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("input", metavar="INPUT", help="animation file, OBJ directory or glob, or - for .npz on stdin")
    parser.add_argument(
        "-o", "--output", metavar="OUT.rtb", help="output file, or - for stdout (default: INPUT's name with .rtb)"
    )
    parser.add_argument(
        "--tol",
        type=parse_tolerance,
        metavar="TOL",
        help="required: the tolerance, a length or a percentage of the base frame's bbox diagonal (e.g. 0.5%%)",
    )
    parser.add_argument(
        "--metric",
        choices=("max", "l2"),
        default="max",
        help="max: every vertex within tol (default); l2: the paper's mean per-frame RMSE",
    )
    parser.add_argument(
        "--window",
        type=_window,
        metavar="N|auto",
        help="frames per window (default: from a memory budget); auto: split each such block where that makes the "
        "file smaller (slower)",
    )
    parser.add_argument(
        "--jobs",
        type=_positive_int,
        default=1,
        metavar="N",
        help="windows encoded in parallel by N processes (default 1); with --scheduler, windows in flight on the "
        "cluster",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="encode windows as tasks on a Dask cluster (e.g. tcp://10.0.0.5:8786); needs pip install rtcodec[dask]",
    )
    parser.add_argument(
        "--base-frame",
        type=_non_negative_int,
        default=0,
        metavar="K",
        help="frame used as the base mesh (default 0; must lie in the first window)",
    )
    parser.add_argument(
        "--segmenter",
        choices=("grow", "paper"),
        default="grow",
        help="grow: region growing (default); paper: the paper's shrinking sets",
    )
    parser.add_argument(
        "--no-skinning",
        dest="skinning",
        action="store_false",
        help="pieces only: do not try bone bases (a few pieces, most vertices blended between two), which suit soft "
        "motion",
    )
    parser.add_argument(
        "--fit-search",
        dest="fit_search",
        action="store_const",
        const=True,
        default=None,
        help="also segment every window within half the fit tolerance and keep the better (twice the time); default: "
        "only for short streams",
    )
    parser.add_argument(
        "--no-fit-search",
        dest="fit_search",
        action="store_const",
        const=False,
        help="one segmentation per window, whatever the stream's size",
    )
    parser.add_argument(
        "--order",
        choices=("input", "vertices", "canonical"),
        default="input",
        help="what the decoded mesh keeps of the input's order: input: vertices and faces (default); vertices: the "
        "vertex order, faces in the coder's order (smaller; the same triangles); canonical: neither "
        "(smallest; decoded vertex order differs from the input)",
    )
    parser.add_argument(
        "--mesh-codec", choices=("valence", "raw"), default=None, help="base mesh coding (default: valence)"
    )
    parser.add_argument(
        "--rank-jumps",
        action="store_true",
        help="code the base mesh's order walks with rank jumps only, not nearest jumps: a few %% more bytes for the "
        "order, faster to open",
    )
    parser.add_argument("--mesh", metavar="BASE", help="base mesh file with the faces, for .pc2 and .mdd inputs")
    parser.add_argument("--clip", metavar="NAME", help="glTF clip to bake: name or index (default: the first)")
    parser.add_argument(
        "--fps",
        type=_positive_float,
        metavar="F",
        help="frames per second (overrides the input's; for glTF the bake rate)",
    )
    parser.add_argument("--list-clips", action="store_true", help="print the glTF file's clips and exit")
    parser.add_argument(
        "--no-metadata",
        dest="metadata",
        action="store_false",
        help="write no META chunk (the input's path, format and clip, and the encoder's settings): a smaller file, "
        "the same frames",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress, no warnings and no summary")
    parser.add_argument("--force", "-f", action="store_true", help="replace an existing output file")
    add_version(parser, PROG)
    return parser


def _window(text: str) -> int | str:
    return "auto" if text == "auto" else _positive_int(text)


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1: {text!r}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number: {text!r}")
    return value


_SIGNATURES = (
    (b"PK\x03\x04", "npz"),
    (b"glTF", "a binary glTF (.glb)"),
    (b"POINTCACHE2\x00", "a Point Cache 2 file (.pc2)"),
    (b"\x89RTB\r\n\x1a\n", "an .rtb file (decode it with rtdec)"),
)


def sniff(data: bytes) -> str:
    """What the first bytes of ``data`` look like: ``"npz"``, a format's description, or ``"unknown"``."""
    for signature, name in _SIGNATURES:
        if data.startswith(signature):
            return name
    head = data[:64].lstrip()
    if head.startswith(b"{"):
        return "a glTF JSON file (.gltf)"
    if head[:2] in (b"v ", b"# ", b"o ", b"vn", b"vt", b"mt", b"g "):
        return "an OBJ file"
    return "unknown"


def read_npz_bytes(data: bytes, fps: float | None, where: str = "<stdin>") -> Animation:
    """An :class:`Animation` from the bytes of an .npz file (keys vertices, faces, optional fps and
    start_time); bytes of another format are refused naming it."""
    from ..io.npz import read_npz

    kind = sniff(data)
    if kind != "npz":
        found = (
            "no bytes" if not data else (f"what looks like {kind}" if kind != "unknown" else "bytes of no known format")
        )
        raise InputFileError(
            describe(
                "standard input takes .npz only; for other formats give the file's path as INPUT",
                expected="npz (zip) bytes",
                found=found,
                path=where,
            )
        )
    stored = read_npz(data, where=where)
    fps = fps if fps is not None else (stored.fps if stored.fps is not None else DEFAULT_FPS)
    return Animation(
        stored.vertices,
        stored.faces,
        fps=fps,
        metadata={"source": where, "format": "npz"},
        start_time=stored.start_time,
    )


class TrackedSource:
    """A frame source over another that counts frames, drives a progress bar and can look ahead.

    ``peek(k)`` reads frames ``0..k`` early (kept and yielded again by the iteration).
    Iterable once. ``metadata``: the input's, limited to short descriptive keys.
    """

    def __init__(self, source, progress: ProgressBar | None = None):
        self._source = source
        self.faces = source.faces
        self.vertex_count = source.vertex_count
        self.frame_count = source.frame_count
        self.fps = source.fps
        self.start_time = start_time_of(source)
        metadata = dict(getattr(source, "metadata", {}) or {})
        self.metadata = {key: metadata[key] for key in _METADATA_KEYS if key in metadata}
        self.progress = progress
        self.frames_read = 0
        self._frames = iter(source)
        self._ahead: list[np.ndarray] = []

    def peek(self, index: int) -> np.ndarray | None:
        """Frame ``index`` read ahead, or ``None`` if the source has fewer frames."""
        while len(self._ahead) <= index:
            frame = next(self._frames, None)
            if frame is None:
                return None
            self._ahead.append(frame)
        return self._ahead[index]

    def __iter__(self) -> Iterator[np.ndarray]:
        ahead, self._ahead = self._ahead, []
        for frame in itertools.chain(ahead, self._frames):
            self.frames_read += 1
            if self.progress is not None:
                self.progress.update()
            yield frame


def open_input(args: argparse.Namespace):
    """The frame source ``INPUT`` names (``-``: .npz bytes on stdin)."""
    if args.input == STDIO:
        if args.mesh or args.clip:
            raise UsageError("--mesh and --clip need a file INPUT, not -")
        return read_npz_bytes(sys.stdin.buffer.read(), args.fps)
    from ..io import open_frames

    suffix = os.path.splitext(args.input)[1].lower()
    if suffix in (".pc2", ".mdd") and args.mesh is None:
        raise UsageError(f"{args.input} stores no faces: give the base mesh with --mesh BASE (OBJ, PLY, OFF or STL)")
    if suffix == ".rtb":
        raise UsageError(f"{args.input} is already an .rtb file: rtenc reads animations (decode it with rtdec first)")
    return open_frames(args.input, mesh=args.mesh, clip=args.clip, fps=args.fps)


def default_output(input_name: str) -> str:
    """``walk.npz`` -> ``walk.rtb``, ``frames/`` -> ``frames.rtb``, ``-`` -> ``-``; UsageError where
    no name follows (a glob)."""
    if input_name == STDIO:
        return STDIO
    stripped = input_name.rstrip("/" + os.sep)
    if set("*?[") & set(os.path.basename(stripped)) and not os.path.exists(stripped):
        raise UsageError("INPUT is a pattern: give the output's name with -o OUT.rtb")
    if os.path.isdir(stripped):
        return stripped + ".rtb"
    root, suffix = os.path.splitext(stripped)
    if suffix.lower() == ".rtb":
        raise UsageError(f"{input_name} is already an .rtb file: rtenc reads animations (decode it with rtdec first)")
    return root + ".rtb"


def check_output_name(output: str) -> None:
    """A folder is no output for rtenc; a name not ending in .rtb gets a warning."""
    if output == STDIO:
        return
    if is_folder_name(output):
        raise UsageError(
            f"-o {output} is a folder: rtenc writes one .rtb file (give a file name, e.g. "
            f"{os.path.join(output.rstrip('/' + os.sep) or output, 'walk.rtb')})"
        )
    parent = os.path.dirname(output)
    if parent and not os.path.isdir(parent):
        raise UsageError(f"-o {output}: the folder {parent} does not exist")


def input_paths(args: argparse.Namespace, source) -> list[str]:
    """Every file the command reads: INPUT (or the OBJ files it names), --mesh."""
    metadata = getattr(source, "metadata", {}) or {}
    paths = [args.input, *metadata.get("files", [])]
    if args.mesh:
        paths.append(args.mesh)
    return paths


def encode_main(args: argparse.Namespace) -> int:
    if args.list_clips:
        if args.input == STDIO:
            raise UsageError("--list-clips needs a .gltf or .glb file")
        from ..io import list_clips

        for name in list_clips(args.input):
            print(name)
        return 0
    if args.tol is None:
        raise UsageError("the following arguments are required: --tol")
    if args.order == "canonical" and args.mesh_codec == "raw":
        raise UsageError("--order canonical needs the valence mesh codec")
    output = args.output if args.output is not None else default_output(args.input)
    check_output_name(output)
    refuse_inputs(output, [args.input] + ([args.mesh] if args.mesh else []))
    check_output_free(output, args.force)

    started = time.perf_counter()
    source = open_input(args)
    refuse_inputs(output, input_paths(args, source))
    if not args.quiet:
        if output != STDIO and not output.lower().endswith(".rtb"):
            warn(PROG, f"the output {output} does not end in .rtb")
        for note in (getattr(source, "metadata", {}) or {}).get("notes", []):
            warn(PROG, note)
    progress = ProgressBar(source.frame_count, label=PROG, enabled=not args.quiet)
    tracked = TrackedSource(source, progress)
    if not args.metadata:
        tracked.metadata = {}
    from ..api import bbox_diagonal, encode_to
    from ..progress import reporting

    tol, relative = args.tol
    if relative:
        base = tracked.peek(args.base_frame)
        if base is None:
            raise UsageError(f"--base-frame {args.base_frame} is past the input's last frame")
        tol *= bbox_diagonal(base)
    options = dict(
        tol=float(tol),
        metric=args.metric,
        window=args.window,
        base_frame_index=args.base_frame,
        segmenter=args.segmenter,
        skinning=args.skinning,
        fit_search=args.fit_search,
        order=args.order,
        mesh_codec=args.mesh_codec,
        nearest_jumps=not args.rank_jumps,
    )
    executor = None
    client = None
    try:
        if args.scheduler:
            client = _dask_client(args.scheduler)
            options.update(executor=client.get_executor(), jobs=max(args.jobs, 2))
        elif args.jobs > 1:
            executor = _worker_pool(args.jobs)
            options.update(executor=executor, jobs=args.jobs)
        with progress, reporting(progress), staged_file(output) as sink:
            progress.start_ticking()
            encoder = encode_to(tracked, sink, **options)
    except BaseException:
        if executor is not None:
            _stop_workers(executor)
            executor = None
        raise
    finally:
        if executor is not None:
            executor.shutdown(wait=True)
        if client is not None:
            client.close()
    if not args.quiet:
        print(summary_line(tracked, encoder, time.perf_counter() - started), file=sys.stderr)
    return 0


def _dask_client(address: str):
    """A dask.distributed client of the scheduler at ``address`` (the optional ``dask`` extra)."""
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask.distributed: pip install 'rtcodec[dask]'") from None
    try:
        return Client(address, timeout=5)
    except (OSError, TimeoutError) as exc:
        raise InputFileError(f"cannot reach the Dask scheduler at {address!r} ({exc})") from None


def _worker_pool(jobs: int):
    """A process pool whose workers leave SIGINT and SIGHUP to the parent, which stops them."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(jobs, initializer=worker_initializer)


def _stop_workers(executor) -> None:
    """Cancel queued windows and end the workers now (a window in progress may take long)."""
    executor.shutdown(wait=False, cancel_futures=True)
    # ProcessPoolExecutor has no public way to stop running tasks; its process table is private
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        process.terminate()
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        process.join(timeout=5)


def summary_line(source: TrackedSource, encoder, seconds: float) -> str:
    """``frames, vertices, raw size, output size, ratio, max error, pieces, time`` on one line."""
    stats = encoder.stats
    frames, vertices = source.frames_read, source.vertex_count
    raw_size = frames * vertices * 12
    ratio = raw_size / stats.total_size if stats.total_size else float("inf")
    pieces = sum(w.piece_count for w in stats.windows)
    small = sum(w.small_vertex_count for w in stats.windows)
    return (
        f"{PROG}: {frames} frames x {vertices} vertices, raw {format_size(raw_size)} -> "
        f"{format_size(stats.total_size)} ({ratio:.1f}:1), max error {stats.max_error:.4g} (tol {encoder.tol:.4g}, "
        f"{encoder.metric}), {pieces} pieces + {small} small vertices in {len(stats.windows)} "
        f"window{'' if len(stats.windows) == 1 else 's'}, {seconds:.2f} s"
    )


def main(argv: list[str] | None = None) -> int:
    return run(PROG, build_parser(), encode_main, argv)


if __name__ == "__main__":
    sys.exit(main())
