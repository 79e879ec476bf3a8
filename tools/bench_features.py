"""Ablation: the chicken's default-window file sizes with this encoder's newer features off, then on one by one.

    python tools/bench_features.py [--input PATH] [--tols 1 0.5 0.1 0.01]

Rows, each adding one feature to the row before: held keys only, with small vertices predicted
by one touching piece (the encoder before these features); + linear keys where they make the window smaller
(spec 4.5); + small vertices predicted within 4 edges, by one piece or a blend of two (spec 4.6).
Features are switched off by replacing the encoder's internals in this process, so the output is
what the encoder would write without them. Prints a markdown table of bytes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import rtcodec
import rtcodec.rt.quantize as quantize
import rtcodec.stream.window_search as window_search

DEFAULT_INPUT = Path(__file__).resolve().parents[1].parent / "shared/data/anim/chicken-crossing/chickenCrossing.npz"


def _held_keys_only(basis, frames, budget, settings, first_frame=0):
    return window_search.written_window(basis, frames, budget, settings, first_frame)


def _touching_piece_only(choose):
    def choose_single(basis, frames, faces, ring_count=4):
        references, second, weights = choose(basis, frames, faces, ring_count=1)
        return references, np.full_like(second, -1), np.zeros_like(weights)

    return choose_single


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--input", type=Path, default=DEFAULT_INPUT)
    parser.add_argument("--tols", type=float, nargs="+", default=[1.0, 0.5, 0.1, 0.01])
    args = parser.parse_args(argv)
    with np.load(args.input) as archive:
        animation = rtcodec.Animation(archive["vertices"], archive["faces"])
    held_or_linear, choose = window_search.held_or_linear, quantize.choose_references
    rows = [
        ("held keys, small vertices by one touching piece", _held_keys_only, _touching_piece_only(choose)),
        ("+ linear keys where they are the better point (size x e2)", held_or_linear, _touching_piece_only(choose)),
        ("+ small vertices by one or two pieces within 4 edges", held_or_linear, choose),
    ]
    print("| encoder | " + " | ".join(f"tol {t:g}" for t in args.tols) + " |")
    print("|---|" + "---|" * len(args.tols))
    try:
        for name, keys, predictions in rows:
            window_search.held_or_linear, quantize.choose_references = keys, predictions
            sizes = [len(rtcodec.encode(animation, tol=tol, jobs=1)) for tol in args.tols]
            print(f"| {name} | " + " | ".join(str(size) for size in sizes) + " |", flush=True)
    finally:
        window_search.held_or_linear, quantize.choose_references = held_or_linear, choose
    return 0


if __name__ == "__main__":
    sys.exit(main())
