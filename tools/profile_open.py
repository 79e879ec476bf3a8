"""Where decoding time goes: opening an .rtb file stage by stage, then its frames.

    python tools/profile_open.py FILE.rtb [FILE.rtb ...] [--repeats 5] [--smooth] [--cprofile]

For each file, in fresh decodes (the mesh cache is per Reader), times with ``time.perf_counter``
around the decoder's stages (the functions are wrapped for the run, nothing is changed):
the container and header, the base mesh's connectivity, copies and remainder faces, geometry,
welds, the neighbour lists and points of the order walks, each order walk, the face rotations, the
labels (LABL and its label graph), the window set-up (WindowDecoder construction), the first frame
and the frames after it. Prints a markdown table of medians over ``--repeats`` runs, in ms and as a
share of the time to the first frame. ``--cprofile`` adds the share of the range decoder's own
calls (``RangeDecoder.decode`` and friends, from the standard library's profiler, which slows every
Python call: read it as a share, not as a time).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

import rtcodec
import rtcodec.mesh as mesh
import rtcodec.mesh.codec as codec
import rtcodec.stream.decoder as decoder
import rtcodec.stream.window as window

_TIMES: dict[str, float] = defaultdict(float)
_ACTIVE: list[str] = []


def _wrap(module, name: str, stage, attribute: str | None = None):
    """Time ``module.name`` under ``stage`` (a string, or a function of the call's keyword arguments)."""
    original = getattr(module, name)

    def timed(*args, **kwargs):
        label = stage(kwargs) if callable(stage) else stage
        start = time.perf_counter()
        _ACTIVE.append(label)
        try:
            return original(*args, **kwargs)
        finally:
            _ACTIVE.pop()
            elapsed = time.perf_counter() - start
            _TIMES[label] += elapsed
            if _ACTIVE:  # exclusive times: a stage inside another is taken out of it
                _TIMES[_ACTIVE[-1]] -= elapsed

    setattr(module, name, timed)
    return original


@contextmanager
def _instrumented():
    wrapped = [
        (codec, "decode_connectivity", "base mesh: connectivity (valence decoder)"),
        (codec, "decode_coordinates", "base mesh: geometry (parallelogram predictions)"),
        (codec, "_decode_welds", "base mesh: welds"),
        (codec, "face_neighbours", "order walks: neighbour lists and points"),
        (codec, "vertex_neighbours", "order walks: neighbour lists and points"),
        (codec, "face_points", "order walks: neighbour lists and points"),
        (
            codec,
            "decode_walk",
            lambda kw: (
                f"order walks: {kw['field'].split('.')[1]} walk"
                + (" (nearest jumps)" if kw.get("points") is not None else "")
            ),
        ),
        (codec, "_decode_rotations", "order walks: face rotations"),
        (mesh, "decode_base_mesh", "base mesh: header, copies, remainder, the rest"),
        (decoder, "read_label_chunk", "labels (LABL, label graph)"),
    ]
    originals = [(module, name, _wrap(module, name, stage)) for module, name, stage in wrapped]
    original_init = window.WindowDecoder.__init__

    def init(self, *args, **kwargs):
        start = time.perf_counter()
        original_init(self, *args, **kwargs)
        _TIMES["window set-up (WindowDecoder)"] += time.perf_counter() - start

    window.WindowDecoder.__init__ = init
    try:
        yield
    finally:
        window.WindowDecoder.__init__ = original_init
        for module, name, original in originals:
            setattr(module, name, original)


def _one_run(path: Path, smooth: bool) -> dict[str, float]:
    _TIMES.clear()
    start = time.perf_counter()
    with rtcodec.open(path, smooth=smooth, sigma=1, tau=3) as reader:
        frames = iter(reader)
        next(frames)
        first = time.perf_counter()
        times = dict(
            _TIMES
        )  # the stages up to the first frame; later windows' labels and set-up go to the frames after it
        count = 1 + sum(1 for _ in frames)
    end = time.perf_counter()
    times["_first"] = first - start
    times["_after"] = end - first
    times["_count"] = count
    return times


def _range_decoder_share(path: Path, smooth: bool) -> float:
    profile = cProfile.Profile()
    profile.enable()
    with rtcodec.open(path, smooth=smooth, sigma=1, tau=3) as reader:
        next(iter(reader))
    profile.disable()
    stats = pstats.Stats(profile).stats
    total = sum(value[2] for value in stats.values())  # own times of every function
    coder = sum(value[2] for key, value in stats.items() if key[0].endswith("rangecoder.py"))
    return coder / total if total else 0.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", type=Path, nargs="+")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--smooth", action="store_true", help="decode with sigma 1, tau 3 (default: unsmoothed)")
    parser.add_argument("--cprofile", action="store_true", help="also the range decoder's share (cProfile)")
    args = parser.parse_args(argv)
    for path in args.files:
        with _instrumented():
            runs = [_one_run(path, args.smooth) for _ in range(args.repeats)]
        stages = sorted({key for run in runs for key in run if not key.startswith("_")})
        median = {key: statistics.median(run.get(key, 0.0) for run in runs) for key in stages + ["_first", "_after"]}
        first = median["_first"]
        # time to the first frame not in a stage: container, header, chunk parsing, the frame itself
        frame_stages = sum(value for key, value in median.items() if not key.startswith("_"))
        count = runs[0]["_count"]
        print(
            f"{path.name}: {count} frames, {'sigma 1, tau 3' if args.smooth else 'unsmoothed'}, medians of "
            f"{args.repeats} runs\n"
        )
        print("| stage | ms | share of the first frame |")
        print("|---|---|---|")
        for key in stages:
            print(f"| {key} | {median[key] * 1000:.1f} | {median[key] / first:.0%} |")
        rest = first - frame_stages
        print(f"| container, header, first frame, the rest | {rest * 1000:.1f} | {rest / first:.0%} |")
        print(f"| **time to the first frame** | **{first * 1000:.1f}** | 100% |")
        after = median["_after"]
        rate = (count - 1) / after if after > 0 else float("inf")
        print(f"| frames after the first ({count - 1}) | {after * 1000:.1f} | {rate:,.0f} frames/s |")
        if args.cprofile:
            print(
                f"\nrange decoder's own calls (cProfile): {_range_decoder_share(path, args.smooth):.0%} of the time "
                "to the first frame"
            )
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
