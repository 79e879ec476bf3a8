"""Section 6: refit each final piece, aggregate its transforms over time, build the basis.

Acceptance criteria, per piece ``p`` of ``n_p`` vertices and per frame ``f``, with
``d_fj = |T_f b_j - v_fj|``:

- ``max`` metric: ``max_{j in p} d_fj <= tol``;
- ``l2`` metric: ``sum_{j in p} d_fj^2 <= n_p tol^2``.

Why the per-piece ``l2`` criterion bounds the paper's global ``e2`` (eq. 2): small
vertices are exact (``d = 0``), so if every piece meets it at frame ``f`` then
``sum_j d_fj^2 <= sum_p n_p tol^2 <= N tol^2``, the frame's RMSE is ``<= tol``, and
so is ``e2``, the mean of the frames' RMSEs. The criterion is sufficient, not
necessary: it does not lend slack between pieces or frames.

Temporal aggregation (the paper's rule): key 0 is the frame-0 transform; at each
later frame the piece keeps the key it holds while that key still meets the
criterion at this frame, and otherwise stores the frame's own (refitted) transform
as a new key. Every key therefore meets the criterion on every frame it covers.
"""

from __future__ import annotations

import numpy as np

from .basis import RigidBasis, rotation_vectors
from .kabsch import fit_rigid, rigid_squared_errors

__all__ = [
    "frames_fit",
    "refit_pieces",
    "aggregate_keys",
    "build_basis",
]


def frames_fit(squared_errors: np.ndarray, tol_squared: float, metric: str) -> np.ndarray:
    """``(F,)`` bool: does a set with errors ``squared_errors`` ``(F, n)`` meet the criterion per frame?"""
    if metric == "max":
        if squared_errors.shape[-1] == 0:
            return np.ones(squared_errors.shape[:-1], dtype=bool)
        return squared_errors.max(axis=-1) <= tol_squared
    return squared_errors.sum(axis=-1) <= squared_errors.shape[-1] * tol_squared


def refit_pieces(
    base: np.ndarray,
    frames_by_vertex: np.ndarray,
    members: list[np.ndarray],
    fallbacks: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None],
    *,
    tol_squared: float,
    metric: str,
) -> tuple[list[np.ndarray], list[tuple[np.ndarray, np.ndarray, np.ndarray]], np.ndarray]:
    """Refit every frame of every piece on the final piece (all weights 1), and repair.

    ``frames_by_vertex`` is ``(N, F, 3)``. ``fallbacks[p]``, when given, is a
    per-frame fit ``(R (F,3,3), c_source (F,3), c_target (F,3))`` known to meet the
    criterion on ``members[p]``; a frame whose refit misses the criterion (a
    least-squares refit minimises the sum of squares, not the maximum) takes the
    fallback instead. A frame that neither meets drops the piece's worst vertex
    (largest error in that frame) and refits, until every frame meets it or fewer
    than 3 vertices remain.

    Returns ``(kept members, per-frame fits, dropped vertex indices)``; pieces that
    fell below 3 vertices are gone and all their vertices are in ``dropped``.
    """
    kept_members: list[np.ndarray] = []
    kept_fits: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    dropped: list[np.ndarray] = []
    for vertices, fallback in zip(members, fallbacks, strict=False):
        vertices = np.asarray(vertices, dtype=np.int64)
        while True:
            if vertices.size < 3:
                dropped.append(vertices)
                break
            source = base[vertices]
            targets = np.swapaxes(frames_by_vertex[vertices], 0, 1)  # (F, n, 3)
            fit = fit_rigid(source, targets)
            sq = rigid_squared_errors(*fit, source[None], targets)
            ok = frames_fit(sq, tol_squared, metric)
            if fallback is not None and not ok.all():
                sq_fb = rigid_squared_errors(*fallback, source[None], targets)
                ok_fb = frames_fit(sq_fb, tol_squared, metric) & ~ok
                if ok_fb.any():
                    fit = tuple(np.where(_expand(ok_fb, a), b, a) for a, b in zip(fit, fallback, strict=False))
                    sq = np.where(ok_fb[:, None], sq_fb, sq)
                    ok = ok | ok_fb
            if ok.all():
                kept_members.append(vertices)
                kept_fits.append(fit)
                break
            # drop the worst vertex of the worst failing frame; the fallback no longer applies
            bad_frame = int(np.flatnonzero(~ok)[np.argmax(sq[~ok].max(axis=1))])
            worst = int(np.argmax(sq[bad_frame]))
            dropped.append(vertices[worst : worst + 1])
            vertices = np.delete(vertices, worst)
            fallback = None
    dropped_all = np.concatenate(dropped) if dropped else np.zeros(0, dtype=np.int64)
    return kept_members, kept_fits, np.sort(dropped_all)


def _expand(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))


def aggregate_keys(
    base: np.ndarray,
    frames: np.ndarray,
    members: list[np.ndarray],
    fits: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    *,
    tol_squared: float,
    metric: str,
) -> np.ndarray:
    """bool ``(F, P)``: where each piece stores a new key (row 0 all True).

    Vectorised over pieces; one step per frame. ``frames`` is ``(F, N, 3)``.
    """
    frame_count = frames.shape[0]
    piece_count = len(members)
    is_key = np.zeros((frame_count, piece_count), dtype=bool)
    if piece_count == 0:
        return is_key
    is_key[0] = True
    vertices = np.concatenate(members)
    sizes = np.array([m.size for m in members])
    piece_of_vertex = np.repeat(np.arange(piece_count), sizes)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    rotations = np.stack([f[0] for f in fits], axis=1)  # (F, P, 3, 3)
    source_centres = np.stack([f[1] for f in fits], axis=1)  # (F, P, 3)
    target_centres = np.stack([f[2] for f in fits], axis=1)
    points = base[vertices]
    held = np.zeros(piece_count, dtype=np.int64)
    pieces = np.arange(piece_count)
    for frame in range(1, frame_count):
        rot = rotations[held, pieces][piece_of_vertex]  # (V, 3, 3)
        rel = points - source_centres[held, pieces][piece_of_vertex]
        moved = np.einsum("vij,vj->vi", rot, rel) + target_centres[held, pieces][piece_of_vertex]
        diff = moved - frames[frame, vertices]
        sq = np.einsum("vi,vi->v", diff, diff)
        if metric == "max":
            fits_held = np.maximum.reduceat(sq, starts) <= tol_squared
        else:
            fits_held = np.add.reduceat(sq, starts) <= sizes * tol_squared
        renew = ~fits_held
        held[renew] = frame
        is_key[frame, renew] = True
    return is_key


def build_basis(
    base: np.ndarray,
    frames: np.ndarray,
    members: list[np.ndarray],
    fits: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    is_key: np.ndarray,
) -> RigidBasis:
    """Assemble a :class:`RigidBasis`: pivots = centroids of the pieces' base vertices.

    A fit ``u = R (b - c_s) + c_t`` becomes the key ``(rotvec(R), R (p - c_s) + c_t - p)``
    about the pivot ``p``. Vertices in no piece are small, with displacements
    ``frames - base``.
    """
    frame_count, vertex_count = frames.shape[0], base.shape[0]
    piece_count = len(members)
    labels = np.full(vertex_count, -1, dtype=np.int32)
    pivots = np.zeros((piece_count, 3))
    key_counts = is_key.sum(axis=0) if piece_count else np.zeros(0, dtype=np.int64)
    key_offsets = np.zeros(piece_count + 1, dtype=np.int64)
    key_offsets[1:] = np.cumsum(key_counts)
    key_frames = np.zeros(int(key_offsets[-1]), dtype=np.int32)
    key_rotations = np.zeros((int(key_offsets[-1]), 3, 3))
    translations = np.zeros((int(key_offsets[-1]), 3))
    for piece, (vertices, (rot, c_source, c_target)) in enumerate(zip(members, fits, strict=False)):
        labels[vertices] = piece
        pivot = base[vertices].mean(axis=0)
        pivots[piece] = pivot
        frames_of_keys = np.flatnonzero(is_key[:, piece])
        span = slice(key_offsets[piece], key_offsets[piece + 1])
        key_frames[span] = frames_of_keys
        r = rot[frames_of_keys]
        key_rotations[span] = r
        translations[span] = (
            np.einsum("kij,kj->ki", r, pivot[None] - c_source[frames_of_keys]) + c_target[frames_of_keys] - pivot
        )
    small = np.flatnonzero(labels == -1).astype(np.int32)
    return RigidBasis(
        base=base,
        frame_count=frame_count,
        labels=labels,
        pivots=pivots,
        key_offsets=key_offsets,
        key_frames=key_frames,
        rotvecs=rotation_vectors(key_rotations),
        translations=translations,
        small_vertices=small,
        small_displacements=_exact_displacements(frames[:, small], base[small]),
    )


def _exact_displacements(positions: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``positions - base``, nudged by its rounding residual so ``base + d`` lands on ``positions``.

    Exact whenever some float64 ``d`` has ``base + d == positions`` after rounding
    (always for float32-valued inputs of similar magnitude); otherwise within one
    float64 rounding step of it.
    """
    displacements = positions - base[None]
    displacements += positions - (base[None] + displacements)
    return displacements
