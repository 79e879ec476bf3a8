"""The user's vertex or face order as a walk over the decoded mesh (spec/base-mesh.md, section 9.1).

Exporters write vertices and faces along walks over the surface: on the horse 75% of consecutive
vertices share an edge, and 51% of consecutive faces. Coding each item as "the j-th not yet placed
neighbour of the item placed just before" (or of one placed up to :data:`BACK_COUNT` + 1 steps
before), and only the rest as a jump, takes 42% fewer bytes than ranks for the horse's vertices.

``sequence[u]`` is the canonical item (vertex or face) that becomes output item ``u``;
:func:`encode_walk` and :func:`decode_walk` turn it into a range-coded stream and back, given the
items' neighbour lists (:func:`vertex_neighbours`, :func:`face_neighbours`).
"""

from __future__ import annotations

import numpy as np

from rtcodec.errors import CorruptDataError, describe
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeDecoder, RangeEncoder, small_uint_model

__all__ = ["BACK_COUNT", "CANDIDATE_COUNT", "decode_walk", "encode_walk", "face_neighbours", "vertex_neighbours"]

CANDIDATE_COUNT = 16
"""Candidates of one step: the first (smallest canonical ids) not yet placed neighbours."""
BACK_COUNT = 32
"""Back symbols 0..31 name the item placed k = 2..33 steps before; symbol 32 is a jump."""
_JUMP_CONTEXTS = 20


def _csr(a: np.ndarray, b: np.ndarray, count: int) -> tuple[list[int], list[int]]:
    """CSR ``(start, neighbours)`` of the distinct pairs ``a -> b`` (``a != b``), each list increasing."""
    keep = a != b
    n = np.uint64(count)  # a * n + b < 2**64 for any u32 count
    pairs = np.unique(a[keep].astype(np.uint64) * n + b[keep].astype(np.uint64))
    start = np.searchsorted(pairs // n, np.arange(count + 1, dtype=np.uint64))
    return start.tolist(), (pairs % n).tolist()


def vertex_neighbours(faces: np.ndarray, vertex_count: int) -> tuple[list[int], list[int]]:
    """CSR ``(start, neighbours)``: the distinct other vertices sharing a face with ``v`` are
    ``neighbours[start[v]:start[v + 1]]``, in increasing order."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    a = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], faces[:, 1], faces[:, 2], faces[:, 0]])
    b = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1], faces[:, 2]])
    return _csr(a, b, vertex_count)


def face_neighbours(faces: np.ndarray) -> tuple[list[int], list[int]]:
    """CSR ``(start, neighbours)`` over faces: for each undirected edge, the faces holding it in
    increasing order, each linked to the one before and after it there (so a face has at most 6
    neighbours, however many faces share an edge); each list increasing, without the face itself."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    face_count = len(faces)
    if face_count == 0:
        return [0], []
    ends = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    lo, hi = ends.min(axis=1).astype(np.uint64), ends.max(axis=1).astype(np.uint64)
    edge = lo * np.uint64(int(faces.max()) + 1) + hi
    face = np.tile(np.arange(face_count, dtype=np.int64), 3)
    order = np.lexsort((face, edge))
    edge, face = edge[order], face[order]
    same = edge[1:] == edge[:-1]
    a, b = face[:-1][same], face[1:][same]
    return _csr(np.concatenate([a, b]), np.concatenate([b, a]), face_count)


class _Models:
    def __init__(self) -> None:
        self.hit = [AdaptiveModel(2) for _ in range(3)]
        self.index = [AdaptiveModel(max(m, 1)) for m in range(CANDIDATE_COUNT + 1)]
        self.back = AdaptiveModel(BACK_COUNT + 1)
        self.jump = [small_uint_model() for _ in range(_JUMP_CONTEXTS)]


def _open(start, neighbours, placed, v) -> list[int]:
    """The first :data:`CANDIDATE_COUNT` neighbours of ``v`` not yet placed."""
    out = []
    for w in neighbours[start[v]:start[v + 1]]:
        if not placed[w]:
            out.append(w)
            if len(out) == CANDIDATE_COUNT:
                break
    return out


def encode_walk(sequence: np.ndarray, lists: tuple[list[int], list[int]]) -> bytes:
    """Code the permutation ``sequence`` (output item -> canonical item) over the neighbour ``lists``."""
    sequence = [int(c) for c in sequence]
    start, neighbours = lists
    placed = [False] * len(sequence)
    position = [-1] * len(sequence)  # where each placed item was placed
    models = _Models()
    enc = RangeEncoder()
    jump_ctx = 0
    for u, c in enumerate(sequence):
        position[c] = u
        if u:
            candidates = _open(start, neighbours, placed, sequence[u - 1])
            if candidates:
                hit_model = models.hit[min(len(candidates), 3) - 1]
                if c in candidates:
                    enc.encode(hit_model, 1)
                    enc.encode(models.index[len(candidates)], candidates.index(c))
                    placed[c] = True
                    continue
                enc.encode(hit_model, 0)
        back_symbol = BACK_COUNT
        # Only c's placed neighbours can list c (neighbour lists are symmetric): try them by step.
        steps = sorted(u - position[w] for w in neighbours[start[c]:start[c + 1]] if 0 <= position[w] < u - 1)
        for k in steps:
            if k > BACK_COUNT + 1:
                break
            candidates = _open(start, neighbours, placed, sequence[u - k])
            if c in candidates:
                back_symbol = k - 2
                break
        enc.encode(models.back, back_symbol)
        if back_symbol < BACK_COUNT:
            enc.encode(models.index[len(candidates)], candidates.index(c))
        else:
            delta = c - (sequence[u - 1] if u else 0)
            z = 2 * delta if delta >= 0 else -2 * delta - 1
            enc.encode_small_uint(models.jump[jump_ctx], z)
            jump_ctx = min(z.bit_length(), _JUMP_CONTEXTS - 1)
        placed[c] = True
    return enc.finish()


def decode_walk(data: bytes, lists: tuple[list[int], list[int]], count: int, *, field: str, offset: int) -> np.ndarray:
    """Inverse of :func:`encode_walk` for ``count`` items; raises CorruptDataError (or
    TruncatedError) on bad bytes."""
    start, neighbours = lists
    placed = [False] * count
    models = _Models()
    dec = RangeDecoder(data, field=field, offset=offset)
    sequence = [0] * count
    jump_ctx = 0

    def corrupt(what: str, u: int) -> CorruptDataError:
        return CorruptDataError(describe(what, field=field, offset=offset + dec.pos, found=f"output item {u}"))

    for u in range(count):
        c = -1
        if u:
            candidates = _open(start, neighbours, placed, sequence[u - 1])
            if candidates and dec.decode(models.hit[min(len(candidates), 3) - 1]):
                c = candidates[dec.decode(models.index[len(candidates)])]
        if c < 0:
            back_symbol = dec.decode(models.back)
            if back_symbol < BACK_COUNT:
                k = back_symbol + 2
                if k > u:
                    raise corrupt("walk steps back before the first item", u)
                candidates = _open(start, neighbours, placed, sequence[u - k])
                if not candidates:
                    raise corrupt("walk steps back to an item without open neighbours", u)
                c = candidates[dec.decode(models.index[len(candidates)])]
            else:
                z = dec.decode_small_uint(models.jump[jump_ctx])
                jump_ctx = min(z.bit_length(), _JUMP_CONTEXTS - 1)
                c = (sequence[u - 1] if u else 0) + ((z >> 1) ^ -(z & 1))
                if not 0 <= c < count or placed[c]:
                    raise corrupt("walk jumps outside the mesh or to a placed item", u)
        placed[c] = True
        sequence[u] = c
    if dec.consumed_size != len(data):
        raise CorruptDataError(describe("walk has unread bytes", field=field, offset=offset))
    return np.asarray(sequence, np.int64)
