"""Write the golden .rtb vectors of the spec to ``spec/vectors/`` (the only writer there).

::

    .venv/bin/python tools/make_vectors.py            # (re)write spec/vectors/
    .venv/bin/python tools/make_vectors.py --check    # rebuild in memory, fail if any file differs

Per vector ``NAME``: ``NAME.rtb``; ``NAME.npz`` with the decoded frames (``vertices`` float32
(F, N, 3) unsmoothed, ``smoothed_vertices`` with the stream's recommended smoothing, ``faces``
int32, ``fps``); ``NAME.hex.txt``, an annotated dump (one line per header field: offset, bytes,
field, value; payloads summarised). Also ``README.md``. The animations are built from fixed
formulas and seeded generators, so every run writes the same bytes (``--check`` verifies).

Before writing, every vector is checked: the decoded frames stay within the tolerance of the
source animation for its metric, and one-shot decoding, the push decoder fed one byte at a time
and the file reader agree exactly.
"""

from __future__ import annotations

import argparse
import io
import math
import struct
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import rtcodec
from rtcodec.format.chunks import (
    END_LAYOUT,
    HEAD_LAYOUT,
    LABEL_LAYOUT,
    SMAL_LAYOUT,
    SMAL_SECTIONS_LAYOUT,
    TABLE_LAYOUT,
    TIME_LAYOUT,
)
from rtcodec.format.constants import (
    CHUNK_HEADER_SIZE,
    CODEC_ZSTD,
    FILE_HEADER_SIZE,
    FLAG_CRITICAL,
    LABEL_TAGS,
    SMALL_CODING_GRAPH,
    SMALL_CODING_SECTIONS,
    TABLE_TAGS,
    TAG_FIDX,
    TAG_META,
    TAG_SMAL,
)
from rtcodec.format.framing import CHUNK_HEADER, ChunkParser, build_chunk, chunk_crc32
from rtcodec.format.layout import fixed_fields
from rtcodec.mesh.codec import BASE_MESH_HEADER
from rtcodec.metrics import e2_error

VECTOR_DIR = Path(__file__).resolve().parent.parent / "spec" / "vectors"


# --- source animations (pure functions of their arguments) ---------------------


def _cube(centre, size: float, offset: int) -> tuple[np.ndarray, np.ndarray]:
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)
    faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ],
        dtype=np.int32,
    )
    return (corners - 0.5) * size + np.asarray(centre, dtype=np.float64), faces + offset


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def with_start_time(animation: rtcodec.Animation, start_time: float) -> rtcodec.Animation:
    return rtcodec.Animation(animation.vertices, animation.faces, fps=animation.fps, start_time=start_time)


def two_bodies(frame_count: int) -> rtcodec.Animation:
    """Two unit cubes (16 vertices, 24 faces): A spins about z on the spot, B slides and tilts."""
    a, fa = _cube((-1.5, 0.0, 0.0), 1.0, 0)
    b, fb = _cube((1.5, 0.0, 0.0), 1.0, 8)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    frames = []
    for f in range(frame_count):
        moved_a = (a - ca) @ _rotation_z(0.15 * f).T + ca
        moved_b = (b - cb) @ _rotation_x(0.1 * f).T + cb + np.array([0.05 * f, 0.0, 0.02 * f])
        frames.append(np.concatenate([moved_a, moved_b]))
    return rtcodec.Animation(np.stack(frames).astype(np.float32), np.concatenate([fa, fb]), fps=24.0)


def _sheet(side: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat ``side`` x ``side`` grid of unit squares, two triangles each: ``(vertices, faces)``."""
    grid = np.array([[x, y, 0.0] for y in range(side) for x in range(side)], dtype=np.float64)
    corners = np.array([side * y + x for y in range(side - 1) for x in range(side - 1)])[:, None]
    faces = np.stack([corners + [0, 1, side + 1], corners + [0, side + 1, side]], axis=1).reshape(-1, 3)
    return grid, faces.astype(np.int32)


def _turning_sheet(side: int, frame_count: int, move) -> rtcodec.Animation:
    """The sheet turning rigidly about z (0.08 rad a frame); ``move(frame)`` then displaces some
    of its vertices in place."""
    grid, faces = _sheet(side)
    centre = grid.mean(axis=0)
    frames = []
    for f in range(frame_count):
        frame = (grid - centre) @ _rotation_z(0.08 * f).T + centre
        move(frame)
        frames.append(frame)
    return rtcodec.Animation(np.stack(frames).astype(np.float32), faces, fps=30.0)


def wandering_sheet(side: int, frame_count: int, wanderer_count: int, seed: int) -> rtcodec.Animation:
    """A turning ``side`` x ``side`` sheet while ``wanderer_count`` of its vertices (seeded) drift
    away on random walks: many small vertices over many frames."""
    rng = np.random.default_rng(seed)
    wanderers = rng.choice(side * side, wanderer_count, replace=False)
    drift = np.zeros((wanderer_count, 3))

    def move(frame):
        drift[:] += rng.normal(scale=0.05, size=drift.shape)
        frame[wanderers] += drift

    return _turning_sheet(side, frame_count, move)


def noisy_sheet(frame_count: int, seed: int) -> rtcodec.Animation:
    """A turning 4x4 sheet (16 vertices, 18 faces) while 3 vertices jitter (seeded)."""
    rng = np.random.default_rng(seed)

    def move(frame):
        frame[[5, 6, 10]] += rng.normal(scale=0.2, size=(3, 3))

    return _turning_sheet(4, frame_count, move)


def _strip() -> tuple[np.ndarray, list[list[int]]]:
    """A flat 2 x 11 strip along x: vertices ``2 i`` (y = 0) and ``2 i + 1`` (y = 1) at x = i, 20 faces."""
    xs = np.arange(11, dtype=np.float64)
    base = np.stack([np.repeat(xs, 2), np.tile([0.0, 1.0], 11), np.zeros(22)], axis=1)
    return base, [[2 * i, 2 * i + 2, 2 * i + 1] for i in range(10)] + [
        [2 * i + 1, 2 * i + 2, 2 * i + 3] for i in range(10)
    ]


def bending_strip(frame_count: int) -> rtcodec.Animation:
    """A 2 x 11 strip (22 vertices, 20 faces): its ends turn apart as two rigid bars; the vertices
    between follow both in proportion (skin over a joint), so they are small vertices blended
    between the two bars' motions."""
    base, faces = _strip()
    share = np.clip((base[:, 0] - 3) / 4, 0, 1)[:, None]
    frames = []
    for f in range(frame_count):
        left = base @ _rotation_z(0.03 * f).T
        right = (base - [10.0, 0, 0]) @ _rotation_z(-0.03 * f).T + [10.0, 0, 0]
        frames.append((1 - share) * left + share * right)
    return rtcodec.Animation(np.stack(frames).astype(np.float32), np.array(faces, dtype=np.int32), fps=30.0)


def bending_grid(columns: int, frame_count: int, seed: int = 0) -> rtcodec.Animation:
    """A grid 10 long (``columns`` x ``columns // 4 + 2`` vertices) whose ends turn apart as two
    rigid bars; between them each vertex follows both in its own seeded proportion, plus a small
    ripple: skin that SMAL predicts by blends, whose predictors coding 3 codes over the mesh."""
    xs, ys = np.meshgrid(np.linspace(0, 10, columns), np.linspace(0, 2, columns // 4 + 2))
    base = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    rows, width = xs.shape
    faces = [
        [y * width + x, y * width + x + 1, (y + 1) * width + x + 1] for y in range(rows - 1) for x in range(width - 1)
    ]
    faces += [
        [y * width + x, (y + 1) * width + x + 1, (y + 1) * width + x] for y in range(rows - 1) for x in range(width - 1)
    ]
    share = np.clip((base[:, 0] - 3) / 4 + 0.15 * np.random.default_rng(seed).random(len(base)), 0, 1)[:, None]
    frames = []
    for f in range(frame_count):
        left = base @ _rotation_z(0.03 * f).T
        right = (base - [10.0, 0, 0]) @ _rotation_z(-0.03 * f).T + [10.0, 0, 0]
        frames.append((1 - share) * left + share * right + 0.002 * np.sin(0.3 * f + base[:, :1]))
    return rtcodec.Animation(np.stack(frames).astype(np.float32), np.array(faces, dtype=np.int32), fps=30.0)


def hinged_bars(frame_count: int, seed: int = 3) -> rtcodec.Animation:
    """The 2 x 11 strip cut into two rigid bars that turn apart while both follow one seeded random
    walk: their translation residuals agree, so the right bar's are stored as differences to the
    left bar's (RTTC translation references, spec 4.5)."""
    base, faces = _strip()
    right = base[:, 0] >= 5.5
    walk = np.cumsum(np.random.default_rng(seed).normal(0, 0.3, size=(frame_count, 3)), axis=0)
    frames = []
    for f in range(frame_count):
        moved = base @ _rotation_z(0.02 * f).T
        moved[right] = (base[right] - [10.0, 0, 0]) @ _rotation_z(-0.04 * f).T + [10.0, 0, 0]
        frames.append(moved + walk[f])
    return rtcodec.Animation(np.stack(frames).astype(np.float32), np.array(faces, dtype=np.int32), fps=30.0)


def flat_shaded_cubes(frame_count: int) -> rtcodec.Animation:
    """Two cubes with a vertex per face corner (48 vertices, 24 faces, as flat-shaded exports
    split them): no two faces share a vertex, so only the twin links of spec 4.4.1 (vertices at
    bit-identical base positions) join a cube's faces into one piece for LABM."""
    animation = two_bodies(frame_count)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    corners = np.array([[cube * 8 + q for q in quad] for cube in (0, 1) for quad in quads]).reshape(-1)  # (48,)
    faces = np.arange(48, dtype=np.int32).reshape(12, 4)[:, [0, 1, 2, 0, 2, 3]].reshape(24, 3)
    return rtcodec.Animation(animation.vertices[:, corners], faces, fps=animation.fps)


def seamed_sheet(frame_count: int) -> rtcodec.Animation:
    """The turning 6 x 6 sheet of :func:`wandering_sheet` without wanderers, cut along its middle
    column as a UV seam cuts a mesh: the faces right of x = 2.5 use copies of that column's six
    vertices (appended), and one more copy of vertex 0 is used by no face (43 vertices, 50 faces)."""
    animation = _turning_sheet(6, frame_count, lambda frame: None)
    grid, faces = _sheet(6)
    column = np.flatnonzero(grid[:, 0] == 3.0)
    copy_of = np.arange(len(grid))
    copy_of[column] = len(grid) + np.arange(len(column))
    right = grid[faces].mean(axis=1)[:, 0] > 3.0
    faces = np.where(right[:, None], copy_of[faces], faces)
    vertices = animation.vertices[:, np.concatenate([np.arange(len(grid)), column, [0]])]
    return rtcodec.Animation(vertices, faces.astype(np.int32), fps=animation.fps)


def sheet_by_alternate_rows(side: int, frame_count: int) -> rtcodec.Animation:
    """The turning ``side`` x ``side`` sheet with its squares listed along the even rows, then the
    odd ones, each row the other way from the one before: the face walk jumps at every row, to a
    face two rows from where it left off (spec base-mesh.md 9.4's nearest jumps)."""
    animation = _turning_sheet(side, frame_count, lambda frame: None)
    squares = _sheet(side)[1].reshape(side - 1, side - 1, 2, 3)  # (row, column, triangle, corner)
    rows = [*range(0, side - 1, 2), *range(1, side - 1, 2)]
    faces = [
        squares[row, column]
        for k, row in enumerate(rows)
        for column in (range(side - 1) if k % 2 == 0 else range(side - 2, -1, -1))
    ]
    return rtcodec.Animation(animation.vertices, np.concatenate(faces).astype(np.int32), fps=animation.fps)


def scattered_squares(side: int, frame_count: int, seed: int) -> rtcodec.Animation:
    """``side`` x ``side`` squares turning together, each with four vertices of its own (numbered row
    by row, as seams everywhere would give), their faces listed square by square in a seeded random
    order: the coder takes the squares in that order, so the user's vertex order jumps at every
    square to one next to the square before (spec base-mesh.md 9.4)."""
    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    origins = np.array([[x, y, 0.0] for y in range(side) for x in range(side)])
    grid = (origins[:, None, :] + corners[None]).reshape(-1, 3)
    quads = np.arange(len(grid)).reshape(-1, 4)
    pairs = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1)
    faces = pairs[np.random.default_rng(seed).permutation(len(pairs))].reshape(-1, 3)
    centre = grid.mean(axis=0)
    frames = [(grid - centre) @ _rotation_z(0.08 * f).T + centre for f in range(frame_count)]
    return rtcodec.Animation(np.stack(frames).astype(np.float32), faces.astype(np.int32), fps=30.0)


def spinning_triangles(count: int, frame_count: int) -> rtcodec.Animation:
    """``count`` separate triangles, each turning about its centre at its own speed: one piece each,
    so with 128 or more pieces the writer's RTTC blocks are 16 frames long (``ceil(2048 / P)``,
    at least 16) and a longer window has several (spec 4.5), its linear keys reaching into the next."""
    triangle = np.array([[0, 0, 0], [0.8, 0, 0], [0, 0.8, 0.0]])
    centres = np.array([[3.0 * (k % 12), 3.0 * (k // 12), 0] for k in range(count)])
    base = (centres[:, None] + triangle[None]).reshape(-1, 3)
    frames = []
    for f in range(frame_count):
        frame = base.copy()
        for k in range(count):
            corners = slice(3 * k, 3 * k + 3)
            centre = base[corners].mean(axis=0)
            frame[corners] = (base[corners] - centre) @ _rotation_z((0.02 + 0.004 * k) * f).T + centre
        frames.append(frame)
    return rtcodec.Animation(
        np.stack(frames).astype(np.float32), np.arange(3 * count, dtype=np.int32).reshape(count, 3), fps=30.0
    )


def flat_sheet(side: int, *, noise_seed: int | None = None, face_seed: int | None = None) -> rtcodec.Animation:
    """A flat ``side`` x ``side`` grid, one frame. As it is, its valences and parallelogram residuals
    are so regular that 53 x 53 codes in about 1 KB, yet some models code over 2,730 symbols and
    rescale (spec base-mesh.md 3: ``total > 65536`` halves every count). ``noise_seed``: seeded noise
    in z, so that at tol 0 its coordinates are coded losslessly with residuals wider than 16 bits
    (raw(n) with n > 16). ``face_seed``: its faces in a seeded random order, at 5 x 5 (seed 1) as
    ints shorter than any walk of them (no face_walk flag)."""
    grid, faces = _sheet(side)
    if noise_seed is not None:
        grid = grid + np.outer(np.random.default_rng(noise_seed).normal(0, 0.05, size=len(grid)), [0, 0, 1.0])
    if face_seed is not None:
        faces = faces[np.random.default_rng(face_seed).permutation(len(faces))]
    return rtcodec.Animation(grid[None].astype(np.float32), faces, fps=30.0)


def _rewrite_chunks(data: bytes, rewrite: Callable[[bytes, bytes], list[bytes]]) -> bytes:
    """``data`` with each chunk replaced by ``rewrite(header, stored)``'s byte strings (header: its
    28 bytes as written, stored: its payload as stored)."""
    parser = ChunkParser()
    parser.feed(data)
    out = [data[:FILE_HEADER_SIZE]]
    while (chunk := parser.next_chunk()) is not None:
        header = chunk.header
        if header.header_size != CHUNK_HEADER_SIZE:
            raise ValueError(f"chunk {header.name} already has a header extension")
        head = data[header.offset : header.offset + CHUNK_HEADER_SIZE]
        out += rewrite(head, data[header.offset + CHUNK_HEADER_SIZE : header.offset + header.total_size])
    parser.finish()
    return b"".join(out)


def _chunk_header(head: bytes, extension: bytes, stored: bytes, flags: int | None = None) -> bytes:
    """``head`` with ``extension`` counted in its header_size, ``flags`` (if given) and its CRC-32
    recomputed over the first 24 header bytes, the extension and the payload (spec 3)."""
    head = bytearray(head)
    struct.pack_into("<H", head, 4, CHUNK_HEADER_SIZE + len(extension))
    if flags is not None:
        head[6] = flags
    struct.pack_into("<I", head, 24, chunk_crc32(bytes(head[:24]), extension, stored))
    return bytes(head) + extension


def with_extensions(data: bytes) -> bytes:
    """``data`` (one window, no FIDX) with a 4-byte header extension on its MESH chunk (inside the
    CRC) and an unknown ancillary chunk ``XTRA`` right after MESH: readers skip both (spec 3)."""

    def rewrite(head: bytes, stored: bytes) -> list[bytes]:
        if head[:4] != b"MESH":
            return [head, stored]
        return [
            _chunk_header(head, b"ext!", stored),
            stored,
            build_chunk(b"XTRA", b"an ancillary chunk no reader knows", critical=False, zstd_level=None),
        ]

    return _rewrite_chunks(data, rewrite)


def with_swapped_criticality(data: bytes) -> bytes:
    """``data`` with the critical flag of its META and FIDX chunks set and that of its second
    window's chunks cleared: known tags with the other criticality, read as those tags (spec 3)."""
    seen = {}

    def rewrite(head: bytes, stored: bytes) -> list[bytes]:
        tag = head[:4]
        seen[tag] = seen.get(tag, 0) + 1
        if tag in (TAG_META, TAG_FIDX):
            return [_chunk_header(head, b"", stored, flags=head[6] | FLAG_CRITICAL), stored]
        if tag in (*LABEL_TAGS, *TABLE_TAGS, TAG_SMAL) and seen[tag] == 2:
            return [_chunk_header(head, b"", stored, flags=head[6] & ~FLAG_CRITICAL), stored]
        return [head, stored]

    return _rewrite_chunks(data, rewrite)


def awkward_mesh(frame_count: int) -> rtcodec.Animation:
    """What the valence coder's rarer paths need, in four rigid parts turning at their own speeds: a
    torus (a handle: the conquest's MERGE, and a SPLIT), a fan of 20 triangles (its centre of valence
    20 an escaped ADD starting a component, its rim a boundary closed by a dummy), two square
    pyramids joined at their apex (a non-manifold vertex, coded as a copy), a vertex in no face (an
    extra welded vertex) and a degenerate face (the remainder list): spec base-mesh.md 4-6."""
    nu, nv = 8, 5
    u, v = (g.ravel() for g in np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij"))
    a, b = 2 * np.pi * u / nu, 2 * np.pi * v / nv
    torus = np.stack([(1 + 0.35 * np.cos(b)) * np.cos(a), (1 + 0.35 * np.cos(b)) * np.sin(a), 0.35 * np.sin(b)], axis=1)
    at = lambda i, j: (i % nu) * nv + (j % nv)  # noqa: E731
    torus_faces = [
        f
        for i in range(nu)
        for j in range(nv)
        for f in ([at(i, j), at(i + 1, j), at(i + 1, j + 1)], [at(i, j), at(i + 1, j + 1), at(i, j + 1)])
    ]
    rim = 2 * np.pi * np.arange(20) / 20
    fan = np.concatenate([[[0, 0, 0.1]], np.stack([np.cos(rim), np.sin(rim), np.zeros(20)], axis=1)])
    fan_faces = [[0, 1 + k, 1 + (k + 1) % 20] for k in range(20)]
    square = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.0]]) * 0.6
    pyramids = np.concatenate([[[0, 0, 0.0]], square + [0, 0, 0.8], square - [0, 0, 0.8]])
    pyramid_faces = [[0, 1 + k, 1 + (k + 1) % 4] for k in range(4)] + [[0, 5 + (k + 1) % 4, 5 + k] for k in range(4)]
    parts = [(torus, torus_faces), (fan, fan_faces), (pyramids, pyramid_faces), (np.array([[0, 3.0, 0]]), [])]
    base, faces, owner, offset = [], [], [], 0
    for k, (points, part_faces) in enumerate(parts):
        base.append(points + [4.0 * k, 0, 0])
        faces += [[offset + i for i in face] for face in part_faces]
        owner += [k] * len(points)
        offset += len(points)
    base, owner = np.concatenate(base), np.array(owner)
    faces.append([0, 0, 1])
    frames = []
    for f in range(frame_count):
        frame = base.copy()
        for k in range(len(parts)):
            part = owner == k
            centre = base[part].mean(axis=0)
            frame[part] = (base[part] - centre) @ _rotation_z((0.05 + 0.03 * k) * f).T + centre + [0, 0.02 * f * k, 0]
        frames.append(frame)
    return rtcodec.Animation(np.stack(frames).astype(np.float32), np.array(faces, dtype=np.int32), fps=30.0)


def reversed_faces(animation: rtcodec.Animation) -> rtcodec.Animation:
    """The same animation with its face list in reverse order."""
    return rtcodec.Animation(animation.vertices, animation.faces[::-1].copy(), fps=animation.fps)


def single_triangle() -> rtcodec.Animation:
    vertices = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]], dtype=np.float32)
    return rtcodec.Animation(vertices, np.array([[0, 1, 2]], dtype=np.int32), fps=30.0)


# --- the vectors --------------------------------------------------------------------


@dataclass
class Vector:
    name: str
    tests: str
    animation: rtcodec.Animation
    tol: float
    options: dict = field(default_factory=dict)
    streamed: bool = False  # encode with frame_count unknown (HEAD frame_count = 0xFFFFFFFF)
    expect: dict = field(default_factory=dict)  # (tag, field) -> value every such chunk must hold
    rewrite: Callable[[bytes], bytes] | None = (
        None  # applied to the encoded stream (a stream the writer would not write)
    )

    @property
    def metric(self) -> str:
        return self.options.get("metric", "max")


def vectors() -> list[Vector]:
    raw = {"mesh_codec": "raw"}
    return [
        Vector(
            "single-triangle-static",
            "the smallest stream: 3 vertices, 1 face, 1 frame, one rigid piece",
            single_triangle(),
            1e-3,
            raw,
            expect={("LABL|LABM", "piece_count"): 1, ("LABL|LABM", "small_count"): 0, ("END ", "window_count"): 1},
        ),
        Vector(
            "two-bodies-rigid",
            "two rigid bodies over 10 frames (metric max): pieces, key changes, RTTC (2-byte rotation step codes) "
            "differences, linear keys (key_interpolation 1)",
            two_bodies(10),
            0.01,
            raw,
            expect={
                ("LABL|LABM", "piece_count"): 2,
                ("LABL|LABM", "small_count"): 0,
                ("HEAD", "metric"): 0,
                ("RTTC", "key_interpolation"): 1,
            },
        ),
        Vector(
            "small-vertices",
            "noise-driven vertices coded as small vertices (SMAL coding 0, quantised)",
            noisy_sheet(6, seed=7),
            0.01,
            raw,
            expect={("LABL|LABM", "small_count"): 3, ("SMAL", "coding"): 0},
        ),
        Vector(
            "small-vertices-sections",
            "12 of a 6x6 sheet's vertices on random walks over 24 frames: SMAL coding 3, the bitmaps and deltas in "
            "zstd frames of their own (spec 4.6.1), the predictors range-coded over the base mesh's graph (4.6.2)",
            wandering_sheet(6, 24, 12, seed=3),
            0.01,
            raw,
            expect={("SMAL", "coding"): 3},
        ),
        Vector(
            "lossless",
            "tol 0: every vertex small, SMAL coding 1 (float32 bit patterns), exact output",
            two_bodies(4),
            0.0,
            raw,
            expect={("LABL|LABM", "piece_count"): 0, ("LABL|LABM", "small_count"): 16, ("SMAL", "coding"): 1},
        ),
        Vector(
            "two-windows",
            "window=4 over 8 frames: two windows (label chunk, RTTC), FIDX with two entries, META (metadata given: "
            "it and the encoder's settings)",
            two_bodies(8),
            0.01,
            dict(raw, window=4, metadata={"name": "2w"}),
            expect={("LABL|LABM", "frame_count"): 4, ("END ", "window_count"): 2},
        ),
        Vector(
            "l2",
            "metric l2 (HEAD metric 1): e2 within tol",
            noisy_sheet(6, seed=11),
            0.02,
            dict(raw, metric="l2"),
            expect={("HEAD", "metric"): 1},
        ),
        Vector(
            "valence-mesh",
            "the base mesh coded by the valence codec (MESH mesh_codec 1), the input's face order as a walk "
            "(base-mesh version 2, flags keep_order | face_walk)",
            two_bodies(5),
            0.01,
            {"mesh_codec": "valence"},
            expect={("MESH", "mesh_codec"): 1, ("MESH", "mesh_version"): 2, ("MESH", "mesh_flags"): 9},
        ),
        Vector(
            "valence-vertex-order",
            "order='vertices': the valence coder keeps the vertex order, faces in its own order (base-mesh version "
            "2, flags keep_order | canonical_faces)",
            reversed_faces(two_bodies(5)),
            0.01,
            {"mesh_codec": "valence", "order": "vertices"},
            expect={("MESH", "mesh_version"): 2, ("MESH", "mesh_flags"): 5},
        ),
        Vector(
            "valence-welds",
            "a sheet cut along a seam (vertices doubled there, one copy used by no face): welded for coding, "
            "the welds section of spec base-mesh.md 8.2 (version 4 since format 1.7: its face walk takes nearest "
            "jumps; v1.6/ holds it as version 3)",
            seamed_sheet(4),
            0.01,
            {"mesh_codec": "valence"},
            expect={("MESH", "mesh_version"): 4},
        ),
        Vector(
            "valence-nearest-faces",
            "a 7 x 7 sheet whose squares are listed along alternate rows: the face walk's jumps named by distance "
            "(base-mesh version 4, flags keep_order | face_walk | nearest_faces; spec base-mesh.md 9.4)",
            sheet_by_alternate_rows(7, 4),
            0.01,
            {"mesh_codec": "valence"},
            expect={("MESH", "mesh_version"): 4, ("MESH", "mesh_flags"): 41},
        ),
        Vector(
            "valence-nearest-vertices",
            "4 x 4 squares with vertices of their own, faces in a random order, order='vertices': the vertex walk's "
            "jumps named by distance (base-mesh version 4, flags keep_order | canonical_faces | nearest_vertices; "
            "spec base-mesh.md 9.4)",
            scattered_squares(4, 4, seed=1),
            0.01,
            {"mesh_codec": "valence", "order": "vertices"},
            expect={("MESH", "mesh_version"): 4, ("MESH", "mesh_flags"): 21},
        ),
        Vector(
            "valence-awkward",
            "the valence coder's rarer paths (spec base-mesh.md 4-6): a torus (MERGE, SPLIT), a 20-triangle fan (a "
            "component starting with an escaped ADD, a dummy), two pyramids sharing their apex (a copy), a vertex in "
            "no face (an extra welded vertex), a degenerate face (the remainder), in the input's face order (base-mesh "
            "version 4); HEAD recommends sigma 1, tau 1 (set by the writer), "
            "so smoothed_vertices average over rings that meet these (spec 6)",
            awkward_mesh(6),
            0.01,
            {"mesh_codec": "valence", "smoothing": (1, 1)},
            expect={("MESH", "mesh_version"): 4, ("MESH", "mesh_flags"): 41, ("HEAD", "sigma"): 1, ("HEAD", "tau"): 1},
        ),
        Vector(
            "valence-awkward-lossless",
            "the same at tol 0: the base mesh's coordinates coded losslessly (flag lossless, spec base-mesh.md 7), "
            "every vertex small (SMAL coding 1)",
            awkward_mesh(6),
            0.0,
            {"mesh_codec": "valence"},
            expect={("MESH", "mesh_version"): 4, ("MESH", "mesh_flags"): 43, ("SMAL", "coding"): 1},
        ),
        Vector(
            "valence-sheet-lossless",
            "a 12 x 12 sheet with seeded noise, one frame, tol 0: lossless base-mesh coordinates with "
            "residuals wider than 16 bits (raw(n), n > 16: spec base-mesh.md 3)",
            flat_sheet(12, noise_seed=5),
            0.0,
            {"mesh_codec": "valence"},
            expect={("MESH", "mesh_flags"): 43, ("SMAL", "coding"): 1},
        ),
        Vector(
            "valence-sheet-rescale",
            "a flat 53 x 53 grid, one frame: range-coder models that code over 2,730 symbols "
            "and so rescale, halving their counts rounded up (spec base-mesh.md 3)",
            flat_sheet(53),
            0.01,
            {"mesh_codec": "valence", "order": "vertices"},
        ),
        Vector(
            "valence-face-ints",
            "a flat 5 x 5 grid with its faces in a seeded random order: the input's face order as ints "
            "(flags keep_order without face_walk: spec base-mesh.md 9 step 1, ints[F] deltas of the permutation)",
            flat_sheet(5, face_seed=1),
            0.01,
            {"mesh_codec": "valence"},
            expect={("MESH", "mesh_flags"): 1},
        ),
        Vector(
            "valence-canonical",
            "order='canonical': the base mesh without its vertex or face order (no keep_order flag), "
            "HEAD vertex_order 1: vertices and faces come out in the coder's order",
            two_bodies(5),
            0.01,
            {"mesh_codec": "valence", "order": "canonical"},
            expect={("HEAD", "vertex_order"): 1, ("MESH", "mesh_flags"): 0},
        ),
        Vector(
            "container-extensions",
            "two-bodies-rigid's stream with a 4-byte header extension on its MESH chunk and an unknown "
            "ancillary chunk XTRA after it (written by tools/make_vectors.py, not by the encoder): a reader skips "
            "both (spec 3)",
            two_bodies(10),
            0.01,
            raw,
            rewrite=with_extensions,
            expect={("LABL|LABM", "piece_count"): 2},
        ),
        Vector(
            "criticality-swapped",
            "two-windows' stream with its META and FIDX chunks flagged critical and its second window's "
            "label and RTTC chunks flagged ancillary (written by tools/make_vectors.py, not by the encoder): known "
            "tags with the other criticality, which a reader SHOULD read as those tags (spec 3); decodes as "
            "two-windows",
            two_bodies(8),
            0.01,
            dict(raw, window=4, metadata={"name": "2w"}),
            rewrite=with_swapped_criticality,
            expect={("LABL|LABM", "frame_count"): 4, ("END ", "window_count"): 2},
        ),
        Vector(
            "rttc-blocks",
            "130 triangles turning at their own speeds over 17 frames: 130 pieces, so the RTTC table has 16-frame "
            "blocks, two in this window (spec 4.5: a block's change mask and residuals), with linear keys whose next "
            "key lies in the next block",
            spinning_triangles(130, 17),
            0.01,
            raw,
            expect={
                ("LABL|LABM", "piece_count"): 130,
                ("RTTC", "block_frame_count"): 16,
                ("RTTC", "key_interpolation"): 1,
            },
        ),
        Vector(
            "blended-skin",
            "small vertices predicted by a blend of two pieces (SMAL second references, weights), held keys",
            bending_strip(12),
            0.002,
            raw,
            expect={("LABL|LABM", "piece_count"): 2, ("SMAL", "coding"): 0, ("RTTC", "key_interpolation"): 0},
        ),
        Vector(
            "blended-skin-graph",
            "a 25 x 8 grid bending between two rigid bars over 6 frames: 72 small vertices, most blended, in SMAL "
            "coding 3 (their references ranked among the pieces around them, weights in neighbours' contexts: spec "
            "4.6.2)",
            bending_grid(25, 6),
            0.002,
            raw,
            expect={("SMAL", "coding"): 3},
        ),
        Vector(
            "flat-shaded-twins",
            "a vertex per face corner (no shared vertices): LABM labels carried across faces by twin links (spec "
            "4.4.1)",
            flat_shaded_cubes(6),
            0.01,
            raw,
            expect={("LABM", "piece_count"): 2, ("LABM", "small_count"): 0},
        ),
        Vector(
            "translation-references",
            "two hinged bars on one random walk: the right bar's translation residuals stored as differences to the "
            "left's (RTTC references)",
            hinged_bars(8),
            0.01,
            raw,
            expect={("LABL|LABM", "piece_count"): 2, ("LABL|LABM", "small_count"): 0},
        ),
        Vector(
            "start-time",
            "an animation whose first frame is at 4.25 s (24 fps): the TIME chunk after HEAD (ancillary, spec 4.9)",
            with_start_time(two_bodies(4), 4.25),
            0.01,
            raw,
            expect={("TIME", "start_time"): 4.25},
        ),
        Vector(
            "streamed-unknown-count",
            "encoded without a frame count (HEAD frame_count 0xFFFFFFFF), window=3 over 7 frames: a short last window; "
            "HEAD recommends sigma 1, tau 7 (set by the writer, not measured), so smoothed_vertices are smoothed "
            "across window borders and at the stream's end",
            two_bodies(7),
            0.01,
            dict(raw, window=3, smoothing=(1, 7)),
            streamed=True,
            expect={
                ("HEAD", "frame_count"): 0xFFFFFFFF,
                ("END ", "window_count"): 3,
                ("HEAD", "sigma"): 1,
                ("HEAD", "tau"): 7,
            },
        ),
    ]


def encode_vector(vector: Vector) -> bytes:
    if not vector.streamed:
        data = rtcodec.encode(vector.animation, tol=vector.tol, **vector.options)
        return data if vector.rewrite is None else vector.rewrite(data)
    animation = vector.animation
    everyday = {key: value for key, value in vector.options.items() if key in ("metric", "order", "window", "metadata")}
    tuning = rtcodec.EncoderOptions(**{key: value for key, value in vector.options.items() if key not in everyday})
    encoder = rtcodec.Encoder(
        animation.faces,
        animation.vertex_count,
        tol=vector.tol,
        fps=animation.fps,
        frame_count=None,
        options=tuning,
        **everyday,
    )
    parts = [encoder.push(frame) for frame in animation.vertices]
    parts.append(encoder.finish())
    return b"".join(parts)


def decode_all_ways(data: bytes, smooth: bool) -> rtcodec.Animation:
    """Decode ``data`` one-shot and check that the push decoder (1 byte per feed) and the Reader agree."""
    one_shot = rtcodec.decode(data, smooth=smooth)
    decoder = rtcodec.Decoder(smooth=smooth)
    pushed = []
    for i in range(len(data)):
        decoder.feed(data[i : i + 1])
        pushed.extend(decoder)
    decoder.close()
    pushed.extend(decoder)
    with rtcodec.open(io.BytesIO(data), smooth=smooth) as reader:
        streamed = list(reader)
        random_access = [reader.frame(i) for i in range(len(reader))]
    for name, frames in (("push decoder", pushed), ("reader iteration", streamed), ("reader.frame", random_access)):
        if len(frames) != one_shot.frame_count or not np.array_equal(np.stack(frames), one_shot.vertices):
            raise SystemExit(f"{name} differs from decode() (smooth={smooth})")
    return one_shot


def chunk_fields(data: bytes) -> list[tuple[str, dict]]:
    """``(tag, fields)`` per chunk: the fixed-layout payload fields (and MESH's mesh_codec)."""
    parser = ChunkParser()
    parser.feed(data)
    out = []
    while (chunk := parser.next_chunk()) is not None:
        payload = chunk.data()
        fields, position = {}, 0
        for name, fmt in _FIXED_PREFIXES.get(chunk.tag, []):
            fields[name] = struct.unpack_from(fmt, payload, position)[0]
            position += struct.calcsize(fmt)
        if chunk.tag == b"MESH":
            fields["mesh_codec"] = payload[0]
            if payload[0] == 1:  # valence: the base-mesh payload's version and flags bytes (spec/base-mesh.md 2)
                fields["mesh_version"], fields["mesh_flags"] = payload[1], payload[2]
        out.append((chunk.header.name, fields))
    parser.finish()
    return out


def check_structure(vector: Vector, data: bytes) -> None:
    """Every chunk named in ``vector.expect`` holds the expected field values (and one exists)."""
    chunks = chunk_fields(data)
    for (tag, name), value in vector.expect.items():
        found = [fields[name] for chunk_tag, fields in chunks if chunk_tag in tag.split("|")]
        if not found or any(v != value for v in found):
            raise SystemExit(f"{vector.name}: expected every {tag!r} chunk to have {name} = {value}, found {found}")


def sorted_triangles(faces: np.ndarray) -> list[tuple[int, int, int]]:
    """Oriented triangles, each rotated to start at its smallest index, sorted."""
    rows = []
    for face in np.asarray(faces).tolist():
        k = face.index(min(face))
        rows.append(tuple(face[k:] + face[:k]))
    return sorted(rows)


def canonical_permutation(vector: Vector, decoded: rtcodec.Animation) -> np.ndarray:
    """Input vertex of each decoded vertex of an ``order="canonical"`` vector (its vertices in the
    coder's order), matched through the base frame: the vectors' vertices are distinct there."""
    source = vector.animation.vertices[0].astype(np.float64)
    permutation = np.array(
        [int(np.argmin(np.abs(source - v).sum(axis=1))) for v in decoded.vertices[0].astype(np.float64)]
    )
    if sorted(permutation.tolist()) != list(range(len(source))):
        raise SystemExit(f"{vector.name}: decoded vertices do not match the input's one to one")
    return permutation


def check_tolerance(vector: Vector, decoded: np.ndarray, permutation: np.ndarray | None = None) -> float:
    source = vector.animation.vertices.astype(np.float64)
    if permutation is not None:
        source = source[:, permutation]
    if vector.metric == "max":
        error = float(np.linalg.norm(decoded.astype(np.float64) - source, axis=2).max())
    else:
        error = float(e2_error(source, decoded.astype(np.float64)))
    if error > vector.tol:
        raise SystemExit(f"{vector.name}: {vector.metric} error {error} exceeds tol {vector.tol}")
    return error


# --- annotated hex dump ------------------------------------------------------------


def _hex(data: bytes) -> str:
    return " ".join(f"{b:02x}" for b in data)


_CHUNK_FIELDS = fixed_fields(CHUNK_HEADER)
_SMAL_SECTION_FIELDS = [(name, fmt) for name, _, _, fmt in fixed_fields(SMAL_SECTIONS_LAYOUT)]  # codings 2 and 3
_FIXED_PREFIXES = {
    tag: [(name, fmt) for name, _, _, fmt in fixed_fields(layout)]
    for tag, layout in (
        (b"LABL", LABEL_LAYOUT),
        (b"LABM", LABEL_LAYOUT),
        (b"RTTB", TABLE_LAYOUT),
        (b"RTTC", TABLE_LAYOUT),
        (b"SMAL", SMAL_LAYOUT),
        (b"END ", END_LAYOUT),
        (b"HEAD", HEAD_LAYOUT),
        (b"TIME", TIME_LAYOUT),
    )
}
"""The fixed-layout fields at the start of each chunk's payload, from the declared layouts."""
_BASE_MESH_FIELDS = [(name, fmt) for name, _, _, fmt in fixed_fields(BASE_MESH_HEADER)]


def _line(offset: int, data: bytes, name: str, value: object = "") -> str:
    return f"{offset:08x}  {_hex(data):<24}  {name}{'  = ' + str(value) if value != '' else ''}"


def hex_dump(data: bytes) -> str:
    """One line per file-header and chunk-header field; payload fields of fixed layout decoded
    (from the decoded payload when zstd); the rest of each payload summarised in one line."""
    lines = ["# offset    bytes (hex)               field = value", "# file header"]
    lines.append(_line(0, data[0:8], "magic", repr(data[0:8])))
    lines.append(_line(8, data[8:10], "major", struct.unpack("<H", data[8:10])[0]))
    lines.append(_line(10, data[10:12], "minor", struct.unpack("<H", data[10:12])[0]))
    parser = ChunkParser()
    parser.feed(data)
    offset = FILE_HEADER_SIZE
    while True:
        chunk = parser.next_chunk()
        if chunk is None:
            break
        header = chunk.header
        raw_header = data[offset : offset + CHUNK_HEADER_SIZE]
        lines.append(
            f"# chunk {header.name!r} ({'critical' if header.critical else 'ancillary'}, "
            f"{'zstd' if header.codec == CODEC_ZSTD else 'raw'})"
        )
        for name, start, size, fmt in _CHUNK_FIELDS:
            value = raw_header[start : start + size]
            shown = repr(value) if fmt is None else struct.unpack(fmt, value)[0]
            if name == "crc32":
                shown = f"{shown:#010x}"
            lines.append(_line(offset + start, value, name, shown))
        payload_offset = offset + header.header_size
        payload = chunk.data()
        fields = _FIXED_PREFIXES.get(header.tag, [])
        if header.tag == b"SMAL" and payload[0] in (SMALL_CODING_SECTIONS, SMALL_CODING_GRAPH):
            fields = fields + _SMAL_SECTION_FIELDS
        if header.tag == b"MESH":
            fields = [("mesh_codec", "<B")] + (_BASE_MESH_FIELDS if payload[0] == 1 else [])
        position = 0
        for name, fmt in fields:
            size = struct.calcsize(fmt)
            value = payload[position : position + size]
            values = struct.unpack(fmt, value)
            shown = values[0] if len(values) == 1 else values
            if header.codec == CODEC_ZSTD:
                lines.append(f"{'(zstd)':8}  {_hex(value):<24}  payload[{position}] {name}  = {shown}")
            else:
                lines.append(_line(payload_offset + position, value, name, shown))
            position += size
        rest = len(payload) - position
        if rest:
            if header.tag == b"MESH":
                what = (
                    "the base-mesh sections (spec/base-mesh.md 4-9)"
                    if payload[0] == 1
                    else "float32 positions, then int32 faces (spec/rtb-v1.md section 4.2)"
                )
            elif header.tag == b"META":
                what = f"JSON {payload.decode('utf-8')}"
            elif header.tag == b"LABM":
                what = "range-coded labels (spec/rtb-v1.md section 4.4.1)"
            elif header.tag == b"SMAL" and payload[0] == SMALL_CODING_SECTIONS:
                what = "three zstd frames: predictors, bitmaps, deltas (spec/rtb-v1.md section 4.6.1)"
            elif header.tag == b"SMAL" and payload[0] == SMALL_CODING_GRAPH:
                what = (
                    "range-coded predictors, then two zstd frames: bitmaps, deltas (spec/rtb-v1.md sections "
                    "4.6.1, 4.6.2)"
                )
            else:
                what = "packed arrays (spec/rtb-v1.md section 4)"
            lines.append(
                f"{payload_offset + (0 if header.codec == CODEC_ZSTD else position):08x}  ...{'':21}  payload: "
                f"{rest} more decoded bytes ({header.payload_size} stored): {what}"
            )
        offset += header.total_size
    parser.finish()
    lines.append(f"{offset:08x}  end of stream ({len(data)} bytes, CRC-32 of the whole file {zlib.crc32(data):#010x})")
    return "\n".join(lines) + "\n"


# --- output ------------------------------------------------------------------------


def npz_bytes(arrays: dict) -> bytes:
    """An uncompressed .npz with fixed zip timestamps (np.savez stamps the current time)."""
    import zipfile

    sink = io.BytesIO()
    with zipfile.ZipFile(sink, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, array in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            archive.writestr(info, member.getvalue())
    return sink.getvalue()


README_HEAD = """# Golden vectors for .rtb v1

Written by `tools/make_vectors.py` (never edit by hand; tests only read them):

    .venv/bin/python tools/make_vectors.py           # rewrite this folder
    .venv/bin/python tools/make_vectors.py --check   # fail if a rebuild differs (determinism)

Each vector `NAME` has:

- `NAME.rtb`: the stream.
- `NAME.npz`: what a conforming decoder outputs: `vertices` float32 (frames, n, 3) without
  smoothing (bit-exact: spec/rtb-v1.md section 5 computes in float64 and rounds to float32 once),
  `smoothed_vertices` with the smoothing HEAD recommends (sigma, tau), `faces` int32 (f, 3), `fps`,
  and `start_time` (seconds of frame 0) where the stream has a TIME chunk.
- `NAME.hex.txt`: annotated dump, one line per header field (offset, bytes, field = value);
  fixed-layout payload fields decoded, the rest summarised.

The source animations are formulas (cubes rotated and slid, a grid with seeded noise) in
`tools/make_vectors.py`; before writing, the tool checks the decoded frames against the source
(error within tol for the vector's metric) and that `rtcodec.decode`, the push decoder fed one
byte at a time, and `rtcodec.open(...)` (iteration and `frame(i)`) agree exactly.
`tests/test_vectors.py` decodes them; `tests/test_corruption.py` truncates and bit-flips them;
`fuzz/corpus/rtb/` is seeded from them. `v1.0/` holds the same vectors as the version 1.0 writer
wrote them (LABL labels, minor version 0), `v1.1/` as the 1.1 writer did (LABM where smaller, RTTB
tables with float64 rotation steps), `v1.2/` as the 1.2 writer did (RTTC tables, SMAL coding 0 or
1 only), `v1.3/` as the 1.3 writer did (base-mesh version 1, its walks of version 1), `v1.4/` as
the 1.4 writer did (SMAL coding 2 where the 1.5 writer codes 3), `v1.5/` as the 1.5 writer did (welds
in base-mesh version 2's copy counts and per-corner copies, where the 1.6 writer writes version 3),
`v1.6/` as the 1.6 writer did (walks with rank jumps only, where the 1.7 writer may write base-mesh
version 4's nearest jumps), `v1.7/` as the 1.7 writer did (minor version 7, no TIME chunk), all
frozen.

[`spec/reference/`](../reference/) holds a decoder written from spec/ alone (Python, numpy and
zstandard; its authors read no rtcodec code, and it imports none). `tests/test_reference_decoder.py`
decodes every vector here and in the frozen folders with it and requires the outputs above bit for
bit, smoothed and not, and frames identical to `rtcodec.decode`. Some vectors exist for the paths
that no other vector takes:
- `valence-awkward` and `valence-awkward-lossless`: the conquest's SPLIT and MERGE, an escaped ADD
  starting a component, copies, the remainder, an extra welded vertex and lossless coordinates.
- `rttc-blocks`: RTTC tables of several blocks.
- `valence-sheet-lossless`: raw values over 16 bits.
- `valence-canonical`: the canonical order.
- `container-extensions`: header extensions and unknown chunks.
- `criticality-swapped`: known tags with the other criticality.
- `valence-sheet-rescale`: range-coder models that rescale.
- `valence-face-ints`: a face part as ints.
- `start-time`: a TIME chunk (start time, sample rate, frame step).

| vector | bytes | frames | vertices | tol | metric | error | what it tests |
|---|---|---|---|---|---|---|---|
"""


def build_all() -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    rows = []
    for vector in vectors():
        data = encode_vector(vector)
        if encode_vector(vector) != data:
            raise SystemExit(f"{vector.name}: two encodings in one run differ (encoder not deterministic)")
        plain = decode_all_ways(data, smooth=False)
        smoothed = decode_all_ways(data, smooth=True)
        permutation = canonical_permutation(vector, plain) if vector.options.get("order") == "canonical" else None
        error = check_tolerance(vector, plain.vertices, permutation)
        check_structure(vector, data)
        if not np.array_equal(plain.faces, vector.animation.faces) and vector.options.get("order", "input") == "input":
            raise SystemExit(f"{vector.name}: the faces changed although their order was to be kept")
        faces = plain.faces if permutation is None else permutation[plain.faces]
        if sorted_triangles(faces) != sorted_triangles(vector.animation.faces):
            raise SystemExit(f"{vector.name}: decoded triangles differ from the input's")
        files[f"{vector.name}.rtb"] = data
        outputs = {
            "vertices": plain.vertices,
            "smoothed_vertices": smoothed.vertices,
            "faces": plain.faces,
            "fps": np.float64(plain.fps),
        }
        if plain.start_time:
            outputs["start_time"] = np.float64(plain.start_time)
        files[f"{vector.name}.npz"] = npz_bytes(outputs)
        files[f"{vector.name}.hex.txt"] = hex_dump(data).encode("utf-8")
        rows.append(
            f"| `{vector.name}` | {len(data)} | {plain.frame_count} | {plain.vertex_count} | {vector.tol:g} | "
            f"{vector.metric} | {error:.3g} | {vector.tests} |"
        )
    files["README.md"] = (README_HEAD + "\n".join(rows) + "\n").encode("utf-8")
    return files


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="rebuild in memory and compare with the files on disk")
    parser.add_argument("--out", type=Path, default=VECTOR_DIR, help="output folder (default spec/vectors)")
    args = parser.parse_args(argv)
    files = build_all()
    if args.check:
        differing = [
            name
            for name, content in files.items()
            if not (args.out / name).exists() or (args.out / name).read_bytes() != content
        ]
        for name in differing:
            print(f"differs: {name}")
        print(f"{len(files) - len(differing)}/{len(files)} files identical")
        return 1 if differing else 0
    args.out.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        (args.out / name).write_bytes(content)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
