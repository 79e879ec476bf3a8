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
  ``rotation_step_p = translation_step / rho_p`` and
  ``translation_step = transform_quantisation / sqrt(3)`` make that <= the share
  (adaptive Q per piece: big pieces get finer rotation steps).
* ``fit`` is what the segmenter may use. It fits against the *quantised* base
  mesh, so the base mesh's own quantisation error is inside ``fit``; the base
  step keeps that error at ``base_share * tol``.
* Small vertices have no fit error: their displacement is quantised on a grid
  and held while the held value stays within ``small_threshold``
  (``tol - output_rounding`` for max; ``transform_quantisation`` for l2).

For the l2 metric the same shares bound e2 by Minkowski's inequality per frame:
``RMSE(fit + q) <= RMSE(fit) + max|q|``, so ``e2 <= e2_fit + transform_quantisation``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InvalidArgumentError, describe
from .basis import RigidBasis

__all__ = [
    "ErrorBudget",
    "split_budget",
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
    small_step_share: float = 1.0,
) -> ErrorBudget:
    """Share ``tol`` between fitting, quantisation and float32 output.

    ``small_step_share``: the small-vertex grid step as a share of the largest
    step that keeps one rounding within ``small_threshold``.
    """
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not math.isfinite(tol) or tol < 0:
        raise InvalidArgumentError(describe("tol must be a finite number >= 0", found=tol))
    if metric not in ("max", "l2"):
        raise InvalidArgumentError(describe("unknown metric", expected="'max' or 'l2'", found=metric))
    output = SQRT3 * 2.0**-23 * max(float(max_abs_coordinate), 1e-30)
    if tol == 0:
        return ErrorBudget(0.0, metric, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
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
    base_step = 2.0 * base_share * tol / SQRT3
    threshold = (tol - output) if metric == "max" else transform
    small_step = small_step_share * 2.0 * threshold / SQRT3
    tol = float(tol)
    return ErrorBudget(tol, metric, output, transform, fit, base_step, threshold, small_step)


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
    small_coding: int  # 0 grid residuals, 1 exact float32 bits
    small_step: float
    small_references: np.ndarray  # int32 (S,): piece whose motion predicts the small vertex, -1: none
    small_ints: np.ndarray  # int64 (F, S, 3)
    linear: bool = False  # keys interpolated linearly (RTTB key_interpolation 1), else held


def _unwrap_rotvecs(rotvecs: np.ndarray, key_offsets: np.ndarray) -> np.ndarray:
    """Replace each key's rotation vector by the equivalent one nearest the previous key's.

    ``r`` and ``r - 2 pi r/|r|`` are the same rotation; choosing the nearer keeps
    per-piece differences small across the angle-pi wrap.
    """
    out = rotvecs.copy()
    first = np.zeros(len(out), dtype=bool)
    first[key_offsets[:-1]] = True
    for k in range(1, len(out)):
        if first[k]:
            continue
        r = out[k]
        angle = np.linalg.norm(r)
        if angle < 1e-12:
            continue
        alternative = r * (1.0 - 2.0 * np.pi / angle)
        if np.linalg.norm(alternative - out[k - 1]) < np.linalg.norm(r - out[k - 1]):
            out[k] = alternative
    return out


def reference_positions(basis: RigidBasis, vertices: np.ndarray, references: np.ndarray) -> np.ndarray:
    """float64 ``(F, n, 3)``: ``vertices`` moved by the pieces ``references`` (-1: not moved)."""
    base = basis.base
    out = np.repeat(base[vertices][None], basis.frame_count, axis=0)
    has = references >= 0
    if has.any():
        from .basis import rotation_matrices

        pieces = references[has]
        rotvecs, translations = basis.frame_transforms(pieces)  # (F, m, 3)
        rotations = rotation_matrices(rotvecs)
        relative = base[vertices[has]] - basis.pivots[pieces]
        out[:, has] = np.einsum("fmij,mj->fmi", rotations, relative) + basis.pivots[pieces] + translations
    return out


def choose_references(basis: RigidBasis, frames: np.ndarray, faces: np.ndarray | None) -> np.ndarray:
    """For each small vertex, the neighbouring piece (on the face graph) whose motion best predicts it.

    The cost of a prediction is the total variation over frames of the residual
    ``v - prediction`` (what the frame-delta coder pays for); "no piece" (the
    base position, i.e. plain displacements) competes too. Ties: the lower piece.
    """
    small = basis.small_vertices
    none = np.full(small.size, -1, dtype=np.int32)
    if small.size == 0 or basis.piece_count == 0 or faces is None or len(faces) == 0 or basis.frame_count < 2:
        return none
    import scipy.sparse as sp

    n = basis.vertex_count
    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    graph = sp.csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n, n))
    sub = graph[small].tocoo()
    neighbour_labels = basis.labels[sub.col]
    keep = neighbour_labels >= 0
    pairs = np.unique(np.stack([sub.row[keep], neighbour_labels[keep]], axis=1), axis=0)  # (small index, piece)
    if pairs.size == 0:
        return none

    def variation(positions: np.ndarray, which: np.ndarray) -> np.ndarray:
        residual = frames[:, small[which]] - positions
        return np.linalg.norm(np.diff(residual, axis=0), axis=2).sum(axis=0)

    none_cost = variation(np.repeat(basis.base[small][None], basis.frame_count, axis=0), np.arange(small.size))
    candidates = reference_positions(basis, small[pairs[:, 0]], pairs[:, 1].astype(np.int32))
    cost = variation(candidates, pairs[:, 0])
    order = np.lexsort((pairs[:, 1], cost, pairs[:, 0]))  # by small vertex, then cost, then piece
    first = order[np.concatenate([[True], np.diff(pairs[order, 0]) != 0])]
    best = none.copy()
    better = cost[first] < none_cost[pairs[first, 0]]
    best[pairs[first[better], 0]] = pairs[first[better], 1]
    return best


def quantise_small(frames: np.ndarray, prediction: np.ndarray, small_vertices: np.ndarray, budget: ErrorBudget) -> tuple[int, float, np.ndarray]:
    """Small vertices' per-frame values: ``(coding, step, ints (F, S, 3))``.

    Grid coding stores ``v - prediction`` on a grid and holds the previous frame's
    value while it stays within ``budget.small_threshold`` of the original (closed
    loop: the check uses the decoded value ``prediction + step * ints``), else
    rounds to the grid. Exact coding stores the float32 bit patterns.
    """
    from ..format.constants import SMALL_CODING_EXACT, SMALL_CODING_QUANTISED

    original = np.asarray(frames[:, small_vertices], dtype=np.float32)
    if budget.exact:
        return SMALL_CODING_EXACT, 0.0, original.view(np.uint32).astype(np.int64)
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
    return SMALL_CODING_QUANTISED, step, ints


def _transforms(basis: RigidBasis, pivots: np.ndarray, budget: ErrorBudget) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(translation_step, rotation_steps, change_mask, rotation_ints, translation_ints)``."""
    p, f = basis.piece_count, basis.frame_count
    radii = piece_radii(basis.base, basis.labels, pivots)
    translation_step = budget.transform_quantisation / SQRT3 if p else 1.0
    # a piece whose vertices all sit on its pivot has any rotation step; cap it at 1 radian
    rotation_steps = np.minimum(translation_step / np.maximum(radii, 1e-300), 1.0)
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


def quantise_basis(basis: RigidBasis, frames: np.ndarray, budget: ErrorBudget, faces: np.ndarray | None = None) -> QuantisedBasis:
    """Quantise ``basis`` (fitted on ``frames`` against ``basis.base``) within ``budget``.

    With ``faces``, small vertices are predicted by a neighbouring piece's motion
    (see :func:`choose_references`) and only the residual is quantised.
    """
    pivots = piece_pivots(basis.base, basis.labels, basis.piece_count)
    translation_step, rotation_steps, change_mask, rotation_ints, translation_ints = _transforms(basis, pivots, budget)
    q = QuantisedBasis(
        labels=basis.labels,
        frame_count=basis.frame_count,
        translation_step=translation_step,
        rotation_steps=rotation_steps,
        change_mask=change_mask,
        rotation_ints=rotation_ints,
        translation_ints=translation_ints,
        small_coding=0,
        small_step=0.0,
        small_references=np.full(basis.small_vertex_count, -1, dtype=np.int32),
        small_ints=np.zeros((basis.frame_count, basis.small_vertex_count, 3), dtype=np.int64),
        linear=basis.linear,
    )
    rigid = _rigid_part(q, basis.base)
    references = q.small_references if budget.exact else choose_references(rigid, frames, faces)
    prediction = reference_positions(rigid, basis.small_vertices, references)
    coding, small_step, small_ints = quantise_small(frames, prediction, basis.small_vertices, budget)
    return replace(q, small_coding=coding, small_step=float(small_step), small_references=references, small_ints=small_ints)
