"""Per-vertex piece labels coded over the base mesh's graph (the LABM chunk, spec/rtb-v1.md 4.4.1).

A window's label of vertex ``j`` is stored as ``s[j] = label[j] + 1`` (0: small vertex, else
piece ``s - 1``), ``0 <= s <= P``. Pieces are connected patches of the mesh, so a vertex almost
always has the label most of its already-coded neighbours have. :class:`LabelGraph` fixes the
coding order (breadth first over the mesh edges and the *twins*, vertices at bit-identical base
positions: split seams and flat-shaded meshes). A vertex whose coded neighbours hold one label
takes it or not, and these outcomes are coded as runs (how many in a row take it); a vertex whose
coded neighbours hold several codes the rank of its label among them (most frequent first) or an
escape; escaped labels, and those of vertices with no coded neighbour, are raw bits.

The graph depends on the base mesh alone, so a stream builds it once for all its windows.
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Callable

import numpy as np

from rtcodec.errors import CorruptDataError, InvalidArgumentError, describe
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeDecoder, RangeEncoder, uint_model

__all__ = [
    "LabelGraph",
    "lazy_label_graph",
    "neighbour_csr",
    "encode_labels",
    "decode_labels",
    "RANK_SYMBOL_COUNT",
    "RANK_MODEL_COUNT",
]

RANK_SYMBOL_COUNT = 4
"""Symbols of a rank model: ranks 0, 1, 2 among the coded neighbours' labels, and 3 = escape."""
_ESCAPE = RANK_SYMBOL_COUNT - 1
RANK_MODEL_COUNT = 2
"""Rank models, for vertices whose coded neighbours hold two labels or more: a strict majority; a
tie for the most. Vertices whose coded neighbours hold one label (most of them) code runs instead."""


class LabelGraph:
    """The coding order of a base mesh's vertices and, per vertex, its neighbours coded before it.

    Neighbours of ``v``: the distinct vertices other than ``v`` sharing a face edge with it, plus
    its twins' chain links (the vertices at ``v``'s bit-identical position, in increasing index,
    each linked to the next). ``order``: breadth first, neighbours in increasing index, each
    unvisited vertex of lowest index starting the next component. ``prior[i]`` (a CSR slice
    ``prior_indices[prior_offsets[i]:prior_offsets[i + 1]]``) lists the neighbours of ``order[i]``
    that come earlier in ``order``; ``neighbour_offsets`` / ``neighbour_indices`` (CSR) list all
    the neighbours of each vertex ``v``, in increasing index.
    """

    __slots__ = (
        "vertex_count",
        "order",
        "prior_offsets",
        "prior_indices",
        "neighbour_offsets",
        "neighbour_indices",
        "_prior_lists",
    )

    def __init__(self, positions: np.ndarray, faces: np.ndarray) -> None:
        positions = np.ascontiguousarray(positions, dtype=np.float64)
        n = self.vertex_count = int(positions.shape[0])
        offsets, neighbours = neighbour_csr(positions, faces)
        self.neighbour_offsets, self.neighbour_indices = offsets, neighbours
        self.order = _breadth_first(n, offsets, neighbours)
        position_of = np.empty(n, dtype=np.int64)
        position_of[self.order] = np.arange(n)
        # the CSR rows of order[0], order[1], ... kept where the neighbour is coded earlier
        rows = np.repeat(position_of, np.diff(offsets))
        earlier = position_of[neighbours] < rows
        by_position = np.argsort(rows[earlier], kind="stable")
        self.prior_indices = neighbours[earlier][by_position]
        self.prior_offsets = np.searchsorted(rows[earlier][by_position], np.arange(n + 1))
        self._prior_lists: list[list[int]] | None = None

    def prior_lists(self) -> list[list[int]]:
        """``prior`` as Python lists, one per position (built once: the decoder's loop reads them)."""
        if self._prior_lists is None:
            self._prior_lists = [part.tolist() for part in np.split(self.prior_indices, self.prior_offsets[1:-1])]
        return self._prior_lists


def lazy_label_graph(positions: np.ndarray, faces: np.ndarray) -> Callable[[], LabelGraph]:
    """A function that builds the :class:`LabelGraph` at its first call and returns that one after."""
    return functools.cache(functools.partial(LabelGraph, positions, faces))


def neighbour_csr(positions: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(offsets, neighbours)`` of ``n >= 1`` vertices: face edges and twin links (vertices at
    bit-identical ``positions``, chained in increasing index), distinct, increasing per vertex: the
    graph LABM codes labels over (spec/rtb-v1.md 4.4.1)."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = positions.shape[0]
    bits = positions.view(np.uint64).reshape(n, 3)
    by_position = np.lexsort((np.arange(n), bits[:, 2], bits[:, 1], bits[:, 0]))
    twins = (bits[by_position[1:]] == bits[by_position[:-1]]).all(axis=1)
    edges = np.concatenate(
        [
            faces[:, [0, 1]],
            faces[:, [1, 2]],
            faces[:, [2, 0]],
            np.stack([by_position[:-1][twins], by_position[1:][twins]], axis=1),
        ]
    )
    edges = edges[edges[:, 0] != edges[:, 1]]
    keys = np.unique(
        np.concatenate([edges[:, 0] * n + edges[:, 1], edges[:, 1] * n + edges[:, 0]])
    )  # from * n + to, sorted
    return np.searchsorted(keys // n, np.arange(n + 1)), keys % n


def _breadth_first(n: int, offsets: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    visited = bytearray(n)
    order: list[int] = []
    starts = offsets.tolist()
    ends = starts[1:]
    adjacent = neighbours.tolist()
    for root in range(n):
        if visited[root]:
            continue
        visited[root] = 1
        queue = deque((root,))
        while queue:
            v = queue.popleft()
            order.append(v)
            for u in adjacent[starts[v] : ends[v]]:
                if not visited[u]:
                    visited[u] = 1
                    queue.append(u)
    return np.asarray(order, dtype=np.int64)


def by_count(values: list[int]) -> tuple[list[int], dict[int, int]]:
    """The distinct ``values`` by count descending then value ascending, and their counts (the
    ranking of spec 4.4.1 step 3 and 4.6.2)."""
    counts: dict[int, int] = {}
    for value in values:
        counts[value] = counts.get(value, 0) + 1
    return sorted(counts, key=lambda value: (-counts[value], value)), counts


def _ranked(labels: list[int]) -> tuple[list[int], int]:
    """Labels holding two values or more: the distinct ones by count descending then value
    ascending, and the rank model (0: a strict majority, 1: a tie for the most)."""
    ranked, counts = by_count(labels)
    return ranked, (0 if counts[ranked[0]] > counts[ranked[1]] else 1)


def encode_labels(stored: np.ndarray, piece_count: int, graph: LabelGraph) -> bytes:
    """The range-coded stream of ``stored`` (``(N,)`` ints in ``[0, piece_count]``) over ``graph``."""
    values = np.asarray(stored, dtype=np.int64)
    if values.shape != (graph.vertex_count,) or (values.size and (values.min() < 0 or values.max() > piece_count)):
        raise InvalidArgumentError(
            describe(
                "labels do not fit the graph",
                expected=f"{graph.vertex_count} values in [0, {piece_count}]",
                found=f"shape {values.shape}",
            )
        )
    raw_bits = int(piece_count).bit_length()
    by_position = values[graph.order].tolist()
    prior_labels = values[graph.prior_indices].tolist()
    offsets = graph.prior_offsets.tolist()
    # what each vertex codes: None (no coded neighbour), True / False (one label among them: that
    # label or not), or (rank model, rank) where they hold two labels or more
    steps: list = []
    for i, label in enumerate(by_position):
        neighbours = prior_labels[offsets[i] : offsets[i + 1]]
        if not neighbours:
            steps.append(None)
        elif neighbours.count(neighbours[0]) == len(neighbours):
            steps.append(label == neighbours[0])
        else:
            ranked, model = _ranked(neighbours)
            steps.append((model, ranked.index(label) if label in ranked[:_ESCAPE] else _ESCAPE))
    # each run: the one-label vertices that take that label, up to the next that does not
    run_lengths: list[int] = []
    length = 0
    for step in steps:
        if step is True:
            length += 1
        elif step is False:
            run_lengths.append(length)
            length = 0
    run_lengths.append(length)
    encoder = RangeEncoder()
    run_model = uint_model()
    models = [AdaptiveModel(RANK_SYMBOL_COUNT) for _ in range(RANK_MODEL_COUNT)]
    runs = iter(run_lengths)
    left = -1  # one-label vertices still to take their label; -1: the next run not coded yet
    for label, step in zip(by_position, steps, strict=False):
        if step is None:
            encoder.encode_bits(label, raw_bits)
        elif step is True or step is False:
            if left < 0:
                left = next(runs)
                encoder.encode_uint(run_model, left)
            if left:
                left -= 1
            else:
                encoder.encode_bits(label, raw_bits)
                left = -1
        else:
            model, rank = step
            encoder.encode(models[model], rank)
            if rank == _ESCAPE:
                encoder.encode_bits(label, raw_bits)
    return encoder.finish()


def decode_labels(data: bytes, piece_count: int, graph: LabelGraph, *, chunk: str, offset: int) -> np.ndarray:
    """``(N,)`` int64 stored labels from the stream ``data``; raises CorruptData or Truncated on a bad stream."""
    raw_bits = int(piece_count).bit_length()
    decoder = RangeDecoder(data, field="labels", offset=offset)
    run_model = uint_model()
    models = [AdaptiveModel(RANK_SYMBOL_COUNT) for _ in range(RANK_MODEL_COUNT)]
    labels = [0] * graph.vertex_count
    left = -1
    where = dict(chunk=chunk, field="labels", offset=offset)
    for v, neighbours in zip(graph.order.tolist(), graph.prior_lists(), strict=False):
        if not neighbours:
            label = decoder.decode_bits(raw_bits)
        else:
            first = labels[neighbours[0]]
            if len(neighbours) == 1 or [labels[u] for u in neighbours].count(first) == len(neighbours):
                if left < 0:
                    left = decoder.decode_uint(run_model)
                if left:
                    left -= 1
                    labels[v] = first
                    continue
                label = decoder.decode_bits(raw_bits)
                left = -1
            else:
                ranked, model = _ranked([labels[u] for u in neighbours])
                rank = decoder.decode(models[model])
                if rank == _ESCAPE:
                    label = decoder.decode_bits(raw_bits)
                elif rank < len(ranked):
                    label = ranked[rank]
                else:
                    raise CorruptDataError(
                        describe(
                            "label rank past the neighbours' labels", expected=f"< {len(ranked)}", found=rank, **where
                        )
                    )
        if label > piece_count:
            raise CorruptDataError(describe("label out of range", expected=f"<= {piece_count}", found=label, **where))
        labels[v] = label
    if left > 0:
        raise CorruptDataError(
            describe("run of labels past the last vertex", expected="0 left", found=f"{left} left", **where)
        )
    if decoder.consumed_size != len(data):
        raise CorruptDataError(
            describe(
                "bytes after the labels' stream",
                expected=f"{decoder.consumed_size} bytes",
                found=f"{len(data)} bytes",
                **where,
            )
        )
    return np.asarray(labels, dtype=np.int64)
