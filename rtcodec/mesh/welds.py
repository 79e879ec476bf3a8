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
from rtcodec.mesh.packing import unpack_zpacked
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeDecoder, RangeEncoder, small_uint_model

__all__ = ["decode_welds_v1", "decode_welds_v3", "edge_predecessors", "encode_welds_v3"]


def decode_welds_v1(
    data: bytes, offset: int, welded_faces: np.ndarray, vertex_count: int, welded_count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Section 8.1: ``(split_count[W], corner_copy[F, 3])`` from a version 1 or 2 welds section."""
    if len(data) < 4:
        raise TruncatedError(
            describe("weld header", expected="4 bytes", found=f"{len(data)} bytes", field="welds", offset=offset)
        )
    (counts_size,) = struct.unpack_from("<I", data, 0)
    if 4 + counts_size > len(data):
        raise TruncatedError(
            describe(
                "weld split counts",
                expected=f"{counts_size} bytes",
                found=f"{len(data) - 4} bytes",
                field="welds.counts",
                offset=offset + 4,
            )
        )
    extra = unpack_zpacked(data[4 : 4 + counts_size], welded_count, field="welds.counts", offset=offset + 4)
    if extra.size and int(extra.max()) >= vertex_count:
        raise CorruptDataError(
            describe("weld split count", expected=f"< {vertex_count}", field="welds.counts", offset=offset + 4)
        )
    split_count = extra.astype(np.int64) + 1
    if int(split_count.sum()) != vertex_count:
        raise CorruptDataError(
            describe(
                "weld split counts sum",
                expected=vertex_count,
                found=int(split_count.sum()),
                field="welds.counts",
                offset=offset + 4,
            )
        )
    flat = welded_faces.ravel()
    multi = split_count[flat] > 1
    sym_off = offset + 4 + counts_size
    dec = RangeDecoder(data[4 + counts_size :], field="welds.corners", offset=sym_off)
    models = [small_uint_model() for _ in range(6)]
    splits = split_count.tolist()
    used: dict[int, int] = {}
    copies = []
    for w in flat[multi].tolist():
        u = used.get(w, 0)
        back = dec.decode_small_uint(models[min(2, u) + (3 if u >= splits[w] else 0)])
        c = u - back
        if back > u or c >= splits[w]:
            raise CorruptDataError(
                describe(
                    "weld corner copy",
                    expected=f"0..{min(u, splits[w] - 1)}",
                    found=c,
                    field="welds.corners",
                    offset=sym_off + dec.pos,
                )
            )
        if c == u:
            used[w] = u + 1
        copies.append(c)
    if dec.consumed_size != len(data) - 4 - counts_size:
        raise CorruptDataError(describe("weld corner stream has unread bytes", field="welds.corners", offset=sym_off))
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
    # before them: `run_start` is the first sorted entry of each (key, face) run.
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


def _first_position(faces: np.ndarray, rows: np.ndarray, vertex: np.ndarray) -> np.ndarray:
    """``first(g, v)`` of spec 8.2: the first corner of face ``rows`` holding ``vertex`` (both
    arrays of one shape; rows -1 give -1, as does a vertex the face lacks)."""
    held = faces[np.maximum(rows, 0)]
    position = np.where(
        held[..., 0] == vertex, 0, np.where(held[..., 1] == vertex, 1, np.where(held[..., 2] == vertex, 2, -1))
    )
    return np.where((rows >= 0) & (position >= 0), position, -1)


_CHUNK_FACE_COUNT = 1 << 14
"""Faces whose corner tables are Python lists at one time (the loop's memory stays bounded)."""


def _corner_tables(faces: np.ndarray, pred: np.ndarray, start: int, stop: int) -> list[list[int]]:
    """For the corners ``i = 3 f + k`` of faces ``start .. stop - 1`` (row-major), the flat corner
    indices spec 8.2 reads, as lists: the corner's vertex ``w``; the face's other two vertices
    ``a``, ``b``; then for each of the corner's two edges (``o`` = face[k+1], then face[k+2]):
    the corner of ``w`` in the predecessor across it, and the corners of ``o`` in this face (only
    when already decoded) and in the predecessor; -1 where there is none."""
    rows = faces[start:stop]
    face_index = np.arange(start, stop, dtype=np.int64)[:, None]
    k = np.arange(3)[None, :]
    others = (np.roll(rows, -1, axis=1), np.roll(rows, -2, axis=1))  # face[k+1], face[k+2]
    tables = [rows.ravel().tolist(), others[0].ravel().tolist(), others[1].ravel().tolist()]
    for o, edge in zip(others, (k, (k + 2) % 3), strict=False):
        g = np.where(o != rows, np.take_along_axis(pred[start:stop], np.broadcast_to(edge, rows.shape), axis=1), -1)
        here = _first_position(rows, np.broadcast_to(face_index - start, rows.shape), o)
        known = (g >= 0) & (here < k)
        tables.append(np.where(g >= 0, 3 * g + _first_position(faces, g, rows), -1).ravel().tolist())
        tables.append(np.where(known, 3 * face_index + here, -1).ravel().tolist())
        tables.append(np.where(known, 3 * g + _first_position(faces, g, o), -1).ravel().tolist())
    return tables


def _code_corners(welded_faces: np.ndarray, welded_count: int, code) -> tuple[list[int], list[int]]:
    """Walk the corners of spec 8.2 in order; ``code(model, candidates, u, corner)`` returns the
    corner's copy (coding or decoding it). Returns (copy per corner, used per welded vertex)."""
    faces = np.asarray(welded_faces, np.int64).reshape(-1, 3)
    pred = edge_predecessors(faces, welded_count)
    # models[n][e][m] has n + 2 symbols: the n candidates, a new copy, an older copy.
    models = [[[AdaptiveModel(n + 2) for _ in range(4)] for _ in range(4)] for n in range(3)]
    used = [0] * welded_count
    copy = [0] * faces.size
    for start in range(0, len(faces), _CHUNK_FACE_COUNT):
        rows = zip(*_corner_tables(faces, pred, start, min(start + _CHUNK_FACE_COUNT, len(faces))), strict=False)
        for i, (w, a, b, w1, h1, t1, w2, h2, t2) in enumerate(rows, 3 * start):
            u = used[w]
            if not u:
                used[w] = 1  # the first corner of a welded vertex is its copy 0
                continue
            candidates = []
            evidence = 0
            if w1 >= 0:
                candidates.append(copy[w1])
                if h1 >= 0:
                    evidence |= 1 if copy[h1] != copy[t1] else 2
            if w2 >= 0:
                if not candidates or copy[w2] != candidates[0]:
                    candidates.append(copy[w2])
                if h2 >= 0:
                    evidence |= 1 if copy[h2] != copy[t2] else 2
            many = (1 if used[a] >= 2 or used[b] >= 2 else 0) + (2 if u >= 2 else 0)
            c = code(models[len(candidates)][evidence][many], candidates, u, i)
            copy[i] = c
            if c == u:
                used[w] = u + 1
    return copy, used


def encode_welds_v3(welded_faces: np.ndarray, corner_copy: np.ndarray, split_count: np.ndarray) -> bytes:
    """Section 8.2: range-code ``corner_copy`` (``(F, 3)``, copies numbered by first use in
    row-major corner order) and the unused copies of each of the ``W`` welded vertices."""
    flat_copy = np.asarray(corner_copy, np.int64).ravel().tolist()
    enc = RangeEncoder()
    back_models = [small_uint_model() for _ in range(_BACK_CONTEXTS)]

    def code(model, candidates, u, corner):
        c = flat_copy[corner]
        if c in candidates:
            enc.encode(model, candidates.index(c))
        elif c == u:
            enc.encode(model, len(candidates))
        else:
            enc.encode(model, len(candidates) + 1)
            enc.encode_small_uint(back_models[min(u, _BACK_CONTEXTS) - 1], u - 1 - c)
        return c

    copy, used = _code_corners(welded_faces, len(split_count), code)
    if copy != flat_copy:
        raise ValueError("corner copies not numbered by first use in corner order")
    spare_model = small_uint_model()
    for count, split in zip(used, np.asarray(split_count).tolist(), strict=False):
        enc.encode_small_uint(spare_model, split - max(count, 1))
    return enc.finish()


def decode_welds_v3(
    data: bytes, offset: int, welded_faces: np.ndarray, vertex_count: int, welded_count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Section 8.2: ``(split_count[W], corner_copy[F, 3])``."""
    dec = RangeDecoder(data, field="welds.corners", offset=offset)
    back_models = [small_uint_model() for _ in range(_BACK_CONTEXTS)]

    def code(model, candidates, u, corner):
        s = dec.decode(model)
        if s < len(candidates):
            return candidates[s]
        if s == len(candidates):
            return u
        c = u - 1 - dec.decode_small_uint(back_models[min(u, _BACK_CONTEXTS) - 1])
        if c < 0:
            raise CorruptDataError(
                describe(
                    "weld corner copy", expected=f"0..{u - 1}", found=c, field="welds.corners", offset=offset + dec.pos
                )
            )
        return c

    copy, used = _code_corners(welded_faces, welded_count, code)
    spare_model = small_uint_model()
    split = []
    total = 0
    for count in used:
        count = max(count, 1) + dec.decode_small_uint(spare_model)
        total += count
        if total > vertex_count:
            raise CorruptDataError(
                describe(
                    "weld copy counts sum",
                    expected=vertex_count,
                    found=f"more than {vertex_count}",
                    field="welds.spare",
                    offset=offset + dec.pos,
                )
            )
        split.append(count)
    if total != vertex_count:
        raise CorruptDataError(
            describe(
                "weld copy counts sum", expected=vertex_count, found=total, field="welds.spare", offset=offset + dec.pos
            )
        )
    if dec.consumed_size != len(data):
        raise CorruptDataError(
            describe("weld corner stream has unread bytes", field="welds.corners", offset=offset + dec.consumed_size)
        )
    return np.asarray(split, np.int64), np.asarray(copy, np.int64).reshape(-1, 3)
