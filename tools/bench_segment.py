"""Benchmark the RT segmenters on the chicken: time, pieces, small vertices, % RTs, size.

Prints a markdown table (one row per tolerance x segmenter x window length) beside
the paper's table 1. Size is the paper's formula with Q = 16 bits a float::

    bits = (K * 6 + S * F * 3) * Q + N * log2(P + 1)

summed over windows (K keys, S small vertices, F frames, P big pieces of each
window; big and small are summed over windows too; max error and e2, the
mean over frames of the per-frame RMSE, are the worst window's). ``--base animation`` fits every
window against the animation's frame 0; ``--base window`` against the window's
own first frame (as the paper's hand-cut sequences had their own base meshes).

From the repository root:

    python tools/bench_segment.py
    python tools/bench_segment.py --tols 0.1 0.01 --segmenter grow --window 50 400
    python tools/bench_segment.py --segmenter grow --window 0 --codec-mode
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from rtcodec.rt.segment import segment

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared/data/anim/chicken-crossing/chickenCrossing.npz"

# the paper's table 1 (chicken): tol -> (big, small, % RTs, size K)
PAPER_ROWS = {
    1.0: (6, 0, 13.4, 37.2),
    0.5: (20, 2, 20.3, 42.7),
    0.1: (113, 48, 55.3, 129.9),
    0.01: (216, 547, 84.3, 1085.8),
}


def size_formula_bits(
    key_count: int, small_count: int, frame_count: int, vertex_count: int, piece_count: int, quant_bits: int = 16
) -> float:
    """The paper's size proxy for one window, in bits."""
    return (key_count * 6 + small_count * frame_count * 3) * quant_bits + vertex_count * math.log2(piece_count + 1)


def run(
    frames: np.ndarray,
    faces: np.ndarray,
    tol: float,
    segmenter: str,
    window: int,
    metric: str,
    base_choice: str = "animation",
    codec_mode: bool = False,
) -> dict:
    """Segment ``frames`` in windows of ``window`` frames; totals over windows (pieces/small summed)."""
    totals = dict(time_s=0.0, cpu_s=0.0, big=0, small=0, keys=0, transforms=0, max_error=0.0, e2=0.0, bits=0.0)
    for start in range(0, frames.shape[0], window):
        chunk = frames[start : start + window].astype(np.float64)
        base = (frames[0] if base_choice == "animation" else chunk[0]).astype(np.float64)
        began, began_cpu = time.perf_counter(), time.process_time()
        basis = segment(
            chunk,
            base,
            faces,
            tol=tol,
            metric=metric,
            segmenter=segmenter,
            small_groups=not codec_mode,
            prune_small_pieces=codec_mode,
        )
        totals["time_s"] += time.perf_counter() - began
        totals["cpu_s"] += time.process_time() - began_cpu
        error = np.linalg.norm(basis.reconstruct() - chunk, axis=2)
        totals["max_error"] = max(totals["max_error"], float(error.max()))
        totals["e2"] = max(totals["e2"], float(np.sqrt((error**2).mean(axis=1)).mean()))
        totals["big"] += basis.piece_count
        totals["small"] += basis.small_vertex_count
        totals["keys"] += basis.key_count
        totals["transforms"] += basis.piece_count * basis.frame_count
        totals["bits"] += size_formula_bits(
            basis.key_count, basis.small_vertex_count, basis.frame_count, basis.vertex_count, basis.piece_count
        )
    return totals


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="npz with vertices (F,N,3) and faces")
    parser.add_argument("--tols", type=float, nargs="+", default=[1.0, 0.5, 0.1, 0.01])
    parser.add_argument("--segmenter", nargs="+", default=["grow", "paper"], choices=["grow", "paper"])
    parser.add_argument(
        "--window",
        type=int,
        nargs="+",
        default=[0, 50],
        help="frames per window; 0 = the whole animation as one window",
    )
    parser.add_argument("--metric", default="max", choices=["max", "l2"])
    parser.add_argument(
        "--base",
        default="animation",
        choices=["animation", "window"],
        help="base mesh of every window: the animation's frame 0, or the window's first frame",
    )
    parser.add_argument(
        "--codec-mode",
        action="store_true",
        help="segment as the encoder does: small_groups=False, prune_small_pieces=True",
    )
    args = parser.parse_args(argv)
    data = np.load(args.data)
    frames, faces = data["vertices"], data["faces"]
    frame_count, vertex_count = frames.shape[:2]
    print(
        f"data: {args.data.name}, {vertex_count} vertices x {frame_count} frames, metric {args.metric}, base "
        f"{args.base}, codec mode {args.codec_mode}\n"
    )
    print("| tol | segmenter | window | time s | cpu s | big | small | % RTs | max error | e2 | size KiB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for tol in args.tols:
        for window in args.window:
            window = window or frame_count
            for segmenter in args.segmenter:
                r = run(frames, faces, tol, segmenter, window, args.metric, args.base, args.codec_mode)
                rts = 100.0 * r["keys"] / r["transforms"] if r["transforms"] else 0.0
                print(
                    f"| {tol:g} | {segmenter} | {window} | {r['time_s']:.2f} | {r['cpu_s']:.2f} | {r['big']} | "
                    f"{r['small']} | {rts:.1f} | {r['max_error']:.4g} | {r['e2']:.4g} | {r['bits'] / 8192:.1f} |",
                    flush=True,
                )
        if tol in PAPER_ROWS:
            big, small, rts, size = PAPER_ROWS[tol]
            print(f"| {tol:g} | paper table 1 | hand cut | | | {big} | {small} | {rts} | | | {size} K |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
