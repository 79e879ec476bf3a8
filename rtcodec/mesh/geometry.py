"""Predictive coding of integer vertex coordinates (spec/base-mesh.md section 7).

Coordinates are integers: grid indices ``round((x - origin) / step)`` when quantised, or the
order-preserving integer image of the float32 bit pattern when lossless (:func:`float32_to_ordered`).
The whole connectivity is known before any coordinate (it is decoded first), so vertex ``i`` is
predicted from every earlier vertex it can use (:func:`build_predictors`):

1. every parallelogram ``y + z - c``: a face ``(i, y, z)`` and the face ``(z, y, c)`` across its
   edge ``y - z``, with ``y, z, c < i``; per axis, one parallelogram is the prediction, two are
   averaged (floor), three or more give their median (floor of the mean of the middle two);
2. else the earlier neighbours of ``i`` (along face edges): ``floor(sum / count)``;
3. else the previous vertex (0 for the first).

Residuals ``actual - predicted`` are zigzag mapped and coded with
:meth:`RangeEncoder.encode_small_uint`; the model is chosen per axis value by a context (one set of
``CONTEXT_COUNT`` models shared by the three axes): 1 for a single parallelogram, ``2 + bits`` of the
spread (max - min) of the parallelogram predictions on that axis for several, 0 otherwise. Copies
(vertices whose coordinates equal an earlier vertex's by construction) are skipped.
"""

from __future__ import annotations

import numpy as np

from rtcodec.errors import CorruptDataError, describe
from rtcodec.mesh.rangecoder import RangeDecoder, RangeEncoder, small_uint_model

__all__ = [
    "Predictors",
    "build_predictors",
    "decode_coordinates",
    "encode_coordinates",
    "float32_to_ordered",
    "ordered_to_float32",
]

CONTEXT_COUNT = 14
_NO_PREDICTION_CONTEXT = (0, 0, 0)
_NEIGHBOUR_CONTEXT = (0, 0, 0)
_ONE_PARALLELOGRAM_CONTEXT = (1, 1, 1)
_FIELD = "geometry"


def float32_to_ordered(values: np.ndarray) -> np.ndarray:
    """int64 image of float32 bit patterns, monotone in the float order (-0.0 < +0.0)."""
    bits = np.ascontiguousarray(values, dtype=np.float32).view(np.int32).astype(np.int64)
    return np.where(bits < 0, -(bits & 0x7FFFFFFF) - 1, bits)


def ordered_to_float32(ordered: np.ndarray) -> np.ndarray:
    """Inverse of :func:`float32_to_ordered` (raises on values outside the int32 range)."""
    ordered = np.asarray(ordered, np.int64)
    if ordered.size and (ordered.min() < -(1 << 31) or ordered.max() >= (1 << 31)):
        raise CorruptDataError(describe("lossless coordinate outside the float32 range", field=_FIELD))
    bits = np.where(ordered < 0, (-(ordered + 1)) | np.int64(-(1 << 31)), ordered)
    return bits.astype(np.int32).view(np.float32)


class Predictors:
    """Per vertex (CSR): parallelogram triples ``(y, z, c)`` and earlier neighbours, as lists."""

    def __init__(self, par_start, par_y, par_z, par_c, nb_start, nb):
        self.par_start = par_start
        self.par_y = par_y
        self.par_z = par_z
        self.par_c = par_c
        self.nb_start = nb_start
        self.nb = nb


def _csr(keys: np.ndarray, count: int, *columns: np.ndarray):
    order = np.lexsort((*reversed(columns), keys)) if columns else np.argsort(keys, kind="stable")
    start = np.zeros(count + 1, np.int64)
    np.cumsum(np.bincount(keys, minlength=count), out=start[1:])
    return start.tolist(), [c[order].tolist() for c in columns]


def build_predictors(faces: np.ndarray, vertex_count: int) -> Predictors:
    """Tables of rule 1 and 2 for ``faces`` (T, 3) over ``0 .. vertex_count - 1``, ``-1`` meaning a
    vertex with no coordinates (a dummy). Face orientation matters: the face across edge ``y -> z``
    is the one containing ``z -> y``."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    n = np.int64(vertex_count + 1)
    # Corner k of each face: target x = face[k], edge y -> z = face[k+1] -> face[k+2].
    x = faces.ravel()
    y = np.roll(faces, -1, axis=1).ravel()
    z = np.roll(faces, -2, axis=1).ravel()
    # Half-edge y -> z has third vertex x; look up the twin z -> y to get c.
    key = (y + 1) * n + (z + 1)
    twin = (z + 1) * n + (y + 1)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    pos = np.minimum(np.searchsorted(sorted_key, twin), max(len(key) - 1, 0))
    found = (sorted_key[pos] == twin) if len(key) else np.zeros(0, bool)
    c = np.where(found, x[order][pos] if len(key) else x, -1)
    ok = found & (x >= 0) & (y >= 0) & (z >= 0) & (c >= 0) & (y < x) & (z < x) & (c < x)
    par_start, (par_y, par_z, par_c) = _csr(x[ok], vertex_count, y[ok], z[ok], c[ok])
    # Earlier neighbours: both directions of every edge between two coded vertices, deduplicated.
    a = np.concatenate([x, y])
    b = np.concatenate([y, x])
    keep = (a >= 0) & (b >= 0) & (b < a)
    pairs = np.unique(np.stack([a[keep], b[keep]], axis=1), axis=0) if keep.any() else np.zeros((0, 2), np.int64)
    nb_start, (nb,) = _csr(pairs[:, 0], vertex_count, pairs[:, 1])
    return Predictors(par_start, par_y, par_z, par_c, nb_start, nb)


def _models():
    shared = [small_uint_model() for _ in range(CONTEXT_COUNT)]
    return [shared, shared, shared]  # indexed [axis][context]; the axes share their models


def _bits(value: int) -> int:
    k = (value if value >= 0 else -value).bit_length()
    return k if k < 12 else 11


def _predict(xs, i, pr, prev):
    """(prediction, per-axis context) of vertex ``i``; see the module docstring."""
    ps, pe = pr.par_start[i], pr.par_start[i + 1]
    if pe > ps:
        py, pz, pc = pr.par_y, pr.par_z, pr.par_c
        if pe - ps == 1:
            a = xs[py[ps]]
            b = xs[pz[ps]]
            d = xs[pc[ps]]
            guess = (a[0] + b[0] - d[0], a[1] + b[1] - d[1], a[2] + b[2] - d[2])
            ctx = _ONE_PARALLELOGRAM_CONTEXT
            return guess, ctx
        k = pe - ps
        per_axis = ([], [], [])
        for j in range(ps, pe):
            a = xs[py[j]]
            b = xs[pz[j]]
            d = xs[pc[j]]
            for t in range(3):
                per_axis[t].append(a[t] + b[t] - d[t])
        guess = []
        ctx = []
        for values in per_axis:
            values.sort()
            if k == 2:
                guess.append((values[0] + values[1]) // 2)
            else:  # median: robust against one parallelogram across a crease
                guess.append((values[(k - 1) // 2] + values[k // 2]) // 2)
            ctx.append(2 + _bits(values[-1] - values[0]))
        return tuple(guess), tuple(ctx)
    ns, ne = pr.nb_start[i], pr.nb_start[i + 1]
    if ne > ns:
        sx = sy = sz = 0
        nb = pr.nb
        for j in range(ns, ne):
            a = xs[nb[j]]
            sx += a[0]
            sy += a[1]
            sz += a[2]
        k = ne - ns
        return (sx // k, sy // k, sz // k), _NEIGHBOUR_CONTEXT
    return prev, _NO_PREDICTION_CONTEXT


def encode_coordinates(coords: np.ndarray, predictors: Predictors, copy_of: np.ndarray) -> bytes:
    """Code ``coords`` (V, 3) int64 in order; ``copy_of[i] >= 0`` marks vertex i as a copy of an
    earlier vertex (no residual)."""
    enc = RangeEncoder()
    models = _models()
    xs = np.asarray(coords, np.int64).tolist()
    copies = np.asarray(copy_of, np.int64).tolist()
    prev = (0, 0, 0)
    for i, (row, c) in enumerate(zip(xs, copies)):
        if c < 0:
            guess, ctx = _predict(xs, i, predictors, prev)
            for axis in range(3):
                r = row[axis] - guess[axis]
                z = (r << 1) if r >= 0 else ((-r << 1) - 1)
                enc.encode_small_uint(models[axis][ctx[axis]], z)
        prev = row
    return enc.finish()


def decode_coordinates(data: bytes, *, offset: int, predictors: Predictors, copy_of: np.ndarray,
                       value_bits: int) -> np.ndarray:
    """Inverse of :func:`encode_coordinates`; residuals wider than ``value_bits + 2`` bits are
    corrupt (keeps the integers bounded). Returns (V, 3) int64."""
    dec = RangeDecoder(data, field=_FIELD, offset=offset)
    models = _models()
    copies = np.asarray(copy_of, np.int64).tolist()
    xs: list = []
    prev = (0, 0, 0)
    max_bits = value_bits + 2
    decode = dec.decode_small_uint
    for i, c in enumerate(copies):
        if c >= 0:
            row = xs[c]
        else:
            guess, ctx = _predict(xs, i, predictors, prev)
            row = [0, 0, 0]
            for axis in range(3):
                z = decode(models[axis][ctx[axis]])
                k = z.bit_length()
                if k > max_bits:
                    raise CorruptDataError(describe("coordinate residual too wide", expected=f"<= {max_bits} bits",
                                                    found=f"{k} bits", field=_FIELD, offset=offset + dec.pos))
                row[axis] = guess[axis] + ((z >> 1) if not (z & 1) else -((z + 1) >> 1))
        xs.append(row)
        prev = row
    if dec.consumed_size != len(data):
        raise CorruptDataError(describe("geometry stream has unread bytes",
                                        found=f"{len(data) - dec.consumed_size} bytes", field=_FIELD, offset=offset))
    if not xs:
        return np.zeros((0, 3), np.int64)
    return np.asarray(xs, np.int64)
