"""Bone bases: a few rigid bones, most vertices blended between two of them (linear blend skinning).

The rigid segmenter (:mod:`.segment`) gives every vertex one rigid piece; skin that bends softly
everywhere then needs hundreds of pieces changing transform every frame. The container
can also say "this small vertex moves as ``w`` times piece ``a``'s motion plus ``1 - w`` times piece
``b``'s" (spec/rtb-v1.md 4.6, ``w = k / 16``), which is linear blend skinning with two influences.
:func:`fit_bones` finds such a skin for a window, in the manner of smooth skinning decomposition
(Le & Deng 2012) restricted to what the format stores:

1. **Start**: ``bone_count`` clusters of vertices that move together (k-means on the vertices'
   positions at a few probe frames, seeded by farthest points, so deterministic), each fitted with
   one rigid transform per frame (weighted Kabsch, :func:`.kabsch.fit_rigid`).
2. **Weights**, transforms held: each vertex takes the prediction ``w P_a + (1 - w) P_b`` (``P_x``
   the vertex moved by bone ``x``; ``w`` in steps of 1/16, ``w = 1``: bone ``a`` alone) with the
   least squared error summed over the frames, ``a`` and ``b`` among its four best single bones.
3. **Transforms**, weights held: each bone's transform per frame is the weighted Kabsch fit that
   best explains what the vertices it influences still need: for a vertex of weight ``w`` on the bone,
   target ``(v - (1 - w) P_other) / w`` with weight ``w^2``, which is the least-squares optimum for
   that bone alone.
4. Steps 2 and 3 repeat ``iterations`` times (3: more rounds move file sizes by about a percent,
   either way, for proportionally more fitting time).

:func:`bone_basis` turns the fit into a :class:`~.basis.RigidBasis` the quantiser and writer take
as they are: vertices that follow one bone within the fit tolerance become that piece's members
(no per-frame data), the others small vertices predicted by their blend (only the residual past the
tolerance is stored). A piece needs a member: each bone is pinned to an anchor vertex it then moves
exactly.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..numbers import BLEND_STEPS
from .basis import RigidBasis, rotation_vectors
from .kabsch import fit_rigid, proper_rotations
from .quantize import piece_pivots

__all__ = ["BoneFit", "bone_basis", "bone_bases", "fit_bones"]

_PROBE_FRAME_COUNT = 12
_KMEANS_ROUNDS = 12
_CANDIDATE_COUNT = 4


@dataclass(frozen=True)
class BoneFit:
    """Bones' transforms and each vertex's two influences.

    Bone ``x`` moves base point ``b`` at window frame ``f`` to ``rotations[f, x] @ b + translations[f, x]``.
    Vertex ``j`` is predicted as ``w P_first + (1 - w) P_second`` with ``w = steps[j] / BLEND_STEPS``;
    ``steps[j] == BLEND_STEPS`` means ``first`` alone (``second`` is then -1).
    """

    rotations: np.ndarray  # (F, B, 3, 3)
    translations: np.ndarray  # (F, B, 3)
    first: np.ndarray  # int (N,)
    second: np.ndarray  # int (N,), -1: none
    steps: np.ndarray  # int (N,), 1 .. BLEND_STEPS
    single_errors: np.ndarray | None = None  # (N, B): squared error over the frames under each bone alone

    @property
    def bone_count(self) -> int:
        return self.rotations.shape[1]

    def predict(self, base: np.ndarray) -> np.ndarray:
        """float64 ``(F, N, 3)``: every vertex's blended prediction."""
        out = _moved(self, base, np.arange(base.shape[0]), self.first)
        blended = np.flatnonzero(self.second >= 0)
        if blended.size:
            w = (self.steps[blended] / BLEND_STEPS)[None, :, None]
            out[:, blended] = w * out[:, blended] + (1 - w) * _moved(self, base, blended, self.second[blended])
        return out


def _moved(fit: BoneFit, base: np.ndarray, vertices: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """``(F, n, 3)``: ``vertices`` moved by ``bones`` (one each), one bone at a time (no per-vertex
    ``(F, n, 3, 3)`` gather of rotations)."""
    out = np.empty((fit.rotations.shape[0], len(vertices), 3))
    for bone in np.unique(bones):
        which = np.flatnonzero(bones == bone)
        out[:, which] = (
            np.einsum("fij,nj->fni", fit.rotations[:, bone], base[vertices[which]]) + fit.translations[:, bone, None]
        )
    return out


def _farthest_point_clusters(features: np.ndarray, count: int) -> np.ndarray:
    """Labels ``(N,)`` of ``count`` k-means clusters of ``features`` ``(N, d)``, seeded by farthest points."""
    n = features.shape[0]
    centres = [int(np.argmin(np.sum((features - features.mean(axis=0)) ** 2, axis=1)))]
    distance = np.sum((features - features[centres[0]]) ** 2, axis=1)
    for _ in range(1, count):
        centres.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.sum((features - features[centres[-1]]) ** 2, axis=1))
    means = features[centres].copy()
    labels = np.zeros(n, dtype=np.int64)
    for _ in range(_KMEANS_ROUNDS):
        # |x - m|^2 = |x|^2 - 2 x.m + |m|^2; |x|^2 is the same for every cluster of a point
        labels = np.argmin(np.sum(means**2, axis=1)[None] - 2.0 * features @ means.T, axis=1)
        counts = np.bincount(labels, minlength=count)
        sums = np.stack(
            [np.bincount(labels, weights=features[:, d], minlength=count) for d in range(features.shape[1])], axis=1
        )
        filled = counts > 0
        means[filled] = sums[filled] / counts[filled, None]
    return labels


def _fit_clusters(
    frames: np.ndarray, base: np.ndarray, labels: np.ndarray, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Each cluster's rigid transform per frame, as ``(rotations (F, B, 3, 3), translations (F, B, 3))``."""
    f = frames.shape[0]
    rotations = np.tile(np.eye(3), (f, count, 1, 1))
    translations = np.zeros((f, count, 3))
    for bone in range(count):
        members = np.flatnonzero(labels == bone)
        if members.size:
            r, cs, ct = fit_rigid(base[members], frames[:, members])
            rotations[:, bone] = r
            translations[:, bone] = ct - np.einsum("fij,fj->fi", r, cs)
    return rotations, translations


def _by_vertex(frames: np.ndarray) -> np.ndarray:
    """``(N, 3F)``: ``[j, (f, i)] = frames[f, j, i]``, the frames as one row per vertex, for the
    closed-form sums of :func:`_assign` and :func:`_refit` (matrix products over all frames)."""
    f, n = frames.shape[:2]
    return np.ascontiguousarray(np.swapaxes(frames, 0, 1).reshape(n, 3 * f))


def _assign(
    by_vertex: np.ndarray, base: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step 2: ``(first, second, steps, single)`` per vertex (frames as :func:`_by_vertex` gives
    them); ``single`` ``(N, B)`` is each vertex's squared error summed over frames under each bone alone.

    Every sum over frames is taken in closed form, with no per-frame prediction formed:
    with ``P_a = R_a b + t_a`` (per frame), ``sum_f P_a . v = b . (sum_f R_a^T v) + sum_f t_a . v``
    (two matrix products over all vertices) and ``sum_f P_a . P_c = b^T K_ac b + b . (m_ac + m_ca) + s_ac``
    with ``K_ac = sum_f R_a^T R_c``, ``m_ac = sum_f R_a^T t_c``, ``s_ac = sum_f t_a . t_c`` (per bone pair).
    A blend ``x P_a + (1 - x) P_c`` then errs by ``x^2 dd - 2 x de + ee`` with ``d = P_a - P_c``,
    ``e = v - P_c``, and the blend step nearest ``de / dd`` is the best one.
    """
    f, bone_count = rotations.shape[:2]
    n = by_vertex.shape[0]
    r, t = rotations, translations  # (F, B, 3, 3), (F, B, 3)
    r_stack = np.transpose(r, (0, 2, 1, 3)).reshape(3 * f, 3 * bone_count)  # [(f, i), (a, k)] = R_a[i, k] at frame f
    t_stack = np.swapaxes(t, 1, 2).reshape(3 * f, bone_count)  # [(f, i), a] = t_a[i] at frame f
    moved_dot = (by_vertex @ r_stack).reshape(n, bone_count, 3)  # [j, a, k] = sum_f (R_a^T v_f)_k
    pv = np.einsum("nak,nk->na", moved_dot, base) + by_vertex @ t_stack  # sum_f P_a . v
    k_pairs = (r_stack.T @ r_stack).reshape(bone_count, 3, bone_count, 3).transpose(0, 2, 1, 3)  # (B, B, 3, 3)
    m_pairs = (r_stack.T @ t_stack).reshape(bone_count, 3, bone_count).transpose(0, 2, 1)  # (B, B, 3)
    s_pairs = t_stack.T @ t_stack  # (B, B)
    vv = np.einsum("ij,ij->i", by_vertex, by_vertex)  # sum_f |v|^2

    def pp(j, a, c):  # sum_f P_a . P_c for vertices j and bones a, c
        b = base[j]
        return (
            np.einsum("ni,nik,nk->n", b, k_pairs[a, c], b)
            + np.sum(b * (m_pairs[a, c] + m_pairs[c, a]), axis=1)
            + s_pairs[a, c]
        )

    everyone = np.arange(n)
    diagonal = np.arange(bone_count)
    # sum_f |P_a|^2 = F |b|^2 + 2 b . m_aa + s_aa, since R_a^T R_a = I
    own = (
        f * np.sum(base**2, axis=1)[:, None]
        + 2.0 * base @ m_pairs[diagonal, diagonal].T
        + s_pairs[diagonal, diagonal][None]
    )  # (N, B)
    single = own - 2 * pv + vv[:, None]
    candidate_count = min(_CANDIDATE_COUNT, bone_count)
    best = np.argsort(single, axis=1, kind="stable")[:, :candidate_count]
    first, second = best[:, 0].copy(), np.full(n, -1)
    steps, error = np.full(n, BLEND_STEPS), single[everyone, best[:, 0]]
    for i in range(candidate_count):
        for k in range(i + 1, candidate_count):
            a, c = best[:, i], best[:, k]
            cross = pp(everyone, a, c)
            dd = own[everyone, a] - 2 * cross + own[everyone, c]
            de = pv[everyone, a] - pv[everyone, c] - cross + own[everyone, c]
            ee = single[everyone, c]
            level = np.clip(np.rint(BLEND_STEPS * de / np.where(dd > 0, dd, 1.0)), 1, BLEND_STEPS - 1)
            x = level / BLEND_STEPS
            err = x * x * dd - 2 * x * de + ee
            better = err < error
            first[better], second[better] = a[better], c[better]
            steps[better], error[better] = level[better].astype(np.int64), err[better]
    return first, second, steps, single


def _refit(by_vertex: np.ndarray, base: np.ndarray, fit: BoneFit) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: new ``(rotations, translations)``, weights held (frames as :func:`_by_vertex` gives them).

    Bone ``x``'s vertices ``j`` (weight ``w_j`` on it, other bone ``o_j`` or none) want targets
    ``y_j = (v_j - (1 - w_j) P_o(b_j)) / w_j`` with least-squares weights ``W_j = w_j^2``: the
    weighted Kabsch fit (:mod:`.kabsch`) of ``b -> y``. Its sums are linear in the frames and in the
    other bones' transforms, so they are taken for all bones at once without forming ``y``: with
    ``c = sum W b / sum W``, ``H_f = sum_j w_j (b_j - c) v_fj^T - sum_o (M_o R_of^T + m_o t_of^T)``
    where ``M_o``, ``m_o`` sum ``w_j (1 - w_j) (b_j - c) b_j^T`` and ``w_j (1 - w_j) (b_j - c)`` over
    the vertices whose other bone is ``o``; the target centroid likewise. Bones that move no vertex
    keep their transforms.
    """
    f, bone_count = fit.rotations.shape[:2]
    n = by_vertex.shape[0]
    # one row per (vertex, bone moving it): the first bone, weight w; the second, weight 1 - w
    w_first = fit.steps / BLEND_STEPS
    blended = np.flatnonzero(fit.second >= 0)
    vertex = np.concatenate([np.arange(n), blended])
    bone = np.concatenate([fit.first, fit.second[blended]])
    other = np.concatenate([fit.second, fit.first[blended]])
    weight = np.concatenate([w_first, 1 - w_first[blended]])
    total = np.bincount(bone, weights=weight**2, minlength=bone_count)
    moving = total > 0
    points = base[vertex]
    centre = np.stack(
        [np.bincount(bone, weights=weight**2 * points[:, d], minlength=bone_count) for d in range(3)], axis=1
    )
    centre /= np.where(moving, total, 1.0)[:, None]
    offset = points - centre[bone]
    spread = sp.csr_matrix(
        (
            (weight[:, None] * offset).ravel(),
            ((3 * bone)[:, None] + np.arange(3)).ravel(),
            np.arange(0, 3 * vertex.size + 1, 3),
        ),
        shape=(vertex.size, 3 * bone_count),
    )  # row m: w (b - c) in bone m's three columns
    cross = (
        spread.T
        @ sp.csr_matrix((np.ones(vertex.size), (np.arange(vertex.size), vertex)), shape=(vertex.size, n))
        @ by_vertex
    )
    cross = np.asarray(cross).reshape(bone_count, 3, f, 3).transpose(0, 2, 1, 3)  # (B, F, 3, 3): [x, f, k, i]
    target_centre = np.asarray(sp.csr_matrix((weight, (bone, vertex)), shape=(bone_count, n)) @ by_vertex).reshape(
        bone_count, f, 3
    )
    pair = np.flatnonzero(other >= 0)
    if pair.size:
        share = weight[pair] * (1 - weight[pair])
        index = (bone[pair], other[pair])
        outer = np.zeros((bone_count, bone_count, 3, 3))
        np.add.at(outer, index, share[:, None, None] * offset[pair][:, :, None] * points[pair][:, None, :])
        offsets = np.zeros((bone_count, bone_count, 3))
        np.add.at(offsets, index, share[:, None] * offset[pair])
        moved = np.zeros((bone_count, bone_count, 3))
        np.add.at(moved, index, share[:, None] * points[pair])
        shares = np.zeros((bone_count, bone_count))
        np.add.at(shares, index, share)
        r, t = fit.rotations, fit.translations  # (F, B, 3, 3), (F, B, 3)
        cross -= np.einsum("xokl,foil->xfki", outer, r) + np.einsum("xok,foi->xfki", offsets, t)
        target_centre -= np.einsum("foij,xoj->xfi", r, moved) + np.einsum("xo,foi->xfi", shares, t)
    target_centre /= np.where(moving, total, 1.0)[:, None, None]
    rotation = proper_rotations(cross[moving])  # (B', F, 3, 3)
    rotations, translations = fit.rotations.copy(), fit.translations.copy()
    rotations[:, moving] = np.swapaxes(rotation, 0, 1)
    translations[:, moving] = np.swapaxes(
        target_centre[moving] - np.einsum("xfij,xj->xfi", rotation, centre[moving]), 0, 1
    )
    return rotations, translations


def fit_bones(frames: np.ndarray, base: np.ndarray, bone_count: int, *, iterations: int = 3) -> BoneFit:
    """A two-influence linear blend skin of ``frames`` ``(F, N, 3)`` over ``base`` with ``bone_count`` bones (see the
    module doc)."""
    frames = np.asarray(frames, dtype=np.float64)
    base = np.asarray(base, dtype=np.float64)
    f, n = frames.shape[:2]
    bone_count = int(min(bone_count, n))
    probes = np.unique(np.linspace(0, f - 1, min(_PROBE_FRAME_COUNT, f)).round().astype(np.int64))
    features = np.concatenate([base] + [frames[p] for p in probes], axis=1)
    labels = _farthest_point_clusters(features, bone_count)
    rotations, translations = _fit_clusters(frames, base, labels, bone_count)
    by_vertex = _by_vertex(frames)
    fit = BoneFit(rotations, translations, *_assign(by_vertex, base, rotations, translations))
    for _ in range(iterations):
        rotations, translations = _refit(by_vertex, base, fit)
        fit = BoneFit(rotations, translations, *_assign(by_vertex, base, rotations, translations))
    return fit


def bone_basis(
    fit: BoneFit, frames: np.ndarray, base: np.ndarray, fit_tol: float
) -> tuple[RigidBasis, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The fit as a window basis and its small vertices' predictions ``(references, second_references,
    blend_weights)`` (as :func:`.quantize.choose_references` returns them).

    A piece needs a member vertex, which has no per-frame data of its own: each bone takes as its
    *anchor* the vertex it moves best (least squared error over the frames), distinct for each bone, and its
    translation is shifted frame by frame so that the anchor follows exactly. The vertices are then
    weighed again; members are the anchors and the vertices predicted by one bone alone within
    ``fit_tol`` at every frame; the others are small vertices. Pieces are numbered in order of their
    first member (labels then read as runs).
    """
    return next(bone_bases(fit, frames, base, (fit_tol,)))


def bone_bases(
    fit: BoneFit, frames: np.ndarray, base: np.ndarray, fit_tols: Iterable[float]
) -> Iterator[tuple[RigidBasis, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """:func:`bone_basis` for each of ``fit_tols`` in turn, lazily: the anchors and the weighing
    again, which do not depend on the tolerance, are done once."""
    frames = np.asarray(frames, dtype=np.float64)
    n = frames.shape[1]
    by_vertex = _by_vertex(frames)
    single = (
        fit.single_errors
        if fit.single_errors is not None
        else _assign(by_vertex, base, fit.rotations, fit.translations)[3]
    )
    anchors = np.full(fit.bone_count, -1, dtype=np.int64)
    for bone in range(fit.bone_count):
        errors = single[:, bone].copy()
        errors[anchors[:bone]] = np.inf
        anchors[bone] = int(np.argmin(errors))
    translations = fit.translations + frames[:, anchors] - _moved(fit, base, anchors, np.arange(fit.bone_count))
    first, second, steps, _ = _assign(by_vertex, base, fit.rotations, translations)
    first[anchors], second[anchors], steps[anchors] = np.arange(fit.bone_count), -1, BLEND_STEPS
    fit = BoneFit(fit.rotations, translations, first, second, steps)
    worst_single = np.max(np.sum((_moved(fit, base, np.arange(n), first) - frames) ** 2, axis=2), axis=0)
    for fit_tol in fit_tols:
        yield _split_members(fit, frames, base, anchors, worst_single, fit_tol)


def _split_members(
    fit: BoneFit, frames: np.ndarray, base: np.ndarray, anchors: np.ndarray, worst_single: np.ndarray, fit_tol: float
) -> tuple[RigidBasis, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The anchored ``fit`` as :func:`bone_basis` returns it, members within ``fit_tol``
    (``worst_single``: each vertex's largest squared error under its first bone alone)."""
    f = frames.shape[0]
    first, second, steps = fit.first, fit.second, fit.steps
    members = np.where((second < 0) & (worst_single <= fit_tol * fit_tol), first, -1)
    members[anchors] = np.arange(fit.bone_count)
    first_member = np.array([np.flatnonzero(members == bone)[0] for bone in range(fit.bone_count)])
    order = np.argsort(first_member, kind="stable")
    piece_of_bone = np.empty(fit.bone_count, dtype=np.int64)
    piece_of_bone[order] = np.arange(fit.bone_count)
    labels = np.where(members >= 0, piece_of_bone[np.maximum(members, 0)], -1).astype(np.int32)
    p = fit.bone_count
    is_member = labels >= 0
    pivots = piece_pivots(base, labels, p)
    rotations = fit.rotations[:, order]  # (F, P, 3, 3)
    # R b + t = R (b - c) + c + t' with t' = R c + t - c
    piece_translations = np.einsum("fpij,pj->fpi", rotations, pivots) + fit.translations[:, order] - pivots[None]
    small = np.flatnonzero(~is_member).astype(np.int32)
    basis = RigidBasis(
        base=base,
        frame_count=f,
        labels=labels,
        pivots=pivots,
        key_offsets=(np.arange(p + 1) * f).astype(np.int64),
        key_frames=np.tile(np.arange(f, dtype=np.int32), p),
        rotvecs=rotation_vectors(np.swapaxes(rotations, 0, 1).reshape(-1, 3, 3)),
        translations=np.swapaxes(piece_translations, 0, 1).reshape(-1, 3),
        small_vertices=small,
        small_displacements=frames[:, small] - base[small][None],
    )
    references = piece_of_bone[first[small]].astype(np.int32)
    second_references = np.where(second[small] >= 0, piece_of_bone[np.maximum(second[small], 0)], -1).astype(np.int32)
    weights = np.where(second_references >= 0, steps[small], 0).astype(np.int32)
    return basis, (references, second_references, weights)
