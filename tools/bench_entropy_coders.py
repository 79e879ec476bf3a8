"""Entropy coders for the RT and small-vertex residuals: zstd (what .rtb v1 does) against
constriction's range coder with a fitted model (a static categorical distribution per component
plane, its table counted).

    pip install constriction   # optional, for this measurement only
    python tools/bench_entropy_coders.py

Prints, per (tol, window) on the chicken, the RTTB and SMAL chunk bytes with zstd and with the
range coder; the RTTB's non-residual part (steps, change mask) is counted the same for both.
"""

import sys
from pathlib import Path

import numpy as np
import zstandard

try:
    import constriction
except ImportError:
    sys.exit("this measurement needs constriction: pip install constriction")
from rtcodec.format.chunks import LabelRecord, SmallTable, TransformTable
from rtcodec.format.chunks.table import _predict
from rtcodec.format.framing import parse_chunk
from rtcodec.format.intcode import pack_varints
from rtcodec.format.limits import DEFAULT_LIMITS
from rtcodec.stream.window_search import WindowSettings, encode_window

d = np.load(Path(__file__).resolve().parents[1].parent / "shared/data/anim/chicken-crossing/chickenCrossing.npz")
v = d["vertices"].astype(np.float64)
faces = d["faces"]
base = v[0].astype(np.float32).astype(np.float64)


def Z(b):
    return len(zstandard.ZstdCompressor(level=19).compress(b))


def range_coded(symbols_per_plane):
    """Bytes of a static categorical model per plane (fitted: the plane's histogram) + its table."""
    total = 0
    for plane in symbols_per_plane:
        values, counts = np.unique(plane, return_counts=True)
        if values.size == 1:  # one symbol: the table alone says it all
            total += len(pack_varints(values)) + len(pack_varints(counts))
            continue
        index = np.searchsorted(values, plane).astype(np.int32)
        model = constriction.stream.model.Categorical(counts / counts.sum(), perfect=False)
        coder = constriction.stream.queue.RangeEncoder()
        coder.encode(index, model)
        table = len(pack_varints(np.diff(np.concatenate([[0], values])))) + len(pack_varints(counts))
        total += coder.get_compressed().nbytes + table
    return total


for tol, window in ((0.1, 173), (0.01, 173), (0.01, 50)):
    ours = ranged = small_ours = small_ranged = 0
    for start in range(0, 400, window):
        w = encode_window(v[start : start + window], WindowSettings(base=base, faces=faces, tol=tol))
        label = LabelRecord.from_payload(parse_chunk(w.label_chunk).data(), 3030, DEFAULT_LIMITS)
        table = TransformTable.from_payload(parse_chunk(w.table_chunk).data(), label.piece_count, label.frame_count)
        values = np.concatenate([table.rotation_ints, table.translation_ints], 1)
        residual = _predict(values, table.key_offsets()[:-1], table.predictor_order)
        ours += len(w.table_chunk)
        header = len(w.table_chunk) - Z(pack_varints(residual.T.ravel()))  # the non-residual part, roughly
        ranged += max(header, 0) + range_coded([residual[:, c] for c in range(6)])
        if w.small_chunk:
            small = SmallTable.from_payload(
                parse_chunk(w.small_chunk).data(), label.small_count, label.frame_count, label.piece_count
            )
            delta = small.ints.copy()
            delta[1:] -= small.ints[:-1]
            small_ours += len(w.small_chunk)
            small_ranged += range_coded([delta[:, :, c].ravel() for c in range(3)])
    print(
        f"tol {tol} window {window}: RTTB zstd {ours} B, range coder {ranged} B ({ranged / ours:.2f}); SMAL zstd "
        f"{small_ours} B, range coder {small_ranged} B ({small_ranged / max(small_ours, 1):.2f})",
        flush=True,
    )
