"""Quantisation of a rigid-transform basis, and the error budget it spends.

The budget (max metric; per vertex, Euclidean)::

    tol = fit + transform_quantisation + output_rounding

* ``output_rounding`` = sqrt(3) * 2**-23 * max|coordinate|: the decoder
  computes in float64 and returns float32 (half an ulp per coordinate, twice
  over for safety).
* ``transform_quantisation`` = ``quantisation_share * tol``, spent half on
  rotation, half on translation: with per-axis rounding error <= step/2, a
  rotation vector moves by at most sqrt(3)/2 * rotation_step, and the exponential
  map is 1-Lipschitz, so a vertex at distance rho from its piece's pivot moves
  by at most sqrt(3)/2 * (rotation_step * rho + translation_step).
  ``rotation_step_p = translation_step / rho_p`` (rounded down to a 2-byte code,
  spec 4.5.1) and ``translation_step = transform_quantisation / sqrt(3)`` make that
  <= the share (adaptive Q per piece: big pieces get finer rotation steps).
* ``fit`` is what the segmenter may use. It fits against the *quantised* base
  mesh, so the base mesh's own quantisation error is inside ``fit``; the base
  step keeps that error at ``base_share * tol``.
* Small vertices have no fit error: their displacement is quantised on a grid
  and held while the held value stays within ``small_threshold``
  (``tol - output_rounding`` for max; ``transform_quantisation`` for l2).

For the l2 metric the same shares bound e2 by Minkowski's inequality per frame:
``RMSE(fit + q) <= RMSE(fit) + max|q|``, so ``e2 <= e2_fit + transform_quantisation``.
The stream encoder takes only the base step from an l2 budget: its l2 windows are max windows
at several times tol, checked by their measured e2 (:func:`rtcodec.stream.window_search.encode_window`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InvalidArgumentError, describe
from ..numbers import BLEND_STEPS, representable_rotation_steps
from .basis import RigidBasis, nearest_equivalent

__all__ = [
    "ErrorBudget",
    "split_budget",
    "coarser_transforms",
    "QuantisedBasis",
    "quantise_basis",
    "quantise_small",
    "choose_references",
    "reference_positions",
    "piece_pivots",
    "piece_radii",
    "key_frames_from_mask",
]

SQRT3 = math.sqrt(3.0)
MAX_TOL = 1e150
"""The largest tolerance :func:`split_budget` takes: sums of squared tolerances stay finite."""


@dataclass(frozen=True)
class ErrorBudget:
    """How a tolerance is shared out (see the module docstring)."""

    tol: float
    metric: str
    output_rounding: float
    transform_quantisation: float
    fit: float
    base_step: float  # 0: lossless base mesh
    small_threshold: float
    small_step: float  # 0: exact small vertices (tol = 0)

    @property
    def exact(self) -> bool:
        return self.tol == 0


def split_budget(
    tol: float,
    metric: str,
    max_abs_coordinate: float,
    *,
    quantisation_share: float = 0.2,
    base_share: float = 0.15,
    l2_base_share: float = 0.25,
    small_step_share: float = 1.0,
) -> ErrorBudget:
    """Share ``tol`` between fitting, quantisation and float32 output.

    The base mesh's grid step keeps its rounding within ``base_share * tol`` (metric max) or its
    RMS, ``step / 2`` for a uniform rounding of three coordinates, at ``l2_base_share * tol``
    (metric l2, whose windows are max windows at several times tol: see
    :func:`rtcodec.stream.window_search.encode_window`).

    ``small_step_share``: the small-vertex grid step as a share of the largest
    step that keeps one rounding within ``small_threshold``.
    """
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not math.isfinite(tol) or tol < 0:
        raise InvalidArgumentError(describe("tol must be a finite number >= 0", found=tol))
    if metric not in ("max", "l2"):
        raise InvalidArgumentError(describe("unknown metric", expected="'max' or 'l2'", found=metric))
    tol = float(tol)  # a numpy float32 would be compared with MAX_TOL in float32, which overflows
    output = SQRT3 * 2.0**-23 * max(float(max_abs_coordinate), 1e-30)
    if tol == 0:
        return ErrorBudget(0.0, metric, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if tol > MAX_TOL:
        raise InvalidArgumentError(
            describe("tol is too large (the fits square it in float64)", expected=f"<= {MAX_TOL:g}", found=tol)
        )
    if tol <= 4 * output:
        raise InvalidArgumentError(
            describe(
                "tol is below float32 precision of these coordinates",
                expected=f"0 (lossless) or > {4 * output:.3g}",
                found=tol,
            )
        )
    transform = quantisation_share * tol
    fit = tol - transform - output
    base_step = 2.0 * base_share * tol / SQRT3 if metric == "max" else 2.0 * l2_base_share * tol
    threshold = (tol - output) if metric == "max" else transform
    small_step = small_step_share * 2.0 * threshold / SQRT3
    return ErrorBudget(tol, metric, output, transform, fit, base_step, threshold, small_step)


def coarser_transforms(budget: ErrorBudget, scale: float) -> ErrorBudget:
    """``budget`` (max metric) with ``scale`` times its transform quantisation, the difference taken
    from the fit, so that ``tol = fit + transform_quantisation + output_rounding`` still holds.

    For bases whose members are few and whose small vertices, predicted by the pieces' quantised
    motion, correct what coarser steps add (bone bases). The fit must stay > 0."""
    extra = (scale - 1.0) * budget.transform_quantisation
    if budget.metric != "max" or not budget.fit - extra > 0:
        raise InvalidArgumentError(
            describe(
                "cannot coarsen these transforms",
                expected="metric 'max', fit > 0 left",
                found=(budget.metric, budget.fit - extra),
            )
        )
    return replace(budget, transform_quantisation=budget.transform_quantisation + extra, fit=budget.fit - extra)


def piece_pivots(base: np.ndarray, labels: np.ndarray, piece_count: int) -> np.ndarray:
    """Centroid of each piece's base vertices, float64 ``(P, 3)``.

    Summed in increasing vertex order in float64 (``np.bincount`` accumulates
    sequentially), so any decoder that does the same gets the same pivots.
    """
    big = labels >= 0
    lab = labels[big]
    counts = np.bincount(lab, minlength=piece_count).astype(np.float64)
    sums = np.stack([np.bincount(lab, weights=base[big, axis], minlength=piece_count) for axis in range(3)], axis=1)
    return sums / np.maximum(counts, 1.0)[:, None]


def piece_radii(base: np.ndarray, labels: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """Largest distance of each piece's base vertices from its pivot, float64 ``(P,)``."""
    radii = np.zeros(pivots.shape[0])
    big = labels >= 0
    if big.any():
        distance = np.linalg.norm(base[big] - pivots[labels[big]], axis=1)
        np.maximum.at(radii, labels[big], distance)
    return radii


def key_frames_from_mask(change_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(key_offsets, key_frames)`` from a ``(P, F-1)`` change mask (piece-major keys)."""
    p, gaps = change_mask.shape
    marks = np.concatenate([np.ones((p, 1), dtype=bool), change_mask.astype(bool)], axis=1)
    piece_index, frame_index = np.nonzero(marks)  # row-major: piece-major, frames ascending
    counts = np.bincount(piece_index, minlength=p)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return offsets, frame_index.astype(np.int32)


@dataclass(frozen=True, eq=False)
class QuantisedBasis:
    """Integer form of a :class:`RigidBasis` as the RTTB and SMAL chunks store it."""

    labels: np.ndarray  # int32 (N,)
    frame_count: int
    translation_step: float
    rotation_steps: np.ndarray  # (P,)
    change_mask: np.ndarray  # bool (P, F-1)
    rotation_ints: np.ndarray  # int64 (K, 3)
    translation_ints: np.ndarray  # int64 (K, 3)
    small_exact: bool  # small vertices' values: False grid residuals, True exact float32 bits
    small_step: float
    small_references: np.ndarray  # int32 (S,): piece whose motion predicts the small vertex, -1: none
    small_ints: np.ndarray  # int64 (F, S, 3)
    linear: bool = False  # keys interpolated linearly (RTTB key_interpolation 1), else held
    small_second_references: np.ndarray | None = None  # int32 (S,): second piece of a blend, -1: none
    small_blend_weights: np.ndarray | None = None  # (S,): weight of small_references in 1/BLEND_STEPS, 0: no blend


def _unwrap_rotvecs(rotvecs: np.ndarray, key_offsets: np.ndarray) -> np.ndarray:
    """Replace each key's rotation vector by the equivalent one nearest the previous key's
    (:func:`~rtcodec.rt.basis.nearest_equivalent`), so per-piece differences stay small through
    the angle-pi wrap and whole turns. Vectorised over pieces, one step per key position."""
    out = rotvecs.copy()
    counts = np.diff(key_offsets)
    for position in range(1, int(counts.max(initial=0))):
        keys = key_offsets[:-1][counts > position] + position
        out[keys] = nearest_equivalent(out[keys], out[keys - 1])
    return out


def reference_positions(
    basis: RigidBasis,
    vertices: np.ndarray,
    references: np.ndarray,
    second: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """float64 ``(F, n, 3)``: ``vertices`` moved by the pieces ``references`` (-1: not moved) or, where
    ``second`` >= 0, blended: ``w`` times moved by ``references`` plus ``1 - w`` times moved by
    ``second``, ``w = weights / BLEND_STEPS`` (spec 4.6)."""
    out = _moved_by(basis, vertices, references)
    if second is not None:
        blended = np.flatnonzero(second >= 0)
        if blended.size:
            share = (np.asarray(weights)[blended] / BLEND_STEPS)[None, :, None]
            out[:, blended] = share * out[:, blended] + (1.0 - share) * _moved_by(
                basis, vertices[blended], second[blended]
            )
    return out


def _moved_by(basis: RigidBasis, vertices: np.ndarray, pieces: np.ndarray) -> np.ndarray:
    """float64 ``(F, n, 3)``: ``vertices`` moved by ``pieces``, at their base position where the piece is -1."""
    base = basis.base
    out = np.repeat(base[vertices][None], basis.frame_count, axis=0)
    has = pieces >= 0
    if has.any():
        out[:, has] = basis.moved(vertices[has], pieces[has])
    return out


_CANDIDATE_BATCH_SIZE = 1 << 22
"""Float64 values of per-candidate motion a batch of small vertices may hold while predictions are chosen."""


def choose_references(
    basis: RigidBasis, frames: np.ndarray, faces: np.ndarray | None, *, ring_count: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each small vertex, the prediction from nearby pieces' motion that leaves the least to code:
    ``(references, second_references, blend_weights)`` as :class:`SmallTable` stores them.

    Candidates are the pieces with a vertex within ``ring_count`` edges of the small vertex. The
    cost of a prediction is the total variation over frames of the residual ``v - prediction``
    (what the frame-delta coder pays for). Competing: no piece (the base position), each candidate
    alone, and the vertex's best single candidate blended with each other candidate at weights
    ``k / BLEND_STEPS``, ``k = 1 .. BLEND_STEPS - 1`` (linear blend skinning of two pieces: skin
    between two rigid parts follows both; pairing every two candidates instead gives slightly
    smaller small-vertex tables for twice the time). Ties go to the simpler prediction, then to the
    earlier candidates.
    """
    small = basis.small_vertices
    none = np.full(small.size, -1, dtype=np.int32)
    result = (none, none.copy(), np.zeros(small.size, dtype=np.int32))
    if small.size == 0 or basis.piece_count == 0 or faces is None or len(faces) == 0 or basis.frame_count < 2:
        return result
    import scipy.sparse as sp

    n = basis.vertex_count
    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0], np.arange(n)])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2], np.arange(n)])
    graph = sp.csr_matrix((np.ones(rows.size, dtype=np.int32), (rows, cols)), shape=(n, n))
    reach = graph[small]
    for _ in range(ring_count - 1):
        reach = (reach @ graph).astype(bool).astype(np.int32)
    reach = reach.tocoo()
    neighbour_labels = basis.labels[reach.col]
    keep = neighbour_labels >= 0
    pairs = np.unique(
        np.stack([reach.row[keep], neighbour_labels[keep]], axis=1), axis=0
    )  # (small index, piece), sorted
    if pairs.size == 0:
        return result
    references, second, weights = result
    bounds = np.searchsorted(pairs[:, 0], np.arange(small.size + 1))
    steps = np.arange(1, BLEND_STEPS) / BLEND_STEPS
    per_vertex = max(1, int(np.diff(bounds).max()))
    batch = max(1, _CANDIDATE_BATCH_SIZE // (3 * basis.frame_count * per_vertex))
    for first in range(0, small.size, batch):
        last = min(first + batch, small.size)
        candidates = pairs[bounds[first] : bounds[last]]
        local = candidates[:, 0] - first
        # frame-to-frame motion: of each small vertex, and of each candidate's prediction for it
        step_target = np.diff(frames[:, small[first:last]], axis=0)  # (F-1, b, 3)
        step_moved = np.diff(
            _moved_by(basis, small[candidates[:, 0]], candidates[:, 1].astype(np.int32)), axis=0
        )  # (F-1, c, 3)
        best = np.linalg.norm(step_target, axis=2).sum(axis=0)  # no piece: the residual moves as the vertex
        single = np.linalg.norm(step_target[:, local] - step_moved, axis=2).sum(axis=0)
        starts = bounds[first:last] - bounds[first]
        has = np.diff(bounds[first : last + 1]) > 0
        anchor = np.zeros(last - first, dtype=np.int64)  # per vertex its cheapest single candidate (first on ties)
        order = np.lexsort((np.arange(single.size), single, local))
        anchor[has] = order[starts[has]]
        wins = has.copy()  # a batch may hold no candidate at all
        wins[has] = single[anchor[has]] < best[has]
        best[wins] = single[anchor[wins]]
        references[first:last][wins] = candidates[anchor[wins], 1]
        # blends of the anchor with each other candidate of its vertex: residual step dD - w dE,
        # dD = target - b, dE = a - b
        other = np.flatnonzero(np.arange(single.size) != anchor[local])
        for chunk in range(0, other.size, 256):
            ib = other[chunk : chunk + 256]
            o = local[ib]
            ia = anchor[o]
            step_rest = step_target[:, o] - step_moved[:, ib]
            step_between = step_moved[:, ia] - step_moved[:, ib]
            # |r - s e|^2 = |r|^2 - 2 s r.e + s^2 |e|^2, summed over frames for every step s at once
            rr = np.einsum("fpi,fpi->fp", step_rest, step_rest)
            re = np.einsum("fpi,fpi->fp", step_rest, step_between)
            ee = np.einsum("fpi,fpi->fp", step_between, step_between)
            squared = rr[None] - (2.0 * steps)[:, None, None] * re[None] + (steps * steps)[:, None, None] * ee[None]
            costs = np.sqrt(np.maximum(squared, 0.0)).sum(axis=1)  # (k, pairs)
            k = np.argmin(costs, axis=0)
            cost = costs[k, np.arange(o.size)]
            for pair in np.flatnonzero(cost < best[o]):  # few: a blend must beat the best single of its vertex
                v = o[pair]
                if cost[pair] < best[v]:
                    best[v] = cost[pair]
                    references[first + v], second[first + v], weights[first + v] = (
                        candidates[ia[pair], 1],
                        candidates[ib[pair], 1],
                        k[pair] + 1,
                    )
    weights[second < 0] = 0
    return references, second, weights


def quantise_small(
    frames: np.ndarray, prediction: np.ndarray, small_vertices: np.ndarray, budget: ErrorBudget
) -> tuple[bool, float, np.ndarray]:
    """Small vertices' per-frame values: ``(exact, step, ints (F, S, 3))``.

    Grid coding stores ``v - prediction`` on a grid and holds the previous frame's
    value while it stays within ``budget.small_threshold`` of the original (closed
    loop: the check uses the decoded value ``prediction + step * ints``), else
    rounds to the grid. Exact coding stores the float32 bit patterns.
    """
    original = np.asarray(frames[:, small_vertices], dtype=np.float32)
    if budget.exact:
        return True, 0.0, original.view(np.uint32).astype(np.int64)
    step = budget.small_step
    target = original.astype(np.float64) - prediction
    ints = np.empty(target.shape, dtype=np.int64)
    current = np.rint(target[0] / step).astype(np.int64)
    ints[0] = current
    threshold_squared = budget.small_threshold**2
    for f in range(1, target.shape[0]):
        held_error = np.sum((current * step - target[f]) ** 2, axis=1)
        moved = held_error > threshold_squared
        if moved.any():
            current = current.copy()
            current[moved] = np.rint(target[f, moved] / step).astype(np.int64)
        ints[f] = current
    return False, step, ints


def _transforms(
    basis: RigidBasis,
    pivots: np.ndarray,
    budget: ErrorBudget,
    reach: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(translation_step, rotation_steps, change_mask, rotation_ints, translation_ints)``.

    ``reach``: ``(vertices, pieces, weights)``: small vertices the pieces also move, each by its
    blend weight ``w`` (1 unblended): a piece's rotation step is fine enough for the farthest of its
    members and for these at ``w`` times their distance, the most of the rotation error ``w``
    passes on. Blended vertices may then take up to 1.5 times the quantisation share; they are small
    vertices, whose residuals are quantised against the quantised motion (closed loop), so tol
    holds. With unweighted distances bone windows are larger at equal tol."""
    p, f = basis.piece_count, basis.frame_count
    radii = piece_radii(basis.base, basis.labels, pivots)
    if reach is not None and len(reach[0]):
        vertices, pieces, weights = reach
        np.maximum.at(radii, pieces, weights * np.linalg.norm(basis.base[vertices] - pivots[pieces], axis=1))
    translation_step = budget.transform_quantisation / SQRT3 if p else 1.0
    # a piece whose vertices all sit on its pivot has any rotation step; cap it at 1 radian
    # rounded down to RTTC's 2-byte codes (spec 4.5.1): finer by at most 1/256, so still within the share
    rotation_steps = representable_rotation_steps(
        np.minimum(translation_step / np.maximum(radii, 1e-300), 1.0), translation_step
    )
    change_mask = np.zeros((p, max(f - 1, 0)), dtype=bool)
    if not p:
        empty = np.zeros((0, 3), dtype=np.int64)
        return float(translation_step), rotation_steps, change_mask, empty, empty
    from .basis import rotation_matrices

    piece_of_key = np.repeat(np.arange(p), np.diff(basis.key_offsets))
    # the basis may use other pivots: move translations to ours (same motion)
    rot = rotation_matrices(basis.rotvecs)
    shift = pivots[piece_of_key] - basis.pivots[piece_of_key]
    translations = basis.translations + np.einsum("kij,kj->ki", rot, shift) - shift
    # linear keys come unwrapped along every frame (rt.interpolate): interpolation was checked on those vectors
    rotvecs = basis.rotvecs if basis.linear else _unwrap_rotvecs(basis.rotvecs, basis.key_offsets)
    rotation_ints = np.rint(rotvecs / rotation_steps[piece_of_key][:, None]).astype(np.int64)
    translation_ints = np.rint(translations / translation_step).astype(np.int64)
    later = np.ones(basis.key_count, dtype=bool)
    later[basis.key_offsets[:-1]] = False
    change_mask[piece_of_key[later], basis.key_frames[later] - 1] = True
    return float(translation_step), rotation_steps, change_mask, rotation_ints, translation_ints


def _rigid_part(q: QuantisedBasis, base: np.ndarray) -> RigidBasis:
    """The dequantised pieces of ``q`` (small vertices still without displacements)."""
    labels = q.labels
    p = q.rotation_steps.shape[0]
    pivots = piece_pivots(base, labels, p)
    key_offsets, key_frames = key_frames_from_mask(q.change_mask)
    piece_of_key = np.repeat(np.arange(p), np.diff(key_offsets))
    small = np.flatnonzero(labels < 0).astype(np.int32)
    return RigidBasis(
        base=base,
        frame_count=q.frame_count,
        labels=labels,
        pivots=pivots,
        key_offsets=key_offsets,
        key_frames=key_frames,
        rotvecs=q.rotation_ints * q.rotation_steps[piece_of_key][:, None],
        translations=(q.translation_ints * q.translation_step).astype(np.float64),
        small_vertices=small,
        small_displacements=np.zeros((q.frame_count, small.size, 3)),
        linear=q.linear,
    )


def quantise_basis(
    basis: RigidBasis,
    frames: np.ndarray,
    budget: ErrorBudget,
    faces: np.ndarray | None = None,
    references: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> QuantisedBasis:
    """Quantise ``basis`` (fitted on ``frames`` against ``basis.base``) within ``budget``.

    With ``faces``, small vertices are predicted by a neighbouring piece's motion
    (see :func:`choose_references`) and only the residual is quantised. ``references``
    (as :func:`choose_references` returns them) fix those predictions instead, and the pieces'
    rotation steps then also serve the small vertices they predict.
    """
    pivots = piece_pivots(basis.base, basis.labels, basis.piece_count)
    reach = None
    if references is not None:
        first, second = references[0], references[1]
        vertices = np.concatenate([basis.small_vertices[first >= 0], basis.small_vertices[second >= 0]])
        share = np.where(second >= 0, np.asarray(references[2]) / BLEND_STEPS, 1.0)  # of the first reference
        reach = (
            vertices,
            np.concatenate([first[first >= 0], second[second >= 0]]),
            np.concatenate([share[first >= 0], 1.0 - share[second >= 0]]),
        )
    translation_step, rotation_steps, change_mask, rotation_ints, translation_ints = _transforms(
        basis, pivots, budget, reach
    )
    q = QuantisedBasis(
        labels=basis.labels,
        frame_count=basis.frame_count,
        translation_step=translation_step,
        rotation_steps=rotation_steps,
        change_mask=change_mask,
        rotation_ints=rotation_ints,
        translation_ints=translation_ints,
        small_exact=False,
        small_step=0.0,
        small_references=np.full(basis.small_vertex_count, -1, dtype=np.int32),
        small_ints=np.zeros((basis.frame_count, basis.small_vertex_count, 3), dtype=np.int64),
        linear=basis.linear,
    )
    rigid = _rigid_part(q, basis.base)
    none = np.full(basis.small_vertex_count, -1, dtype=np.int32)
    if budget.exact:
        references, second, weights = none, none, np.zeros_like(none)
    elif references is not None:
        references, second, weights = (np.asarray(x, dtype=np.int32) for x in references)
    else:
        references, second, weights = choose_references(rigid, frames, faces)
    prediction = reference_positions(rigid, basis.small_vertices, references, second, weights)
    exact, small_step, small_ints = quantise_small(frames, prediction, basis.small_vertices, budget)
    return replace(
        q,
        small_exact=exact,
        small_step=float(small_step),
        small_references=references,
        small_ints=small_ints,
        small_second_references=second,
        small_blend_weights=weights,
    )
