"""Small vertices' predictors coded over the base mesh's graph (SMAL coding 3, spec/rtb-v1.md 4.6.2).

A window's small vertex ``s`` is predicted by the motion of a reference piece ``ref[s]`` (-1: none),
or blended between it and a second piece ``ref2[s]`` with weight ``k[s] / 16``. Skin that bends
between two rigid parts sees the same pieces as its neighbours, so each reference is coded as its
rank among the pieces the vertex's neighbours show (their labels, and the references of small
neighbours coded before it), and each weight in the context of a coded neighbour blending the
same pair. The coding order is the graph's (:class:`~rtcodec.graph.labels.LabelGraph`), small
vertices only. Models: ``first[c]`` (c = candidates, 0-4; 5 symbols: a rank, or 4 = raw),
``second[5 c + f]`` (c = second candidates, f = the first symbol; 6 symbols: 0 = none, 1-4 a
rank, 5 = raw), ``weight[w]`` (w = the neighbour's weight, 0 if none; 15 symbols, ``k - 1``).
"""

from __future__ import annotations

import numpy as np

from rtcodec.errors import CorruptDataError, InvalidArgumentError, describe
from rtcodec.format.chunks import SmallTable
from rtcodec.format.constants import BLEND_STEPS, SMALL_CODING_GRAPH
from rtcodec.graph.labels import LabelGraph, by_count
from rtcodec.mesh.packing import int_array
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeDecoder, RangeEncoder

__all__ = ["encode_predictors", "decode_predictors", "CANDIDATE_COUNT"]

CANDIDATE_COUNT = 4
"""Pieces ranked per reference (most seen around the vertex first, ties by smaller piece)."""
_FIRST_RAW = CANDIDATE_COUNT
_SECOND_NONE = 0
_SECOND_RAW = CANDIDATE_COUNT + 1


def _ranked(values: list[int]) -> list[int]:
    """The distinct ``values`` by count descending then value ascending, the first CANDIDATE_COUNT."""
    if not values:
        return []
    if values.count(values[0]) == len(values):  # most vertices: one piece around them
        return values[:1]
    return by_count(values)[0][:CANDIDATE_COUNT]


class _Context:
    """What both sides know while coding small vertex after small vertex: per coding step ``i``
    (``order[i]``: the small index ``s``), the labels of its neighbours that are not small and the
    small indices of its small neighbours coded before it (each in increasing vertex index, as
    flat lists with offsets), and the predictors coded so far."""

    __slots__ = ("order", "members", "member_offsets", "coded", "coded_offsets", "refs", "refs2", "weights")

    def __init__(self, labels: np.ndarray, graph: LabelGraph) -> None:
        small = np.flatnonzero(labels < 0)
        count = small.size
        position = np.full(labels.size, -1, dtype=np.int64)
        position[small] = np.arange(count)
        order = graph.order[labels[graph.order] < 0]
        step_of = np.full(labels.size, count, dtype=np.int64)
        step_of[order] = np.arange(count)
        starts = graph.neighbour_offsets[order]
        counts = graph.neighbour_offsets[order + 1] - starts
        steps = np.repeat(np.arange(count), counts)
        neighbours = graph.neighbour_indices[
            np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
        ]
        member = labels[neighbours] >= 0
        coded = ~member & (step_of[neighbours] < steps)
        bounds = np.arange(count + 1)
        # flat arrays, not lists of Python ints (4-8 bytes an entry instead of about 36): a
        # window's neighbourhoods are held while it opens
        self.order = int_array(position[order])
        self.members = int_array(labels[neighbours[member]])
        self.member_offsets = int_array(np.searchsorted(steps[member], bounds))
        self.coded = int_array(position[neighbours[coded]])
        self.coded_offsets = int_array(np.searchsorted(steps[coded], bounds))
        self.refs = [-1] * count
        self.refs2 = [-1] * count
        self.weights = [0] * count

    def neighbourhood(self, step: int) -> tuple[list[int], list[int]]:
        """``(labels of the members around, small indices of the coded small vertices around)``."""
        return (
            self.members[self.member_offsets[step] : self.member_offsets[step + 1]].tolist(),
            self.coded[self.coded_offsets[step] : self.coded_offsets[step + 1]].tolist(),
        )

    def first_candidates(self, members: list[int], coded: list[int]) -> list[int]:
        refs = self.refs
        return _ranked(members + [refs[t] for t in coded if refs[t] >= 0] if coded else members)

    def second_candidates(self, members: list[int], coded: list[int], reference: int) -> list[int]:
        seen = [label for label in members if label != reference]
        refs, refs2 = self.refs, self.refs2
        for t in coded:
            if refs[t] >= 0 and refs[t] != reference:
                seen.append(refs[t])
            if refs2[t] >= 0 and refs2[t] != reference:
                seen.append(refs2[t])
        return _ranked(seen)

    def weight_context(self, coded: list[int], first: int, second: int) -> int:
        for t in coded:
            if self.refs[t] == first and self.refs2[t] == second:
                return self.weights[t]
        return 0

    def set(self, s: int, first: int, second: int, weight: int) -> None:
        self.refs[s], self.refs2[s], self.weights[s] = first, second, weight


class _Models:
    __slots__ = ("first", "second", "weight")

    def __init__(self) -> None:
        self.first = [AdaptiveModel(CANDIDATE_COUNT + 1) for _ in range(CANDIDATE_COUNT + 1)]
        self.second = [AdaptiveModel(CANDIDATE_COUNT + 2) for _ in range((CANDIDATE_COUNT + 1) ** 2)]
        self.weight = [AdaptiveModel(BLEND_STEPS - 1) for _ in range(BLEND_STEPS)]


def _check_predictors(
    labels: np.ndarray,
    graph: LabelGraph,
    piece_count: int,
    references: np.ndarray,
    second: np.ndarray,
    weights: np.ndarray,
) -> None:
    """InvalidArgumentError unless the arrays keep the SMAL rules (spec 4.6) for these labels."""
    if labels.shape != (graph.vertex_count,):
        raise InvalidArgumentError(
            describe("labels do not fit the graph", expected=f"{graph.vertex_count} labels", found=labels.shape)
        )
    small_count = int((labels < 0).sum())
    if not references.shape == second.shape == weights.shape == (small_count,):
        raise InvalidArgumentError(
            describe(
                "predictors do not fit the labels",
                expected=f"{small_count} small vertices",
                found=f"{references.shape}, {second.shape}, {weights.shape}",
            )
        )
    if references.size and min(references.min(), second.min()) < -1:
        raise InvalidArgumentError(
            describe(
                "predictors break the SMAL rules",
                expected="pieces >= -1",
                found=int(min(references.min(), second.min())),
            )
        )
    try:  # the rules a decoder checks (spec 4.6), on what the stream would store
        SmallTable.checked_predictors([references + 1, second + 1, weights], piece_count, SMALL_CODING_GRAPH)
    except CorruptDataError as error:
        raise InvalidArgumentError(describe("predictors break the SMAL rules", found=str(error))) from None


def encode_predictors(
    references: np.ndarray,
    second_references: np.ndarray,
    blend_weights: np.ndarray,
    labels: np.ndarray,
    piece_count: int,
    graph: LabelGraph,
) -> bytes:
    """The range-coded stream of one window's small-vertex predictors (``(S,)`` each, pieces or -1,
    weights 0 or 1-15, as SMAL holds them) given the window's ``labels`` over ``graph``."""
    labels = np.asarray(labels, dtype=np.int64)
    _check_predictors(
        labels,
        graph,
        piece_count,
        *(np.asarray(a, dtype=np.int64) for a in (references, second_references, blend_weights)),
    )
    references, second_references, blend_weights = (
        np.asarray(a, dtype=np.int64).tolist() for a in (references, second_references, blend_weights)
    )
    raw_bits = int(piece_count).bit_length()
    context, models, encoder = _Context(labels, graph), _Models(), RangeEncoder()
    for step, s in enumerate(context.order):
        members, coded = context.neighbourhood(step)
        first, second, weight = references[s], second_references[s], blend_weights[s]
        candidates = context.first_candidates(members, coded)
        symbol = candidates.index(first) if first in candidates else _FIRST_RAW
        encoder.encode(models.first[len(candidates)], symbol)
        if symbol == _FIRST_RAW:
            encoder.encode_bits(first + 1, raw_bits)
        if first >= 0:
            seconds = context.second_candidates(members, coded, first)
            second_symbol = (
                _SECOND_NONE if second < 0 else 1 + seconds.index(second) if second in seconds else _SECOND_RAW
            )
            encoder.encode(models.second[(CANDIDATE_COUNT + 1) * len(seconds) + symbol], second_symbol)
            if second_symbol == _SECOND_RAW:
                encoder.encode_bits(second + 1, raw_bits)
            if second >= 0:
                encoder.encode(models.weight[context.weight_context(coded, first, second)], weight - 1)
        context.set(s, first, second, weight)
    return encoder.finish()


def decode_predictors(
    data: bytes, labels: np.ndarray, piece_count: int, graph: LabelGraph, *, chunk: str, offset: int | None
) -> list[np.ndarray]:
    """``(stored references, stored second references, blend weights)``, int64 ``(S,)`` each
    (stored = piece + 1, 0: none), from the stream ``data``, read exactly; the caller checks the
    SMAL rules. Raises CorruptData or Truncated on a bad stream."""
    labels = np.asarray(labels, dtype=np.int64)
    raw_bits = int(piece_count).bit_length()
    decoder = RangeDecoder(data, field="predictors", offset=offset or 0)
    context, models = _Context(labels, graph), _Models()
    where = dict(chunk=chunk, field="predictors", offset=offset)
    for step, s in enumerate(context.order):
        members, coded = context.neighbourhood(step)
        candidates = context.first_candidates(members, coded)
        symbol = decoder.decode(models.first[len(candidates)])
        if symbol == _FIRST_RAW:
            first = decoder.decode_bits(raw_bits) - 1
            if first >= piece_count:
                raise CorruptDataError(
                    describe(
                        "small vertex reference piece out of range",
                        expected=f"<= {piece_count}",
                        found=first + 1,
                        **where,
                    )
                )
        elif symbol < len(candidates):
            first = candidates[symbol]
        else:
            raise CorruptDataError(
                describe(
                    "reference rank past the candidates",
                    expected=f"< {len(candidates)} or {_FIRST_RAW}",
                    found=symbol,
                    **where,
                )
            )
        second, weight = -1, 0
        if first >= 0:
            seconds = context.second_candidates(members, coded, first)
            second_symbol = decoder.decode(models.second[(CANDIDATE_COUNT + 1) * len(seconds) + symbol])
            if second_symbol == _SECOND_RAW:
                second = decoder.decode_bits(raw_bits) - 1
                if second >= piece_count:
                    raise CorruptDataError(
                        describe(
                            "small vertex second reference piece out of range",
                            expected=f"<= {piece_count}",
                            found=second + 1,
                            **where,
                        )
                    )
            elif second_symbol > len(seconds):
                raise CorruptDataError(
                    describe(
                        "second reference rank past the candidates",
                        expected=f"<= {len(seconds)} or {_SECOND_RAW}",
                        found=second_symbol,
                        **where,
                    )
                )
            elif second_symbol != _SECOND_NONE:
                second = seconds[second_symbol - 1]
            if second == first:
                raise CorruptDataError(
                    describe("a second reference must differ from the first", found=f"both {first}", **where)
                )
            if second >= 0:
                weight = decoder.decode(models.weight[context.weight_context(coded, first, second)]) + 1
        context.set(s, first, second, weight)
    if decoder.consumed_size != len(data):
        raise CorruptDataError(
            describe(
                "bytes after the predictors' stream",
                expected=f"{decoder.consumed_size} bytes",
                found=f"{len(data)} bytes",
                **where,
            )
        )
    return [
        np.asarray(context.refs, dtype=np.int64) + 1,
        np.asarray(context.refs2, dtype=np.int64) + 1,
        np.asarray(context.weights, dtype=np.int64),
    ]
