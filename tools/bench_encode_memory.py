"""Peak memory of a streaming encode: a long PC2 animation encoded window by window.

    python tools/bench_encode_memory.py [--frames 5000] [--vertices 3000] [--tol 0.01] [--window N]

Writes a generated animation (a wavy, twisting grid: rigid-ish pieces and soft
parts) as PC2 plus an OBJ base mesh to a temporary folder, frame by frame, then
encodes it in a fresh process that streams frames from the PC2 reader, sampling
that process's current resident set (VmRSS) at every frame. Prints peak RSS,
the RSS after imports, the .rtb size and the time. Target: peak < 300 MB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_CHILD = r"""
import json, sys, time
def rss():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmRSS:"))
import rtcodec
from rtcodec.io import open_frames
from rtcodec.api import encode_to
after_imports = rss()
source = open_frames(sys.argv[1], mesh=sys.argv[2])
peak = [after_imports]
class Sampled:
    faces, vertex_count, frame_count, fps = source.faces, source.vertex_count, source.frame_count, source.fps
    def __iter__(self):
        for frame in source:
            peak[0] = max(peak[0], rss())
            yield frame
start = time.perf_counter()
window = int(sys.argv[5]) if sys.argv[5] != "0" else None
with open(sys.argv[3], "wb") as sink:
    encoder = encode_to(Sampled(), sink, tol=float(sys.argv[4]), window=window)
print(json.dumps(dict(after_imports=after_imports, peak=max(peak[0], rss()), seconds=time.perf_counter() - start,
                      windows=len(encoder.stats.windows), window=encoder.window, size=encoder.stats.total_size)))
"""


class GeneratedFrames:
    """A frame source computing each frame on demand (never the whole animation in memory)."""

    def __init__(self, frame_count: int, vertex_count: int):
        side = int(np.ceil(np.sqrt(vertex_count)))
        y, x = np.mgrid[0:side, 0:side].astype(np.float64)
        self.grid = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)[:vertex_count] / side
        index = np.arange(side * side).reshape(side, side)
        a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel()
        faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
        self.faces = faces[(faces < vertex_count).all(axis=1)].astype(np.int32)
        self.vertex_count, self.frame_count, self.fps = vertex_count, frame_count, 30.0

    def __iter__(self):
        x, y = self.grid[:, 0], self.grid[:, 1]
        for i in range(self.frame_count):
            t = i / 30.0
            angle = 0.8 * np.sin(0.7 * t) * (x > 0.5)  # the right half hinges rigidly
            frame = self.grid.copy()
            frame[:, 0] = np.where(x > 0.5, 0.5 + (x - 0.5) * np.cos(angle), x)
            frame[:, 2] = np.where(
                x > 0.5, (x - 0.5) * np.sin(angle), 0.02 * np.sin(6 * y + 2 * t)
            )  # left half ripples
            yield (frame + [0.1 * t, 0.0, 0.0]).astype(np.float32)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=5000)
    parser.add_argument("--vertices", type=int, default=3000)
    parser.add_argument("--tol", type=float, default=0.01)
    parser.add_argument("--window", type=int, default=0, help="0: the encoder's default")
    args = parser.parse_args(argv)
    from rtcodec.io import write_animation
    from rtcodec.io.obj import face_lines_text, format_obj

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        source = GeneratedFrames(args.frames, args.vertices)
        start = time.perf_counter()
        write_animation(folder / "anim.pc2", source)
        first = next(iter(source))
        (folder / "base.obj").write_bytes(format_obj(first, face_lines_text(source.faces)))
        written = time.perf_counter() - start
        pc2_size = (folder / "anim.pc2").stat().st_size
        out = subprocess.run(
            [
                sys.executable,
                "-c",
                _CHILD,
                str(folder / "anim.pc2"),
                str(folder / "base.obj"),
                str(folder / "out.rtb"),
                str(args.tol),
                str(args.window),
            ],
            capture_output=True,
            text=True,
        )
        if out.returncode:
            print(out.stderr)
            return 1
        r = json.loads(out.stdout)
    mib = 1 << 20
    print(
        f"{args.frames} frames x {args.vertices} vertices, PC2 {pc2_size / mib:.0f} MiB (written in {written:.0f} "
        f"s), tol {args.tol}\n"
    )
    print("| window | windows | RSS after imports MiB | peak RSS MiB | .rtb bytes | encode s |")
    print("|---|---|---|---|---|---|")
    print(
        f"| {r['window']} | {r['windows']} | {r['after_imports'] / mib:.0f} | {r['peak'] / mib:.0f} | {r['size']} | "
        f"{r['seconds']:.0f} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
