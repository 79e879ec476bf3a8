"""Benchmark decode-side smoothing (rtcodec.rt.smooth) on one animation.

Prints, for sigma in {0, 1, 2} x tau in {0, 3, 7}: streaming frames/s (push
every frame + finish, median of --runs runs), microseconds per frame, and
random-access frames/s (smooth_frame on --random-count frames); then the ring
matrix build time per sigma. Target: sigma 1, tau 3 far above 1000 frames/s
(< 0.3 ms per frame) on the chicken (3030 vertices, 400 frames).

    python tools/bench_smooth.py [path.npz] [--runs 5]      # from the repository root
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from rtcodec.rt.smooth import StreamingSmoother, ring_mean_matrix, smooth_frame

DEFAULT_PATH = (
    Path(__file__).resolve().parents[1].parent / "shared" / "data" / "anim" / "chicken-crossing" / "chickenCrossing.npz"
)


def stream_seconds(frames: list[np.ndarray], base, faces, sigma: int, tau: int) -> float:
    start = time.perf_counter()
    smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=None)
    produced = 0
    for frame in frames:
        produced += len(smoother.push(frame))
    produced += len(smoother.finish())
    elapsed = time.perf_counter() - start
    if produced != len(frames):
        raise SystemExit(f"smoother produced {produced} frames for {len(frames)} pushed")
    return elapsed


def random_access_seconds(frames, base, ring, tau: int, indices: np.ndarray) -> float:
    start = time.perf_counter()
    for index in indices:
        smooth_frame(frames.__getitem__, int(index), len(frames), base, ring, tau)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", type=Path, default=DEFAULT_PATH)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--random-count", type=int, default=50)
    args = parser.parse_args()

    data = np.load(args.path)
    vertices, faces = data["vertices"], data["faces"]
    frames = list(vertices)  # per-frame views, as a decoder would hand them over
    base = vertices[0]
    frame_count, vertex_count = vertices.shape[:2]
    rng = np.random.default_rng(0)
    indices = rng.integers(0, frame_count, size=args.random_count)
    print(
        f"{args.path.name}: {vertex_count} vertices, {frame_count} frames, {len(faces)} faces; "
        f"median of {args.runs} runs"
    )
    print(f"{'sigma':>5} {'tau':>4} {'stream fps':>11} {'us/frame':>9} {'random fps':>11}")
    for sigma in (0, 1, 2):
        ring = ring_mean_matrix(faces, vertex_count, sigma)
        for tau in (0, 3, 7):
            seconds = statistics.median(stream_seconds(frames, base, faces, sigma, tau) for _ in range(args.runs))
            random_seconds = statistics.median(
                random_access_seconds(frames, base, ring, tau, indices) for _ in range(args.runs)
            )
            print(
                f"{sigma:5d} {tau:4d} {frame_count / seconds:11.0f} "
                f"{1e6 * seconds / frame_count:9.1f} {len(indices) / random_seconds:11.0f}"
            )
    print(f"{'sigma':>5} {'ring nnz':>9} {'build ms':>9}")
    for sigma in (0, 1, 2, 3):
        times = []
        for _ in range(args.runs):
            start = time.perf_counter()
            ring = ring_mean_matrix(faces, vertex_count, sigma)
            times.append(time.perf_counter() - start)
        print(f"{sigma:5d} {ring.nnz:9d} {1e3 * statistics.median(times):9.2f}")


if __name__ == "__main__":
    main()
