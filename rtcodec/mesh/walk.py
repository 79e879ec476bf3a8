"""The user's vertex or face order as a walk over the decoded mesh (spec/base-mesh.md, sections 9.2, 9.3).

Exporters write vertices and faces along walks over the surface: most consecutive items share an
edge. Each item is coded as "the j-th not yet placed neighbour of the item placed just before" (or
of one placed up to :data:`BACK_COUNT` + 1 steps before), and only the rest as a jump, which takes
far fewer bytes than ranks (docs/BASEMESH.md, "Walks").

``sequence[u]`` is the canonical item (vertex or face) that becomes output item ``u``;
:func:`encode_walk` and :func:`decode_walk` turn it into a range-coded stream and back, given the
items' neighbour lists (:func:`vertex_neighbours`, :func:`face_neighbours`).

Version 2 (spec 9.3) codes the same kinds of symbol with three changes: an item's open neighbours
are listed most recently touched first (by a placed neighbour of theirs other than the item
itself); a jump is a step in rank among the items not yet placed rather than in canonical id; and
the models are chosen by how the item before was coded: shorter walks than version 1's.

*Nearest jumps* (spec 9.4, base-mesh version 4): given a point per item (a vertex's position, a
face's corner sum), a jump codes the target's index among the items not yet placed ordered by
squared distance to the point of the item placed before. Exporters number vertices and faces along
strips and patches that end near where the next begins, so such jumps are short. Finding the target costs
far more than a rank jump: a k-d tree search per jump (:class:`_Nearest`).
"""

from __future__ import annotations

import math
from array import array
from contextlib import nullcontext

import numpy as np
from scipy.spatial import cKDTree

from rtcodec.errors import CorruptDataError, InvalidArgumentError, LimitExceededError, describe
from rtcodec.mesh.packing import int_array
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeDecoder, RangeEncoder, small_uint_model

__all__ = [
    "BACK",
    "BACK_COUNT",
    "CANDIDATE_COUNT",
    "HIT",
    "JUMP",
    "WALK_VERSIONS",
    "decode_walk",
    "encode_walk",
    "encode_walks",
    "face_neighbours",
    "face_points",
    "vertex_neighbours",
]

CANDIDATE_COUNT = 16
"""Candidates of one step: the first of the not yet placed neighbours (version 1: by canonical id;
version 2: most recently touched first)."""
BACK_COUNT = 32
"""Back symbols 0..31 name the item placed k = 2..33 steps before; symbol 32 is a jump."""
_JUMP_CONTEXTS = 20
WALK_VERSIONS = (1, 2)
_SORT_COUNT = 128
"""Up to this many candidates a jump's target is found by sorting them (faster than partitioning)."""
_NO_GUARD = nullcontext()


Lists = tuple[array, array]
"""CSR neighbour lists ``(start, neighbours)`` as ``array`` objects (int64 starts, uint32 ids): a
decoder's walk reads them item by item from Python, and unlike lists of ints they cost 4-8 bytes
an entry and leave no int objects behind."""


def _csr(a: np.ndarray, b: np.ndarray, count: int) -> Lists:
    """CSR ``(start, neighbours)`` of the distinct pairs ``a -> b`` (``a != b``), each list increasing."""
    keep = a != b
    key_type = np.uint32 if count < 1 << 16 else np.uint64  # a * n + b < 2**32 or 2**64
    n = key_type(count)
    pairs = np.unique(a[keep].astype(key_type) * n + b[keep].astype(key_type))
    start = np.searchsorted(pairs // n, np.arange(count + 1, dtype=key_type))
    return int_array(start), int_array(pairs % n, "I")


def vertex_neighbours(faces: np.ndarray, vertex_count: int) -> Lists:
    """CSR ``(start, neighbours)``: the distinct other vertices sharing a face with ``v`` are
    ``neighbours[start[v]:start[v + 1]]``, in increasing order."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    a = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], faces[:, 1], faces[:, 2], faces[:, 0]])
    b = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1], faces[:, 2]])
    return _csr(a, b, vertex_count)


def face_neighbours(faces: np.ndarray) -> Lists:
    """CSR ``(start, neighbours)`` over faces (spec 9.2): for each unordered corner pair (equal ends
    included), the faces having it in increasing order, each linked to the one before and after it
    there (so a face has at most 6 neighbours, however many faces share an edge); each list
    increasing, without the face itself."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    face_count = len(faces)
    if face_count == 0:
        return int_array(np.zeros(1)), int_array(np.zeros(0), "I")
    ends = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    lo, hi = ends.min(axis=1).astype(np.uint64), ends.max(axis=1).astype(np.uint64)
    edge = lo * np.uint64(int(faces.max()) + 1) + hi
    face = np.tile(np.arange(face_count, dtype=np.int64), 3)
    order = np.lexsort((face, edge))
    edge, face = edge[order], face[order]
    same = edge[1:] == edge[:-1]
    a, b = face[:-1][same], face[1:][same]
    return _csr(np.concatenate([a, b]), np.concatenate([b, a]), face_count)


def face_points(faces: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Each face's point for nearest jumps (spec 9.4): ``(p0 + p1) + p2`` of its corners' positions,
    float64, added in that order."""
    corners = np.asarray(positions, np.float64)[np.asarray(faces, np.int64).reshape(-1, 3)]
    return (corners[:, 0] + corners[:, 1]) + corners[:, 2]


def _select_by_distance_then_id(ids: np.ndarray, d: np.ndarray, index: int) -> int:
    """``ids[i]`` at ``index`` in ``(d, id)`` order (ids distinct): sorted when short (one numpy
    call), else in O(len) without a sort."""
    if len(d) <= _SORT_COUNT:
        return int(ids[np.lexsort((ids, d))[index]])
    value = np.partition(d, index)[index]
    before = int(np.count_nonzero(d < value))
    return int(np.sort(ids[d == value])[index - before])


class _Nearest:
    """Nearest jumps (spec 9.4): the items not yet placed ordered by ``(d, id)``, ``d`` the squared
    distance ``(dx dx + dy dy) + dz dz`` (float64) from the anchor's point.

    With at most :data:`SCAN_COUNT` items unplaced, or an index of at least a :data:`SCAN_SHARE`-th
    of them (a ball holding that many costs more than one numpy pass over all), every unplaced item
    is scanned. Otherwise a k-d tree over the items unplaced when it was built
    (rebuilt once :data:`REBUILD_COUNT` of them, or a sixteenth, are placed: the walk places items
    around the anchor, which the tree would have to step over) finds those within a radius, and
    every order is still decided by ``d`` as the spec computes it. The ball holds every item with
    ``d`` strictly below the radius squared less a relative margin far above rounding, so those
    decide the j-th unless fewer than ``j + 1`` of them are unplaced; then the radius doubles.
    """

    SCAN_COUNT = 1024
    SCAN_SHARE = 64
    REBUILD_COUNT = 256
    BALL_TRIES = 24
    BUDGET_PER_ITEM = 4096
    BUDGET_BASE = 1 << 26
    """select() may look at ``BUDGET_PER_ITEM * count + BUDGET_BASE`` items in all (the shared
    animations' walks look at 70-620 per item): past that a stream is refused (LimitExceededError),
    since a crafted stream could make every jump search every item. The encoder counts as the
    decoder will, and keeps rank jumps for a walk that would go past it."""
    _MARGIN = 1e-9

    def __init__(self, points: np.ndarray) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        self.unplaced = np.ones(len(self.points), bool)
        self.count = self.left = len(self.points)
        self._ids = np.arange(self.left)  # a superset of the unplaced ids, increasing ...
        self._columns = self.points.T.copy()  # ... and their coordinates, one row per axis
        self._tree: cKDTree | None = None
        self._tree_size = 0
        self.examined = 0  # items the searches of select() have looked at
        self.budget = self.BUDGET_PER_ITEM * self.left + self.BUDGET_BASE
        # The tree's own distances overflow long before d does: scan such meshes.
        self._scan_only = bool(self.left) and not float(np.abs(self.points).max()) < 1e150
        extent = np.ptp(self.points, axis=0) if self.left and not self._scan_only else np.zeros(3)
        self._diameter = float(np.sqrt((extent * extent).sum()))
        # Ball radius = unit * sqrt(index + 1); the unit starts at the spacing of a grid of that
        # many items and then follows the radius that answered last, but not below a millionth of
        # that spacing (items at one point would shrink it without end), and after BALL_TRIES
        # doublings the items are scanned: a jump costs at most that many balls and one scan.
        self._unit = max(self._diameter / max(self.left, 1) ** (1 / 3), 1e-300)
        self._smallest_unit = self._unit * 1e-6

    def remove(self, item: int) -> None:
        self.unplaced[item] = False
        self.left -= 1

    def _squared(self, anchor: int, ids: np.ndarray) -> np.ndarray:
        return self._from_columns(anchor, self.points[ids].T)

    def _from_columns(self, anchor: int, columns: np.ndarray) -> np.ndarray:
        x, y, z = self.points[anchor]
        # Only coordinates this large can overflow d to inf (as the spec's arithmetic does); entering
        # np.errstate costs more than the arithmetic of a small ball, so the others go without it.
        with np.errstate(over="ignore") if self._scan_only else _NO_GUARD:
            dx, dy, dz = columns[0] - x, columns[1] - y, columns[2] - z
            return (dx * dx + dy * dy) + dz * dz

    def _scan(self, anchor: int, compact: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Every unplaced id, increasing, and its ``d``; ``compact``: first drop the placed ones
        from the arrays scanned when they are many."""
        if compact and len(self._ids) > self.left + max(64, self.left // 4):
            keep = self.unplaced[self._ids]
            self._ids, self._columns = self._ids[keep], self._columns[:, keep]
        d = self._from_columns(anchor, self._columns)
        keep = self.unplaced[self._ids]
        return self._ids[keep], d[keep]

    def _ball(self, anchor: int, radius: float, rebuild: bool = True) -> np.ndarray:
        """The unplaced ids within ``radius`` of the anchor by the tree's distance (a superset of
        those with ``d < radius**2 (1 - margin)``; the tree holds every unplaced item, however
        stale); ``rebuild``: first (re)build the tree if it is stale."""
        if rebuild and (
            self._tree is None or self._tree_size - self.left > max(self.REBUILD_COUNT, self._tree_size // 16)
        ):
            ids, _ = self._scan(anchor)
            self._tree_ids, self._tree_size = ids, len(ids)
            self._tree = cKDTree(self.points[ids], balanced_tree=False, compact_nodes=False)
        ids = self._tree_ids[self._tree.query_ball_point(self.points[anchor], radius, return_sorted=False)]
        return ids[self.unplaced[ids]]

    def _scans(self, index: int) -> bool:
        return self._scan_only or self.left <= self.SCAN_COUNT or self.SCAN_SHARE * (index + 1) >= self.left

    def index(self, anchor: int, target: int) -> int:
        """How many unplaced items come before ``target`` in ``(d, id)`` order from ``anchor``.
        Changes nothing that :meth:`select` depends on (so an encoder can count select's search
        as a decoder will run it)."""
        target_d = float(self._squared(anchor, np.array([target]))[0])
        radius = math.sqrt(target_d) * (1 + self._MARGIN) + 1e-300
        if self._tree is None or self._scans(0) or not math.isfinite(radius) or radius > self._diameter:
            ids, d = self._scan(anchor, compact=False)
        else:
            ids = self._ball(anchor, radius, rebuild=False)
            d = self._squared(anchor, ids)
        return int(np.count_nonzero((d < target_d) | ((d == target_d) & (ids < target))))

    def select(self, anchor: int, index: int) -> int:
        """The unplaced item at ``index`` in ``(d, id)`` order from ``anchor``; needs
        ``0 <= index <`` :attr:`left`."""
        if not self._scans(index):
            scale = math.sqrt(index + 1)
            radius = self._unit * scale
            for _ in range(self.BALL_TRIES):
                if radius > self._diameter:
                    break
                ids = self._ball(anchor, radius)
                self._spend(len(ids))
                if len(ids) > index:
                    d = self._squared(anchor, ids)
                    keep = d < radius * radius * (1 - self._MARGIN)
                    if np.count_nonzero(keep) > index:
                        self._unit = max(0.8 * radius / scale, self._smallest_unit)
                        return _select_by_distance_then_id(ids[keep], d[keep], index)
                radius *= 2
        ids, d = self._scan(anchor)
        self._spend(len(self._ids))
        return _select_by_distance_then_id(ids, d, index)

    def _spend(self, count: int) -> None:
        self.examined += count
        if self.examined > self.budget:
            raise LimitExceededError(
                describe(
                    "nearest-jump searches", expected=f"<= {self.budget} items looked at", found=f"{self.examined}"
                )
            )

    def needs_counting(self) -> bool:
        """Whether select() could go past the budget at all (every jump can look at 25 times the items)."""
        return (self.BALL_TRIES + 1) * self.count * self.count > self.budget


HIT, BACK, JUMP = 0, 1, 2
"""How an item was coded: what version 2's models are chosen by (the item before the first is a JUMP)."""


class _Models:
    """Version 1: ``hit[min(m, 3) - 1]``, one ``back``, one set of ``index[m]``. Version 2 also
    splits them by how the item before was coded (``last``): ``hit[3 last + min(m, 3) - 1]``,
    ``back[last]``, and three ``index`` sets: 0 for a hit when the item before was a hit, 1 for a
    hit when it was a back step or a jump, 2 for the index of a back step."""

    def __init__(self, version: int) -> None:
        contexts = 3 if version == 2 else 1
        self.version = version
        self.hit = [AdaptiveModel(2) for _ in range(3 * contexts)]
        self.back = [AdaptiveModel(BACK_COUNT + 1) for _ in range(contexts)]
        self.index = [[AdaptiveModel(max(m, 1)) for m in range(CANDIDATE_COUNT + 1)] for _ in range(contexts)]
        self.jump = [small_uint_model() for _ in range(_JUMP_CONTEXTS)]

    def hit_model(self, last: int, candidate_count: int) -> AdaptiveModel:
        return self.hit[(3 * last if self.version == 2 else 0) + min(candidate_count, 3) - 1]

    def back_model(self, last: int) -> AdaptiveModel:
        return self.back[last if self.version == 2 else 0]

    def index_model(self, last: int, kind: int, candidate_count: int) -> AdaptiveModel:
        if self.version == 1:
            return self.index[0][candidate_count]
        return self.index[2 if kind == BACK else 0 if last == HIT else 1][candidate_count]


class _Unplaced:
    """The items not yet placed, as a Fenwick tree of 0/1 counts: rank and select in O(log n)."""

    __slots__ = ("left", "_size", "_top", "_tree")

    def __init__(self, size: int) -> None:
        self.left = self._size = size
        ids = np.arange(size + 1, dtype=np.int64)
        self._tree = int_array(ids & -ids)  # every item present
        self._top = 1 << max(size.bit_length() - 1, 0)

    def remove(self, item: int) -> None:
        tree, size, i = self._tree, self._size, item + 1
        while i <= size:
            tree[i] -= 1
            i += i & -i
        self.left -= 1

    def rank(self, item: int) -> int:
        """How many items with an id below ``item`` are not placed."""
        tree, i, total = self._tree, item, 0
        while i > 0:
            total += tree[i]
            i -= i & -i
        return total

    def select(self, k: int) -> int:
        """The not-placed item of rank ``k`` (0-based, by id); needs ``0 <= k < left``."""
        tree, size, at, bit = self._tree, self._size, 0, self._top
        while bit:
            step = at + bit
            if step <= size and tree[step] <= k:
                at = step
                k -= tree[step]
            bit >>= 1
        return at


class _State:
    """What encoder and decoder both know of the items placed so far, and ``open`` (spec 9.2, 9.3).

    Version 2 keeps, for every item, the positions of its two most recently placed neighbours
    (and which neighbour the latest was), so that ``touch_x(w)`` costs O(1) per candidate.
    """

    def __init__(self, lists: Lists, count: int, version: int, ranks: bool = True) -> None:
        """``ranks``: keep :attr:`unplaced` (version 2's rank jumps need it; nearest jumps do not)."""
        self.start, self.neighbours = lists
        self.version = version
        self.count = count
        self.position = array("q", [-1]) * count  # where each item was placed; -1: not yet
        self.unplaced = None
        if version == 2:
            self.latest = array("q", [-1]) * count  # position of the item's latest placed neighbour
            self.latest_item = array("q", [-1]) * count  # and which neighbour that is
            self.second = array("q", [-1]) * count  # position of the one placed before it
            if ranks:
                self.unplaced = _Unplaced(count)

    def open(self, v: int) -> list[int]:
        """The first :data:`CANDIDATE_COUNT` neighbours of ``v`` not yet placed: by id (version 1);
        by decreasing ``touch_v`` (the latest position of a placed neighbour other than ``v``, -1
        if none), ties by id (version 2)."""
        position, start = self.position, self.start
        neighbours = self.neighbours[start[v] : start[v + 1]]
        if self.version == 1:
            out = []
            for w in neighbours:
                if position[w] < 0:
                    out.append(w)
                    if len(out) == CANDIDATE_COUNT:
                        break
            return out
        latest, latest_item, second = self.latest, self.latest_item, self.second
        # one int per candidate, ordered as (-touch, id): -touch * m + id with m above every id
        m = self.count
        keyed = [(latest[w] if latest_item[w] != v else second[w]) * -m + w for w in neighbours if position[w] < 0]
        if len(keyed) > 1:
            keyed.sort()
        return [key % m for key in keyed[:CANDIDATE_COUNT]]

    def place(self, c: int, u: int) -> None:
        self.position[c] = u
        if self.version == 2:
            latest, latest_item, second, start = self.latest, self.latest_item, self.second, self.start
            for w in self.neighbours[start[c] : start[c + 1]]:
                second[w] = latest[w]
                latest[w] = u
                latest_item[w] = c
            if self.unplaced is not None:
                self.unplaced.remove(c)


def _nearest(points: np.ndarray | None, count: int, version: int) -> _Nearest | None:
    if points is None:
        return None
    if version != 2 or np.shape(points) != (count, 3):
        raise InvalidArgumentError(
            describe(
                "nearest-jump points",
                expected=f"({count}, 3) with walk version 2",
                found=f"{np.shape(points)}, version {version}",
            )
        )
    return _Nearest(points)


def _check_version(version: int) -> None:
    if version not in WALK_VERSIONS:
        raise InvalidArgumentError(
            describe("walk version", expected=" or ".join(map(str, WALK_VERSIONS)), found=version)
        )


class _WalkCoder:
    """One stream of :func:`encode_walks`: its models, range encoder, nearest-jump search (or
    ``None``), jump context, and whether it spends the search budget as the decoder will
    (``counts``) and went past it (``failed``)."""

    __slots__ = ("models", "encoder", "nearest", "jump_context", "counts", "failed")

    def __init__(self, models: _Models, encoder: RangeEncoder, nearest: _Nearest | None) -> None:
        self.models, self.encoder, self.nearest, self.jump_context = models, encoder, nearest, 0
        self.counts = nearest is not None and nearest.needs_counting()
        self.failed = False


def encode_walk(sequence: np.ndarray, lists: Lists, version: int, points: np.ndarray | None = None) -> bytes:
    """Code the permutation ``sequence`` (output item -> canonical item) over the neighbour
    ``lists`` as a walk of ``version`` (1: spec 9.2, 2: spec 9.3); with ``points`` (one per item,
    version 2 only) its jumps are nearest jumps (spec 9.4). Raises LimitExceededError when
    decoding those would go past the search budget (:attr:`_Nearest.BUDGET_PER_ITEM`)."""
    stream = encode_walks(sequence, lists, version, [points])[0]
    if stream is None:
        raise LimitExceededError(
            describe(
                "nearest-jump searches",
                expected="within the decoder's budget",
                found=f"a walk of {len(sequence)} items past it",
            )
        )
    return stream


def encode_walks(
    sequence: np.ndarray, lists: Lists, version: int, point_sets: list[np.ndarray | None]
) -> list[bytes | None]:
    """:func:`encode_walk` once per entry of ``point_sets`` (``None``: rank jumps), in one pass:
    the walks differ only in how their jumps are coded. A walk with nearest jumps whose decoding
    would go past the search budget comes back as ``None``."""
    _check_version(version)
    sequence = np.asarray(sequence, dtype=np.int64).tolist()
    start, neighbours = lists
    state = _State(lists, len(sequence), version)
    position = state.position
    coders = []
    for points in point_sets:
        nearest = _nearest(points, len(sequence), version)
        if nearest is not None and not np.isfinite(nearest.points).all():
            raise InvalidArgumentError(describe("nearest-jump points", expected="finite values", found="inf or nan"))
        coders.append(_WalkCoder(_Models(version), RangeEncoder(), nearest))
    active = list(coders)
    last = JUMP
    for u, c in enumerate(sequence):
        kind = JUMP
        if u:
            candidates = state.open(sequence[u - 1])
            if candidates:
                hit = c in candidates
                for coder in active:
                    coder.encoder.encode(coder.models.hit_model(last, len(candidates)), int(hit))
                if hit:
                    kind = HIT
                    for coder in active:
                        coder.encoder.encode(coder.models.index_model(last, HIT, len(candidates)), candidates.index(c))
        if kind != HIT:
            back_symbol = BACK_COUNT
            # Only c's placed neighbours can list c (neighbour lists are symmetric): try them by step.
            steps = sorted(u - position[w] for w in neighbours[start[c] : start[c + 1]] if 0 <= position[w] < u - 1)
            for k in steps:
                if k > BACK_COUNT + 1:
                    break
                candidates = state.open(sequence[u - k])
                if c in candidates:
                    back_symbol = k - 2
                    break
            for coder in active:
                coder.encoder.encode(coder.models.back_model(last), back_symbol)
            if back_symbol < BACK_COUNT:
                kind = BACK
                for coder in active:
                    coder.encoder.encode(coder.models.index_model(last, BACK, len(candidates)), candidates.index(c))
            else:
                previous = sequence[u - 1] if u else 0
                for coder in list(active):
                    if coder.nearest is not None:
                        z = coder.nearest.index(previous, c)
                        if coder.counts:
                            try:
                                coder.nearest.select(previous, z)  # spends as the decoder will
                            except LimitExceededError:
                                coder.failed = True
                                active.remove(coder)
                                continue
                    else:
                        delta = c - previous if version == 1 else state.unplaced.rank(c) - state.unplaced.rank(previous)
                        z = 2 * delta if delta >= 0 else -2 * delta - 1
                    coder.encoder.encode_small_uint(coder.models.jump[coder.jump_context], z)
                    coder.jump_context = min(z.bit_length(), _JUMP_CONTEXTS - 1)
        last = kind
        state.place(c, u)
        for coder in active:
            if coder.nearest is not None:
                coder.nearest.remove(c)
    return [None if coder.failed else coder.encoder.finish() for coder in coders]


def decode_walk(
    data: bytes, lists: Lists, count: int, *, field: str, offset: int, version: int, points: np.ndarray | None = None
) -> np.ndarray:
    """Inverse of :func:`encode_walk` for ``count`` items (``points`` as given to it); raises
    CorruptDataError (or TruncatedError) on bad bytes."""
    _check_version(version)
    state = _State(lists, count, version, ranks=points is None)
    nearest = _nearest(points, count, version)
    if nearest is not None and not np.isfinite(nearest.points).all():
        raise CorruptDataError(
            describe("nearest jumps over points that are not all finite", field=field, offset=offset)
        )
    position = state.position
    models = _Models(version)
    dec = RangeDecoder(data, field=field, offset=offset)
    sequence = array("q", bytes(8 * count))
    jump_ctx, last = 0, JUMP

    def corrupt(what: str, u: int) -> CorruptDataError:
        return CorruptDataError(describe(what, field=field, offset=offset + dec.pos, found=f"output item {u}"))

    # the loop below is the decoder's hottest: models looked up from local lists, no method calls per item
    # (the models are those of _Models.hit_model, back_model and index_model)
    decode, decode_small_uint, open_, place = dec.decode, dec.decode_small_uint, state.open, state.place
    remove = None if nearest is None else nearest.remove
    v2 = version == 2
    hit_models, back_models, index_models, jump_models = models.hit, models.back, models.index, models.jump
    for u in range(count):
        kind = JUMP
        if u:
            candidates = open_(sequence[u - 1])
            if candidates:
                n = len(candidates)
                if decode(hit_models[(3 * last if v2 else 0) + (n if n < 3 else 3) - 1]):
                    kind = HIT
                    c = candidates[decode(index_models[(0 if last == HIT else 1) if v2 else 0][n])]
        if kind != HIT:
            back_symbol = decode(back_models[last if v2 else 0])
            if back_symbol < BACK_COUNT:
                kind = BACK
                k = back_symbol + 2
                if k > u:
                    raise corrupt("walk steps back before the first item", u)
                candidates = open_(sequence[u - k])
                if not candidates:
                    raise corrupt("walk steps back to an item without open neighbours", u)
                c = candidates[decode(index_models[2 if v2 else 0][len(candidates)])]
            else:
                z = decode_small_uint(jump_models[jump_ctx])
                jump_ctx = min(z.bit_length(), _JUMP_CONTEXTS - 1)
                previous = sequence[u - 1] if u else 0
                delta = (z >> 1) ^ -(z & 1)
                if nearest is not None:
                    if z >= nearest.left:
                        raise corrupt(f"walk jumps to nearest {z} of the {nearest.left} items not placed", u)
                    c = nearest.select(previous, z)
                elif version == 1:
                    c = previous + delta
                    if not 0 <= c < count or position[c] >= 0:
                        raise corrupt("walk jumps outside the mesh or to a placed item", u)
                else:
                    rank = state.unplaced.rank(previous) + delta
                    if not 0 <= rank < state.unplaced.left:
                        raise corrupt(f"walk jumps to rank {rank} of the {state.unplaced.left} items not placed", u)
                    c = state.unplaced.select(rank)
        last = kind
        place(c, u)
        if remove is not None:
            remove(c)
        sequence[u] = c
    if dec.consumed_size != len(data):
        raise CorruptDataError(describe("walk has unread bytes", field=field, offset=offset))
    return np.frombuffer(sequence, dtype=np.int64).copy()
