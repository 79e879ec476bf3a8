"""Decode speed and memory on a real animation, beside per-frame Draco decoding.

    python tools/bench_decode.py [--input ../shared/data/anim/chicken-crossing/chickenCrossing.npz] [--tol 0.01] [--repeats 5] [--rss-runs 3]

Encodes the input at ``--tol`` (written to a file in the system's temporary folder) and prints the
time to open it (header and base mesh, once per file), then a markdown table: frames/s (median of
repeats, opening excluded) for rtcodec unsmoothed, smoothed (sigma 1, tau 3), random access, and
DracoPy decoding each frame of the same animation (14-bit positions), and the ratios. Then the
memory of a streaming decode in fresh processes (medians of --rss-runs): RSS after import (cold),
after decoding a 3-vertex stream once (warm), sampled at every frame (peak), the kernel's VmHWM
reset at warm (high water), tracemalloc's peaks while opening and reading, against the budget
base mesh (float64 positions, int32 faces) + 3 tau-windows of 7 float32 frames.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import rtcodec

DEFAULT_INPUT = Path(__file__).resolve().parents[1].parent / "shared/data/anim/chicken-crossing/chickenCrossing.npz"

_RSS_CHILD = r"""
import sys, json, tracemalloc
import numpy as np, rtcodec
def rss(field="VmRSS:"):  # bytes (ru_maxrss would carry the parent's high-water mark across exec)
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith(field))
def reset_high_water_mark():  # Linux >= 4.0: VmHWM restarts from the current RSS
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False
cold = rss()
# a player has the decoder's code loaded: decode a 3-vertex stream once, so the warm baseline holds it
tiny = rtcodec.Animation(np.random.default_rng(0).normal(size=(4, 3, 3)).astype(np.float32), np.array([[0, 1, 2]]))
for _ in rtcodec.decode(rtcodec.encode(tiny, tol=0.01), sigma=1, tau=3):
    pass
warm = rss()
peak = warm
traced = sys.argv[3] == "1"  # tracemalloc's own tables take RSS: RSS is measured in runs without it
hwm_reset = reset_high_water_mark()
if traced:
    tracemalloc.start()
with rtcodec.open(sys.argv[1], smooth=sys.argv[2] == "1", sigma=1, tau=3) as reader:
    after_header = rss()
    open_traced, open_peak = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    count = 0
    for frame in reader:
        count += 1
        peak = max(peak, rss())
frames_peak = tracemalloc.get_traced_memory()[1]
high_water = rss("VmHWM:") if hwm_reset else None  # includes opening and every moment between two frames
print(json.dumps(dict(cold=cold, warm=warm, after_header=after_header, peak=peak, high_water=high_water, open_peak=open_peak, frames_peak=frames_peak, frames=count)))
"""


def frames_per_second(function, frame_count: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return frame_count / statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--input", type=Path, default=DEFAULT_INPUT)
    parser.add_argument("--tol", type=float, default=0.01)
    parser.add_argument("--window", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--mesh-codec", default=None, help="raw or valence (default: valence)")
    parser.add_argument("--rss-runs", type=int, default=3, help="fresh processes per memory row (median of each column)")
    args = parser.parse_args(argv)
    data = np.load(args.input)
    animation = rtcodec.Animation(data["vertices"], data["faces"])
    m, n = animation.vertices.shape[:2]
    encoded = rtcodec.encode(animation, tol=args.tol, window=args.window, mesh_codec=args.mesh_codec)
    path = Path("/tmp/bench_decode.rtb")
    path.write_bytes(encoded)

    start = time.perf_counter()
    with rtcodec.open(path, smooth=False):
        pass
    open_s = time.perf_counter() - start  # header and base mesh, once per file
    readers = {smooth: rtcodec.open(path, smooth=smooth, sigma=1, tau=3) for smooth in (False, True)}

    def sequential(smooth):
        def run():
            for _ in readers[smooth]:
                pass
        return run

    def random_access():
        reader = rtcodec.open(path, smooth=False)
        for i in np.random.default_rng(0).permutation(m):
            reader.frame(int(i))

    rows = [
        ("rtcodec unsmoothed (sequential)", frames_per_second(sequential(False), m, args.repeats)),
        ("rtcodec sigma 1, tau 3 (sequential)", frames_per_second(sequential(True), m, args.repeats)),
        ("rtcodec unsmoothed, random order frame(i)", frames_per_second(random_access, m, args.repeats)),
    ]
    draco_note = ""
    try:
        import DracoPy

        blobs = [DracoPy.encode(frame, animation.faces, quantization_bits=14, compression_level=7) for frame in animation.vertices]
        rows.append(("DracoPy per frame, 14 bits", frames_per_second(lambda: [DracoPy.decode(b) for b in blobs], m, args.repeats)))
        draco_note = f"Draco bytes: {sum(map(len, blobs))}"
    except ImportError:
        draco_note = "DracoPy not installed (pip install .[peers]): no Draco row"
    reference = rows[-1][1] if draco_note.startswith("Draco bytes") else None
    print(f"{args.input.name}: {n} vertices, {m} frames, tol {args.tol}, .rtb {len(encoded)} bytes; {draco_note}")
    print(f"opening the file (header and base mesh, once per file): {open_s * 1000:.0f} ms; frames/s below exclude it "
          "(random access includes decoding each window it touches)\n")
    print("| decoder | frames/s (median of %d) | vs Draco |" % args.repeats)
    print("|---|---|---|")
    for name, fps in rows:
        ratio = f"{fps / reference:.2f}x" if reference else ""
        print(f"| {name} | {fps:,.0f} | {ratio} |")
    print()
    mib = 1 << 20
    frame_size = n * 3 * 4
    budget = (n * 3 * 8 + animation.faces.size * 4 + 3 * 7 * frame_size) / mib
    print("Peak RSS of a streaming decode (`rtcodec.open`, iteration) in a fresh process. cold: after `import rtcodec`; "
          "warm: after decoding a 3-vertex stream once (the decoder's code loaded, as in a player). peak: RSS sampled at "
          "every frame; high water: the kernel's VmHWM, reset at warm, so opening and the moments between frames count (both "
          f"medians of {args.rss_runs} processes without tracemalloc). traced: Python "
          "allocations (tracemalloc) while opening (header, base mesh, smoothing rings) and while reading the frames. "
          f"budget: base mesh (float64 positions, int32 faces) + 3 tau-windows of 7 float32 frames = {budget:.2f} MiB.\n")
    print("| streaming decode | cold RSS MiB | warm RSS MiB | peak RSS MiB | peak - warm MiB | high water - warm MiB | peak - cold MiB | traced open MiB | traced frames MiB | budget MiB |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    child_env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(rtcodec.__file__).parents[1]), os.environ.get("PYTHONPATH")])))
    for smooth in ("0", "1"):
        def child(traced):
            # -P and PYTHONPATH: the child imports the rtcodec this process imported, whatever the working directory
            return json.loads(subprocess.run([sys.executable, "-P", "-c", _RSS_CHILD, str(path), smooth, traced], env=child_env, capture_output=True, text=True, check=True).stdout)

        runs = [child("0") for _ in range(args.rss_runs)]
        for run in runs:  # differences within each process, then medians
            run["above_warm"] = run["peak"] - run["warm"]
            run["high_water_above_warm"] = None if run["high_water"] is None else run["high_water"] - run["warm"]
            run["above_cold"] = run["peak"] - run["cold"]
        r = {key: None if runs[0][key] is None else statistics.median(run[key] for run in runs) for key in runs[0]}
        r.update({key: value for key, value in child("1").items() if key in ("open_peak", "frames_peak")})
        label = "sigma 1, tau 3" if smooth == "1" else "unsmoothed"
        high_water = "n/a" if r["high_water_above_warm"] is None else f"{r['high_water_above_warm'] / mib:.2f}"
        print(f"| {label} | {r['cold'] / mib:.1f} | {r['warm'] / mib:.1f} | {r['peak'] / mib:.1f} | {r['above_warm'] / mib:.2f} | {high_water} | {r['above_cold'] / mib:.1f} | "
              f"{r['open_peak'] / mib:.2f} | {r['frames_peak'] / mib:.2f} | {budget:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
