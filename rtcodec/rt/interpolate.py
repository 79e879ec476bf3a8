"""Linear keys: a piece's transform interpolated between keys instead of held (spec 4.5).

A held key must be renewed as soon as a moving piece drifts past the tolerance, so
moving pieces take a key on nearly every frame. Interpolating the rotation vector and
translation linearly between keys follows steady motion with far fewer keys.

Candidate values: at every frame each piece's least-squares rigid fit, or, where that
misses the criterion (least squares minimises the sum, not the maximum), the held
key in force there, which meets it. Key frames are chosen greedily, all pieces in
lock-step over the frames: a piece's segment from key ``a`` grows frame by frame
while holding ``a``'s value still meets the criterion (no test of interpolation
needed) or, once it does not, while interpolating from ``a`` to the current
frame's candidate meets it on every frame between. When it fails at frame ``g``,
a key is placed at ``g - 1``. A decoder looks only one RTTB block ahead, so a key
is also placed at the last frame of the block after ``a``'s, or :data:`MAX_SPAN_FRAME_COUNT`
frames after ``a`` if that comes first. After the last key a
piece holds, so a piece that holds to the window's end takes no final key.

With the max metric the search tests only each piece's sentinels (:data:`SENTINEL_COUNT`
worst-fitting and outermost vertices); then every vertex is checked at every frame between
keys, and a segment that misses somewhere gets a key at its first such frame (its candidate
value), until all meet it or :data:`_VALIDATION_ROUNDS` rounds have passed. Every frame between
keys therefore meets the criterion (before quantisation; the encoder's decode check, against
the whole tolerance, covers the rest).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .basis import RigidBasis, nearest_equivalent, rotation_matrices, rotation_vectors
from .kabsch import fit_rigid

__all__ = ["linear_keys"]

LINEAR_FIT_SHARE = 0.5
"""Share of the fit tolerance the encoder gives linear keys (:func:`rtcodec.stream.window_search.encode_window`).
With the whole of it, interpolation spends the tolerance on every frame between keys where held
keys, refitted at most frames, stay well inside it: files at a tol are smaller but the error
rises more than the size falls (spec/rtb-v1.md section 9). Within half of it, linear keys are
smaller than held ones at equal error."""
_VERTEX_TESTS_PER_BATCH = 1 << 17
SENTINEL_COUNT = 8
"""With the max metric, keys are chosen on each piece's 8 worst-fitting and 8 outermost vertices
(then every vertex is checked, and a segment that misses is split): the search tests every
frame of a growing span each frame, and on all vertices it was most of the encode time."""
_VALIDATION_ROUNDS = 8
MAX_SPAN_FRAME_COUNT = 32
"""Longest gap between two keys of a piece: each frame re-tests the frames of a growing span, so
the work grows with its square; the bound adds at most ``ceil(F / 32)`` keys a piece to an
``F``-frame window."""


def _unwrap(rotvecs: np.ndarray) -> np.ndarray:
    """Per piece along axis 0 (frames): each rotation vector replaced by the equivalent one nearest
    the previous frame's (:func:`~rtcodec.rt.basis.nearest_equivalent`), so a piece spinning past pi
    keeps a continuous rotation vector and interpolation between keys takes the short way."""
    out = rotvecs.copy()
    for f in range(1, out.shape[0]):
        out[f] = nearest_equivalent(out[f], out[f - 1])
    return out


class _Pieces:
    """Big vertices grouped by piece, for batched error tests of per-piece transforms."""

    def __init__(
        self, basis: RigidBasis, frames: np.ndarray, tol_squared: float, metric: str, vertices: np.ndarray | None = None
    ):
        labels = basis.labels
        self.vertices = np.flatnonzero(labels >= 0) if vertices is None else np.asarray(vertices, dtype=np.int64)
        self.vertices = self.vertices[np.argsort(labels[self.vertices], kind="stable")]
        self.piece_of_vertex = labels[self.vertices].astype(np.int64)
        self.sizes = np.bincount(self.piece_of_vertex, minlength=basis.piece_count)
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)[:-1]])
        self.relative = basis.base[self.vertices] - basis.pivots[self.piece_of_vertex]
        self.pivots = basis.pivots
        self.frame_count = frames.shape[0]
        self.targets = frames[:, self.vertices].transpose(1, 0, 2).reshape(-1, 3)  # row slot * F + frame
        self.tol_squared = tol_squared
        self.metric = metric

    def meet(
        self, pieces: np.ndarray, frame_of: np.ndarray, rotvecs: np.ndarray, translations: np.ndarray
    ) -> np.ndarray:
        """bool per test ``i``: does piece ``pieces[i]`` moved by ``rotvecs[i]``, ``translations[i]``
        meet the criterion at frame ``frame_of[i]``?"""
        counts = self.sizes[pieces]
        total = np.cumsum(counts)
        if pieces.size and total[-1] > _VERTEX_TESTS_PER_BATCH:  # bounded temporaries: about 200 bytes per vertex test
            cuts = np.searchsorted(
                total, np.arange(_VERTEX_TESTS_PER_BATCH, total[-1], _VERTEX_TESTS_PER_BATCH), side="right"
            )
            bounds = np.unique(np.concatenate([[0], cuts, [pieces.size]]))
            return np.concatenate(
                [
                    self._meet(pieces[a:b], frame_of[a:b], rotvecs[a:b], translations[a:b])
                    for a, b in zip(bounds[:-1], bounds[1:], strict=False)
                ]
            )
        return self._meet(pieces, frame_of, rotvecs, translations)

    def squared_errors(self, pieces, frame_of, rotvecs, translations) -> np.ndarray:
        """Squared error of each test's vertices in turn (tests in order, each piece's vertices in
        :attr:`vertices` order)."""
        counts = self.sizes[pieces]
        test = np.repeat(np.arange(pieces.size), counts)
        first = np.repeat(self.starts[pieces] - (np.cumsum(counts) - counts), counts)
        slot = np.arange(test.size) + first  # position of each tested vertex in self.vertices
        rotations = rotation_matrices(rotvecs)
        moved = (
            np.einsum("tij,tj->ti", rotations[test], self.relative[slot]) + (self.pivots[pieces] + translations)[test]
        )
        diff = moved - self.targets[slot * self.frame_count + frame_of[test]]
        return np.einsum("ti,ti->t", diff, diff)

    def criterion(self, squared: np.ndarray, counts: np.ndarray, axis: int = -1) -> np.ndarray:
        """bool per run of ``counts`` consecutive vertices along ``axis`` of ``squared``: does that set
        meet the criterion (max: every squared error <= tol^2; l2: their sum <= count tol^2)?"""
        bounds = np.cumsum(counts) - counts
        if self.metric == "max":
            return np.maximum.reduceat(squared, bounds, axis=axis) <= self.tol_squared
        return np.add.reduceat(squared, bounds, axis=axis) <= counts * self.tol_squared

    def _meet(self, pieces, frame_of, rotvecs, translations) -> np.ndarray:
        if pieces.size == 0:
            return np.zeros(0, dtype=bool)
        return self.criterion(self.squared_errors(pieces, frame_of, rotvecs, translations), self.sizes[pieces])


def _candidates(basis: RigidBasis, frames: np.ndarray, pieces: _Pieces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64 ``(F, P, 3)`` rotation vectors (unwrapped over frames) and translations about the
    pivots, and per vertex of ``pieces`` the largest squared error of its piece's least-squares fits."""
    f, p = basis.frame_count, basis.piece_count
    rotvecs = np.empty((f, p, 3))
    translations = np.empty((f, p, 3))
    for piece in range(p):
        vertices = pieces.vertices[pieces.starts[piece] : pieces.starts[piece] + pieces.sizes[piece]]
        rotations, source_centres, target_centres = fit_rigid(basis.base[vertices], frames[:, vertices])
        pivot = basis.pivots[piece]
        rotvecs[:, piece] = rotation_vectors(rotations)
        translations[:, piece] = np.einsum("fij,fj->fi", rotations, pivot - source_centres) + target_centres - pivot
    held_rotvecs, held_translations = basis.frame_transforms()
    fitted, worst = _fits_and_worst(pieces, rotvecs, translations)
    rotvecs = np.where(fitted[..., None], rotvecs, held_rotvecs)
    translations = np.where(fitted[..., None], translations, held_translations)
    return _unwrap(rotvecs), translations, worst


def _fits_and_worst(pieces: _Pieces, rotvecs: np.ndarray, translations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """With each piece moved by ``rotvecs``/``translations`` ``(F, P, 3)``: bool ``(F, P)``, does
    it meet the criterion there, and per vertex of ``pieces`` (its order) the largest squared error
    over the frames. A few frames at a time."""
    f, p = rotvecs.shape[:2]
    meets = np.empty((f, p), dtype=bool)
    worst = np.zeros(pieces.vertices.size)
    step = max(1, _VERTEX_TESTS_PER_BATCH // max(pieces.vertices.size, 1))
    for first in range(0, f, step):
        frames_here = np.arange(first, min(first + step, f))
        tests = np.tile(np.arange(p), frames_here.size)
        squared = pieces.squared_errors(
            tests,
            np.repeat(frames_here, p),
            rotvecs[frames_here].reshape(-1, 3),
            translations[frames_here].reshape(-1, 3),
        )
        squared = squared.reshape(frames_here.size, -1)  # (frames, vertices in piece order)
        np.maximum(worst, squared.max(axis=0), out=worst)
        if p:
            meets[frames_here] = pieces.criterion(squared, pieces.sizes, axis=1)
    return meets, worst


def _sentinels(pieces: _Pieces, worst: np.ndarray) -> np.ndarray:
    """Per piece the :data:`SENTINEL_COUNT` vertices with the largest ``worst`` error and the
    :data:`SENTINEL_COUNT` farthest from the pivot (rotation errors grow with the distance)."""
    radius = np.einsum("vi,vi->v", pieces.relative, pieces.relative)
    chosen = []
    for score in (worst, radius):
        order = np.lexsort((-score, pieces.piece_of_vertex))  # by piece, largest score first
        rank = np.arange(order.size) - np.repeat(pieces.starts, pieces.sizes)
        chosen.append(pieces.vertices[order[rank < SENTINEL_COUNT]])
    return np.unique(np.concatenate(chosen))


def linear_keys(
    basis: RigidBasis, frames: np.ndarray, *, tol_squared: float, metric: str, block_frame_count: int
) -> RigidBasis:
    """``basis``'s pieces with linear keys chosen as the module docstring says.

    ``basis`` holds its keys (each meets the criterion where it holds); ``frames``
    float64 ``(F, N, 3)``; ``block_frame_count``: the RTTB block length the keys
    will be written with.
    """
    f, p = basis.frame_count, basis.piece_count
    if p == 0 or f < 2:
        return replace(basis, linear=True)
    every_vertex = _Pieces(basis, frames, tol_squared, metric)
    rotvecs, translations, worst = _candidates(basis, frames, every_vertex)
    pieces = every_vertex
    if metric == "max":  # l2 sums over all of a piece's vertices: no subset stands for it
        pieces = _Pieces(basis, frames, tol_squared, metric, _sentinels(every_vertex, worst))
    is_key = np.zeros((f, p), dtype=bool)
    is_key[0] = True
    key_rotvecs = rotvecs.copy()  # where is_key: the key's value
    key_translations = translations.copy()
    everyone = np.arange(p)
    start = np.zeros(p, dtype=np.int64)  # frame of each piece's current key
    start_rotvecs, start_translations = rotvecs[0].copy(), translations[0].copy()
    holding = np.ones(p, dtype=bool)  # the current key's value meets every frame since it started

    def place(which: np.ndarray, frame: np.ndarray, rv: np.ndarray, t: np.ndarray) -> None:
        is_key[frame, which] = True
        key_rotvecs[frame, which], key_translations[frame, which] = rv, t
        start[which] = frame
        start_rotvecs[which], start_translations[which] = rv, t

    for g in range(1, f):
        frame_g = np.full(p, g)
        hold_meets = pieces.meet(everyone, frame_g, start_rotvecs, start_translations)
        was_holding = holding.copy()
        holding &= hold_meets
        # interpolation from the current key to this frame's candidate, on the frames between
        ramping = np.flatnonzero(~holding & (g - start >= 2))
        spans = g - start[ramping] - 1
        test_piece = np.repeat(ramping, spans)
        test_start = np.repeat(start[ramping], spans)
        test_frame = test_start + 1 + np.arange(spans.sum()) - np.repeat(np.cumsum(spans) - spans, spans)
        weight = ((test_frame - test_start) / (g - test_start))[:, None]
        test_rv = start_rotvecs[test_piece] + (rotvecs[g, test_piece] - start_rotvecs[test_piece]) * weight
        test_t = (
            start_translations[test_piece] + (translations[g, test_piece] - start_translations[test_piece]) * weight
        )
        failed_tests = ~pieces.meet(test_piece, test_frame, test_rv, test_t)
        failed = np.unique(test_piece[failed_tests])
        if failed.size:
            # key at g - 1: the held value if it still held there, else that frame's candidate
            previous = np.full(failed.size, g - 1)
            kept = was_holding[failed][:, None]
            place(
                failed,
                previous,
                np.where(kept, start_rotvecs[failed], rotvecs[g - 1, failed]),
                np.where(kept, start_translations[failed], translations[g - 1, failed]),
            )
            holding[failed] = pieces.meet(
                failed, np.full(failed.size, g), start_rotvecs[failed], start_translations[failed]
            )
        capped = np.flatnonzero(
            g == np.minimum((start // block_frame_count + 2) * block_frame_count - 1, start + MAX_SPAN_FRAME_COUNT)
        )
        if capped.size:
            kept = holding[capped][:, None]
            place(
                capped,
                np.full(capped.size, g),
                np.where(kept, start_rotvecs[capped], rotvecs[g, capped]),
                np.where(kept, start_translations[capped], translations[g, capped]),
            )
            holding[capped] = True
    ends = np.flatnonzero(~holding & (start < f - 1))
    place(ends, np.full(ends.size, f - 1), rotvecs[f - 1, ends], translations[f - 1, ends])
    _drop_trailing_repeats(is_key, key_rotvecs, key_translations)
    checked = np.arange(p) if pieces is not every_vertex else np.zeros(0, dtype=np.int64)
    for _round in range(_VALIDATION_ROUNDS):
        if not checked.size:
            break
        # every vertex, every frame between keys: split a segment at its first frame that misses;
        # then check again the pieces that were split
        linear = _basis_of(basis, is_key, key_rotvecs, key_translations)
        now_rotvecs, now_translations = linear.frame_transforms(checked)
        grid_pieces = np.tile(checked, f)
        meets = every_vertex.meet(
            grid_pieces,
            np.repeat(np.arange(f), checked.size),
            now_rotvecs.reshape(-1, 3),
            now_translations.reshape(-1, 3),
        )
        misses = ~meets.reshape(f, checked.size) & ~is_key[:, checked]
        segment = linear.key_index_per_frame()[:, checked]
        frame_of_miss, column = np.nonzero(misses)
        _, first = np.unique(segment[frame_of_miss, column], return_index=True)  # row-major: earliest frame first
        where, which = frame_of_miss[first], checked[column[first]]
        is_key[where, which] = True
        key_rotvecs[where, which], key_translations[where, which] = rotvecs[where, which], translations[where, which]
        checked = np.unique(which)
    return _basis_of(basis, is_key, key_rotvecs, key_translations)


def _basis_of(
    basis: RigidBasis, is_key: np.ndarray, key_rotvecs: np.ndarray, key_translations: np.ndarray
) -> RigidBasis:
    """``basis``'s pieces with linear keys where ``is_key`` ``(F, P)``, of the values ``(F, P, 3)`` there."""
    key_pieces, key_frames = np.nonzero(is_key.T)  # piece-major, frames ascending
    counts = np.bincount(key_pieces, minlength=basis.piece_count)
    return replace(
        basis,
        key_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        key_frames=key_frames.astype(np.int32),
        rotvecs=key_rotvecs[key_frames, key_pieces],
        translations=key_translations[key_frames, key_pieces],
        linear=True,
    )


def _drop_trailing_repeats(is_key: np.ndarray, rotvecs: np.ndarray, translations: np.ndarray) -> None:
    """Clear the keys (``is_key`` ``(F, P)``, in place) that end a piece by repeating the key before:
    forced keys of a piece that holds to the end copy its value, and after its last key it holds anyway."""
    for piece in np.flatnonzero(is_key.sum(axis=0) > 1):
        frames = np.flatnonzero(is_key[:, piece])
        values = np.concatenate([rotvecs[frames, piece], translations[frames, piece]], axis=1)
        repeats = np.all(values[1:] == values[:-1], axis=1)
        trailing = np.logical_and.accumulate(repeats[::-1])[::-1]
        is_key[frames[1:][trailing], piece] = False
