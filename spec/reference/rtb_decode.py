#!/usr/bin/env python3
"""Reference decoder for .rtb v1 streams, written from spec/rtb-v1.md and spec/base-mesh.md alone.

Usage: ``python rtb_decode.py IN.rtb OUT.npz [--smooth]``

Writes ``vertices`` float32 (frames, n, 3), unsmoothed, and ``faces`` int32 (f, 3) (with
``--smooth`` also ``smoothed_vertices``, HEAD's recommended sigma and tau, spec section 6).
Dependencies: the standard library, numpy and zstandard. Nothing here imports rtcodec.

Section numbers in comments: "rtb N" is spec/rtb-v1.md section N, "bm N" spec/base-mesh.md.

Layout of this file:
  1. errors and byte helpers          (rtb 1, 7, 8)
  2. range decoder and models         (bm 3)
  3. base-mesh decoder                (bm 2, 4-9)
  4. container framing                (rtb 2, 3)
  5. records: HEAD, MESH, labels, transform tables, small vertices   (rtb 4)
  6. window reconstruction            (rtb 5) and smoothing (rtb 6)
  7. decode() and the command line
"""

from __future__ import annotations

import json
import math
import struct
import sys
import zlib
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import zstandard

# ---------------------------------------------------------------------------------------------
# 1. Errors and byte helpers
# ---------------------------------------------------------------------------------------------


class RtbError(Exception):
    """Any invalid or unsupported input (rtb 7). Subclasses name the kind."""


class Truncated(RtbError):
    """The input ends inside the file header, a chunk, a declared part, or before END."""


class Checksum(RtbError):
    """A chunk's CRC-32 does not match."""


class Limits(RtbError):
    """A declared size is above this decoder's limits (rtb 8)."""


class Corrupt(RtbError):
    """Anything else that breaks a MUST of the spec."""


class UnsupportedVersion(RtbError):
    """A major version, critical tag, flag, codec or code this decoder does not know."""


# rtb 8: the reference reader's default limits, used here too.
MAX_VERTICES = 1 << 24
MAX_FACES = 1 << 25
MAX_FRAMES = 1 << 20
MAX_OUTPUT_BYTES = 1 << 32
MAX_CHUNK_BYTES = 1 << 30
MAX_TOTAL_DECODED = 1 << 34
MAX_META_BYTES = 1 << 20


def unzigzag(u: int) -> int:
    """rtb 1 / bm 1: (u >> 1) ^ -(u & 1)."""
    return (u >> 1) ^ -(u & 1)


def bits(v: int) -> int:
    """Bit length of |v| (bm 1)."""
    return abs(v).bit_length()


class Reader:
    """Sequential little-endian reads from a bytes object; running past the end is Truncated."""

    def __init__(self, data: bytes, what: str, pos: int = 0, end: int | None = None):
        self.data = data
        self.pos = pos
        self.end = len(data) if end is None else end
        self.what = what

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > self.end:
            raise Truncated(f"{self.what}: needs {n} bytes at offset {self.pos}, {self.end - self.pos} left")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str):
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))

    def u8(self) -> int:
        return self.unpack("B")[0]

    def u16(self) -> int:
        return self.unpack("H")[0]

    def u32(self) -> int:
        return self.unpack("I")[0]

    def u64(self) -> int:
        return self.unpack("Q")[0]

    def f64(self) -> float:
        return self.unpack("d")[0]

    def left(self) -> int:
        return self.end - self.pos

    def expect_end(self) -> None:
        if self.pos != self.end:
            raise Corrupt(f"{self.what}: {self.end - self.pos} bytes after the last field (offset {self.pos})")


def read_packed(r: Reader, count: int, what: str) -> np.ndarray:
    """rtb 1 packed[count]: u8 width in {1, 2, 4, 8}, then count unsigned integers (as uint64)."""
    width = r.u8()
    if width not in (1, 2, 4, 8):
        raise Corrupt(f"{what}: packed width {width}")
    if count * width > r.left():
        raise Truncated(f"{what}: {count} values of {width} bytes, {r.left()} bytes left")
    raw = r.take(count * width)
    return np.frombuffer(raw, dtype=f"<u{width}").astype(np.uint64)


def zstd_frame(data: bytes, declared: int, what: str, exact: bool = True) -> bytes:
    """One zstd frame that declares its content size, equal to ``declared`` (rtb 3, bm 1).

    The declared size is compared before decompressing; bytes after the frame are Corrupt, a
    frame cut short Truncated."""
    try:
        params = zstandard.get_frame_parameters(data)
    except zstandard.ZstdError as exc:
        if len(data) < 18:
            raise Truncated(f"{what}: zstd frame header cut short ({exc})") from None
        raise Corrupt(f"{what}: not a zstd frame ({exc})") from None
    size = params.content_size
    if size == zstandard.CONTENTSIZE_UNKNOWN or size == zstandard.CONTENTSIZE_ERROR:
        raise Corrupt(f"{what}: zstd frame without a content size")
    if size != declared:
        raise Corrupt(f"{what}: zstd frame declares {size} bytes, expected {declared}")
    dobj = zstandard.ZstdDecompressor().decompressobj()
    try:
        out = dobj.decompress(data)
    except zstandard.ZstdError as exc:
        raise Corrupt(f"{what}: zstd error ({exc})") from None
    if not dobj.eof:
        raise Truncated(f"{what}: zstd frame cut short")
    if dobj.unused_data:
        raise Corrupt(f"{what}: {len(dobj.unused_data)} bytes after the zstd frame")
    if len(out) != declared:
        raise Corrupt(f"{what}: zstd frame decodes to {len(out)} bytes, declared {declared}")
    return out


def read_varints(data: bytes, pos: int, count: int, what: str) -> tuple[np.ndarray, int]:
    """``count`` unsigned LEB128 varints (rtb 4.5: at most 10 bytes, the 10th at most 1) from
    ``data[pos:]``, vectorised; returns the zigzag-decoded int64 values and the end position."""
    if count == 0:
        return np.zeros(0, dtype=np.int64), pos
    buf = np.frombuffer(data, dtype=np.uint8, offset=pos, count=min(len(data) - pos, 10 * count))
    ends = np.flatnonzero(buf < 0x80)
    if len(ends) < count:
        raise Truncated(f"{what}: {count} varints needed, {len(ends)} complete ones left")
    ends = ends[:count]
    starts = np.empty(count, dtype=np.int64)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    lengths = ends - starts + 1
    if lengths.max() > 10:
        raise Corrupt(f"{what}: varint longer than 10 bytes")
    if np.any((lengths == 10) & (buf[ends] > 1)):
        raise Corrupt(f"{what}: varint above 2^64 - 1")
    values = np.zeros(count, dtype=np.uint64)
    for k in range(int(lengths.max())):
        sel = lengths > k
        values[sel] |= (buf[starts[sel] + k].astype(np.uint64) & np.uint64(0x7F)) << np.uint64(7 * k)
    # zigzag (rtb 1): (u >> 1) ^ -(u & 1), in 64-bit two's complement
    signed = (values >> np.uint64(1)).astype(np.int64) ^ -(values & np.uint64(1)).astype(np.int64)
    return signed, pos + int(ends[-1]) + 1


# ---------------------------------------------------------------------------------------------
# 2. Range decoder and adaptive models (bm 3)
# ---------------------------------------------------------------------------------------------


class Model:
    """An adaptive frequency model of ``size`` symbols (bm 3)."""

    __slots__ = ("freq", "total")

    def __init__(self, size: int, counts: list[int] | None = None):
        self.freq = list(counts) if counts is not None else [1] * size
        self.total = sum(self.freq)


class RangeDecoder:
    """The 32-bit range decoder of bm 3 over ``data`` (one whole stream)."""

    def __init__(self, data: bytes, what: str):
        self.data = data
        self.what = what
        if len(data) < 4:
            raise Truncated(f"{what}: range-coded stream of {len(data)} bytes (at least 4)")
        self.code = int.from_bytes(data[:4], "big")
        self.range = 0xFFFFFFFF
        self.pos = 4

    def _normalise(self) -> None:
        while self.range < (1 << 24):
            if self.pos >= len(self.data):
                raise Truncated(f"{self.what}: range-coded stream read past its end")
            self.code = (self.code << 8) | self.data[self.pos]
            self.pos += 1
            self.range <<= 8

    def decode(self, model: Model) -> int:
        freq = model.freq
        total = model.total
        r = self.range // total
        v = self.code // r
        if v >= total:
            raise Corrupt(f"{self.what}: range decoder value out of range")
        s = 0
        cum = 0
        while cum + freq[s] <= v:
            cum += freq[s]
            s += 1
        self.code -= r * cum
        self.range = r * freq[s]
        self._normalise()
        freq[s] += 24
        model.total = total + 24
        if model.total > 65536:
            for i in range(len(freq)):
                freq[i] = (freq[i] + 1) >> 1
            model.total = sum(freq)
        return s

    def raw(self, n: int) -> int:
        value = 0
        while n > 0:
            t = min(n, 16)
            r = self.range >> t
            v = self.code // r
            if v >= (1 << t):
                raise Corrupt(f"{self.what}: raw bits out of range")
            self.code -= r * v
            self.range = r
            self._normalise()
            value = (value << t) | v
            n -= t
        return value

    def uint(self, model: Model) -> int:
        """A model of 65 symbols: k <= 1 is k, else (1 << (k - 1)) | raw(k - 1)."""
        k = self.decode(model)
        return k if k <= 1 else (1 << (k - 1)) | self.raw(k - 1)

    def small(self, model: Model) -> int:
        """A model of 76 symbols: s < 16 is s, else with k = s - 11, (1 << (k - 1)) | raw(k - 1)."""
        s = self.decode(model)
        if s < 16:
            return s
        k = s - 11
        return (1 << (k - 1)) | self.raw(k - 1)

    def finish(self) -> None:
        """bm 3 end rule: the stream is consumed exactly."""
        if self.pos != len(self.data):
            raise Corrupt(f"{self.what}: {len(self.data) - self.pos} bytes left after the last symbol")


def uint_model() -> Model:
    return Model(65)


def small_model() -> Model:
    return Model(76)


# ---------------------------------------------------------------------------------------------
# 3. Base-mesh decoder, mesh codec 1 "valence" (bm 2, 4-9)
# ---------------------------------------------------------------------------------------------

FLAG_KEEP_ORDER = 1
FLAG_LOSSLESS = 2
FLAG_CANONICAL_FACES = 4
FLAG_FACE_WALK = 8
FLAG_NEAREST_VERTICES = 16
FLAG_NEAREST_FACES = 32


def read_zpacked(data: bytes, count: int, what: str) -> np.ndarray:
    """bm 1 zpacked[count], filling the whole of ``data``: u8 width, then one zstd frame."""
    if len(data) < 1:
        raise Truncated(f"{what}: no width byte")
    width = data[0]
    if width not in (0, 1, 2, 4, 8):
        raise Corrupt(f"{what}: zpacked width {width}")
    if width == 0:
        if count != 0:
            raise Corrupt(f"{what}: width 0 for {count} values")
        if len(data) != 1:
            raise Corrupt(f"{what}: bytes after a width-0 zpacked field")
        return np.zeros(0, dtype=np.uint64)
    raw = zstd_frame(data[1:], count * width, what)
    return np.frombuffer(raw, dtype=f"<u{width}").astype(np.uint64)


def read_ints(data: bytes, count: int, what: str) -> np.ndarray:
    """bm 1 ints[count] (uint64 values), filling the whole of ``data``."""
    if len(data) < 1:
        raise Truncated(f"{what}: no mode byte")
    mode = data[0]
    if mode == 0:
        return read_zpacked(data[1:], count, what)
    if mode != 1:
        raise Corrupt(f"{what}: ints mode {mode}")
    rc = RangeDecoder(data[1:], what)
    models = [small_model() for _ in range(20)]
    out = np.zeros(count, dtype=np.uint64)
    ctx = 0
    for i in range(count):
        v = rc.small(models[ctx])
        out[i] = v
        ctx = min(bits(v), 19)
    rc.finish()
    return out


def unzigzag_array(u: np.ndarray) -> np.ndarray:
    """Vectorised zigzag decoding of uint64 values into int64 (bm 1)."""
    u = u.astype(np.uint64)
    return (u >> np.uint64(1)).astype(np.int64) ^ -(u & np.uint64(1)).astype(np.int64)


def permutation_from_deltas(values: np.ndarray, n: int, what: str) -> np.ndarray:
    """bm 9: cumsum(unzigzag(values) + 1) - 1, which MUST be a permutation of 0..n-1."""
    with np.errstate(over="ignore"):
        perm = np.cumsum(unzigzag_array(values) + 1, dtype=np.int64) - 1
    if n and (perm.min() < 0 or perm.max() >= n or len(np.unique(perm)) != n):
        raise Corrupt(f"{what}: not a permutation")
    return perm


def conquest(data: bytes, V: int, T: int, C: int) -> tuple[list[tuple[int, int, int]], list[bool]]:
    """bm 4: the Touma-Gotsman conquest. Returns the T faces (conquest vertex ids, conquest
    order) and, per ADD vertex, whether it is a dummy."""
    what = "MESH connectivity"
    rc = RangeDecoder(data, what)
    op = [Model(18) for _ in range(18)]
    m_valence, m_dummy, m_split_offset, m_split_free, m_merge_index, m_merge_offset, m_merge_free = (
        uint_model() for _ in range(7)
    )
    dummy: list[bool] = []
    faces: list[tuple[int, int, int]] = []
    # nodes: vertex, free-edge count, links, removed mark
    vert: list[int] = []
    free: list[int] = []
    nxt: list[int] = []
    prv: list[int] = []
    removed: list[bool] = []
    context = 0

    def new_node(v: int, f: int) -> int:
        vert.append(v)
        free.append(f)
        nxt.append(-1)
        prv.append(-1)
        removed.append(False)
        return len(vert) - 1

    def link(a: int, b: int) -> None:
        nxt[a] = b
        prv[b] = a

    def take_edge(x: int) -> None:
        free[x] -= 1
        if free[x] < 0:
            raise Corrupt(f"{what}: negative free-edge count")

    def read_op() -> tuple[int, int, int]:
        """One op symbol (and the valence of an ADD): (symbol, new vertex, valence)."""
        nonlocal context
        s = rc.decode(op[context])
        context = s
        if s > 15:
            return s, -1, 0
        if s <= 13:
            valence = s + 2
        elif s == 14:
            valence = rc.uint(m_valence)
        else:
            valence = rc.uint(m_dummy)
        if not 2 <= valence <= T + 2:
            raise Corrupt(f"{what}: valence {valence} outside 2..T+2")
        if len(dummy) >= V:
            raise Corrupt(f"{what}: more than V = {V} ADD symbols")
        dummy.append(s == 15)
        return s, len(dummy) - 1, valence

    def output(face: tuple[int, int, int]) -> None:
        if len(faces) >= T + 1:
            raise Corrupt(f"{what}: more than T = {T} faces")
        faces.append(face)

    def close(lst: list[int], nodes: list[int]) -> None:
        """bm 4 close(list, nodes); ``lst`` is [head, length]."""
        work = list(nodes)
        while work:
            x = work.pop()
            if removed[x] or free[x] != 0:
                continue
            p, q = prv[x], nxt[x]
            output((vert[p], vert[x], vert[q]))
            if lst[1] == 3:
                if free[p] != 0 or free[q] != 0:
                    raise Corrupt(f"{what}: closing a triangle with free edges left")
                removed[p] = removed[x] = removed[q] = True
                lst[1] = 0
                return
            link(p, q)
            removed[x] = True
            take_edge(p)
            take_edge(q)
            lst[1] -= 1
            if lst[0] == x:
                lst[0] = p
            work.append(q)
            work.append(p)

    def step(n: int, start: int) -> int:
        for _ in range(n):
            start = nxt[start]
        return start

    for _component in range(C):
        context = 0
        first = []
        for _ in range(3):
            s, w, valence = read_op()
            if s > 15:
                raise Corrupt(f"{what}: a component starts with SPLIT or MERGE")
            first.append((w, valence))
        (a, va), (b, vb), (c, vc) = first
        output((a, b, c))
        node_a, node_c, node_b = new_node(a, va - 2), new_node(c, vc - 2), new_node(b, vb - 2)
        link(node_a, node_c)
        link(node_c, node_b)
        link(node_b, node_a)
        current = [node_a, 3]
        stack: list[list[int]] = []
        close(current, [node_b, node_c, node_a])
        while True:
            while current[1] == 0 and stack:
                current = stack.pop()
            if current[1] == 0:
                break
            if len(faces) > T:
                raise Corrupt(f"{what}: more than T = {T} faces")
            f = current[0]
            n = nxt[f]
            s, w, valence = read_op()
            if s <= 15:  # ADD / DUMMY ADD
                output((vert[f], vert[n], w))
                node_w = new_node(w, valence - 2)
                link(f, node_w)
                link(node_w, n)
                take_edge(f)
                take_edge(n)
                current[1] += 1
                close(current, [f, node_w, n])
            elif s == 16:  # SPLIT
                d = rc.uint(m_split_offset) + 3
                x = rc.uint(m_split_free)
                if not 3 <= d <= current[1] - 2:
                    raise Corrupt(f"{what}: SPLIT offset {d} outside 3..{current[1] - 2}")
                o = step(d, f)
                w = vert[o]
                if not 0 <= x <= free[o] - 2:
                    raise Corrupt(f"{what}: SPLIT free count {x} outside 0..{free[o] - 2}")
                output((vert[f], vert[n], w))
                ak = prv[o]
                node_o1 = new_node(w, x)
                link(ak, node_o1)
                link(node_o1, n)
                link(f, o)
                free[o] = free[o] - 2 - x
                take_edge(f)
                take_edge(n)
                split_off = [n, d]
                current[1] = current[1] - d + 1
                close(split_off, [node_o1, n])
                if split_off[1] > 0:
                    stack.append(split_off)
                close(current, [o, f])
            else:  # MERGE
                j = rc.uint(m_merge_index)
                e = rc.uint(m_merge_offset)
                x = rc.uint(m_merge_free)
                if j >= len(stack):
                    raise Corrupt(f"{what}: MERGE index {j} with {len(stack)} lists stacked")
                merged = stack.pop(len(stack) - 1 - j)
                if e >= merged[1]:
                    raise Corrupt(f"{what}: MERGE offset {e} on a list of {merged[1]}")
                o = step(e, merged[0])
                w = vert[o]
                if not 0 <= x <= free[o] - 2:
                    raise Corrupt(f"{what}: MERGE free count {x} outside 0..{free[o] - 2}")
                output((vert[f], vert[n], w))
                cj = prv[o]
                node_o2 = new_node(w, free[o] - 2 - x)
                link(cj, node_o2)
                link(node_o2, n)
                link(f, o)
                free[o] = x
                take_edge(f)
                take_edge(n)
                current[1] += merged[1] + 1
                close(current, [node_o2, o, n, f])
    if len(dummy) != V or len(faces) != T:
        raise Corrupt(f"{what}: {len(dummy)} ADDs and {len(faces)} faces, header says V = {V}, T = {T}")
    rc.finish()
    return faces, dummy


GEO_INITIAL = [24, 20, 17, 14, 12, 10, 8, 7, 6, 5, 4, 4, 3, 3, 2, 2] + [1] * 60  # bm 7.3


def subsets(m: int) -> list[tuple[int, ...]]:
    """bm 7.3: the non-empty subsets of {0..m-1} by increasing size, then lexicographically."""
    return [c for size in range(1, m + 1) for c in combinations(range(m), size)]


SUBSETS = {m: subsets(m) for m in (2, 3, 4)}


def set_rule(values: list[int]) -> tuple[int, int]:
    """bm 7.2 rule of a set, one axis: (prediction, context)."""
    s = sorted(values)
    n = len(s)
    if n == 1:
        return s[0], 1
    return (s[(n - 1) // 2] + s[n // 2]) // 2, 2 + min(bits(s[-1] - s[0]), 11)


def geometry(
    data: bytes, faces: list[list[int]], M: int, copy_of: list[int], coordinate_bits: int, lossless: bool
) -> list[list[int]]:
    """bm 7: the integer coordinates of the M geometry ids. ``faces`` are the T conquest faces
    over geometry ids (dummy -1); ``copy_of[v]`` is v's primary, or -1."""
    what = "MESH geometry"
    if len(data) < 1:
        raise Truncated(f"{what}: empty section")
    mode = data[0]
    if mode not in (0, 1):
        raise Corrupt(f"{what}: mode {mode}")
    # opp(f, k) (bm 7): the tip of the corner with the smallest 3g + j across the directed edge
    across: dict[tuple[int, int], int] = {}
    for face in faces:
        for j in range(3):
            key = (face[(j + 1) % 3], face[(j + 2) % 3])
            if key not in across:
                across[key] = face[j]

    def opp(f: int, k: int) -> int:
        face = faces[f]
        return across.get((face[(k + 2) % 3], face[(k + 1) % 3]), -1)

    # 7.1 coding order
    real = [all(v >= 0 for v in face) for face in faces]
    corners: list[list[tuple[int, int]]] = [[] for _ in range(M)]
    for f, face in enumerate(faces):
        if real[f]:
            for k in range(3):
                corners[face[k]].append((f, k))
    copies_of: list[list[int]] = [[] for _ in range(M)]
    for v in range(M):
        if copy_of[v] >= 0:
            copies_of[copy_of[v]].append(v)
    coded = [False] * M
    degree = [0] * M
    many: list[int] = []
    one: list[int] = []
    near: list[int] = []
    order: list[int] = []

    def visit(v: int) -> None:
        order.append(v)
        coded[v] = True
        for f, k in corners[v]:
            face = faces[f]
            a, b = face[(k + 1) % 3], face[(k + 2) % 3]
            if coded[a] and coded[b]:
                for j in range(3):
                    t = opp(f, j)
                    if t >= 0 and not coded[t]:
                        degree[t] += 1
                        (many if degree[t] >= 2 else one).append(t)
            else:
                for x in (a, b):
                    if not coded[x] and degree[x] == 0:
                        near.append(x)

    cursor = 0
    while len(order) < M:
        if many:
            v = many.pop()
        elif one:
            v = one.pop()
        elif near:
            v = near.pop()
        else:
            while coded[cursor] or copy_of[cursor] >= 0:
                cursor += 1
            v = cursor
        if coded[v]:
            continue
        if copy_of[v] >= 0:
            v = copy_of[v]
        visit(v)
        for c in copies_of[v]:
            visit(c)

    # relabel by position
    position = [0] * M
    for p, v in enumerate(order):
        position[v] = p
    pfaces = [[position[v] if v >= 0 else -1 for v in face] for face in faces]
    pcopy = [-1] * M
    for v in range(M):
        if copy_of[v] >= 0:
            pcopy[position[v]] = position[copy_of[v]]

    # 7.2 predictors: parallelograms (y, z, c) and earlier neighbours, per position
    triples: list[list[tuple[int, int, int]]] = [[] for _ in range(M)]
    earlier: list[set[int]] = [set() for _ in range(M)]
    for f, face in enumerate(pfaces):
        for k in range(3):
            x, y, z = face[k], face[(k + 1) % 3], face[(k + 2) % 3]
            c = opp(f, k)
            c = position[c] if c >= 0 else -1
            if x >= 0 and y >= 0 and z >= 0 and c >= 0 and y < x and z < x and c < x:
                triples[x].append((y, z, c))
            if x >= 0 and y >= 0:
                if y < x:
                    earlier[x].add(y)
                elif x < y:
                    earlier[y].add(x)

    # 7.3 residuals
    rc = RangeDecoder(data[1:], what)
    geo = [Model(76, GEO_INITIAL) for _ in range(14)]
    mant = {(b, q): Model(2) for b in range(5, 65) for q in (0, 1)}
    sel = {2: Model(4), 3: Model(8), 4: Model(16)}
    max_b = coordinate_bits + 2

    def residual(ctx: int) -> int:
        s = rc.decode(geo[ctx])
        if s < 16:
            if bits(s) > max_b:
                raise Corrupt(f"{what}: residual of {bits(s)} bits with coordinate_bits {coordinate_bits}")
            return s
        b = s - 11
        if b > max_b:
            raise Corrupt(f"{what}: residual of {b} bits with coordinate_bits {coordinate_bits}")
        u = 1
        for q in (0, 1):
            u = (u << 1) | rc.decode(mant[(b, q)])
        return (u << (b - 3)) | rc.raw(b - 3)

    coords: list[list[int]] = [[0, 0, 0] for _ in range(M)]
    prev = [0, 0, 0]
    for i in range(M):
        if pcopy[i] >= 0:
            coords[i] = list(coords[pcopy[i]])
            prev = coords[i]
            continue
        par = sorted(triples[i])
        k = len(par)
        if k >= 1:
            preds = [[coords[y][a] + coords[z][a] - coords[c][a] for a in range(3)] for y, z, c in par]
            rules = [set_rule([p[a] for p in preds]) for a in range(3)]
            ctxs = [r[1] for r in rules]
            prediction = [r[0] for r in rules]
            if mode == 1 and k >= 2:
                m = min(k, 4)
                s = rc.decode(sel[m])
                if s >= 1:
                    chosen = [preds[j] for j in SUBSETS[m][s - 1]]
                    prediction = [set_rule([p[a] for p in chosen])[0] for a in range(3)]
        elif earlier[i]:
            nb = earlier[i]
            prediction = [sum(coords[y][a] for y in nb) // len(nb) for a in range(3)]
            ctxs = [0, 0, 0]
        else:
            prediction = list(prev)
            ctxs = [0, 0, 0]
        value = [prediction[a] + unzigzag(residual(ctxs[a])) for a in range(3)]
        if lossless:
            if any(not -(1 << 31) <= q < (1 << 31) for q in value):
                raise Corrupt(f"{what}: lossless coordinate out of range")
        elif any(not 0 <= q < (1 << coordinate_bits) for q in value):
            raise Corrupt(f"{what}: coordinate outside [0, 2^{coordinate_bits})")
        coords[i] = value
        prev = value
    rc.finish()
    return [coords[position[v]] for v in range(M)]


def welds_v1(data: bytes, wfaces: list[list[int]], W: int, N: int) -> tuple[list[int], list[list[int]]]:
    """bm 8.1: split counts (zpacked) and per-corner copies (range-coded). Returns (split, copies)."""
    what = "MESH welds"
    r = Reader(data, what)
    counts_size = r.u32()
    counts = read_zpacked(r.take(counts_size), W, what)
    if len(counts) and int(counts.max()) >= N:
        raise Corrupt(f"{what}: copy count above N")
    split = [int(c) + 1 for c in counts]
    if sum(split) != N:
        raise Corrupt(f"{what}: copies sum to {sum(split)}, N = {N}")
    rc = RangeDecoder(data[r.pos :], what)
    weld = [small_model() for _ in range(6)]
    used = [0] * W
    copies = []
    for face in wfaces:
        row = []
        for w in face:
            if split[w] == 1:
                row.append(0)
                continue
            u = used[w]
            back = rc.small(weld[min(u, 2) + 3 * (u >= split[w])])
            copy = u - back
            if back > u or copy >= split[w]:
                raise Corrupt(f"{what}: copy {copy} of a vertex with {split[w]}")
            if copy == u:
                used[w] += 1
            row.append(copy)
        copies.append(row)
    rc.finish()
    return split, copies


def welds_v3(data: bytes, wfaces: list[list[int]], W: int, N: int) -> tuple[list[int], list[list[int]]]:
    """bm 8.2: per-corner copies predicted across edges, then the spare copies."""
    what = "MESH welds"
    rc = RangeDecoder(data, what)
    weldc = [[[Model(n + 2) for _m in range(4)] for _e in range(4)] for n in range(3)]
    weldback = [small_model() for _ in range(3)]
    spare = small_model()
    used = [0] * W
    copies: list[list[int]] = []
    latest: dict[tuple[int, int], int] = {}  # unordered edge -> latest earlier face holding it

    def pred(face: list[int], j: int) -> int:
        a, b = face[j], face[(j + 1) % 3]
        if a == b:
            return -1
        return latest.get((min(a, b), max(a, b)), -1)

    for f, face in enumerate(wfaces):
        row: list[int] = []
        for k in range(3):
            w = face[k]
            u = used[w]
            if u == 0:
                copy = 0
            else:
                cands: list[int] = []
                e = 0
                for o, j in ((face[(k + 1) % 3], k), (face[(k + 2) % 3], (k + 2) % 3)):
                    if o == w:
                        continue
                    g = pred(face, j)
                    if g < 0:
                        continue
                    gface = wfaces[g]
                    cand = copies[g][gface.index(w)]
                    if cand not in cands:
                        cands.append(cand)
                    fo = face.index(o)
                    if fo < k:
                        e |= 1 if row[fo] != copies[g][gface.index(o)] else 2
                n = len(cands)
                m = (1 if used[face[(k + 1) % 3]] >= 2 or used[face[(k + 2) % 3]] >= 2 else 0) + (2 if u >= 2 else 0)
                s = rc.decode(weldc[n][e][m])
                if s < n:
                    copy = cands[s]
                elif s == n:
                    copy = u
                else:
                    copy = u - 1 - rc.small(weldback[min(u, 3) - 1])
                    if copy < 0:
                        raise Corrupt(f"{what}: copy back-reference before copy 0")
            row.append(copy)
            if copy == used[w]:
                used[w] += 1
        copies.append(row)
        for j in range(3):
            a, b = face[j], face[(j + 1) % 3]
            if a != b:
                latest[(min(a, b), max(a, b))] = f
    split = []
    total = 0
    for w in range(W):
        s = max(used[w], 1) + rc.small(spare)
        total += s
        if total > N:
            raise Corrupt(f"{what}: copies sum past N = {N}")
        split.append(s)
    if total != N:
        raise Corrupt(f"{what}: copies sum to {total}, N = {N}")
    rc.finish()
    return split, copies


class Unplaced:
    """The items not yet placed, as a Fenwick tree: rank of an id, and the id of a rank (bm 9.3)."""

    def __init__(self, n: int):
        self.n = n
        self.count = n
        self.tree = [0] * (n + 1)
        for i in range(1, n + 1):
            self.tree[i] += 1
            j = i + (i & -i)
            if j <= n:
                self.tree[j] += self.tree[i]
        self.top = 1 << max(n.bit_length() - 1, 0)

    def remove(self, item: int) -> None:
        i = item + 1
        while i <= self.n:
            self.tree[i] -= 1
            i += i & -i
        self.count -= 1

    def below(self, item: int) -> int:
        """How many items not yet placed have an id below ``item``."""
        i, s = item, 0
        while i > 0:
            s += self.tree[i]
            i -= i & -i
        return s

    def select(self, rank: int) -> int:
        """The id of the not-yet-placed item of ``rank`` (from 0)."""
        pos, step, rank = 0, self.top, rank + 1
        while step:
            nxt = pos + step
            if nxt <= self.n and self.tree[nxt] < rank:
                pos = nxt
                rank -= self.tree[nxt]
            step >>= 1
        return pos


def walk(
    data: bytes, n: int, neighbours: list[list[int]], version: int, points: np.ndarray | None, what: str
) -> list[int]:
    """bm 9.2 (version 1), 9.3 (versions 2-4) and, with ``points``, 9.4: a permutation seq[0..n-1]."""
    rc = RangeDecoder(data, what)
    placed = [False] * n
    seq: list[int] = []
    unplaced = Unplaced(n)
    jump = [small_model() for _ in range(20)]
    jctx = 0
    if version == 1:
        hit = [Model(2) for _ in range(3)]
        index = {m: Model(m) for m in range(1, 17)}
        back = Model(33)
    else:
        hit = [Model(2) for _ in range(9)]
        index_sets = [{m: Model(m) for m in range(1, 17)} for _ in range(3)]
        backs = [Model(33) for _ in range(3)]
        last = 2
        # touch: the two latest steps u' at which a neighbour of w was placed (bm 9.3)
        latest1 = [-1] * n
        latest2 = [-1] * n
    budget = 4096 * n + (1 << 26)  # bm 9.4 / rtb 8: items looked at by nearest jumps
    if points is not None:
        if not np.all(np.isfinite(points)):
            raise Corrupt(f"{what}: nearest jumps over points that are not finite")
        alive = np.ones(n, dtype=bool)

    def open_list(x: int) -> list[int]:
        if version == 1:
            out = []
            for w in neighbours[x]:
                if not placed[w]:
                    out.append(w)
                    if len(out) == 16:
                        break
            return out

        def touch(w: int) -> int:
            t = latest1[w]
            if t >= 0 and seq[t] == x:
                t = latest2[w]
            return t

        cands = [w for w in neighbours[x] if not placed[w]]
        cands.sort(key=lambda w: (-touch(w), w))
        return cands[:16]

    for u in range(n):
        item = -1
        how = 0
        c = open_list(seq[u - 1]) if u > 0 else []
        if c:
            if version == 1:
                h = rc.decode(hit[min(len(c), 3) - 1])
                if h:
                    item = c[rc.decode(index[len(c)])]
            else:
                h = rc.decode(hit[3 * last + min(len(c), 3) - 1])
                if h:
                    item = c[rc.decode((index_sets[0] if last == 0 else index_sets[1])[len(c)])]
        if item < 0:
            b = rc.decode(back if version == 1 else backs[last])
            if b < 32:
                k = b + 2
                c = open_list(seq[u - k]) if k <= u else []
                if not c:
                    raise Corrupt(f"{what}: back step {k} at item {u} names nothing")
                item = c[rc.decode((index if version == 1 else index_sets[2])[len(c)])]
                how = 1
            else:
                z = rc.small(jump[jctx])
                jctx = min(bits(z), 19)
                p = seq[u - 1] if u > 0 else 0
                how = 2
                if version == 1:
                    item = p + unzigzag(z)
                    if not 0 <= item < n or placed[item]:
                        raise Corrupt(f"{what}: jump to {item} at item {u}")
                elif points is None:
                    rank = unplaced.below(p) + unzigzag(z)
                    if not 0 <= rank < unplaced.count:
                        raise Corrupt(f"{what}: rank jump to {rank} of {unplaced.count} at item {u}")
                    item = unplaced.select(rank)
                else:  # 9.4 nearest jump: anchor seq[u-1] (item 0 when u = 0)
                    if z >= unplaced.count:
                        raise Corrupt(f"{what}: nearest jump {z} of {unplaced.count} at item {u}")
                    budget -= unplaced.count
                    if budget < 0:
                        raise Limits(f"{what}: nearest jumps look at more than 4096 n + 2^26 items")
                    ids = np.flatnonzero(alive)
                    delta = points[ids] - points[p]
                    with np.errstate(over="ignore"):
                        dist = (delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1]) + delta[:, 2] * delta[:, 2]
                    # L[z]: the z-th smallest distance, ties by increasing id (ids are increasing)
                    value = np.partition(dist, z)[z]
                    ties = np.flatnonzero(dist == value)
                    item = int(ids[ties[z - np.count_nonzero(dist < value)]])
        seq.append(item)
        placed[item] = True
        unplaced.remove(item)
        if points is not None:
            alive[item] = False
        if version != 1:
            last = how
            for w in neighbours[item]:
                latest2[w] = latest1[w]
                latest1[w] = u
    rc.finish()
    return seq


def vertex_neighbours(faces: np.ndarray, N: int) -> list[list[int]]:
    """bm 9.2: the distinct vertices other than v sharing a face with v, increasing."""
    sets: list[set[int]] = [set() for _ in range(N)]
    for a, b, c in faces.tolist():
        sets[a].update((b, c))
        sets[b].update((a, c))
        sets[c].update((a, b))
    return [sorted(s - {v}) for v, s in enumerate(sets)]


def face_neighbours(faces: np.ndarray) -> list[list[int]]:
    """bm 9.2: faces linked along the list of each corner pair (pairs with equal ends included)."""
    lists: dict[tuple[int, int], list[int]] = {}
    for f, (a, b, c) in enumerate(faces.tolist()):
        for x, y in ((a, b), (b, c), (c, a)):
            lists.setdefault((min(x, y), max(x, y)), []).append(f)
    sets: list[set[int]] = [set() for _ in range(len(faces))]
    for entries in lists.values():
        for i in range(len(entries) - 1):
            sets[entries[i]].add(entries[i + 1])
            sets[entries[i + 1]].add(entries[i])
    return [sorted(s - {f}) for f, s in enumerate(sets)]


def lexmin_rotation(face: list[int]) -> int:
    """bm 9 step 3: the rotation r of (h_r, h_r+1, h_r+2) that is lexicographically smallest."""
    rots = [(face[r], face[(r + 1) % 3], face[(r + 2) % 3]) for r in range(3)]
    return min(range(3), key=lambda r: (rots[r], r))


def copies_table(data: bytes, K: int, V_r: int) -> list[int]:
    """bm 5: zpacked[2K] (gap, primary) pairs -> copy_of[v], v's primary (-1: not a copy)."""
    pairs = read_zpacked(data, 2 * K, "MESH copies").tolist()
    copy_of = [-1] * V_r
    index = -1
    for i in range(K):
        gap, primary = pairs[2 * i], pairs[2 * i + 1]
        if gap > V_r:
            raise Corrupt("MESH copies: gap above V_r")
        index += gap + 1  # cumsum(gap + 1) - 1
        if index >= V_r or primary >= index:
            raise Corrupt("MESH copies: copy or primary out of range")
        copy_of[index] = primary
    if any(copy_of[p] >= 0 for p in copy_of if p >= 0):
        raise Corrupt("MESH copies: a primary is itself a copy")
    return copy_of


def order_section(
    data: bytes, order_size: int, version: int, flags: int, canon_pos: np.ndarray, canon_faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """bm 9: the input's order restored from the canonical mesh -> (positions, faces)."""
    N, F = len(canon_pos), len(canon_faces)
    canonical_faces = bool(flags & FLAG_CANONICAL_FACES)
    face_walk = bool(flags & FLAG_FACE_WALK)
    nearest_vertices = bool(flags & FLAG_NEAREST_VERTICES)
    nearest_faces = bool(flags & FLAG_NEAREST_FACES)
    r = Reader(data, "MESH order")
    face_size, vertex_size, rotation_size = r.u32(), r.u32(), r.u32()
    if face_size + vertex_size + rotation_size + 12 != order_size:
        raise Corrupt(f"MESH order: part sizes {face_size} + {vertex_size} + {rotation_size} + 12 != {order_size}")
    face_part, vertex_part, rotation_part = r.take(face_size), r.take(vertex_size), r.take(rotation_size)
    if canonical_faces:
        if face_size or rotation_size:
            raise Corrupt("MESH order: face or rotation part with canonical_faces")
        perm = np.arange(F)
    elif face_walk:
        points = None
        if nearest_faces:
            p = canon_pos[canon_faces]
            points = (p[:, 0] + p[:, 1]) + p[:, 2]
        perm = np.array(
            walk(face_part, F, face_neighbours(canon_faces), version, points, "MESH face walk"), dtype=np.int64
        )
    else:
        perm = permutation_from_deltas(read_ints(face_part, F, "MESH face order"), F, "MESH face order")
    G = canon_faces[perm].reshape(F, 3)

    def ranks_to_seq(part: bytes) -> np.ndarray:
        """bm 9 step 2: ints[N] ranks -> seq[u], the canonical vertex of output vertex u."""
        t = permutation_from_deltas(read_ints(part, N, "MESH vertex order"), N, "MESH vertex order")
        flat = G.reshape(-1)
        _, first = np.unique(flat, return_index=True)
        in_faces = np.unique(flat)
        by_rank = in_faces[np.argsort(first, kind="stable")]
        rest = np.setdiff1d(np.arange(N), in_faces)
        return np.concatenate([by_rank, rest]).astype(np.int64)[t]

    if version == 1 and not canonical_faces:
        seq = ranks_to_seq(vertex_part)
    else:  # bm 9.1
        if len(vertex_part) < 1:
            raise Truncated("MESH vertex order: no coding byte")
        coding = vertex_part[0]
        if coding == 0:
            seq = ranks_to_seq(vertex_part[1:])
        elif coding == 1:
            points = canon_pos if nearest_vertices else None
            seq = np.array(
                walk(vertex_part[1:], N, vertex_neighbours(canon_faces, N), version, points, "MESH vertex walk"),
                dtype=np.int64,
            )
        else:
            raise Corrupt(f"MESH vertex order: coding {coding}")
    if nearest_vertices and (version != 4 or vertex_part[0] != 1):
        raise Corrupt("MESH vertex order: nearest_vertices needs a vertex walk")
    out_id = np.empty(N, dtype=np.int64)
    out_id[seq] = np.arange(N)
    positions = canon_pos[seq]
    H = out_id[G]
    if canonical_faces:
        return positions, H
    return positions, rotations(rotation_part, H, version)


def rotations(data: bytes, H: np.ndarray, version: int) -> np.ndarray:
    """bm 9 step 3: output face i is rotation (s + m) mod 3 of H[i], m its smallest rotation."""
    N = int(H.max()) + 1 if H.size else 0
    F = len(H)
    if (len(data) == 0) != (F == 0):
        raise Corrupt("MESH rotations: the part MUST be empty exactly when F = 0")
    if F == 0:
        return H.reshape(0, 3)
    rc = RangeDecoder(data, "MESH rotations")
    rot = [Model(3) for _ in range(3 if version == 1 else 81)]
    seen = np.zeros(N, dtype=bool)  # vertices of H[j] for j < i - 1
    faces_out = np.empty((F, 3), dtype=np.int64)
    rows = H.tolist()
    p = 0
    for i, h in enumerate(rows):
        m = lexmin_rotation(h)
        if version == 1:
            s = rc.decode(rot[p])
        else:
            before = rows[i - 1] if i > 0 else ()
            t = [2 if h[(m + k) % 3] in before else (1 if seen[h[(m + k) % 3]] else 0) for k in range(3)]
            s = rc.decode(rot[3 * (t[0] + 3 * t[1] + 9 * t[2]) + p])
            if i > 0:
                seen[before] = True
        rr = (s + m) % 3
        faces_out[i] = (h[rr], h[(rr + 1) % 3], h[(rr + 2) % 3])
        p = s
    rc.finish()
    return faces_out


def decode_base_mesh(
    payload: bytes, max_vertices: int = MAX_VERTICES, max_faces: int = MAX_FACES
) -> tuple[np.ndarray, np.ndarray]:
    """bm 2-9: (positions float64 (N, 3), faces int64 (F, 3)) from one valence payload."""
    what = "MESH valence"
    if len(payload) < 92:
        raise Truncated(f"{what}: header of {len(payload)} bytes (92)")
    (version, flags, coordinate_bits, reserved, N, F, W, V, T, C, K, R, ox, oy, oz, step, *sizes) = struct.unpack_from(
        "<4B8I4d6I", payload, 0
    )
    # bm 2 header checks
    if not 1 <= version <= 4:
        raise UnsupportedVersion(f"{what}: base-mesh version {version}")
    keep_order = bool(flags & FLAG_KEEP_ORDER)
    lossless = bool(flags & FLAG_LOSSLESS)
    canonical_faces = bool(flags & FLAG_CANONICAL_FACES)
    face_walk = bool(flags & FLAG_FACE_WALK)
    nearest_vertices = bool(flags & FLAG_NEAREST_VERTICES)
    nearest_faces = bool(flags & FLAG_NEAREST_FACES)
    allowed = 0x3F if version == 4 else 0x0F
    if flags & ~allowed:
        raise Corrupt(f"{what}: flags {flags:#x}")
    if canonical_faces and not keep_order:
        raise Corrupt(f"{what}: canonical_faces without keep_order")
    if face_walk and not (keep_order and not canonical_faces and F > 0):
        raise Corrupt(f"{what}: face_walk needs keep_order, no canonical_faces and F > 0")
    if version == 4:
        if not (nearest_vertices or nearest_faces):
            raise Corrupt(f"{what}: version 4 without nearest_vertices or nearest_faces")
        if nearest_vertices and not keep_order:
            raise Corrupt(f"{what}: nearest_vertices without keep_order")
        if nearest_faces and not face_walk:
            raise Corrupt(f"{what}: nearest_faces without face_walk")
    if reserved != 0:
        raise Corrupt(f"{what}: reserved byte {reserved}")
    if N > max_vertices:
        raise Limits(f"{what}: vertex_count {N} above {max_vertices}")
    if F > max_faces:
        raise Limits(f"{what}: face_count {F} above {max_faces}")
    if N < 1 or not 1 <= W <= N:
        raise Corrupt(f"{what}: vertex_count {N}, welded_vertex_count {W}")
    if R > F:
        raise Corrupt(f"{what}: remainder_face_count {R} above face_count {F}")
    F_tg = F - R
    if T > 4 * F_tg or C > F_tg or V > 3 * F_tg + C or K > V:
        raise Limits(f"{what}: T = {T}, C = {C}, V = {V}, K = {K} above what F - R = {F_tg} allows")
    if (C > 0) != (F_tg > 0):
        raise Corrupt(f"{what}: component_count {C} with {F_tg} conquest faces")
    if lossless:
        if coordinate_bits != 32 or (ox, oy, oz, step) != (0.0, 0.0, 0.0, 0.0):
            raise Corrupt(f"{what}: lossless needs coordinate_bits 32, origin and step 0")
    else:
        if coordinate_bits > 62:
            raise Corrupt(f"{what}: coordinate_bits {coordinate_bits} above 62")
        if not (math.isfinite(step) and step > 0 and all(math.isfinite(o) for o in (ox, oy, oz))):
            raise Corrupt(f"{what}: grid step {step} or origin not finite and positive")
    conn_size, copies_size, rem_size, geo_size, welds_size, order_size = sizes
    if C == 0 and (conn_size or V or T):
        raise Corrupt(f"{what}: no components but connectivity_size {conn_size}, V {V}, T {T}")
    if (welds_size == 0) != (W == N):
        raise Corrupt(f"{what}: welds_size {welds_size} with W = {W}, N = {N}")
    if (order_size == 0) == keep_order:
        raise Corrupt(f"{what}: order_size {order_size} with keep_order {int(keep_order)}")
    total = 92 + sum(sizes)
    if len(payload) < total:
        raise Truncated(f"{what}: payload of {len(payload)} bytes, sections need {total}")
    if len(payload) > total:
        raise Corrupt(f"{what}: {len(payload) - total} bytes after the sections")
    parts = []
    pos = 92
    for size in sizes:
        parts.append(payload[pos : pos + size])
        pos += size
    conn_data, copies_data, rem_data, geo_data, welds_data, order_data = parts

    # bm 4 connectivity
    tg_faces, dummy = conquest(conn_data, V, T, C) if C else ([], [])
    real_id = []
    V_r = 0
    for d in dummy:
        real_id.append(-1 if d else V_r)
        V_r += 0 if d else 1
    conquest_faces = [[real_id[v] for v in face] for face in tg_faces]
    real_faces = [face for face in conquest_faces if min(face) >= 0]
    if len(real_faces) != F_tg:
        raise Corrupt(f"{what}: {len(real_faces)} faces without a dummy, F - R = {F_tg}")
    if K > V_r or V_r - K > W:
        raise Corrupt(f"{what}: copy_count {K} with {V_r} real vertices and W = {W}")

    # bm 5 copies
    copy_of = copies_table(copies_data, K, V_r)
    E = W - (V_r - K)
    welded_id = [0] * V_r
    rank = 0
    for v in range(V_r):
        if copy_of[v] < 0:
            welded_id[v] = rank
            rank += 1
    for v in range(V_r):
        if copy_of[v] >= 0:
            welded_id[v] = welded_id[copy_of[v]]

    # bm 6 remainder faces
    rem = unzigzag_array(read_zpacked(rem_data, 3 * R, "MESH remainder"))
    with np.errstate(over="ignore"):
        rem = np.cumsum(rem, dtype=np.int64)
    if R and (rem.min() < 0 or rem.max() >= W):
        raise Corrupt("MESH remainder: welded id out of range")
    welded_faces = [[welded_id[v] for v in face] for face in real_faces] + rem.reshape(R, 3).tolist()

    # bm 7 geometry over geometry ids: real vertices, then the E extras
    M = V_r + E
    coords = geometry(geo_data, conquest_faces, M, copy_of + [-1] * E, coordinate_bits, lossless)
    geometry_ids = [v for v in range(V_r) if copy_of[v] < 0] + list(range(V_r, M))
    q = np.array([coords[g] for g in geometry_ids], dtype=np.int64).reshape(W, 3)
    if lossless:
        bits32 = np.where(q >= 0, q, (-(q + 1)) | 0x80000000).astype(np.uint32)
        welded_pos = bits32.view(np.float32).astype(np.float64)
    else:
        welded_pos = np.array([ox, oy, oz]) + q.astype(np.float64) * step
        if not np.all(np.isfinite(welded_pos)):
            raise Corrupt("MESH geometry: position not finite")

    # bm 8 welds: the canonical mesh
    if W < N:
        if version >= 3:
            split, corner_copies = welds_v3(welds_data, welded_faces, W, N)
        else:
            split, corner_copies = welds_v1(welds_data, welded_faces, W, N)
        base = np.concatenate([[0], np.cumsum(split)[:-1]]).astype(np.int64)
        wf = np.array(welded_faces, dtype=np.int64).reshape(F, 3)
        canon_faces = base[wf] + np.array(corner_copies, dtype=np.int64).reshape(F, 3)
        canon_pos = np.repeat(welded_pos, split, axis=0)
    else:
        canon_faces = np.array(welded_faces, dtype=np.int64).reshape(F, 3)
        canon_pos = welded_pos
    if not keep_order:
        return canon_pos, canon_faces

    # bm 9 order
    return order_section(order_data, order_size, version, flags, canon_pos, canon_faces)


# ---------------------------------------------------------------------------------------------
# 4. Container framing (rtb 2, 3)
# ---------------------------------------------------------------------------------------------

MAGIC = b"\x89RTB\r\n\x1a\n"
FLAG_CRITICAL = 1
CODEC_RAW, CODEC_ZSTD = 0, 1


@dataclass
class Chunk:
    tag: bytes
    critical: bool
    codec: int
    payload: bytes  # after undoing the codec
    offset: int  # stream offset of the chunk header
    header_size: int
    stored_size: int

    @property
    def name(self) -> str:
        return self.tag.decode("latin-1")


class Framing:
    """Reads the file header, then one chunk at a time (rtb 3), checking sizes, CRC and codec."""

    def __init__(self, data: bytes):
        self.data = data
        self.decoded_total = 0
        if len(data) < 12:
            if data[: len(MAGIC)] != MAGIC[: len(data)]:
                raise RtbError("not an .rtb stream (bad magic)")
            raise Truncated(f"file header: {len(data)} of 12 bytes")
        if data[:8] != MAGIC:
            raise RtbError("not an .rtb stream (bad magic)")
        self.major, self.minor = struct.unpack_from("<HH", data, 8)
        if self.major != 1:
            raise UnsupportedVersion(f"file header: major version {self.major}")
        self.pos = 12

    def at_end(self) -> bool:
        return self.pos >= len(self.data)

    def next_chunk(self) -> Chunk:
        data, pos = self.data, self.pos
        if pos + 28 > len(data):
            raise Truncated(f"chunk header at offset {pos}: {len(data) - pos} of 28 bytes")
        tag = data[pos : pos + 4]
        header_size, flags, codec, payload_size, decoded_size, crc = struct.unpack_from("<HBBQQI", data, pos + 4)
        where = f"chunk {tag!r} at offset {pos}"
        if header_size < 28:
            raise Corrupt(f"{where}: header_size {header_size} below 28")
        # rtb 3: sizes against the limits before reading or allocating
        if payload_size > MAX_CHUNK_BYTES or decoded_size > MAX_CHUNK_BYTES:
            raise Limits(f"{where}: payload_size {payload_size} / decoded_size {decoded_size} above 2^30")
        end = pos + header_size + payload_size
        if end > len(data):
            raise Truncated(f"{where}: needs {end - pos} bytes, {len(data) - pos} left")
        stored = data[pos + header_size : end]
        check = zlib.crc32(data[pos + 28 : pos + header_size], zlib.crc32(data[pos : pos + 24]))
        check = zlib.crc32(stored, check)
        if check != crc:
            raise Checksum(f"{where}: CRC-32 {check:08x}, stored {crc:08x}")
        if flags & ~FLAG_CRITICAL:
            raise UnsupportedVersion(f"{where}: unknown flag bits {flags:#04x}")
        if codec == CODEC_RAW:
            if decoded_size != payload_size:
                raise Corrupt(f"{where}: codec 0 with decoded_size {decoded_size} != payload_size {payload_size}")
            payload = stored
        elif codec == CODEC_ZSTD:
            if self.decoded_total + decoded_size > MAX_TOTAL_DECODED:
                raise Limits(f"{where}: decoded bytes of all chunks above 2^34")
            payload = zstd_frame(stored, decoded_size, where)
        else:
            raise UnsupportedVersion(f"{where}: unknown codec {codec}")
        self.decoded_total += decoded_size
        if self.decoded_total > MAX_TOTAL_DECODED:
            raise Limits(f"{where}: decoded bytes of all chunks above 2^34")
        self.pos = end
        return Chunk(tag, bool(flags & FLAG_CRITICAL), codec, payload, pos, header_size, payload_size)


# ---------------------------------------------------------------------------------------------
# 5. Records (rtb 4)
# ---------------------------------------------------------------------------------------------


@dataclass
class Head:
    N: int
    F: int
    M: int | None  # None: unknown (0xFFFFFFFF)
    fps: float
    tol: float
    metric: int
    vertex_order: int
    sigma: int
    tau: int
    base_frame_index: int


def parse_head(payload: bytes) -> Head:
    """rtb 4.1."""
    if len(payload) != 36:
        raise Corrupt(f"HEAD: decoded_size {len(payload)}, MUST be 36")
    N, F, M, fps, tol, metric, vorder, sigma, tau, base_frame = struct.unpack("<IIIddBBBBI", payload)
    if N < 1:
        raise Corrupt("HEAD: vertex_count 0")
    if M == 0:
        raise Corrupt("HEAD: frame_count 0")
    if not (math.isfinite(fps) and fps > 0):
        raise Corrupt(f"HEAD: fps {fps}")
    if not (math.isfinite(tol) and tol >= 0):
        raise Corrupt(f"HEAD: tol {tol}")
    if metric not in (0, 1):
        raise UnsupportedVersion(f"HEAD: metric {metric}")
    if vorder not in (0, 1):
        raise UnsupportedVersion(f"HEAD: vertex_order {vorder}")
    known = None if M == 0xFFFFFFFF else M
    if N > MAX_VERTICES:
        raise Limits(f"HEAD: vertex_count {N} above 2^24")
    if F > MAX_FACES:
        raise Limits(f"HEAD: face_count {F} above 2^25")
    if known is not None:
        if known > MAX_FRAMES:
            raise Limits(f"HEAD: frame_count {known} above 2^20")
        if known * N * 12 > MAX_OUTPUT_BYTES:
            raise Limits(f"HEAD: output of {known} x {N} x 12 bytes above 2^32")
    return Head(N, F, known, fps, tol, metric, vorder, sigma, tau, base_frame)


def parse_mesh(payload: bytes, head: Head) -> tuple[np.ndarray, np.ndarray]:
    """rtb 4.2: base positions b (float64, N x 3) and faces (int64, F x 3)."""
    if len(payload) < 1:
        raise Corrupt("MESH: empty payload")
    codec = payload[0]
    N, F = head.N, head.F
    if codec == 0:
        if len(payload) - 1 != 12 * N + 12 * F:
            raise Corrupt(f"MESH raw: body of {len(payload) - 1} bytes, MUST be 12 N + 12 F = {12 * N + 12 * F}")
        pos = np.frombuffer(payload, dtype="<f4", count=3 * N, offset=1).reshape(N, 3)
        if not np.all(np.isfinite(pos)):
            raise Corrupt("MESH raw: position not finite")
        faces = np.frombuffer(payload, dtype="<u4", count=3 * F, offset=1 + 12 * N).reshape(F, 3)
        if F and int(faces.max()) >= N:
            raise Corrupt("MESH raw: vertex index >= N")
        return pos.astype(np.float64), faces.astype(np.int64)
    if codec == 1:
        pos, faces = decode_base_mesh(payload[1:], MAX_VERTICES, MAX_FACES)
        if len(pos) != N or len(faces) != F:
            raise Corrupt(f"MESH valence: {len(pos)} vertices and {len(faces)} faces, HEAD says {N} and {F}")
        return pos, faces
    raise UnsupportedVersion(f"MESH: mesh_codec {codec}")


class Graph:
    """rtb 4.4.1: edge neighbours and twin links of the base mesh, and its breadth-first order."""

    def __init__(self, base: np.ndarray, faces: np.ndarray):
        N = len(base)
        src = [faces[:, 0], faces[:, 1], faces[:, 1], faces[:, 2], faces[:, 2], faces[:, 0]]
        dst = [faces[:, 1], faces[:, 0], faces[:, 2], faces[:, 1], faces[:, 0], faces[:, 2]]
        # twin links: bit-identical float64 positions, consecutive indices within a group
        keys = np.ascontiguousarray(base).view(np.uint64).reshape(N, 3)
        sort = np.lexsort((np.arange(N), keys[:, 2], keys[:, 1], keys[:, 0]))
        same = np.all(keys[sort[1:]] == keys[sort[:-1]], axis=1)
        a, b = sort[:-1][same], sort[1:][same]
        src += [a, b]
        dst += [b, a]
        s = np.concatenate(src).astype(np.int64)
        d = np.concatenate(dst).astype(np.int64)
        keep = s != d
        pairs = np.unique(s[keep] * N + d[keep])
        s, d = pairs // N, pairs % N
        starts = np.searchsorted(s, np.arange(N + 1))
        dl = d.tolist()
        self.neighbours = [dl[starts[v] : starts[v + 1]] for v in range(N)]
        # breadth-first order
        visited = [False] * N
        order: list[int] = []
        for r in range(N):
            if visited[r]:
                continue
            visited[r] = True
            queue = [r]
            head = 0
            while head < len(queue):
                v = queue[head]
                head += 1
                order.append(v)
                for w in self.neighbours[v]:
                    if not visited[w]:
                        visited[w] = True
                        queue.append(w)
        self.order = order


@dataclass
class Labels:
    first_frame: int
    W: int
    P: int
    S: int
    label: np.ndarray  # int64, -1 for small vertices
    small: np.ndarray  # vertex of small index s


def parse_label_fields(payload: bytes, tag: str) -> tuple[Reader, int, int, int, int]:
    r = Reader(payload, tag)
    if len(payload) < 16:
        raise Corrupt(f"{tag}: payload of {len(payload)} bytes, shorter than its 16-byte head")
    return (r, *r.unpack("IIII"))


def check_labels(
    tag: str, first: int, W: int, P: int, S: int, stored: np.ndarray, N: int, M: int | None, expected_first: int
) -> Labels:
    """rtb 4.4 rules, shared by LABL and LABM."""
    if first != expected_first:
        raise Corrupt(f"{tag}: first_frame {first}, expected {expected_first}")
    if W < 1:
        raise Corrupt(f"{tag}: window_frame_count 0")
    if M is not None and first + W > M:
        raise Corrupt(f"{tag}: window ends at {first + W}, past frame_count {M}")
    if first + W > MAX_FRAMES:
        raise Limits(f"{tag}: window ends at {first + W}, above 2^20 frames")
    if M is None and (first + W) * N * 12 > MAX_OUTPUT_BYTES:
        raise Limits(f"{tag}: output up to frame {first + W} above 2^32 bytes")
    if len(stored) and int(stored.max()) > P:
        raise Corrupt(f"{tag}: stored label above piece_count {P}")
    label = stored.astype(np.int64) - 1
    if int(np.count_nonzero(label < 0)) != S:
        raise Corrupt(f"{tag}: {int(np.count_nonzero(label < 0))} small vertices, small_count {S}")
    if P and np.count_nonzero(np.bincount(label[label >= 0], minlength=P)) != P:
        raise Corrupt(f"{tag}: a piece without vertices")
    return Labels(first, W, P, S, label, np.flatnonzero(label < 0))


def parse_labl(payload: bytes, N: int, M: int | None, expected_first: int) -> Labels:
    """rtb 4.4."""
    r, first, W, P, S = parse_label_fields(payload, "LABL")
    if P > N or S > N:
        raise Corrupt(f"LABL: piece_count {P} or small_count {S} above N")
    stored = read_packed(r, N, "LABL labels")
    r.expect_end()
    return check_labels("LABL", first, W, P, S, stored, N, M, expected_first)


def parse_labm(payload: bytes, N: int, M: int | None, expected_first: int, graph: Graph) -> Labels:
    """rtb 4.4.1: the labels range-coded over the graph."""
    _r, first, W, P, S = parse_label_fields(payload, "LABM")
    if P > N or S > N:
        raise Corrupt(f"LABM: piece_count {P} or small_count {S} above N")
    rc = RangeDecoder(payload[16:], "LABM")
    run = uint_model()
    rank = [Model(4), Model(4)]
    n = bits(P)
    left = -1
    s = [-1] * N  # stored labels; -1: not decoded yet
    for i, v in enumerate(graph.order):
        counts: dict[int, int] = {}
        for u in graph.neighbours[v]:
            if s[u] >= 0:
                counts[s[u]] = counts.get(s[u], 0) + 1
        if not counts:  # step 1
            value = rc.raw(n)
        elif len(counts) == 1:  # step 2
            (c,) = counts
            if left < 0:
                left = rc.uint(run)
                if left > N - i:
                    raise Corrupt(f"LABM: run of {left} past the last vertex")
            if left > 0:
                value = c
                left -= 1
            else:
                value = rc.raw(n)
                left = -1
        else:  # step 3
            ranked = sorted(counts, key=lambda c: (-counts[c], c))
            x = 0 if counts[ranked[0]] > counts[ranked[1]] else 1
            r = rc.decode(rank[x])
            if r <= 2:
                if r >= len(ranked):
                    raise Corrupt(f"LABM: rank {r} of {len(ranked)} labels")
                value = ranked[r]
            else:
                value = rc.raw(n)
        if value > P:
            raise Corrupt(f"LABM: stored label {value} above piece_count {P}")
        s[v] = value
    if left > 0:
        raise Corrupt("LABM: a run past the last vertex")
    rc.finish()
    return check_labels("LABM", first, W, P, S, np.array(s, dtype=np.int64), N, M, expected_first)


@dataclass
class Table:
    """A decoded RTTB / RTTC chunk (rtb 4.5): the steps and every key's six integers."""

    qt: float
    qr: np.ndarray  # (P,)
    interpolation: int
    piece: np.ndarray  # (K,) the keys, sorted by piece then frame
    frame: np.ndarray  # (K,)
    value: np.ndarray  # (K, 6) int64


def parse_table(payload: bytes, tag: str, labels: Labels) -> Table:
    """rtb 4.5 (RTTB) and 4.5.1 (RTTC)."""
    r = Reader(payload, tag)
    P, K = r.u32(), r.u32()
    qt = r.f64()
    order, B, interp = r.unpack("BHB")
    W = labels.W
    if P != labels.P:
        raise Corrupt(f"{tag}: piece_count {P}, the window's is {labels.P}")
    if not (math.isfinite(qt) and qt > 0):
        raise Corrupt(f"{tag}: translation_step {qt}")
    if order not in (1, 2):
        raise Corrupt(f"{tag}: predictor_order {order}")
    if B == 0:
        raise Corrupt(f"{tag}: block_frame_count 0")
    if interp not in (0, 1):
        raise UnsupportedVersion(f"{tag}: key_interpolation {interp}")
    if tag == "RTTB":
        qr = np.frombuffer(r.take(8 * P), dtype="<f8").astype(np.float64)
    else:  # 4.5.1: qr = qt * ldexp(256 + m, e - 136), one float64 multiplication
        codes = np.frombuffer(r.take(2 * P), dtype="<u2").astype(np.int64)
        with np.errstate(over="ignore", under="ignore"):
            qr = qt * np.ldexp((256 + (codes & 255)).astype(np.float64), (codes >> 8) - 136)
    if not np.all(np.isfinite(qr) & (qr > 0)):
        raise Corrupt(f"{tag}: rotation step not finite and positive")
    ref = read_packed(r, P, f"{tag} references").astype(np.int64) - 1
    if P and int(ref.max()) >= P:
        raise Corrupt(f"{tag}: stored reference above piece_count")
    # reference chains: no self-reference, no loop, at most 8 links (depth)
    depth = np.zeros(P, dtype=np.int64)
    for p in range(P):
        d, q = 0, p
        while ref[q] >= 0:
            q = int(ref[q])
            d += 1
            if q == p or d > 8:
                raise Corrupt(f"{tag}: translation references of piece {p} loop or chain over 8 links")
        depth[p] = d

    # blocks
    data = payload
    pos = r.pos
    keys_piece, keys_frame, keys_block, stored = [], [], [], []
    nblocks = -(-W // B)
    total = 0
    for i in range(nblocks):
        lo, hi = i * B, min(i * B + B, W)
        change = np.arange(max(lo, 1), hi)
        n = len(change)
        nbytes = (P * n + 7) // 8
        if pos + nbytes > len(data):
            raise Truncated(f"{tag}: block {i} change mask cut short")
        mask = np.unpackbits(np.frombuffer(data, np.uint8, nbytes, pos), bitorder="little")[: P * n].reshape(P, n)
        pos += nbytes
        bp, bj = np.nonzero(mask)  # piece-major: by piece, then frame
        if i == 0:  # the P keys at frame 0 come first in their piece
            bp = np.concatenate([np.arange(P), bp])
            bf = np.concatenate([np.zeros(P, dtype=np.int64), change[bj]])
            o = np.lexsort((bf, bp))
            bp, bf = bp[o], bf[o]
        else:
            bf = change[bj]
        k = len(bp)
        total += k
        if total > K:
            raise Corrupt(f"{tag}: change masks hold more than key_count {K} keys")
        res, pos = read_varints(data, pos, 6 * k, f"{tag} block {i}")
        keys_piece.append(bp)
        keys_frame.append(bf)
        keys_block.append(np.full(k, i))
        stored.append(res.reshape(6, k).T)
    if pos != len(data):
        raise Corrupt(f"{tag}: {len(data) - pos} bytes after the last block")
    if total != K:
        raise Corrupt(f"{tag}: {total} keys, key_count {K}")
    piece = np.concatenate(keys_piece).astype(np.int64) if nblocks else np.zeros(0, np.int64)
    frame = np.concatenate(keys_frame).astype(np.int64) if nblocks else np.zeros(0, np.int64)
    block = np.concatenate(keys_block).astype(np.int64) if nblocks else np.zeros(0, np.int64)
    res = np.concatenate(stored) if nblocks else np.zeros((0, 6), np.int64)
    o = np.lexsort((frame, piece))
    piece, frame, block, res = piece[o], frame[o], block[o], res[o].copy()

    # undo translation references, depth 1 first (a reference key has the same frame)
    code = piece * W + frame
    with np.errstate(over="ignore"):
        for d in range(1, 9):
            sel = np.flatnonzero(depth[piece] == d)
            if not len(sel):
                continue
            target = ref[piece[sel]] * W + frame[sel]
            at = np.searchsorted(code, target)
            at = np.minimum(at, len(code) - 1)
            hit = code[at] == target
            res[sel[hit], 3:] += res[at[hit], 3:]
    # undo the prediction along each piece's keys (64-bit wrap-around)
    start = np.searchsorted(piece, np.arange(P))  # first key of each piece
    first = np.zeros(len(piece), dtype=bool)
    first[start] = True
    if order == 1:  # value[i] = value[i-1] + res[i]
        value = segmented_cumsum(res, first)
    else:  # value[i] = 2 value[i-1] - value[i-2] + res[i]: the steps are sums of res[1..i]
        steps = res.copy()
        steps[first] = 0
        with np.errstate(over="ignore"):
            value = segmented_cumsum(segmented_cumsum(steps, first), first) + res[start][np.cumsum(first) - 1]
    if interp == 1:  # a piece's next key starts in the same block or the next
        nxt = np.flatnonzero(~first[1:]) + 1
        if np.any(block[nxt] - block[nxt - 1] > 1):
            raise Corrupt(f"{tag}: linear keys more than one block apart")
    # finite rotations and translations of every key
    with np.errstate(over="ignore", invalid="ignore"):
        fv = value.astype(np.float64)
        if not (np.all(np.isfinite(qr[piece][:, None] * fv[:, :3])) and np.all(np.isfinite(qt * fv[:, 3:]))):
            raise Corrupt(f"{tag}: a key's rotation or translation is not finite")
    return Table(qt, qr, interp, piece, frame, value)


def segmented_cumsum(x: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Inclusive prefix sums along axis 0 restarting where ``first`` is set (int64, wrapping)."""
    with np.errstate(over="ignore"):
        cs = np.cumsum(x, axis=0, dtype=np.int64)
        seg = np.cumsum(first) - 1
        starts = np.flatnonzero(first)
        offset = cs[starts] - x[starts]
        return cs - offset[seg]


def transforms(table: Table, W: int, P: int) -> tuple[np.ndarray, np.ndarray]:
    """rtb 4.5: per window frame and piece, R (W, P, 3, 3) and t (W, P, 3), float64."""
    f = np.arange(W)
    code = table.piece * W + table.frame
    idx = np.searchsorted(code, np.arange(P)[None, :] * W + f[:, None], side="right") - 1  # key in force
    v = table.value[idx].astype(np.float64)  # (W, P, 6)
    if table.interpolation == 1:
        nxt = np.minimum(idx + 1, len(code) - 1)
        has_next = (nxt != idx) & (table.piece[nxt] == table.piece[idx])
        fa = table.frame[idx].astype(np.float64)
        fb = table.frame[nxt].astype(np.float64)
        vb = table.value[nxt].astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = (f[:, None].astype(np.float64) - fa) / (fb - fa)
            x = v + (vb - v) * w[..., None]
        v = np.where(has_next[..., None], x, v)
    r = table.qr[None, :, None] * v[..., :3]
    t = table.qt * v[..., 3:]
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
        raise Corrupt("transform table: an interpolated rotation or translation is not finite")
    return rodrigues(r), t


def rodrigues(r: np.ndarray) -> np.ndarray:
    """rtb 4.5: R = I + A K + B K^2, in the reference's order of float64 operations."""
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    theta2 = (x * x + y * y) + z * z
    theta = np.sqrt(theta2)
    small = theta < 1e-8
    with np.errstate(invalid="ignore", divide="ignore"):
        A = np.where(small, 1 - theta2 / 6, np.sin(theta) / theta)
        B = np.where(small, 0.5 - theta2 / 24, (1 - np.cos(theta)) / (theta * theta))
    R = np.empty(r.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - B * (y * y + z * z)
    R[..., 0, 1] = B * (x * y) - A * z
    R[..., 0, 2] = B * (x * z) + A * y
    R[..., 1, 0] = B * (x * y) + A * z
    R[..., 1, 1] = 1 - B * (x * x + z * z)
    R[..., 1, 2] = B * (y * z) - A * x
    R[..., 2, 0] = B * (x * z) - A * y
    R[..., 2, 1] = B * (y * z) + A * x
    R[..., 2, 2] = 1 - B * (x * x + y * y)
    return R


@dataclass
class Small:
    """A decoded SMAL chunk (rtb 4.6): predictors and the accumulated integers a[f][s]."""

    coding: int
    qs: float
    ref: np.ndarray  # (S,) int64
    ref2: np.ndarray  # (S,)
    k: np.ndarray  # (S,)
    a: np.ndarray  # (W, S, 3) int64


def check_predictors(ref: np.ndarray, ref2: np.ndarray, k: np.ndarray, P: int, coding: int, what: str) -> None:
    """rtb 4.6 rules on references, second references and blend weights."""
    if coding == 1 and (np.any(ref >= 0) or np.any(ref2 >= 0)):
        raise Corrupt(f"{what}: coding 1 with references")
    if np.any(ref >= P) or np.any(ref2 >= P):
        raise Corrupt(f"{what}: reference above piece_count")
    blended = ref2 >= 0
    if np.any(blended & ((ref < 0) | (ref2 == ref))):
        raise Corrupt(f"{what}: second reference without a different first one")
    if np.any(blended & ((k < 1) | (k > 15))) or np.any(~blended & (k != 0)):
        raise Corrupt(f"{what}: blend weight out of range")


def packed_predictors(r: Reader, S: int, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ref = read_packed(r, S, what).astype(np.int64) - 1
    ref2 = read_packed(r, S, what).astype(np.int64) - 1
    k = read_packed(r, S, what).astype(np.int64)
    return ref, ref2, k


def coded_predictors(data: bytes, labels: Labels, graph: Graph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rtb 4.6.2: ref, ref2 and k range-coded over the base mesh's graph."""
    what = "SMAL predictors"
    rc = RangeDecoder(data, what)
    first = [Model(5) for _ in range(5)]
    second = [Model(6) for _ in range(25)]
    weight = [Model(15) for _ in range(16)]
    P = labels.P
    n = bits(P)
    label = labels.label.tolist()
    S = labels.S
    small_index = {int(v): s for s, v in enumerate(labels.small)}
    ref, ref2, kk = [-1] * S, [-1] * S, [0] * S
    coded = [False] * len(label)

    def ranking(values: list[int]) -> list[int]:
        counts: dict[int, int] = {}
        for x in values:
            counts[x] = counts.get(x, 0) + 1
        return sorted(counts, key=lambda c: (-counts[c], c))[:4]

    for v in graph.order:
        if label[v] >= 0:
            continue
        s = small_index[v]
        nb = graph.neighbours[v]
        # step 1: first candidates
        values = []
        for u in nb:
            if label[u] >= 0:
                values.append(label[u])
            elif coded[u] and ref[small_index[u]] >= 0:
                values.append(ref[small_index[u]])
        a = ranking(values)
        c = len(a)
        f = rc.decode(first[c])
        if f < c:
            r1 = a[f]
        elif f == 4:
            r1 = rc.raw(n) - 1
            if r1 >= P:
                raise Corrupt(f"{what}: escaped reference {r1} >= P")
        else:
            raise Corrupt(f"{what}: first symbol {f} with {c} candidates")
        r2, k = -1, 0
        if r1 >= 0:
            # step 2: second candidates
            values = []
            for u in nb:
                if label[u] >= 0:
                    if label[u] != r1:
                        values.append(label[u])
                elif coded[u]:
                    su = small_index[u]
                    for x in (ref[su], ref2[su]):
                        if x >= 0 and x != r1:
                            values.append(x)
            b = ranking(values)
            d = len(b)
            g = rc.decode(second[5 * d + f])
            if g == 0:
                r2 = -1
            elif g <= d:
                r2 = b[g - 1]
            elif g == 5:
                r2 = rc.raw(n) - 1
                if r2 >= P or r2 == r1:
                    raise Corrupt(f"{what}: escaped second reference {r2}")
            else:
                raise Corrupt(f"{what}: second symbol {g} with {d} candidates")
            # step 3: weight, in the context of a coded neighbour blending the same pair
            if r2 >= 0:
                ctx = 0
                for u in nb:
                    if label[u] < 0 and coded[u]:
                        su = small_index[u]
                        if ref[su] == r1 and ref2[su] == r2:
                            ctx = kk[su]
                            break
                k = rc.decode(weight[ctx]) + 1
        ref[s], ref2[s], kk[s] = r1, r2, k
        coded[v] = True
    rc.finish()
    return np.array(ref, np.int64), np.array(ref2, np.int64), np.array(kk, np.int64)


def distribute_rows(bitmaps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """rtb 4.6: rows of component-major deltas for the set bits -> dense deltas (W, S, 3)."""
    W, S = bitmaps.shape
    deltas = np.zeros((W, S, 3), dtype=np.int64)
    rows, cols = np.nonzero(bitmaps)
    counts = bitmaps.sum(axis=1).astype(np.int64)
    row_start = np.concatenate([[0], np.cumsum(counts)[:-1]])  # in changed vertices
    j = np.arange(len(rows)) - row_start[rows]
    for comp in range(3):
        deltas[rows, cols, comp] = values[3 * row_start[rows] + comp * counts[rows] + j]
    return deltas


def parse_small(payload: bytes, labels: Labels, graph_of) -> Small:
    """rtb 4.6, 4.6.1, 4.6.2."""
    what = "SMAL"
    r = Reader(payload, what)
    coding = r.u8()
    S, W = r.u32(), r.u32()
    qs = r.f64()
    if coding not in (0, 1, 2, 3):
        raise UnsupportedVersion(f"{what}: coding {coding}")
    if S != labels.S or W != labels.W:
        raise Corrupt(f"{what}: small_count {S} / frame_count {W}, the window's are {labels.S} / {labels.W}")
    if coding != 1 and not (math.isfinite(qs) and qs > 0):
        raise Corrupt(f"{what}: step {qs}")
    nb = (S + 7) // 8
    if coding in (0, 1):
        ref, ref2, k = packed_predictors(r, S, what)
        check_predictors(ref, ref2, k, labels.P, coding, what)
        if W * nb > r.left():  # the W bitmaps alone, before allocating anything per row
            raise Truncated(f"{what}: {r.left()} bytes left for {W} rows of {nb}-byte bitmaps")
        bitmaps = np.zeros((W, S), dtype=bool)
        parts = []
        pos = r.pos
        for f in range(W):
            if pos + nb > len(payload):
                raise Truncated(f"{what}: row {f} bitmap cut short")
            bm = np.unpackbits(np.frombuffer(payload, np.uint8, nb, pos), bitorder="little")[:S].astype(bool)
            pos += nb
            bitmaps[f] = bm
            vals, pos = read_varints(payload, pos, 3 * int(bm.sum()), f"{what} row {f}")
            parts.append(vals)
        if pos != len(payload):
            raise Corrupt(f"{what}: {len(payload) - pos} bytes after the last row")
        values = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    else:
        psize, bsize, dsize = r.u32(), r.u32(), r.u32()
        if 29 + psize + bsize + dsize != len(payload):
            raise Corrupt(f"{what}: section sizes {psize} + {bsize} + {dsize} + 29 != payload {len(payload)}")
        pdata, bdata, ddata = r.take(psize), r.take(bsize), r.take(dsize)
        if coding == 2:
            declared = zstd_declared(pdata, f"{what} predictors")
            if not 3 * (1 + S) <= declared <= 3 * (1 + 8 * S):
                raise Corrupt(f"{what}: predictors section declares {declared} bytes")
            pr = Reader(zstd_frame(pdata, declared, f"{what} predictors"), f"{what} predictors")
            ref, ref2, k = packed_predictors(pr, S, f"{what} predictors")
            pr.expect_end()
        else:
            ref, ref2, k = coded_predictors(pdata, labels, graph_of())
        check_predictors(ref, ref2, k, labels.P, coding, what)
        if zstd_declared(bdata, f"{what} bitmaps") != W * nb:
            raise Corrupt(f"{what}: bitmaps section does not declare W ceil(S/8) bytes")
        bits_ = np.frombuffer(zstd_frame(bdata, W * nb, f"{what} bitmaps"), np.uint8).reshape(W, nb)
        bitmaps = np.unpackbits(bits_, axis=1, bitorder="little")[:, :S].astype(bool)
        declared = zstd_declared(ddata, f"{what} deltas")
        if not 0 <= declared <= 30 * S * W:
            raise Corrupt(f"{what}: deltas section declares {declared} bytes")
        deltas = zstd_frame(ddata, declared, f"{what} deltas")
        values, end = read_varints(deltas, 0, 3 * int(bitmaps.sum()), f"{what} deltas")
        if end != len(deltas):
            raise Corrupt(f"{what}: {len(deltas) - end} bytes after the last delta")
    with np.errstate(over="ignore"):
        a = np.cumsum(distribute_rows(bitmaps, values), axis=0, dtype=np.int64)  # a[f] = a[f-1] + row[f]
    return Small(coding, qs, ref, ref2, k, a)


def zstd_declared(data: bytes, what: str) -> int:
    """The content size a zstd frame header declares (rtb 4.6.1: checked before decoding)."""
    try:
        size = zstandard.get_frame_parameters(data).content_size
    except zstandard.ZstdError as exc:
        raise Corrupt(f"{what}: not a zstd frame ({exc})") from None
    if size in (zstandard.CONTENTSIZE_UNKNOWN, zstandard.CONTENTSIZE_ERROR):
        raise Corrupt(f"{what}: zstd frame without a content size")
    return size


# ---------------------------------------------------------------------------------------------
# 6. Window reconstruction (rtb 5) and smoothing (rtb 6)
# ---------------------------------------------------------------------------------------------


def pivots(base: np.ndarray, label: np.ndarray, P: int) -> np.ndarray:
    """rtb 5: c[p], the mean of b[j] over piece p, summed in increasing j (bincount adds in order)."""
    inside = label >= 0
    lab = label[inside]
    counts = np.bincount(lab, minlength=P).astype(np.float64)
    sums = np.stack([np.bincount(lab, weights=base[inside, a], minlength=P) for a in range(3)], axis=1)
    return sums / counts[:, None] if P else np.zeros((0, 3))


def move(R: np.ndarray, t: np.ndarray, c: np.ndarray, piece: np.ndarray, x: np.ndarray) -> np.ndarray:
    """M_p(x) = R (x - c[p]) + c[p] + t of one frame (rtb 4.5, 5), per coordinate i:
    ((R[i,0] d0 + R[i,1] d1) + R[i,2] d2) + (c[p] + t) with d = x - c[p].

    rtb 5 lets decoders order these float64 additions as they like (one float32 ulp apart at
    worst). This order, with c + t added as one term, is the one that agrees with rtcodec's
    output bit for bit where the order matters (large pivots); ((R d) + c) + t does not."""
    d = x - c[piece]
    Rp = R[piece]
    y = (Rp[:, :, 0] * d[:, 0:1] + Rp[:, :, 1] * d[:, 1:2]) + Rp[:, :, 2] * d[:, 2:3]
    return y + (c[piece] + t[piece])


def reconstruct(base: np.ndarray, labels: Labels, table: Table, small: Small | None) -> np.ndarray:
    """rtb 5: the window's W frames, float32 (W, N, 3)."""
    W, P = labels.W, labels.P
    label = labels.label
    c = pivots(base, label, P)
    R, t = transforms(table, W, P)
    out = np.empty((W, len(base), 3), dtype=np.float32)
    in_piece = np.flatnonzero(label >= 0)
    lp = label[in_piece]
    sv = labels.small
    if small is not None and small.coding != 1:
        qa = small.qs * small.a.astype(np.float64)
        one = np.flatnonzero(small.ref >= 0)
        blend = np.flatnonzero(small.ref2 >= 0)
        w = small.k[blend].astype(np.float64) / 16
    for f in range(W):
        out[f, in_piece] = move(R[f], t[f], c, lp, base[in_piece])
        if small is None or not len(sv):
            continue
        if small.coding == 1:  # the low 32 bits are the float32 bit patterns
            out[f, sv] = (small.a[f] & 0xFFFFFFFF).astype(np.uint32).view(np.float32)
            continue
        pred = base[sv].copy()
        pred[one] = move(R[f], t[f], c, small.ref[one], base[sv[one]])
        if len(blend):
            mp = move(R[f], t[f], c, small.ref[blend], base[sv[blend]])
            mq = move(R[f], t[f], c, small.ref2[blend], base[sv[blend]])
            pred[blend] = w[:, None] * mp + (1 - w)[:, None] * mq
        out[f, sv] = pred + qa[f]
    return out


def smooth(frames: np.ndarray, base: np.ndarray, faces: np.ndarray, sigma: int, tau: int) -> np.ndarray:
    """rtb 6: the temporal mean over [i - tau, i + tau] first, then the mean over each vertex's ring
    (vertices within sigma face edges), all in float64, rounded to float32 once."""
    M, N = frames.shape[:2]
    ring = factor = None
    if sigma > 0:
        nb: list[set[int]] = [set() for _ in range(N)]
        for a, b, c in faces.tolist():
            for x, y in ((a, b), (b, c), (c, a)):
                if x != y:
                    nb[x].add(y)
                    nb[y].add(x)
        rings = []
        for j in range(N):
            members, frontier = {j}, {j}
            for _ in range(sigma):
                frontier = {y for x in frontier for y in nb[x]} - members
                members |= frontier
            rings.append(sorted(members))
        # rings padded to one length; a padded term adds +0.0, which leaves a sum started at +0.0 as is
        # (a sum of float64 terms from +0.0 is never -0.0)
        width = max(len(r) for r in rings)
        ring = np.zeros((N, width), dtype=np.int64)
        factor = np.zeros((N, width))
        for j, r in enumerate(rings):
            ring[j, : len(r)] = r
            factor[j, : len(r)] = 1 / len(r)
    out = np.empty_like(frames)
    for i in range(M):
        lo, hi = max(0, i - tau), min(M - 1, i + tau)
        U = frames[lo].astype(np.float64)
        for k in range(lo + 1, hi + 1):  # left to right
            U = U + frames[k].astype(np.float64)
        D = U / (hi - lo + 1) - base
        if ring is not None:  # each coordinate of R D: 0.0 + the terms (1 / |ring|) * D[l], l increasing
            RD = np.zeros_like(D)
            for col in range(ring.shape[1]):
                term = factor[:, col : col + 1] * D[ring[:, col]]
                RD = RD + np.where(factor[:, col : col + 1] > 0, term, 0.0)
            D = RD
        out[i] = (base + D).astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------------
# 7. Decoding a stream, and the command line
# ---------------------------------------------------------------------------------------------

KNOWN = {b"HEAD", b"META", b"TIME", b"MESH", b"LABL", b"LABM", b"RTTB", b"RTTC", b"SMAL", b"FIDX", b"END "}


def decode(
    data: bytes, smooth_frames: bool = False, sigma: int | None = None, tau: int | None = None
) -> dict[str, np.ndarray]:
    """Decode a whole .rtb stream: ``vertices`` float32 (M, N, 3), ``faces`` int32 (F, 3), ``fps``,
    ``start_time`` where the stream has a TIME chunk, and with ``smooth_frames`` ``smoothed_vertices`` (HEAD's sigma and
    tau unless given). Raises RtbError."""
    framing = Framing(bytes(data))
    head: Head | None = None
    base = faces = None
    graph: Graph | None = None
    windows: list[tuple[int, int, int]] = []  # (first_frame, frame_count, label chunk offset)
    frames: list[np.ndarray] = []
    group: list = []  # the open window group: [labels, table]
    fidx_offset = 0
    fidx: list[tuple[int, int, int]] | None = None
    start_time: float | None = None

    def graph_of() -> Graph:
        nonlocal graph
        if graph is None:
            graph = Graph(base, faces)
        return graph

    def close_group() -> None:
        labels, table = group[0], group[1]
        small = group[2] if len(group) > 2 else None
        with np.errstate(over="ignore", invalid="ignore"):  # huge outputs round to +-inf: valid
            frames.append(reconstruct(base, labels, table, small))
        group.clear()

    while True:
        if framing.at_end():
            raise Truncated("the stream ends before END")
        chunk = framing.next_chunk()
        tag, name = chunk.tag, chunk.name
        where = f"{name} at offset {chunk.offset}"
        if head is None:
            if tag != b"HEAD":
                raise Corrupt(f"chunk out of order: {where} before HEAD")
            head = parse_head(chunk.payload)
            continue
        if tag not in KNOWN:
            if chunk.critical:
                raise UnsupportedVersion(f"unknown critical chunk {where}")
            if group:
                raise Corrupt(f"chunk out of order: unknown chunk {where} inside a window group")
            continue
        if tag == b"META":
            if len(chunk.payload) > MAX_META_BYTES:
                raise Limits(f"{where}: above 2^20 bytes")
            try:
                meta = json.loads(chunk.payload.decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                raise Corrupt(f"{where}: not UTF-8 JSON") from None
            if not isinstance(meta, dict):
                raise Corrupt(f"{where}: not a JSON object")
            continue
        if tag == b"TIME":
            if base is not None or start_time is not None:
                raise Corrupt(f"chunk out of order: {where} (TIME comes at most once, before MESH)")
            if len(chunk.payload) != 8:
                raise Corrupt(f"{where}: {len(chunk.payload)} bytes, TIME holds 8")
            (start_time,) = struct.unpack("<d", chunk.payload)
            if not math.isfinite(start_time):
                raise Corrupt(f"{where}: start_time {start_time} is not finite")
            continue
        # a window group: label chunk, table chunk, SMAL exactly when S > 0
        if group:
            labels = group[0]
            if len(group) == 1:
                if tag not in (b"RTTB", b"RTTC"):
                    raise Corrupt(f"chunk out of order: {where} where the window's table belongs")
                group.append(parse_table(chunk.payload, name, labels))
                if labels.S == 0:
                    close_group()
                continue
            if tag != b"SMAL":
                raise Corrupt(f"chunk out of order: {where} where the window's SMAL belongs")
            group.append(parse_small(chunk.payload, labels, graph_of))
            close_group()
            continue
        if tag == b"HEAD":
            raise Corrupt(f"chunk out of order: a second HEAD at offset {chunk.offset}")
        if tag == b"MESH":
            if base is not None:
                raise Corrupt(f"chunk out of order: a second MESH at offset {chunk.offset}")
            base, faces = parse_mesh(chunk.payload, head)
            continue
        if tag in (b"LABL", b"LABM"):
            if base is None:
                raise Corrupt(f"chunk out of order: {where} before MESH")
            if fidx is not None:
                raise Corrupt(f"chunk out of order: {where} after FIDX")
            first = windows[-1][0] + windows[-1][1] if windows else 0
            if tag == b"LABL":
                labels = parse_labl(chunk.payload, head.N, head.M, first)
            else:
                labels = parse_labm(chunk.payload, head.N, head.M, first, graph_of())
            windows.append((labels.first_frame, labels.W, chunk.offset))
            group.append(labels)
            continue
        if tag == b"FIDX":
            if not windows or fidx is not None:
                raise Corrupt(f"chunk out of order: {where}")
            fidx = parse_fidx(chunk.payload, where)
            if fidx != windows:
                raise Corrupt(f"{where}: does not match the windows {windows}")
            fidx_offset = chunk.offset
            continue
        if tag == b"END ":
            if not windows:
                raise Corrupt(f"chunk out of order: END without a window at offset {chunk.offset}")
            if chunk.header_size != 28 or chunk.codec != CODEC_RAW or len(chunk.payload) != 16:
                raise Corrupt(f"{where}: END MUST be a 28-byte header, codec 0, and 16 bytes")
            total, count, offset = struct.unpack("<IIQ", chunk.payload)
            frames_seen = windows[-1][0] + windows[-1][1]
            if total != frames_seen or (head.M is not None and total != head.M):
                raise Corrupt(f"{where}: frame_count {total}, windows hold {frames_seen}, HEAD says {head.M}")
            if count != len(windows):
                raise Corrupt(f"{where}: window_count {count}, the stream has {len(windows)}")
            if offset != fidx_offset:
                raise Corrupt(f"{where}: frame_index_offset {offset}, FIDX is at {fidx_offset}")
            if not framing.at_end():
                raise Corrupt(f"{len(data) - framing.pos} bytes after END")
            break
        raise Corrupt(f"chunk out of order: {where}")  # RTTB/RTTC/SMAL outside a group

    vertices = np.concatenate(frames, axis=0)
    out = {"vertices": vertices, "faces": faces.astype(np.int32), "fps": np.float64(head.fps)}
    if start_time is not None:
        out["start_time"] = np.float64(start_time)
    if smooth_frames:
        with np.errstate(over="ignore", invalid="ignore"):
            out["smoothed_vertices"] = smooth(
                vertices, base, faces, head.sigma if sigma is None else sigma, head.tau if tau is None else tau
            )
    return out


def parse_fidx(payload: bytes, where: str) -> list[tuple[int, int, int]]:
    """rtb 4.7: windows tiling [0, M) in order, at increasing offsets."""
    r = Reader(payload, where)
    count = r.u32()
    if r.left() != 16 * count:
        raise Corrupt(f"{where}: {r.left()} bytes for {count} entries")
    entries = [r.unpack("IIQ") for _ in range(count)]
    expected = 0
    for i, (first, n, offset) in enumerate(entries):
        if first != expected or n < 1 or (i and offset <= entries[i - 1][2]):
            raise Corrupt(f"{where}: entry {i} does not tile the frames at an increasing offset")
        expected = first + n
    return [tuple(e) for e in entries]


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    do_smooth = "--smooth" in args
    args = [a for a in args if a != "--smooth"]
    if len(args) != 2:
        print("usage: rtb_decode.py IN.rtb OUT.npz [--smooth]", file=sys.stderr)
        return 2
    with open(args[0], "rb") as fh:
        data = fh.read()
    try:
        out = decode(data, smooth_frames=do_smooth)
    except RtbError as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    np.savez(args[1], **out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
