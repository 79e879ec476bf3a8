"""The rigid-transform basis of one window of frames: what the container stores.

A window is ``F`` consecutive frames of an animation with ``N`` vertices,
approximated against one fixed base mesh ``base`` ``(N, 3)``. Every vertex is
either in a *big piece* (3 or more vertices sharing one rigid transform per
frame) or a *small vertex* (coded as its own per-frame displacement).

Reconstruction at window frame ``f`` (0-based), exactly as a decoder does it::

    piece p = labels[j] >= 0:   k = last key of p with key_frames[k] <= f
                                u[f, j] = R(rotvecs[k]) @ (base[j] - pivots[p]) + pivots[p] + translations[k]
    small vertex labels[j] == -1, s = its index in small_vertices:
                                u[f, j] = base[j] + small_displacements[f, s]

With ``linear`` keys, a piece between its keys ``k`` (frame ``fa``) and ``k + 1`` (frame ``fb``)
moves by the interpolated key ``w = (f - fa) / (fb - fa)``, ``r = rotvecs[k] + w (rotvecs[k+1] -
rotvecs[k])``, likewise the translation; after its last key it holds that key.

``R(r)`` is the rotation by angle ``|r|`` about axis ``r / |r|`` (Rodrigues).
Keys of piece ``p`` are ``key_offsets[p]:key_offsets[p+1]`` in the flat key
arrays, with strictly increasing ``key_frames`` whose first value is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InvalidArgumentError

__all__ = ["RigidBasis", "nearest_equivalent", "rotation_matrices", "rotation_vectors"]


def rotation_matrices(rotvecs: np.ndarray) -> np.ndarray:
    """Rodrigues: ``(..., 3)`` rotation vectors to ``(..., 3, 3)`` rotation matrices (float64).

    ``R = I + A K + B K^2`` (``K`` the cross-product matrix of ``r``, ``K^2 = r r^T - |r|^2 I``),
    ``A = sin t / t``, ``B = (1 - cos t) / t^2``, Taylor series for ``t < 1e-8``; written out
    entry by entry (2.4x faster than forming ``K`` and ``K @ K`` for the decoder's key batches).
    """
    r = np.asarray(rotvecs, dtype=np.float64)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    xx, yy, zz = x * x, y * y, z * z
    theta2 = xx + yy + zz
    theta = np.sqrt(theta2)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    bxy, bxz, byz = b * (x * y), b * (x * z), b * (y * z)
    ax, ay, az = a * x, a * y, a * z
    out = np.empty(r.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0 - b * (yy + zz)
    out[..., 0, 1] = bxy - az
    out[..., 0, 2] = bxz + ay
    out[..., 1, 0] = bxy + az
    out[..., 1, 1] = 1.0 - b * (xx + zz)
    out[..., 1, 2] = byz - ax
    out[..., 2, 0] = bxz - ay
    out[..., 2, 1] = byz + ax
    out[..., 2, 2] = 1.0 - b * (xx + yy)
    return out


def rotation_vectors(matrices: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_matrices` for proper rotations: ``(..., 3, 3)`` to ``(..., 3)``.

    Angles lie in ``[0, pi]``.
    """
    m = np.asarray(matrices, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros(m.shape[:-2] + (3,))
    return Rotation.from_matrix(flat).as_rotvec().reshape(m.shape[:-2] + (3,))


def nearest_equivalent(rotvecs: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """``(n, 3)``: each rotation vector replaced by the one of the same rotation nearest ``previous``.

    ``r`` and ``(|r| + 2 pi k) r / |r|`` (any integer ``k``) are the same rotation; choosing by
    ``previous`` keeps a sequence continuous through any number of turns. A null ``r`` takes the
    direction of ``previous``.
    """
    angle = np.linalg.norm(rotvecs, axis=1)
    null = angle < 1e-12
    axis = np.where(null[:, None], previous, rotvecs)
    length = np.linalg.norm(axis, axis=1)
    axis = axis / np.where(length > 0, length, 1.0)[:, None]
    angle = np.where(null, 0.0, angle)
    along = np.einsum("ni,ni->n", previous, axis)  # the previous vector's component along this axis
    turns = np.rint((along - angle) / (2.0 * np.pi))
    return axis * (angle + 2.0 * np.pi * turns)[:, None]


@dataclass(frozen=True, eq=False)
class RigidBasis:
    """One window's rigid-transform basis (see the module docstring for the formula).

    Attributes:
        base: float64 ``(N, 3)``: the base mesh the transforms move (the
            *quantised* base mesh, as the decoder will have it).
        frame_count: ``F``, frames in the window.
        labels: int32 ``(N,)``: piece index in ``[0, P)``, or -1 for a small vertex.
        pivots: float64 ``(P, 3)``: each piece's rotation centre.
        key_offsets: int64 ``(P + 1,)``: CSR offsets into the key arrays.
        key_frames: int32 ``(K,)``: window frame where each key starts to hold.
        rotvecs: float64 ``(K, 3)``: rotation vector of each key.
        translations: float64 ``(K, 3)``: translation of each key.
        small_vertices: int32 ``(S,)``: ascending vertex indices with label -1.
        small_displacements: float64 ``(F, S, 3)``: ``u - base`` of each small vertex.
        linear: keys are interpolated linearly in time (else each holds until the next).
    """

    base: np.ndarray
    frame_count: int
    labels: np.ndarray
    pivots: np.ndarray
    key_offsets: np.ndarray
    key_frames: np.ndarray
    rotvecs: np.ndarray
    translations: np.ndarray
    small_vertices: np.ndarray
    small_displacements: np.ndarray
    linear: bool = False

    @property
    def vertex_count(self) -> int:
        return int(self.base.shape[0])

    @property
    def piece_count(self) -> int:
        """Big pieces (``P``)."""
        return int(self.pivots.shape[0])

    @property
    def small_vertex_count(self) -> int:
        """Small vertices (``S``), each coded as its own translation."""
        return int(self.small_vertices.shape[0])

    @property
    def key_count(self) -> int:
        """Rigid transforms kept after temporal aggregation (``K``)."""
        return int(self.key_frames.shape[0])

    @property
    def rts_kept_percent(self) -> float:
        """The paper's "% RTs": kept transforms over ``P * F``, in percent (0 when P = 0)."""
        total = self.piece_count * self.frame_count
        return 100.0 * self.key_count / total if total else 0.0

    def check(self) -> None:
        """Raise :class:`InvalidArgumentError` if the arrays break the documented invariants."""
        n, p, k, f = self.vertex_count, self.piece_count, self.key_count, self.frame_count
        problems = []
        if self.labels.shape != (n,) or (self.labels.size and (self.labels.min() < -1 or self.labels.max() >= p)):
            problems.append("labels")
        if self.key_offsets.shape != (p + 1,) or self.key_offsets[0] != 0 or self.key_offsets[-1] != k:
            problems.append("key_offsets")
        elif p and np.any(np.diff(self.key_offsets) < 1):
            problems.append("key_offsets (a piece without keys)")
        if self.rotvecs.shape != (k, 3) or self.translations.shape != (k, 3):
            problems.append("rotvecs/translations")
        if p:
            starts = self.key_offsets[:-1]
            if np.any(self.key_frames[starts] != 0):
                problems.append("key_frames (first key not at frame 0)")
            d = np.diff(self.key_frames.astype(np.int64))
            inner = np.ones(k - 1, bool) if k > 1 else np.zeros(0, bool)
            if k > 1:
                inner[self.key_offsets[1:-1] - 1] = False
            if np.any(d[inner] <= 0) or (k and self.key_frames.max() >= f):
                problems.append("key_frames (not increasing inside a piece, or past the window)")
        small = np.flatnonzero(self.labels == -1).astype(np.int32)
        if not np.array_equal(small, self.small_vertices):
            problems.append("small_vertices")
        if self.small_displacements.shape != (f, small.size, 3):
            problems.append("small_displacements")
        if problems:
            raise InvalidArgumentError("RigidBasis breaks its invariants: " + ", ".join(problems))

    def key_index_per_frame(self) -> np.ndarray:
        """int64 ``(F, P)``: the flat key index that holds for each piece at each frame."""
        f, p = self.frame_count, self.piece_count
        out = np.empty((f, p), dtype=np.int64)
        piece_of_key = np.repeat(np.arange(p), np.diff(self.key_offsets))
        marks = np.zeros((f, p), dtype=np.int64)
        marks[self.key_frames, piece_of_key] = 1
        # cumulative count of keys seen so far, offset to the piece's first key
        out[:] = np.cumsum(marks, axis=0) - 1 + self.key_offsets[:-1][None, :]
        return out

    def frame_transforms(self, pieces: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(rotvecs, translations)``, float64 ``(F, P', 3)`` each: the motion of ``pieces``
        (default all) at every frame, held or interpolated as the keys say."""
        index = self.key_index_per_frame()
        if pieces is not None:
            index = index[:, pieces]
        rotvecs, translations = self.rotvecs[index], self.translations[index]
        if self.linear and index.size:
            piece_of_key = np.repeat(np.arange(self.piece_count), np.diff(self.key_offsets))
            nxt = np.minimum(index + 1, self.key_count - 1)
            moving = index + 1 < self.key_offsets[1:][piece_of_key[index]]
            start = self.key_frames[index].astype(np.float64)
            span = np.where(moving, self.key_frames[nxt] - start, 1.0)
            weight = np.where(moving, (np.arange(self.frame_count)[:, None] - start) / span, 0.0)[..., None]
            rotvecs = rotvecs + (self.rotvecs[nxt] - rotvecs) * weight
            translations = translations + (self.translations[nxt] - translations) * weight
        return rotvecs, translations

    def moved(self, vertices: np.ndarray, pieces: np.ndarray, frames: slice | None = None) -> np.ndarray:
        """float64 ``(F', n, 3)``: ``vertices`` moved by ``pieces`` (one per vertex, each >= 0) at
        window frames ``frames`` (default all), held or interpolated as the keys say."""
        frame_range = np.arange(self.frame_count)[frames if frames is not None else slice(None)]
        relative = self.base[vertices] - self.pivots[pieces]
        used, which = np.unique(pieces, return_inverse=True)
        if self.linear:  # Rodrigues once per used piece and frame
            rotvecs, translations = self.frame_transforms(used)
            rotations = rotation_matrices(rotvecs[frame_range])
            shift = translations[frame_range]
        else:  # held keys: Rodrigues once per key (the segmenter calls reconstruct per block of frames)
            keys = self.key_index_per_frame()[frame_range][:, used]  # (F', U)
            rotations = rotation_matrices(self.rotvecs)[keys]
            shift = self.translations[keys]
        shift = shift + self.pivots[used][None]
        # One piece at a time: gathering a (F', n, 3, 3) matrix per vertex cost more than the products.
        out = np.empty((frame_range.size, len(relative), 3))
        order = np.argsort(which, kind="stable")
        bounds = np.searchsorted(which[order], np.arange(len(used) + 1))
        for u in range(len(used)):
            members = order[bounds[u] : bounds[u + 1]]
            rel = relative[members]  # (n_u, 3)
            rot = rotations[:, u]  # (F', 3, 3)
            out[:, members] = (
                rot[:, None, :, 0] * rel[None, :, 0, None]
                + rot[:, None, :, 1] * rel[None, :, 1, None]
                + rot[:, None, :, 2] * rel[None, :, 2, None]
            ) + shift[:, u, None]
        return out

    def reconstruct(self, frames: slice | None = None) -> np.ndarray:
        """float64 ``(F', N, 3)``: the unsmoothed approximation for window frames ``frames``."""
        frame_range = np.arange(self.frame_count)[frames if frames is not None else slice(None)]
        out = np.empty((frame_range.size, self.vertex_count, 3))
        big = np.flatnonzero(self.labels >= 0)
        if self.piece_count:
            out[:, big] = self.moved(big, self.labels[big], frames)
        if self.small_vertex_count:
            disp = self.small_displacements if frames is None else self.small_displacements[frames]
            out[:, self.small_vertices] = self.base[self.small_vertices][None] + disp
        return out
