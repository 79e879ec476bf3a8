"""File size on the chicken at the paper's tolerances, beside the paper's table 1.

    python tools/bench_size.py [--input PATH] [--tols 1 0.5 0.1 0.01] [--windows 0 50 20] [--mesh-codec raw|valence]
    python tools/bench_size.py --windows 173 50 auto        # the table of docs/PERFORMANCE.md

``--windows 0`` means one window for the whole animation, ``auto`` the encoder's automatic split
(of blocks of the default window). Prints one markdown
row per (tol, window): bytes, KiB, the paper's size, the ratio to it (target:
<= 0.5), max error (unsmoothed, must be <= tol), pieces, small vertices,
% RTs kept, bytes per chunk kind and encode seconds.
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

import numpy as np

import rtcodec
from rtcodec import metrics
from rtcodec.api import encode_to

DEFAULT_INPUT = Path(__file__).resolve().parents[1].parent / "shared/data/anim/chicken-crossing/chickenCrossing.npz"
PAPER_TABLE_1 = {
    1.0: (37.2, 6, 0, 13.4),
    0.5: (42.7, 20, 2, 20.3),
    0.1: (129.9, 113, 48, 55.3),
    0.01: (1085.8, 216, 547, 84.3),
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--input", type=Path, default=DEFAULT_INPUT)
    parser.add_argument("--tols", type=float, nargs="+", default=[1.0, 0.5, 0.1, 0.01])
    parser.add_argument(
        "--windows",
        nargs="+",
        default=["0", "50", "20"],
        help="frames per window; 0: one window; auto: the encoder's automatic split",
    )
    parser.add_argument("--metric", default="max")
    parser.add_argument("--mesh-codec", default=None)
    parser.add_argument("--segmenter", default="grow")
    args = parser.parse_args(argv)
    data = np.load(args.input)
    animation = rtcodec.Animation(data["vertices"], data["faces"])
    print(
        f"{args.input.name}: {animation.vertex_count} vertices, {animation.frame_count} frames, metric "
        f"{args.metric}, segmenter {args.segmenter}\n"
    )
    print(
        "| tol | window (count) | bytes | KiB | paper K | ratio | max err | pieces | small | % RTs | mesh | labels | "
        "RT tables | small tab | encode s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for tol in args.tols:
        for window in args.windows:
            sink = io.BytesIO()
            start = time.perf_counter()
            chosen = "auto" if window == "auto" else (int(window) or animation.frame_count)
            encoder = encode_to(
                animation,
                sink,
                tol=tol,
                metric=args.metric,
                window=chosen,
                mesh_codec=args.mesh_codec,
                segmenter=args.segmenter,
            )
            seconds = time.perf_counter() - start
            size = len(sink.getvalue())
            decoded = rtcodec.decode(sink.getvalue(), smooth=False).vertices
            error = metrics.max_error(animation.vertices, decoded)
            stats = encoder.stats
            windows = stats.windows
            keys = sum(w.key_count for w in windows)
            slots = sum(w.piece_count * w.frame_count for w in windows)
            paper = PAPER_TABLE_1.get(tol)
            paper_k = f"{paper[0]}" if paper else ""
            ratio = f"{size / 1024 / paper[0]:.3f}" if paper else ""
            print(
                f"| {tol:g} | {window if window != '0' else 'all'} ({len(windows)}) | {size} | {size / 1024:.1f} | "
                f"{paper_k} | {ratio} | {error:.4g} | {sum(w.piece_count for w in windows)} | "
                f"{sum(w.small_vertex_count for w in windows)} | "
                f"{100 * keys / max(slots, 1):.1f} | {stats.mesh_size} | {sum(w.label_size for w in windows)} | "
                f"{sum(w.table_size for w in windows)} | {sum(w.small_size for w in windows)} | {seconds:.1f} |"
            )
            sys.stdout.flush()
    print(
        "\nratio = KiB / paper K (the paper's K read as KiB; read as 1000 bytes the ratios are 2.4% larger). Pieces "
        "and small vertices are summed over windows."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
