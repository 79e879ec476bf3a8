"""Predictive coding of integer vertex coordinates (spec/base-mesh.md section 7).

Coordinates are integers: grid indices ``round((x - origin) / step)`` when quantised, or the
order-preserving integer image of the float32 bit pattern when lossless (:func:`float32_to_ordered`).
The whole connectivity is known before any coordinate (it is decoded first), so both sides derive
the coding order from it (:func:`geometry_order`, a prediction-degree traversal: the next vertex is
one with the most parallelograms available, after Cohen-Or et al., "Multi-way geometry encoding")
and predict the ``p``-th vertex of that order from the earlier ones (:func:`build_predictors` on
the relabelled faces):

1. every parallelogram ``y + z - c``: a face ``(i, y, z)`` and the face ``(z, y, c)`` across its
   edge ``y - z``, with ``y, z, c < i``; per axis, one parallelogram is the prediction, two are
   averaged (floor), three or more give their median (floor of the mean of the middle two);
2. else the earlier neighbours of ``i`` (along face edges): ``floor(sum / count)``;
3. else the previous vertex (0 for the first).

Mode 1 (*selected parallelograms*) adds, for each vertex with two or more parallelograms, one symbol
naming which of them (a subset of the first four, or the rule-1 default) predict it; the encoder
picks the cheapest per vertex, which wins across creases and on flat CAD-like parts. The encoder
codes the stream in both modes and keeps the smaller; the mode is the section's first byte.

Residuals ``actual - predicted`` are zigzag mapped and coded like
:meth:`RangeEncoder.encode_small_uint` (models start from :data:`RESIDUAL_PRIOR`; the two bits
below an escaped value's top bit use adaptive binary models per bit length); the model is chosen
per axis value by a context (one set of ``CONTEXT_COUNT`` models shared by the three axes): 1 for a
single parallelogram, ``2 + bits`` of the spread (max - min) of all the parallelogram predictions
on that axis for several (whichever subset mode 1 chose), 0 otherwise. Copies (vertices whose
coordinates equal an earlier vertex's by construction) are skipped.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from rtcodec.errors import CorruptDataError, InvalidArgumentError, TruncatedError, describe
from rtcodec.mesh.packing import int_array
from rtcodec.mesh.rangecoder import SMALL_DIRECT, SMALL_K0, AdaptiveModel, RangeDecoder, RangeEncoder, small_uint_model

__all__ = [
    "MODE_FIXED",
    "MODE_SELECTED",
    "Predictors",
    "build_predictors",
    "decode_coordinates",
    "encode_coordinates",
    "float32_to_ordered",
    "geometry_order",
    "ordered_to_float32",
]

MODE_FIXED = 0
MODE_SELECTED = 1
# Mode 1: a vertex chooses among subsets of its first SELECT_MAX parallelograms (or the default rule).
SELECT_MAX = 4
# SUBSETS[k]: the subsets of range(k), by increasing size, then lexicographic; symbol s >= 1 names SUBSETS[k][s - 1].
SUBSETS = {k: [c for n in range(1, k + 1) for c in combinations(range(k), n)] for k in range(2, SELECT_MAX + 1)}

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
    return int_array(start), [int_array(c[order]) for c in columns]


def _opposite_tips(faces: np.ndarray, vertex_count: int):
    """Per corner ``3 f + k`` of ``faces`` (T, 3): the corner's vertex ``x``, the edge ``y -> z`` facing
    it, and ``c``, the third vertex of the first face (in order, then corner) holding ``z -> y``
    (``-1`` when there is none)."""
    n = np.int64(vertex_count + 1)
    x = faces.ravel()
    y = np.roll(faces, -1, axis=1).ravel()
    z = np.roll(faces, -2, axis=1).ravel()
    if not len(x):
        return x, y, z, x.copy()
    # in place and freed early: at most six (3T,) int64 tables live at once (the decoder's memory peak)
    key = y + 1
    key *= n
    key += z + 1  # (y + 1) n + (z + 1)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    del key
    twin = z + 1
    twin *= n
    twin += y + 1  # (z + 1) n + (y + 1)
    pos = np.searchsorted(sorted_key, twin)
    np.minimum(pos, len(x) - 1, out=pos)
    found = sorted_key[pos] == twin
    del sorted_key, twin
    tips = x[order]
    del order
    c = np.where(found, tips[pos], -1)
    return x, y, z, c


def build_predictors(faces: np.ndarray, vertex_count: int) -> Predictors:
    """Tables of rule 1 and 2 for ``faces`` (T, 3) over ``0 .. vertex_count - 1``, ``-1`` meaning a
    vertex with no coordinates (a dummy). Face orientation matters: the face across edge ``y -> z``
    is the one containing ``z -> y``. A vertex's parallelograms are sorted by ``(y, z, c)``."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    x, y, z, c = _opposite_tips(faces, vertex_count)
    ok = (x >= 0) & (y >= 0) & (z >= 0) & (c >= 0) & (y < x) & (z < x) & (c < x)
    par_start, (par_y, par_z, par_c) = _csr(x[ok], vertex_count, y[ok], z[ok], c[ok])
    del z, c, ok
    # Earlier neighbours: both directions of every edge between two coded vertices, deduplicated and
    # sorted by (a, b) as one key a * V + b (0 <= b < a < V)
    a = np.concatenate([x, y])
    b = np.concatenate([y, x])
    del x, y
    keep = (a >= 0) & (b >= 0) & (b < a)
    pairs = np.unique(a[keep] * np.int64(max(vertex_count, 1)) + b[keep])
    del a, b, keep
    first, second = np.divmod(pairs, np.int64(max(vertex_count, 1)))
    nb_start, (nb,) = _csr(first, vertex_count, second)
    return Predictors(par_start, par_y, par_z, par_c, nb_start, nb)


def geometry_order(faces: np.ndarray, vertex_count: int, copy_of: np.ndarray) -> np.ndarray:
    """The coding order of the ``vertex_count`` vertices (``order[p]`` = vertex coded ``p``-th):
    a traversal that always continues with a vertex that has the most parallelograms available
    (two or more, then one, then a neighbour of a coded vertex; each class a LIFO stack), starting
    each component at its smallest uncoded non-copy vertex; a copy follows its primary at once.
    Exact rules: spec/base-mesh.md section 7.1. Runs in time linear in the face count."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    real = np.repeat((faces >= 0).all(axis=1), 3) if len(faces) else np.zeros(0, bool)
    # each (3T,) table is dropped once used: the loop below reads the array('q') tables only
    tips = _opposite_tips(faces, vertex_count)
    x, c = tips[0], tips[3]
    del tips
    opp = int_array(np.where(real, c, -1))
    del c
    corner_index = np.flatnonzero(real)
    corner_vertex = x[real]
    del x, real
    by_vertex = np.argsort(corner_vertex, kind="stable")
    start = np.zeros(vertex_count + 1, np.int64)
    np.cumsum(np.bincount(corner_vertex, minlength=vertex_count), out=start[1:])
    del corner_vertex
    start = int_array(start)
    corners = int_array(corner_index[by_vertex])
    del corner_index, by_vertex
    flat = int_array(faces.ravel())
    copy_list = np.asarray(copy_of, np.int64).tolist()
    copies: dict = {}  # primary -> its copies, in increasing order
    for v, primary in enumerate(copy_list):
        if primary >= 0:
            copies.setdefault(primary, []).append(v)
    coded = [False] * vertex_count
    degree = [0] * vertex_count
    many: list = []  # two or more parallelograms available
    one: list = []
    near: list = []  # a neighbour of a coded vertex, no parallelogram yet
    out: list = []
    cursor = 0

    def visit(v):
        coded[v] = True
        out.append(v)
        for j in range(start[v], start[v + 1]):
            corner = corners[j]
            f3 = corner - corner % 3
            a = flat[f3 + (corner + 1) % 3]
            b = flat[f3 + (corner + 2) % 3]
            coded_a = coded[a]
            coded_b = coded[b]
            if coded_a and coded_b:
                # The face is complete: each of its edges now completes a parallelogram for the
                # (uncoded) tip across it.
                for t in (opp[f3], opp[f3 + 1], opp[f3 + 2]):
                    if t >= 0 and not coded[t]:
                        d = degree[t] = degree[t] + 1
                        (many if d >= 2 else one).append(t)
            else:
                if not coded_a and degree[a] == 0:
                    near.append(a)
                if not coded_b and degree[b] == 0:
                    near.append(b)

    while len(out) < vertex_count:
        if many:
            v = many.pop()
        elif one:
            v = one.pop()
        elif near:
            v = near.pop()
        else:
            while coded[cursor] or copy_list[cursor] >= 0:
                cursor += 1
            v = cursor
        if coded[v]:
            continue
        if copy_list[v] >= 0:
            v = copy_list[v]
        visit(v)
        for w in copies.get(v, ()):
            visit(w)
    return np.asarray(out, np.int64)


# Initial counts of the residual models' direct symbols 0..15 (round(24 * 2**(-s / 4))); escapes start at 1.
# A fresh model that already expects small residuals costs less while it learns (small meshes).
RESIDUAL_PRIOR = (24, 20, 17, 14, 12, 10, 8, 7, 6, 5, 4, 4, 3, 3, 2, 2)
# Bits below the top one of an escaped residual that are coded with adaptive binary models (per
# bit length and position); the rest are raw.
MANTISSA_MODELLED_BITS = 2


def _models():
    shared = []
    for _ in range(CONTEXT_COUNT):
        shared.append(small_uint_model(RESIDUAL_PRIOR))
    return [shared, shared, shared]  # indexed [axis][context]; the axes share their models


class _Mantissa:
    """Binary models ``[bit length][position]`` for the top bits below the leading one of escaped
    residuals, created on first use (the same models the specification creates up front)."""

    __slots__ = ("models",)

    def __init__(self) -> None:
        self.models: dict = {}

    def pair(self, bit_length: int):
        pair = self.models.get(bit_length)
        if pair is None:
            pair = self.models[bit_length] = [AdaptiveModel(2) for _ in range(MANTISSA_MODELLED_BITS)]
        return pair


def _put_residual(enc: RangeEncoder, model: AdaptiveModel, mantissa: _Mantissa, value: int) -> None:
    """``value >= 0`` as :meth:`RangeEncoder.encode_small_uint`, except that the first
    ``MANTISSA_MODELLED_BITS`` bits below an escaped value's top bit use ``mantissa`` models."""
    if value < SMALL_DIRECT:
        enc.encode(model, value)
        return
    k = value.bit_length()
    enc.encode(model, SMALL_DIRECT + k - SMALL_K0)
    rest = k - 1
    for bit_model in mantissa.pair(k):
        rest -= 1
        enc.encode(bit_model, (value >> rest) & 1)
    enc.encode_bits(value, rest)


def _get_residual(dec: RangeDecoder, model: AdaptiveModel, mantissa: _Mantissa, max_bits: int, offset: int) -> int:
    """Inverse of :func:`_put_residual`; a bit length above ``max_bits`` is corrupt."""
    s = dec.decode(model)
    k = s.bit_length() if s < SMALL_DIRECT else s - SMALL_DIRECT + SMALL_K0
    if k > max_bits:
        raise CorruptDataError(
            describe(
                "coordinate residual too wide",
                expected=f"<= {max_bits} bits",
                found=f"{k} bits",
                field=_FIELD,
                offset=offset + dec.pos,
            )
        )
    if s < SMALL_DIRECT:
        return s
    value = 1
    rest = k - 1
    for bit_model in mantissa.pair(k):
        rest -= 1
        value = (value << 1) | dec.decode(bit_model)
    return (value << rest) | dec.decode_bits(rest)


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


def _subset_guess(xs, pr, ps, subset):
    """Rule-1 prediction from the parallelograms ``ps + j`` for ``j`` in ``subset`` (one: itself;
    two: floor mean; more: median)."""
    py, pz, pc = pr.par_y, pr.par_z, pr.par_c
    k = len(subset)
    per_axis = ([], [], [])
    for j in subset:
        a = xs[py[ps + j]]
        b = xs[pz[ps + j]]
        d = xs[pc[ps + j]]
        for t in range(3):
            per_axis[t].append(a[t] + b[t] - d[t])
    if k == 1:
        return per_axis[0][0], per_axis[1][0], per_axis[2][0]
    guess = []
    for values in per_axis:
        values.sort()
        guess.append((values[(k - 1) // 2] + values[k // 2]) // 2)
    return tuple(guess)


def _selection_models():
    # One model per capped parallelogram count 2..SELECT_MAX: symbol 0 = default rule, s >= 1 = SUBSETS[k][s - 1].
    return {k: AdaptiveModel(1 + len(SUBSETS[k])) for k in SUBSETS}


def _cost_bits(model: AdaptiveModel, value: int) -> float:
    """Estimated bits :func:`_put_residual` spends on ``value`` with ``model`` now (every bit below
    an escape's top bit counted as one)."""
    if value < SMALL_DIRECT:
        return math.log2(model.total / model.freq[value])
    k = value.bit_length()
    return math.log2(model.total / model.freq[SMALL_DIRECT + k - SMALL_K0]) + k - 1


def _zigzag(r: int) -> int:
    return (r << 1) if r >= 0 else ((-r << 1) - 1)


def _encode_stream(xs, copies, pr, mode) -> bytes:
    enc = RangeEncoder()
    models = _models()
    shared = models[0]
    mantissa = _Mantissa()
    select = _selection_models()
    prev = (0, 0, 0)
    for i, (row, c) in enumerate(zip(xs, copies, strict=False)):
        if c < 0:
            k = pr.par_start[i + 1] - pr.par_start[i]
            if mode == MODE_SELECTED and k >= 2:
                ps = pr.par_start[i]
                capped = min(k, SELECT_MAX)
                model = select[capped]
                # The contexts are those of the default whatever the choice: contexts that followed the
                # choice would learn only from the residuals of winning subsets and bias the choice.
                default, ctx = _predict(xs, i, pr, prev)
                options = [default] + [_subset_guess(xs, pr, ps, sub) for sub in SUBSETS[capped]]
                best_cost = None
                for symbol, guess in enumerate(options):
                    cost = math.log2(model.total / model.freq[symbol])
                    for axis in range(3):
                        cost += _cost_bits(shared[ctx[axis]], _zigzag(row[axis] - guess[axis]))
                    if best_cost is None or cost < best_cost:
                        best_cost, best_symbol = cost, symbol
                enc.encode(model, best_symbol)
                guess = options[best_symbol]
            else:
                guess, ctx = _predict(xs, i, pr, prev)
            for axis in range(3):
                _put_residual(enc, models[axis][ctx[axis]], mantissa, _zigzag(row[axis] - guess[axis]))
        prev = row
    return bytes((mode,)) + enc.finish()


def _relabel(faces: np.ndarray, copy_of: np.ndarray, order: np.ndarray):
    """Faces and copy table in coding positions (``order[p]`` is the vertex coded ``p``-th)."""
    position = np.empty(len(order), np.int64)
    position[order] = np.arange(len(order))
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    pos_faces = np.where(faces >= 0, position[np.maximum(faces, 0)], -1) if faces.size else faces
    primary = copy_of[order]
    pos_copy = np.where(primary >= 0, position[np.maximum(primary, 0)], -1)
    return pos_faces, pos_copy


def encode_coordinates(coords: np.ndarray, faces: np.ndarray, copy_of: np.ndarray, *, mode: int | None = None) -> bytes:
    """Code ``coords`` (V, 3) int64 of the vertices of ``faces`` (T, 3; ``-1`` = dummy);
    ``copy_of[i] >= 0`` marks vertex i as a copy of an earlier vertex (no residual). Returns the
    mode byte and the range-coded stream, in ``mode`` (:data:`MODE_FIXED` or :data:`MODE_SELECTED`),
    or by default in whichever is smaller (mode 0 on a tie)."""
    coords = np.asarray(coords, np.int64)
    copy_of = np.asarray(copy_of, np.int64)
    order = geometry_order(faces, len(coords), copy_of)
    pos_faces, pos_copy = _relabel(faces, copy_of, order)
    pr = build_predictors(pos_faces, len(coords))
    xs = coords[order].tolist()
    copies = pos_copy.tolist()
    if mode is not None:
        if mode not in (MODE_FIXED, MODE_SELECTED):
            raise InvalidArgumentError(describe("geometry mode", expected="0, 1 or None", found=repr(mode)))
        return _encode_stream(xs, copies, pr, mode)
    fixed = _encode_stream(xs, copies, pr, MODE_FIXED)
    if not any(pr.par_start[i + 1] - pr.par_start[i] >= 2 for i in range(len(xs))):
        return fixed
    selected = _encode_stream(xs, copies, pr, MODE_SELECTED)
    return selected if len(selected) < len(fixed) else fixed


def decode_coordinates(
    data: bytes, *, offset: int, faces: np.ndarray, copy_of: np.ndarray, value_bits: int
) -> np.ndarray:
    """Inverse of :func:`encode_coordinates`; residuals wider than ``value_bits + 2`` bits are
    corrupt (keeps the integers bounded). Returns (V, 3) int64, ``V = len(copy_of)``, in vertex-id order."""
    copy_of = np.asarray(copy_of, np.int64)
    vertex_count = len(copy_of)
    if not data:
        raise TruncatedError(
            describe("geometry mode byte", expected="1 byte", found="0 bytes", field=_FIELD, offset=offset)
        )
    mode = data[0]
    if mode not in (MODE_FIXED, MODE_SELECTED):
        raise CorruptDataError(
            describe("geometry mode", expected="0 or 1", found=str(mode), field=_FIELD, offset=offset)
        )
    order = geometry_order(faces, vertex_count, copy_of)
    pos_faces, pos_copy = _relabel(faces, copy_of, order)
    pr = build_predictors(pos_faces, vertex_count)
    dec = RangeDecoder(data[1:], field=_FIELD, offset=offset + 1)
    models = _models()
    mantissa = _Mantissa()
    select = _selection_models()
    copies = pos_copy.tolist()
    par_start = pr.par_start
    xs: list = []
    prev = (0, 0, 0)
    max_bits = value_bits + 2
    for i, c in enumerate(copies):
        if c >= 0:
            row = xs[c]
        else:
            k = par_start[i + 1] - par_start[i]
            if mode == MODE_SELECTED and k >= 2:
                capped = min(k, SELECT_MAX)
                symbol = dec.decode(select[capped])
                guess, ctx = _predict(xs, i, pr, prev)
                if symbol:
                    guess = _subset_guess(xs, pr, par_start[i], SUBSETS[capped][symbol - 1])
            else:
                guess, ctx = _predict(xs, i, pr, prev)
            row = [0, 0, 0]
            for axis in range(3):
                z = _get_residual(dec, models[axis][ctx[axis]], mantissa, max_bits, offset + 1)
                row[axis] = guess[axis] + ((z >> 1) if not (z & 1) else -((z + 1) >> 1))
        xs.append(row)
        prev = row
    if dec.consumed_size != len(data) - 1:
        raise CorruptDataError(
            describe(
                "geometry stream has unread bytes",
                found=f"{len(data) - 1 - dec.consumed_size} bytes",
                field=_FIELD,
                offset=offset,
            )
        )
    if not xs:
        return np.zeros((0, 3), np.int64)
    out = np.empty((vertex_count, 3), np.int64)
    out[order] = np.asarray(xs, np.int64)
    return out
