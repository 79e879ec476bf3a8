"""Estimate: how many RT keys would linear interpolation between keys need, against holding them?

    python tools/estimate_interpolated_keys.py [--input chickenCrossing.npz] [--frames 173] [--tol 0.01]

Segments the first ``--frames`` frames as the encoder does (fit share 0.65 tol), then for each
piece fits a rigid transform to every frame (least squares) and greedily extends each key as far
as interpolating the rotation vector and the centre linearly between two fitted frames keeps every
vertex of the piece within the fit tolerance. Prints the encoder's held keys beside that count.
A crude upper bound on the keys interpolation needs (keys are the fits at key frames, not
optimised), to judge whether an interpolating key mode is worth a format change; it is not one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rtcodec.rt.basis import rotation_matrices, rotation_vectors
from rtcodec.rt.kabsch import apply_rigid, fit_rigid
from rtcodec.rt.segment import segment

DEFAULT_INPUT = Path(__file__).resolve().parents[1].parent / "shared/data/anim/chicken-crossing/chickenCrossing.npz"
FIT_SHARE = 0.65  # roughly the encoder's share of tol for the fit (rtcodec.rt.quantize.split_budget)


def interpolated_key_count(source: np.ndarray, targets: np.ndarray, tol: float) -> int:
    """Keys of one piece (``source`` (n, 3) base points, ``targets`` (F, n, 3)) under linear interpolation."""
    rotations, source_centre, target_centres = fit_rigid(source, targets)
    rotvecs = rotation_vectors(rotations)
    frame_count = targets.shape[0]

    def worst(a: int, b: int) -> float:
        t = ((np.arange(a, b + 1) - a) / (b - a))[:, None]
        rv = rotvecs[a] + (rotvecs[b] - rotvecs[a]) * t
        centres = target_centres[a] + (target_centres[b] - target_centres[a]) * t
        predicted = apply_rigid(rotation_matrices(rv), np.broadcast_to(source_centre[a], centres.shape), centres, source)
        return float(np.sqrt(((predicted - targets[a : b + 1]) ** 2).sum(-1)).max())

    keys, start = 1, 0
    while start < frame_count - 1:
        end = start + 1
        while end + 1 < frame_count and worst(start, end + 1) <= tol:
            end += 1
        keys, start = keys + 1, end
    return keys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--input", type=Path, default=DEFAULT_INPUT)
    parser.add_argument("--frames", type=int, default=173)
    parser.add_argument("--tol", type=float, default=0.01, help="absolute, or a share of the base diagonal with --relative")
    parser.add_argument("--relative", action="store_true")
    args = parser.parse_args(argv)
    data = np.load(args.input)
    frames = data["vertices"][: args.frames].astype(np.float64)
    tol = args.tol * float(np.linalg.norm(np.ptp(frames[0], axis=0))) if args.relative else args.tol
    basis = segment(frames, frames[0], data["faces"], tol=FIT_SHARE * tol, small_groups=False, prune_small_pieces=True)
    interpolated = sum(
        interpolated_key_count(frames[0, basis.labels == p], frames[:, basis.labels == p], FIT_SHARE * tol) for p in range(basis.piece_count)
    )
    print(f"{args.input.name}: {args.frames} frames, tol {tol:.4g}, {basis.piece_count} pieces: held keys {basis.key_count}, "
          f"interpolated keys {interpolated} ({interpolated / basis.key_count:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
