"""Decode speed and memory on a real animation, beside per-frame Draco decoding.

    python tools/bench_decode.py [--input ../shared/data/anim/chicken-crossing/chickenCrossing.npz] [--tol 0.01]
        [--repeats 5] [--rss-runs 3]
    python tools/bench_decode.py --input FILE.npz --baseline REV [--repeats 5]

Encodes the input at ``--tol`` (written to a file in the system's temporary folder) and prints the
time to open it (header and base mesh, once per file), then a markdown table: frames/s (median of
repeats, opening excluded) for rtcodec unsmoothed, smoothed (sigma 1, tau 3), random access,
DracoPy decoding each frame of the same animation (14-bit positions) and meshoptimizer's vertex
codec (``tools/baselines/meshopt.py``, grid step diagonal / 16384, all frames in one call), and the
ratios. Then the
memory of a streaming decode in fresh processes (medians of --rss-runs): RSS after import (cold),
after decoding a 3-vertex stream once (warm), sampled at every frame (peak), the kernel's VmHWM
reset at warm (high water), tracemalloc's peaks while opening and reading, against the budget
base mesh (float64 positions, int32 faces) + 3 tau-windows of 7 float32 frames.

``--baseline REV`` prints instead a before/after table: the git revision REV of this repository
(exported to a temporary folder) against the working tree, on the same file, in fresh processes
that alternate between the two (``--repeats`` each): time to the first frame of a new
``rtcodec.open`` (header, base mesh, first window, first frame; the decoder's code loaded first)
and frames/s after the first, unsmoothed and smoothed (sigma 1, tau 3); medians, and the ratios
working tree / REV.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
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
print(
    json.dumps(
        dict(
            cold=cold,
            warm=warm,
            after_header=after_header,
            peak=peak,
            high_water=high_water,
            open_peak=open_peak,
            frames_peak=frames_peak,
            frames=count,
        )
    )
)
"""


_TIMING_CHILD = r"""
import json, sys, time
import numpy as np, rtcodec
tiny = rtcodec.Animation(np.random.default_rng(0).normal(size=(4, 3, 3)).astype(np.float32), np.array([[0, 1, 2]]))
for _ in rtcodec.decode(rtcodec.encode(tiny, tol=0.01), sigma=1, tau=3):  # the decoder's code loaded
    pass
out = {}
for smooth in (False, True):
    start = time.perf_counter()
    with rtcodec.open(sys.argv[1], smooth=smooth, sigma=1, tau=3) as reader:
        frames = iter(reader)
        next(frames)
        first = time.perf_counter()
        count = sum(1 for _ in frames)
        end = time.perf_counter()
    out[smooth] = dict(first=first - start, rate=count / (end - first), rtcodec=rtcodec.__file__)
print(json.dumps(out))
"""


def _export(revision: str, folder: Path) -> Path:
    """The files of ``revision`` of this repository, written under ``folder``; returns that tree."""
    root = Path(__file__).resolve().parents[1]
    archive = subprocess.run(
        ["git", "-C", str(root), "archive", "--format=tar", revision, "rtcodec"], capture_output=True, check=True
    ).stdout
    tree = folder / "baseline"
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(tree, filter="data")
    return tree


def compare(path: Path, revision: str, repeats: int) -> None:
    """Print the before/after table of ``--baseline`` for the .rtb file ``path``."""
    with tempfile.TemporaryDirectory(prefix="bench_decode_") as folder:
        trees = {revision: _export(revision, Path(folder)), "working tree": Path(__file__).resolve().parents[1]}
        runs = {name: [] for name in trees}
        for _ in range(repeats):
            for name, tree in trees.items():  # alternating: load changes hit both alike
                env = dict(os.environ, PYTHONPATH=str(tree))
                result = json.loads(
                    subprocess.run(
                        [sys.executable, "-P", "-c", _TIMING_CHILD, str(path)],
                        env=env,
                        capture_output=True,
                        text=True,
                        check=True,
                    ).stdout
                )
                assert Path(result["false"]["rtcodec"]).resolve().is_relative_to(tree.resolve()), result
                runs[name].append(result)
    columns = [
        ("time to first frame ms, unsmoothed", "false", "first", 1000),
        ("time to first frame ms, sigma 1 tau 3", "true", "first", 1000),
        ("frames/s after the first, unsmoothed", "false", "rate", 1),
        ("frames/s after the first, sigma 1 tau 3", "true", "rate", 1),
    ]
    median = {
        name: [statistics.median(run[smooth][key] for run in runs[name]) * scale for _, smooth, key, scale in columns]
        for name in trees
    }
    print(
        f"| code (medians of {repeats} alternating processes) | "
        + " | ".join(title for title, *_ in columns)
        + " | smoothed / unsmoothed rate |"
    )
    print("|---" * (len(columns) + 2) + "|")
    for name in trees:
        values = median[name]
        print(
            f"| {name} | "
            + " | ".join(f"{v:,.1f}" if v < 100 else f"{v:,.0f}" for v in values)
            + f" | {values[3] / values[2]:.2f} |"
        )
    new, old = median["working tree"], median[revision]
    print(
        f"| working tree / {revision} | " + " | ".join(f"{a / b:.2f}x" for a, b in zip(new, old, strict=False)) + " | |"
    )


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
    parser.add_argument(
        "--rss-runs", type=int, default=3, help="fresh processes per memory row (median of each column)"
    )
    parser.add_argument("--baseline", metavar="REV", help="before/after table against this git revision (see above)")
    args = parser.parse_args(argv)
    data = np.load(args.input)
    animation = rtcodec.Animation(data["vertices"], data["faces"])
    m, n = animation.vertices.shape[:2]
    encoded = rtcodec.encode(animation, tol=args.tol, window=args.window, mesh_codec=args.mesh_codec)
    with tempfile.TemporaryDirectory(prefix="bench_decode_") as folder:
        path = Path(folder) / "bench_decode.rtb"
        path.write_bytes(encoded)
        if args.baseline:
            print(f"{args.input.name}: {n} vertices, {m} frames, tol {args.tol}, .rtb {len(encoded)} bytes\n")
            compare(path, args.baseline, args.repeats)
            return 0
        return _measure(args, animation, encoded, path)


def _measure(args, animation, encoded: bytes, path: Path) -> int:
    m, n = animation.vertices.shape[:2]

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

        blobs = [
            DracoPy.encode(frame, animation.faces, quantization_bits=14, compression_level=7)
            for frame in animation.vertices
        ]
        rows.append(
            (
                "DracoPy per frame, 14 bits",
                frames_per_second(lambda: [DracoPy.decode(b) for b in blobs], m, args.repeats),
            )
        )
        draco_note = f"Draco bytes: {sum(map(len, blobs))}"
    except ImportError:
        draco_note = "DracoPy not installed (pip install .[peers]): no Draco row"
    reference = rows[-1][1] if draco_note.startswith("Draco bytes") else None
    from baselines import meshopt

    if meshopt.available():
        diagonal = float(np.linalg.norm(np.ptp(animation.vertices.reshape(-1, 3), axis=0)))
        blob = meshopt.encode(animation, step=diagonal / 16384)
        rows.append(
            (
                "meshoptimizer, all frames (step diagonal / 16384)",
                frames_per_second(lambda: meshopt.decode(blob), m, args.repeats),
            )
        )
        draco_note += f"; meshoptimizer bytes: {len(blob)}"
    else:
        draco_note += "; meshoptimizer not installed: no meshoptimizer row"
    print(f"{args.input.name}: {n} vertices, {m} frames, tol {args.tol}, .rtb {len(encoded)} bytes; {draco_note}")
    print(
        f"opening the file (header and base mesh, once per file): {open_s * 1000:.0f} ms; frames/s below exclude it "
        "(random access includes decoding each window it touches)\n"
    )
    print("| decoder | frames/s (median of %d) | vs Draco |" % args.repeats)
    print("|---|---|---|")
    for name, fps in rows:
        ratio = f"{fps / reference:.2f}x" if reference else ""
        print(f"| {name} | {fps:,.0f} | {ratio} |")
    print()
    mib = 1 << 20
    frame_size = n * 3 * 4
    budget = (n * 3 * 8 + animation.faces.size * 4 + 3 * 7 * frame_size) / mib
    print(
        "Peak RSS of a streaming decode (`rtcodec.open`, iteration) in a fresh process. cold: after `import rtcodec`; "
        "warm: after decoding a 3-vertex stream once (the decoder's code loaded, as in a player). peak: RSS sampled at "
        "every frame; high water: the kernel's VmHWM, reset at warm, so opening and the moments between frames count "
        f"(both medians of {args.rss_runs} processes without tracemalloc). traced: Python "
        "allocations (tracemalloc) while opening (header, base mesh, smoothing rings) and while reading the frames. "
        f"budget: base mesh (float64 positions, int32 faces) + 3 tau-windows of 7 float32 frames = {budget:.2f} MiB.\n"
    )
    print(
        "| streaming decode | cold RSS MiB | warm RSS MiB | peak RSS MiB | peak - warm MiB | high water - warm MiB | "
        "peak - cold MiB | traced open MiB | traced frames MiB | budget MiB |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    child_env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            filter(None, [str(Path(rtcodec.__file__).parents[1]), os.environ.get("PYTHONPATH")])
        ),
    )
    for smooth in ("0", "1"):

        def child(traced, smooth=smooth):
            # -P and PYTHONPATH: the child imports the rtcodec this process imported, whatever the working directory
            return json.loads(
                subprocess.run(
                    [sys.executable, "-P", "-c", _RSS_CHILD, str(path), smooth, traced],
                    env=child_env,
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
            )

        runs = [child("0") for _ in range(args.rss_runs)]
        for run in runs:  # differences within each process, then medians
            run["above_warm"] = run["peak"] - run["warm"]
            run["high_water_above_warm"] = None if run["high_water"] is None else run["high_water"] - run["warm"]
            run["above_cold"] = run["peak"] - run["cold"]
        r = {key: None if runs[0][key] is None else statistics.median(run[key] for run in runs) for key in runs[0]}
        r.update({key: value for key, value in child("1").items() if key in ("open_peak", "frames_peak")})
        label = "sigma 1, tau 3" if smooth == "1" else "unsmoothed"
        high_water = "n/a" if r["high_water_above_warm"] is None else f"{r['high_water_above_warm'] / mib:.2f}"
        print(
            f"| {label} | {r['cold'] / mib:.1f} | {r['warm'] / mib:.1f} | {r['peak'] / mib:.1f} | "
            f"{r['above_warm'] / mib:.2f} | {high_water} | {r['above_cold'] / mib:.1f} | "
            f"{r['open_peak'] / mib:.2f} | {r['frames_peak'] / mib:.2f} | {budget:.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
