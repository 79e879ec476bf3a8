"""The welds section: which input vertex each corner of a welded vertex uses (spec/base-mesh.md section 8).

Input vertices at bit-identical positions are coded as one *welded* vertex; its input vertices
are its *copies*, numbered 0, 1, ... by first use in the welded faces' corner order (row-major),
unused ones last. Version 1 and 2 payloads store every welded vertex's copy count and, for each
corner of a vertex with several copies, how far back its copy is (section 8.1). Version 3
(section 8.2) predicts a corner's copy from the faces already coded across the corner's two
edges: at a UV or normal seam the copy changes, elsewhere it is the neighbour's, so most corners
cost a small fraction of a bit and the copy counts follow from the corners.
"""

from __future__ import annotations

import struct

import numpy as np

from rtcodec.errors import CorruptDataError, TruncatedError, describe
from rtcodec.mesh.packing import unpack_uints
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeDecoder, RangeEncoder, small_uint_model

__all__ = ["decode_welds_v1", "decode_welds_v3", "edge_predecessors", "encode_welds_v3"]


def _corrupt(what: str, field: str, offset: int, expected=None, found=None) -> CorruptDataError:
    return CorruptDataError(describe(what, expected=expected, found=found, field=field, offset=offset))


def decode_welds_v1(data: bytes, offset: int, welded_faces: np.ndarray, vertex_count: int,
                    welded_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Section 8.1: ``(split_count[W], corner_copy[F, 3])`` from a version 1 or 2 welds section."""
    if len(data) < 4:
        raise TruncatedError(describe("weld header", expected="4 bytes", found=f"{len(data)} bytes",
                                      field="welds", offset=offset))
    (counts_size,) = struct.unpack_from("<I", data, 0)
    if 4 + counts_size > len(data):
        raise TruncatedError(describe("weld split counts", expected=f"{counts_size} bytes",
                                      found=f"{len(data) - 4} bytes", field="welds.counts", offset=offset + 4))
    extra = unpack_uints(data[4:4 + counts_size], welded_count, field="welds.counts", offset=offset + 4)
    if extra.size and int(extra.max()) >= vertex_count:
        raise _corrupt("weld split count", "welds.counts", offset + 4, expected=f"< {vertex_count}")
    split_count = extra.astype(np.int64) + 1
    if int(split_count.sum()) != vertex_count:
        raise _corrupt("weld split counts sum", "welds.counts", offset + 4, expected=vertex_count,
                       found=int(split_count.sum()))
    flat = welded_faces.ravel()
    multi = split_count[flat] > 1
    sym_off = offset + 4 + counts_size
    dec = RangeDecoder(data[4 + counts_size:], field="welds.corners", offset=sym_off)
    models = [small_uint_model() for _ in range(6)]
    splits = split_count.tolist()
    used: dict[int, int] = {}
    copies = []
    for w in flat[multi].tolist():
        u = used.get(w, 0)
        back = dec.decode_small_uint(models[min(2, u) + (3 if u >= splits[w] else 0)])
        c = u - back
        if back > u or c >= splits[w]:
            raise _corrupt("weld corner copy", "welds.corners", sym_off + dec.pos,
                           expected=f"0..{min(u, splits[w] - 1)}", found=c)
        if c == u:
            used[w] = u + 1
        copies.append(c)
    if dec.consumed_size != len(data) - 4 - counts_size:
        raise _corrupt("weld corner stream has unread bytes", "welds.corners", sym_off)
    corner_copy = np.zeros(flat.size, np.int64)
    corner_copy[multi] = np.asarray(copies, np.int64)
    return split_count, corner_copy.reshape(-1, 3)


def edge_predecessors(welded_faces: np.ndarray, welded_count: int) -> np.ndarray:
    """``(F, 3)``: for face ``f`` and edge ``j`` (the unordered pair ``{face[j], face[j+1 mod 3]}``)
    the largest face ``g < f`` having that pair as one of its three corner pairs; -1 when there is
    none or the pair's ends are equal."""
    face_count = len(welded_faces)
    faces = np.asarray(welded_faces, np.int64).reshape(-1, 3)
    a, b = faces, np.roll(faces, -1, axis=1)
    key = (np.minimum(a, b) * max(welded_count, 1) + np.maximum(a, b)).ravel()
    face = np.repeat(np.arange(face_count, dtype=np.int64), 3)
    order = np.lexsort((face, key))
    sorted_key, sorted_face = key[order], face[order]
    # Walking back over entries of the same face (a face can hold one pair twice) to the entry
    # before them: `start` is the first sorted entry of each (key, face) run.
    new_run = np.ones(order.size, bool)
    new_run[1:] = (sorted_key[1:] != sorted_key[:-1]) | (sorted_face[1:] != sorted_face[:-1])
    run_start = np.maximum.accumulate(np.where(new_run, np.arange(order.size), 0))
    before = run_start - 1
    valid = (before >= 0) & (sorted_key[np.maximum(before, 0)] == sorted_key)
    pred_sorted = np.where(valid, sorted_face[np.maximum(before, 0)], -1)
    pred = np.empty(order.size, np.int64)
    pred[order] = pred_sorted
    pred[(a == b).ravel()] = -1
    return pred.reshape(-1, 3)


_BACK_CONTEXTS = 3


class _CornerContexts:
    """The state both sides of section 8.2 keep while corners are coded in row-major order."""

    def __init__(self, welded_faces: np.ndarray, welded_count: int) -> None:
        self.faces = np.asarray(welded_faces, np.int64).reshape(-1, 3).tolist()
        self.pred = edge_predecessors(welded_faces, welded_count).tolist()
        self.copy = [[0, 0, 0] for _ in self.faces]
        self.used = [0] * welded_count
        # models[n][e][m] has n + 2 symbols: the n candidates, a new copy, an older copy.
        self.models = [[[AdaptiveModel(n + 2) for _ in range(4)] for _ in range(4)] for n in range(3)]
        self.back = [small_uint_model() for _ in range(_BACK_CONTEXTS)]

    def candidates(self, f: int, k: int) -> tuple[list[int], AdaptiveModel]:
        """Corner ``k`` of face ``f`` (its vertex has ``used >= 1``): its candidate copies and the model
        its symbol is coded with."""
        face = self.faces[f]
        w = face[k]
        used = self.used
        cands: list[int] = []
        evidence = 0
        for o, edge in ((face[(k + 1) % 3], k), (face[(k + 2) % 3], (k + 2) % 3)):
            g = self.pred[f][edge]
            if g < 0 or o == w:
                continue
            other = self.faces[g]
            c = self.copy[g][other.index(w)]
            if c not in cands:
                cands.append(c)
            ko = face.index(o)
            if ko < k:
                evidence |= 1 if self.copy[f][ko] != self.copy[g][other.index(o)] else 2
        many = (1 if used[face[(k + 1) % 3]] >= 2 or used[face[(k + 2) % 3]] >= 2 else 0) + (2 if used[w] >= 2 else 0)
        return cands, self.models[len(cands)][evidence][many]

    def record(self, f: int, k: int, c: int) -> None:
        self.copy[f][k] = c
        w = self.faces[f][k]
        if c == self.used[w]:
            self.used[w] = c + 1


def encode_welds_v3(welded_faces: np.ndarray, corner_copy: np.ndarray, split_count: np.ndarray) -> bytes:
    """Section 8.2: range-code ``corner_copy`` (``(F, 3)``, copies numbered by first use in
    row-major corner order) and the unused copies of each of the ``W`` welded vertices."""
    state = _CornerContexts(welded_faces, len(split_count))
    enc = RangeEncoder()
    for f, row in enumerate(np.asarray(corner_copy, np.int64).reshape(-1, 3).tolist()):
        for k, c in enumerate(row):
            u = state.used[state.faces[f][k]]
            if u:
                cands, model = state.candidates(f, k)
                if c in cands:
                    enc.encode(model, cands.index(c))
                elif c == u:
                    enc.encode(model, len(cands))
                else:
                    enc.encode(model, len(cands) + 1)
                    enc.encode_small_uint(state.back[min(u, _BACK_CONTEXTS) - 1], u - 1 - c)
            elif c:
                raise ValueError(f"corner copy {c} of a vertex's first corner (copies are numbered by first use)")
            state.record(f, k, c)
    spare_model = small_uint_model()
    for used, split in zip(state.used, np.asarray(split_count).tolist()):
        enc.encode_small_uint(spare_model, split - max(used, 1))
    return enc.finish()


def decode_welds_v3(data: bytes, offset: int, welded_faces: np.ndarray, vertex_count: int,
                    welded_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Section 8.2: ``(split_count[W], corner_copy[F, 3])``."""
    state = _CornerContexts(welded_faces, welded_count)
    dec = RangeDecoder(data, field="welds.corners", offset=offset)
    for f, face in enumerate(state.faces):
        for k in range(3):
            u = state.used[face[k]]
            c = 0
            if u:
                cands, model = state.candidates(f, k)
                s = dec.decode(model)
                if s < len(cands):
                    c = cands[s]
                elif s == len(cands):
                    c = u
                else:
                    back = dec.decode_small_uint(state.back[min(u, _BACK_CONTEXTS) - 1])
                    c = u - 1 - back
                    if c < 0:
                        raise _corrupt("weld corner copy", "welds.corners", offset + dec.pos,
                                       expected=f"0..{u - 1}", found=c)
            state.record(f, k, c)
    spare_model = small_uint_model()
    split = []
    total = 0
    for used in state.used:
        count = max(used, 1) + dec.decode_small_uint(spare_model)
        total += count
        if total > vertex_count:
            raise _corrupt("weld copy counts sum", "welds.spare", offset + dec.pos,
                           expected=vertex_count, found=f"more than {vertex_count}")
        split.append(count)
    if total != vertex_count:
        raise _corrupt("weld copy counts sum", "welds.spare", offset + dec.pos, expected=vertex_count, found=total)
    if dec.consumed_size != len(data):
        raise _corrupt("weld corner stream has unread bytes", "welds.corners", offset + dec.consumed_size)
    return np.asarray(split, np.int64), np.asarray(state.copy, np.int64).reshape(-1, 3)
