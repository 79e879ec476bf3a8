"""``rtdemo``: encode and decode the packaged sample animation and print what it cost and gained."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from .common import add_version, format_size, parse_tolerance, run
from .output_files import UsageError, check_output_free, staged_file

__all__ = ["main", "build_parser", "demo"]

PROG = "rtdemo"

DEFAULT_TOL = "0.5%"

EPILOG = """\
The sample is rtcodec.samples.sample_animation(): a three-segment arm (3074
vertices, 120 frames) that bends at two joints, twists at the tip and trembles
at its end, built with numpy (no data file).

examples:
  rtdemo                          tol 0.5% of the bbox diagonal, metric max
  rtdemo --tol 0.1% --out arm.rtb
  rtdemo --tol 0.002 --metric l2

Exit status 0 when every decoded vertex is within the tolerance (metric max,
unsmoothed) or the L2 error is (metric l2); 1 otherwise.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Encode and decode rtcodec's sample animation; print sizes, errors and speeds.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--tol",
        type=parse_tolerance,
        default=parse_tolerance(DEFAULT_TOL),
        metavar="TOL",
        help=f"a length, or a percentage of the bbox diagonal (default {DEFAULT_TOL.replace('%', '%%')})",
    )
    parser.add_argument("--metric", choices=("max", "l2"), default="max", help="error metric (default max)")
    parser.add_argument("--frames", type=int, default=120, metavar="N", help="frames of the sample (default 120)")
    parser.add_argument(
        "--mesh-codec", choices=("valence", "raw"), default=None, help="base mesh coding (default: valence)"
    )
    parser.add_argument("--out", metavar="FILE.rtb", help="also write the encoded file here")
    parser.add_argument("--force", "-f", action="store_true", help="replace an existing --out file")
    add_version(parser, PROG)
    return parser


def demo(
    *, tol: float, relative: bool, metric: str = "max", frame_count: int = 120, mesh_codec: str | None = None
) -> dict:
    """Encode and decode the sample; return the numbers the table shows."""
    from .. import decode, encode
    from ..samples import sample_animation

    animation = sample_animation(frame_count)
    vertices = animation.vertices
    diagonal = float(np.linalg.norm(vertices[0].max(axis=0) - vertices[0].min(axis=0)))
    absolute_tol = float(tol * diagonal if relative else tol)

    started = time.perf_counter()
    data = encode(animation, tol=absolute_tol, metric=metric, mesh_codec=mesh_codec)
    encode_seconds = time.perf_counter() - started

    started = time.perf_counter()
    decoded = decode(data, smooth=False)
    decode_seconds = time.perf_counter() - started
    smoothed = decode(data, smooth=True)

    errors = np.linalg.norm(decoded.vertices.astype(np.float64) - vertices, axis=2)  # (frames, n)
    smoothed_errors = np.linalg.norm(smoothed.vertices.astype(np.float64) - vertices, axis=2)
    e2 = float(np.mean(np.sqrt(np.mean(errors**2, axis=1))))
    smoothed_e2 = float(np.mean(np.sqrt(np.mean(smoothed_errors**2, axis=1))))
    raw_size = int(vertices.shape[0] * vertices.shape[1] * 12)
    from ..stream.inspect import inspect

    info = inspect(data)
    return dict(
        data=data,
        vertex_count=animation.vertex_count,
        face_count=int(animation.faces.shape[0]),
        frame_count=animation.frame_count,
        diagonal=diagonal,
        tol=absolute_tol,
        metric=metric,
        raw_size=raw_size,
        encoded_size=len(data),
        ratio=raw_size / len(data),
        max_error=float(errors.max()),
        e2=e2,
        smoothed_max_error=float(smoothed_errors.max()),
        smoothed_e2=smoothed_e2,
        smoothing=(info["sigma"], info["tau"]),
        big_pieces=info["big_pieces"],
        small_pieces=info["small_pieces"],
        rts_kept_percent=info["rts_kept_percent"],
        encode_seconds=encode_seconds,
        decode_frames_per_second=animation.frame_count / decode_seconds if decode_seconds > 0 else float("inf"),
        within_tol=(float(errors.max()) if metric == "max" else e2) <= absolute_tol,
    )


def demo_main(args: argparse.Namespace) -> int:
    if args.frames < 1:
        raise UsageError("--frames must be >= 1")
    if args.out:
        check_output_free(args.out, args.force)
    tol, relative = args.tol
    result = demo(tol=tol, relative=relative, metric=args.metric, frame_count=args.frames, mesh_codec=args.mesh_codec)
    measured = result["max_error"] if args.metric == "max" else result["e2"]
    measured_smoothed = result["smoothed_max_error"] if args.metric == "max" else result["smoothed_e2"]
    measure = "max" if args.metric == "max" else "L2 (e2)"
    verdict = "within tol" if result["within_tol"] else "OVER TOL"
    rows = [
        ("sample", f"rtcodec.samples.sample_animation() (bbox diagonal {result['diagonal']:.4g})"),
        ("vertices", f"{result['vertex_count']}   ({result['face_count']} faces)"),
        ("frames", f"{result['frame_count']}"),
        ("raw size", f"{result['raw_size']} bytes ({format_size(result['raw_size'])}, float32 xyz)"),
        ("encoded size", f"{result['encoded_size']} bytes ({format_size(result['encoded_size'])})"),
        (
            "compression ratio",
            f"{result['ratio']:.1f} : 1   "
            f"({8 * result['encoded_size'] / (result['vertex_count'] * result['frame_count']):.3f} bits per "
            "vertex per frame)",
        ),
        (
            "tolerance",
            f"{result['tol']:.6g} ({args.metric})" + (f" = {100 * tol:g}% of the diagonal" if relative else ""),
        ),
        (f"{measure} error, unsmoothed", f"{measured:.6g}   {verdict}"),
        (
            f"{measure} error, default decode",
            f"{measured_smoothed:.6g}   (smoothing sigma {result['smoothing'][0]}, tau {result['smoothing'][1]}: "
            "the encoder's pick: within tol and nearest the input)",
        ),
        (
            "pieces",
            f"{result['big_pieces']} big, {result['small_pieces']} small vertices, {result['rts_kept_percent']:.1f}% "
            "of RTs kept",
        ),
        ("encode time", f"{result['encode_seconds']:.2f} s"),
        (
            "decode speed",
            f"{result['decode_frames_per_second']:.0f} frames/s (unsmoothed, whole file: base mesh included)",
        ),
    ]
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"{name.ljust(width)}  {value}")
    if args.out:
        with staged_file(args.out) as sink:
            sink.write(result["data"])
        print(f"{'written'.ljust(width)}  {args.out}")
    return 0 if result["within_tol"] else 1


def main(argv: list[str] | None = None) -> int:
    return run(PROG, build_parser(), demo_main, argv)


if __name__ == "__main__":
    sys.exit(main())
