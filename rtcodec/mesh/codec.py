"""The base-mesh payload: header, sections, and the two entry points (spec/base-mesh.md)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import NamedTuple

import construct as cs
import numpy as np

from rtcodec.errors import (
    CorruptDataError,
    InvalidArgumentError,
    LimitExceededError,
    TruncatedError,
    UnsupportedVersionError,
    describe,
)
from rtcodec.format.intcode import unzigzag, zigzag
from rtcodec.format.layout import field_offsets
from rtcodec.mesh.geometry import (
    decode_coordinates,
    encode_coordinates,
    float32_to_ordered,
    ordered_to_float32,
)
from rtcodec.mesh.packing import (
    pack_best,
    pack_zpacked,
    unpack_best,
    unpack_zpacked,
)
from rtcodec.mesh.prepare import split_manifold
from rtcodec.mesh.rangecoder import (
    AdaptiveModel,
    RangeDecoder,
    RangeEncoder,
)
from rtcodec.mesh.valence import decode_connectivity, encode_connectivity
from rtcodec.mesh.walk import decode_walk, encode_walk, encode_walks, face_neighbours, face_points, vertex_neighbours
from rtcodec.mesh.welds import decode_welds_v1, decode_welds_v3, encode_welds_v3

__all__ = [
    "FORMAT_VERSION",
    "FORMAT_VERSIONS",
    "HEADER_SIZE",
    "EncodedBaseMesh",
    "decode_base_mesh",
    "encode_base_mesh",
]

FORMAT_VERSION = 2
"""The version written when the order is kept and no vertices are welded: its walks are version 2
(spec 9.3) and its vertex part always starts with a coding byte. Payloads without an order section
or welds are written as version 1, which readers of format 1.3 and earlier also read."""
WELDS_VERSION = 3
"""The version written when vertices are welded: version 2 with the welds section of spec 8.2."""
NEAREST_VERSION = 4
"""The version written when a walk has nearest jumps (spec 9.4): version 3 with flags 4 and 5."""
WALK_VERSION = 2
"""The walks the writer codes (spec 9.3)."""
FORMAT_VERSIONS = (1, 2, 3, 4)
FLAG_KEEP_ORDER = 1
FLAG_LOSSLESS = 2
FLAG_CANONICAL_FACES = 4
VERTEX_CODING_RANKS = 0
VERTEX_CODING_WALK = 1
FLAG_FACE_WALK = 8
FLAG_NEAREST_VERTEX_JUMPS = 16
FLAG_NEAREST_FACE_JUMPS = 32
ORDERS = ("input", "vertices", "canonical")
"""What :func:`encode_base_mesh` keeps of the input's order: ``input`` vertices and faces (corner
rotation included); ``vertices`` the vertex order, faces in the coder's order (each still the same
oriented triangle, its corners possibly rotated) or in the input's, whichever costs less;
``canonical`` neither."""
BASE_MESH_HEADER = cs.Struct(
    "version" / cs.Int8ul,
    "flags" / cs.Int8ul,
    "coordinate_bits" / cs.Int8ul,
    "reserved" / cs.Int8ul,
    "vertex_count" / cs.Int32ul,
    "face_count" / cs.Int32ul,
    "welded_vertex_count" / cs.Int32ul,
    "tg_vertex_count" / cs.Int32ul,
    "tg_face_count" / cs.Int32ul,
    "component_count" / cs.Int32ul,
    "copy_count" / cs.Int32ul,
    "remainder_face_count" / cs.Int32ul,
    "origin" / cs.Array(3, cs.Float64l),
    "step" / cs.Float64l,
    "connectivity_size" / cs.Int32ul,
    "copies_size" / cs.Int32ul,
    "remainder_size" / cs.Int32ul,
    "geometry_size" / cs.Int32ul,
    "welds_size" / cs.Int32ul,
    "order_size" / cs.Int32ul,
)
"""The base-mesh payload's header (spec/base-mesh.md section 2)."""
HEADER_SIZE = BASE_MESH_HEADER.sizeof()
_AT = field_offsets(BASE_MESH_HEADER)
_ORDER_HEADER = struct.Struct("<3I")
_MAX_COORDINATE_BITS = 62
_U32_MAX = (1 << 32) - 1


@dataclass(frozen=True)
class EncodedBaseMesh:
    """A coded base mesh and exactly what :func:`decode_base_mesh` returns for it.

    ``vertex_order[i]`` is the input vertex of decoded vertex ``i`` (identity when the order is kept).
    Sizes are bytes of ``payload``'s parts: ``connectivity_size`` = valence stream + copies +
    remainder faces + welds, ``geometry_size`` = coordinates, ``order_size`` = the order section
    (0 with ``order="canonical"``); the 92-byte header is in none of them.
    """

    payload: bytes
    positions: np.ndarray
    faces: np.ndarray
    vertex_order: np.ndarray
    connectivity_size: int
    geometry_size: int
    order_size: int


def _lexmin_rotation(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation index r, rotated faces): the lexicographically smallest rotation ``roll(face, -r)``."""
    best = faces
    best_r = np.zeros(len(faces), np.int64)
    for r in (1, 2):
        cand = np.roll(faces, -r, axis=1)
        less = (cand[:, 0] < best[:, 0]) | (
            (cand[:, 0] == best[:, 0])
            & ((cand[:, 1] < best[:, 1]) | ((cand[:, 1] == best[:, 1]) & (cand[:, 2] < best[:, 2])))
        )
        best = np.where(less[:, None], cand, best)
        best_r = np.where(less, r, best_r)
    return best_r, best


def _roll_rows(faces: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Row i rotated left by ``shift[i]`` (0, 1 or 2)."""
    cols = (np.arange(3)[None, :] + shift[:, None]) % 3
    return np.take_along_axis(faces, cols, axis=1)


def _first_appearance_rank(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """rank[v]: position of v in the order of first appearance in ``faces`` (row-major), then the
    vertices in no face in increasing order."""
    flat = faces.ravel()
    first = np.full(vertex_count, np.iinfo(np.int64).max, np.int64)
    if flat.size:
        np.minimum.at(first, flat, np.arange(flat.size, dtype=np.int64))
    order = np.lexsort((np.arange(vertex_count), first))
    rank = np.empty(vertex_count, np.int64)
    rank[order] = np.arange(vertex_count)
    return rank


_ROTATION_CONTEXTS = 27
"""Version 2's rotation models per previous symbol: each of a face's three corners is new, used by
an earlier face, or in the face just before (spec 9, step 3)."""


def _rotation_contexts(faces: np.ndarray, lexmin: np.ndarray, vertex_count: int) -> np.ndarray:
    """Version 2's context of each face's rotation symbol, ``sum(state[k] * 3**k)`` over corner
    ``k`` counted from the lexicographically smallest rotation ``lexmin``: state 2 when its vertex
    is in the face before, 1 when it is in an earlier face only, 0 when it is new."""
    count = len(faces)
    rolled = _roll_rows(faces, lexmin)
    before = np.vstack([np.full((min(count, 1), 3), -1, np.int64), rolled[:-1]])
    in_before = (rolled[:, :, None] == before[:, None, :]).any(axis=2)
    first_face = np.full(vertex_count, count, np.int64)
    np.minimum.at(first_face, rolled.ravel(), np.repeat(np.arange(count, dtype=np.int64), 3))
    used = first_face[rolled] < np.arange(count)[:, None]
    return (used.astype(np.int64) + in_before) @ np.array([1, 3, 9])


def _rotation_models() -> list[AdaptiveModel]:
    return [AdaptiveModel(3) for _ in range(3 * _ROTATION_CONTEXTS)]


def _code_rotations(shifts: np.ndarray, contexts: np.ndarray) -> bytes:
    """The rotation part: each symbol coded with model ``rot[3 * context + previous symbol]``
    (version 1 is ``contexts`` all 0: models ``rot[previous symbol]``)."""
    enc = RangeEncoder()
    models = _rotation_models()
    previous = 0
    for s, context in zip(shifts.tolist(), contexts.tolist(), strict=False):
        enc.encode(models[3 * context + previous], s)
        previous = s
    return enc.finish()


def _decode_rotations(data: bytes, contexts: np.ndarray, offset: int) -> np.ndarray:
    """Inverse of :func:`_code_rotations` for ``len(contexts)`` faces."""
    dec = RangeDecoder(data, field="order.rotations", offset=offset)
    models = _rotation_models()
    out = []
    previous = 0
    for context in contexts.tolist():
        previous = dec.decode(models[3 * context + previous])
        out.append(previous)
    if dec.consumed_size != len(data):
        raise CorruptDataError(describe("rotation stream has unread bytes", field="order.rotations", offset=offset))
    return np.asarray(out, np.int64)


def _check_inputs(positions, faces, step):
    pos = np.asarray(positions)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
        raise InvalidArgumentError(describe("positions", expected="shape (N>=1, 3)", found=pos.shape))
    if pos.shape[0] > _U32_MAX:
        raise InvalidArgumentError(describe("vertex count", expected=f"<= {_U32_MAX}", found=pos.shape[0]))
    f = np.asarray(faces)
    if f.size == 0:
        f = np.zeros((0, 3), np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InvalidArgumentError(describe("faces", expected="shape (F, 3)", found=f.shape))
    if not np.issubdtype(f.dtype, np.integer):
        raise InvalidArgumentError(describe("faces dtype", expected="integers", found=f.dtype))
    f = f.astype(np.int64)
    if f.size and (f.min() < 0 or f.max() >= pos.shape[0]):
        raise InvalidArgumentError(
            describe("face index", expected=f"in [0, {pos.shape[0]})", found=f"[{f.min()}, {f.max()}]")
        )
    if step is not None:
        if not (isinstance(step, (int, float, np.integer, np.floating)) and np.isfinite(step) and step > 0):
            raise InvalidArgumentError(describe("step", expected="a finite number > 0 or None", found=step))
        if not np.all(np.isfinite(pos)):
            raise InvalidArgumentError(
                describe("positions", expected="finite values when quantised", found="NaN or infinity")
            )
    return pos, f


def _quantise(pos: np.ndarray, step: float | None) -> _Grid:
    """The grid of ``step`` over ``pos`` (origin: the per-axis minimum), or float32 bits when lossless."""
    if step is None:
        values = pos.astype(np.float32)
        return _Grid(float32_to_ordered(values), np.zeros(3), 0.0, 32, values.astype(np.float64))
    pos64 = pos.astype(np.float64)
    origin = pos64.min(axis=0)
    step = float(step)
    scaled = np.rint((pos64 - origin) / step)
    top = float(scaled.max()) if scaled.size else 0.0
    if top >= 2.0**_MAX_COORDINATE_BITS:
        raise InvalidArgumentError(describe("step", expected=f"extent / step < 2**{_MAX_COORDINATE_BITS}", found=step))
    q = scaled.astype(np.int64)
    bits = int(q.max()).bit_length()
    return _Grid(q, origin, step, bits, _dequantise(q, origin, step))


def _dequantise(q: np.ndarray, origin: np.ndarray, step: float) -> np.ndarray:
    return origin[None, :] + q.astype(np.float64) * step


def _weld(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(welded id of each vertex, first vertex of each welded id): vertices with identical key rows
    share a welded id; welded ids are numbered by first appearance."""
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    rank = np.empty(len(first), np.int64)
    by_first = np.argsort(first, kind="stable")
    rank[by_first] = np.arange(len(first))
    return rank[inverse], first[by_first]


WELD_MIN_SHARE = 0.01
"""Below this share of merged vertices welding is not tried: its welds section costs more than it
saves (a mesh with a few duplicate positions codes larger welded), and trying it costs a second
encode (docs/BASEMESH.md, "Welding")."""


def encode_base_mesh(
    positions, faces, *, step: float | None, order: str = "input", nearest_jumps: bool = True
) -> EncodedBaseMesh:
    """Code one triangle mesh. ``step=None``: positions lossless as float32; else every coordinate
    within ``step / 2`` of the input (grid origin = per-axis minimum). Every face round-trips
    exactly, in the input's order or, as ``order`` (one of :data:`ORDERS`) allows, the coder's.

    Vertices at bit-identical positions are welded for coding when that makes the payload smaller
    (both are tried when welding merges at least :data:`WELD_MIN_SHARE` of the vertices). Each walk
    takes nearest jumps (spec 9.4) where they are shorter, unless ``nearest_jumps`` is false.
    """
    if order not in ORDERS:
        raise InvalidArgumentError(describe("order", expected=" or ".join(ORDERS), found=order))
    pos, in_faces = _check_inputs(positions, faces, step)
    if pos.shape[0] > _U32_MAX or len(in_faces) > _U32_MAX:
        raise InvalidArgumentError(
            describe("vertex or face count", expected=f"<= {_U32_MAX}", found=(pos.shape[0], len(in_faces)))
        )
    grid = _quantise(pos, step)
    coords = grid.coords
    # Weld vertices at bit-identical input positions (float32 bits when lossless).
    weld_key = coords if step is None else np.ascontiguousarray(pos, dtype=np.float64).view(np.int64)
    weld_of_input, welded_rep = _weld(weld_key)
    identity = np.arange(pos.shape[0], dtype=np.int64)
    merged_count = pos.shape[0] - len(welded_rep)
    options = dict(step=step, order=order, grid=grid, nearest_jumps=nearest_jumps)
    plain_welding = _Welding(identity, identity)
    if merged_count == 0 or merged_count < WELD_MIN_SHARE * pos.shape[0]:
        return _encode(pos, in_faces, welding=plain_welding, **options)
    welded = _encode(pos, in_faces, welding=_Welding(weld_of_input, welded_rep), **options)
    plain = _encode(pos, in_faces, welding=plain_welding, **options)
    return welded if len(welded.payload) <= len(plain.payload) else plain


class _Grid(NamedTuple):
    """The quantised positions (:func:`_quantise`)."""

    coords: np.ndarray  # int64 (N, 3): grid indices, or ordered float32 bits when lossless
    origin: np.ndarray
    step: float  # 0.0 when lossless
    coordinate_bits: int
    dequantised: np.ndarray  # float64 (N, 3): what the decoder rebuilds


class _Welding(NamedTuple):
    """Input vertices merged for coding: ``weld_of_input`` (N,) their welded vertex, ``welded_rep``
    (W,) one input vertex of each (both the identity when nothing is welded)."""

    weld_of_input: np.ndarray
    welded_rep: np.ndarray


class _Coded(NamedTuple):
    """The conquest's result over the welded faces (spec/base-mesh.md 4-6)."""

    conn_bytes: bytes
    component_count: int
    tg_vertex_count: int
    add_faces: np.ndarray  # the conquest's faces over ADD ids, dummies included
    add_to_real: np.ndarray  # ADD id -> real coded vertex, -1 for dummies
    source: np.ndarray  # welded vertex of each real coded vertex
    copy_of: np.ndarray  # primary of each real coded vertex, -1 where it is one
    extras: np.ndarray  # welded vertices in no coded face (unreferenced or remainder-only)
    welded_to_canonical: np.ndarray
    welded_faces: np.ndarray  # faces over canonical welded vertices: coded real faces, then remainder
    remainder: np.ndarray


def _encode(
    pos: np.ndarray,
    in_faces: np.ndarray,
    *,
    step: float | None,
    order: str,
    grid: _Grid,
    welding: _Welding,
    nearest_jumps: bool,
) -> EncodedBaseMesh:
    """One payload of :func:`encode_base_mesh` for one choice of welding."""
    vertex_count, face_count = pos.shape[0], len(in_faces)
    welded_count = len(welding.welded_rep)
    w_faces = welding.weld_of_input[in_faces] if face_count else in_faces
    coded = _conquer(w_faces, welded_count)
    w_coords = grid.coords[welding.welded_rep]
    # Geometry: real coded vertices in ADD order, then the extras.
    geo_coords = np.concatenate([w_coords[coded.source], w_coords[coded.extras]])
    geo_copy = np.concatenate([coded.copy_of, np.full(len(coded.extras), -1, np.int64)])
    geo_bytes = encode_coordinates(geo_coords, coded.add_to_real[coded.add_faces], geo_copy)
    copy_index = np.flatnonzero(coded.copy_of >= 0)
    copy_values = np.stack([np.diff(copy_index, prepend=-1) - 1, coded.copy_of[copy_index]], axis=1)
    copies_bytes = pack_zpacked(copy_values.astype(np.uint64))
    remainder_bytes = pack_zpacked(zigzag(np.diff(coded.remainder.ravel(), prepend=0)))

    user_welded = coded.welded_to_canonical[w_faces] if face_count else w_faces
    face_perm, corner_input = _match_faces(coded.welded_faces, user_welded, in_faces)
    canonical_to_input, input_to_canonical, weld_bytes = _unweld(
        coded, welding.weld_of_input, corner_input, vertex_count
    )
    canonical_faces = input_to_canonical[corner_input].reshape(-1, 3)
    order_bytes, flags, out_positions, out_faces, vertex_order = _order_part(
        order,
        grid.dequantised,
        canonical_faces,
        face_perm,
        canonical_to_input,
        input_to_canonical,
        in_faces,
        nearest_jumps,
    )
    flags |= FLAG_LOSSLESS if step is None else 0
    nearest = flags & (FLAG_NEAREST_VERTEX_JUMPS | FLAG_NEAREST_FACE_JUMPS)
    version = (
        NEAREST_VERSION if nearest else WELDS_VERSION if weld_bytes else 1 if order == "canonical" else FORMAT_VERSION
    )
    header = BASE_MESH_HEADER.build(
        dict(
            version=version,
            flags=flags,
            coordinate_bits=grid.coordinate_bits,
            reserved=0,
            vertex_count=vertex_count,
            face_count=face_count,
            welded_vertex_count=welded_count,
            tg_vertex_count=coded.tg_vertex_count,
            tg_face_count=len(coded.add_faces),
            component_count=coded.component_count,
            copy_count=len(copy_index),
            remainder_face_count=len(coded.remainder),
            origin=[float(grid.origin[0]), float(grid.origin[1]), float(grid.origin[2])],
            step=grid.step,
            connectivity_size=len(coded.conn_bytes),
            copies_size=len(copies_bytes),
            remainder_size=len(remainder_bytes),
            geometry_size=len(geo_bytes),
            welds_size=len(weld_bytes),
            order_size=len(order_bytes),
        )
    )
    sections = (coded.conn_bytes, copies_bytes, remainder_bytes, geo_bytes, weld_bytes, order_bytes)
    return EncodedBaseMesh(
        payload=header + b"".join(sections),
        positions=out_positions,
        faces=out_faces,
        vertex_order=vertex_order,
        connectivity_size=len(coded.conn_bytes) + len(copies_bytes) + len(remainder_bytes) + len(weld_bytes),
        geometry_size=len(geo_bytes),
        order_size=len(order_bytes),
    )


def _conquer(w_faces: np.ndarray, welded_count: int) -> _Coded:
    """Split the welded faces into a manifold and a remainder, code the manifold's connectivity, and
    number the welded vertices canonically (coded primaries in ADD order, then the extras)."""
    split = split_manifold(w_faces, welded_count)
    mv = split.manifold_vertex_count
    if len(split.accepted_face_index):
        conn_bytes, res, component_count = encode_connectivity(
            split.closed_faces, mv + split.dummy_count, mv, len(split.accepted_face_index)
        )
        add_vertices, add_faces = res.vertex_order, res.faces
    else:
        conn_bytes, component_count = b"", 0
        add_vertices, add_faces = np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    is_dummy = add_vertices >= mv
    add_to_real = np.where(is_dummy, -1, np.cumsum(~is_dummy) - 1)
    source = split.source_vertex[add_vertices[~is_dummy]]  # welded vertex of each real coded vertex
    real_count = len(source)
    first_real = np.full(welded_count, -1, np.int64)
    if real_count:
        rev = np.arange(real_count - 1, -1, -1)
        first_real[source[rev]] = rev
    copy_of = np.where(first_real[source] == np.arange(real_count), -1, first_real[source])
    extras = np.flatnonzero(first_real < 0)
    canonical_to_welded = np.concatenate([source[copy_of < 0], extras])
    welded_to_canonical = np.empty(welded_count, np.int64)
    welded_to_canonical[canonical_to_welded] = np.arange(welded_count)
    real_faces_mask = ~is_dummy[add_faces].any(axis=1) if len(add_faces) else np.zeros(0, bool)
    tg_real_faces = add_faces[real_faces_mask]
    tg_canonical = (
        welded_to_canonical[source[add_to_real[tg_real_faces]]] if len(tg_real_faces) else np.zeros((0, 3), np.int64)
    )
    remainder = welded_to_canonical[w_faces[split.remainder_face_index]].reshape(-1, 3)
    return _Coded(
        conn_bytes=conn_bytes,
        component_count=component_count,
        tg_vertex_count=len(add_vertices),
        add_faces=add_faces,
        add_to_real=add_to_real,
        source=source,
        copy_of=copy_of,
        extras=extras,
        welded_to_canonical=welded_to_canonical,
        welded_faces=np.concatenate([tg_canonical, remainder]).reshape(-1, 3),
        remainder=remainder,
    )


def _match_faces(
    welded_faces: np.ndarray, user_welded: np.ndarray, in_faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(face_perm, corner_input)``: the coded face of each input face, and the input vertex of
    every coded corner (coded corner k of face j is input corner ``(k - shift) % 3`` of its input face)."""
    face_count = len(in_faces)
    _, canon_key = _lexmin_rotation(welded_faces)
    _, user_key = _lexmin_rotation(user_welded)
    order_c = np.lexsort((canon_key[:, 2], canon_key[:, 1], canon_key[:, 0]))
    order_u = np.lexsort((user_key[:, 2], user_key[:, 1], user_key[:, 0]))
    face_perm = np.empty(face_count, np.int64)
    face_perm[order_u] = order_c
    src = np.empty(face_count, np.int64)
    src[face_perm] = np.arange(face_count)
    shift = np.full(face_count, -1, np.int64)
    for k in (2, 1, 0):
        shift = np.where((np.roll(welded_faces, -k, axis=1) == user_welded[src]).all(axis=1), k, shift)
    if face_count and shift.min() < 0:
        raise RuntimeError("face matching lost a face (bug)")
    corner_input = np.take_along_axis(in_faces[src], (np.arange(3)[None, :] - shift[:, None]) % 3, axis=1)
    return face_perm, corner_input


def _unweld(
    coded: _Coded, weld_of_input: np.ndarray, corner_input: np.ndarray, vertex_count: int
) -> tuple[np.ndarray, np.ndarray, bytes]:
    """Number the input vertices of each welded vertex by first use in coded corner order:
    ``(canonical_to_input, input_to_canonical, welds section)`` (empty when nothing is welded)."""
    welded_count = len(coded.welded_to_canonical)
    input_welded = coded.welded_to_canonical[weld_of_input]
    split_count = np.bincount(input_welded, minlength=welded_count)
    first_use = np.full(vertex_count, np.iinfo(np.int64).max, np.int64)
    flat_input = corner_input.ravel()
    if flat_input.size:
        np.minimum.at(first_use, flat_input, np.arange(flat_input.size, dtype=np.int64))
    canonical_to_input = np.lexsort((np.arange(vertex_count), first_use, input_welded))
    input_to_canonical = np.empty(vertex_count, np.int64)
    input_to_canonical[canonical_to_input] = np.arange(vertex_count)
    if welded_count == vertex_count:
        return canonical_to_input, input_to_canonical, b""
    welded_base = np.concatenate([[0], np.cumsum(split_count)[:-1]])
    input_copy = input_to_canonical - welded_base[input_welded]
    return (
        canonical_to_input,
        input_to_canonical,
        encode_welds_v3(coded.welded_faces, input_copy[corner_input], split_count),
    )


def _order_part(
    order: str,
    dequantised: np.ndarray,
    canonical_faces: np.ndarray,
    face_perm: np.ndarray,
    canonical_to_input: np.ndarray,
    input_to_canonical: np.ndarray,
    in_faces: np.ndarray,
    nearest_jumps: bool,
) -> tuple[bytes, int, np.ndarray, np.ndarray, np.ndarray]:
    """The order section (spec/base-mesh.md 9) ``order`` asks for, with the header flags it sets
    (all but ``lossless``) and what the decoder will rebuild: ``(section, flags, positions, faces,
    vertex_order)``."""
    vertex_count = len(canonical_to_input)
    if order == "canonical":
        return b"", 0, dequantised[canonical_to_input], canonical_faces.astype(np.int32), canonical_to_input
    face_walk = face_nearest = faces_in_coder_order = False
    canonical_positions = dequantised[canonical_to_input] if nearest_jumps else None
    walk, vertex_nearest = _shorter_walk(
        input_to_canonical, vertex_neighbours(canonical_faces, vertex_count), canonical_positions
    )
    vertex_walk = bytes((VERTEX_CODING_WALK,)) + walk
    vertices_only = None
    if order == "vertices":
        # The user's vertex order often follows the user's face order (exporters number vertices
        # by first use): then restoring the face order too can cost less than the vertex order alone.
        rank = _first_appearance_rank(canonical_faces, vertex_count)
        vertex_part, vertices_only_walk = _vertex_part(rank[input_to_canonical], vertex_walk)
        vertices_only = _ORDER_HEADER.pack(0, len(vertex_part), 0) + vertex_part
    whole = _input_order_section(
        canonical_faces,
        face_perm,
        canonical_to_input,
        input_to_canonical,
        in_faces,
        vertex_walk,
        canonical_positions,
        beat=None if vertices_only is None else len(vertices_only),
    )
    if whole is not None and (vertices_only is None or len(whole[0]) <= len(vertices_only)):
        section, face_walk, face_nearest, vertex_part_walk = whole
        out_faces = in_faces.astype(np.int32)
    else:
        section = vertices_only
        out_faces = canonical_to_input[canonical_faces].astype(np.int32)
        faces_in_coder_order, vertex_part_walk = True, vertices_only_walk
    flags = (
        FLAG_KEEP_ORDER
        | (FLAG_CANONICAL_FACES if faces_in_coder_order else 0)
        | (FLAG_FACE_WALK if face_walk else 0)
        | (FLAG_NEAREST_VERTEX_JUMPS if vertex_nearest and vertex_part_walk else 0)
        | (FLAG_NEAREST_FACE_JUMPS if face_nearest and face_walk else 0)
    )
    return section, flags, dequantised, out_faces, np.arange(vertex_count, dtype=np.int64)


def _limit(what: str, value: int, limit: int, field: str, offset: int) -> None:
    if value > limit:
        raise LimitExceededError(describe(what, expected=f"<= {limit}", found=value, field=field, offset=offset))


def _corrupt(what: str, field: str, offset: int, expected=None, found=None) -> CorruptDataError:
    return CorruptDataError(describe(what, expected=expected, found=found, field=field, offset=offset))


def _pack_permutation(values: np.ndarray) -> bytes:
    """An ``ints`` part of section 9: ``zigzag(values[i] - values[i - 1] - 1)`` with ``values[-1] = -1``."""
    return pack_best(zigzag(np.diff(values, prepend=-1) - 1))


def _unpack_permutation(data: bytes, count: int, what: str, field: str, offset: int) -> np.ndarray:
    """Inverse of :func:`_pack_permutation`; the values MUST be a permutation of ``0 .. count - 1``."""
    values = np.cumsum(unzigzag(unpack_best(data, count, field=field, offset=offset)) + 1) - 1
    if count and not _is_permutation(values, count):
        raise _corrupt(what, field, offset)
    return values


def _shorter_walk(
    sequence: np.ndarray, lists, points: np.ndarray | None, ranked: bytes | None = None
) -> tuple[bytes, bool]:
    """The walk of ``sequence`` with rank jumps (spec 9.3; ``ranked`` if already coded) or nearest
    jumps over ``points`` (9.4, only when given, all finite, and the decoder's search stays within
    its budget), whichever is shorter (rank jumps on a tie), and whether it is the nearest one."""
    if points is None or not np.isfinite(points).all():
        return (encode_walk(sequence, lists, version=WALK_VERSION) if ranked is None else ranked), False
    if ranked is None:
        ranked, nearest = encode_walks(sequence, lists, WALK_VERSION, [None, points])
    else:
        nearest = encode_walks(sequence, lists, WALK_VERSION, [points])[0]
    return (nearest, True) if nearest is not None and len(nearest) < len(ranked) else (ranked, False)


def _vertex_part(ranks: np.ndarray, walk: bytes) -> tuple[bytes, bool]:
    """A vertex part of section 9.1: ``ranks`` (coding 0) or ``walk`` (coding 1, its byte included),
    whichever is shorter, and whether it is the walk."""
    coded_ranks = bytes((VERTEX_CODING_RANKS,)) + _pack_permutation(ranks)
    return (walk, True) if len(walk) < len(coded_ranks) else (coded_ranks, False)


def _input_order_section(
    canonical_faces,
    face_perm,
    canonical_to_input,
    input_to_canonical,
    in_faces,
    vertex_walk: bytes,
    canonical_positions: np.ndarray | None,
    beat: int | None = None,
) -> tuple[bytes, bool, bool, bool] | None:
    """Section 9 restoring the input's vertex and face order (corner rotation included); whether
    its face part is a walk (flag ``face_walk``) rather than deltas, whichever is shorter, and if
    so with nearest jumps; whether the vertex part is ``vertex_walk`` rather than ranks, whichever
    is shorter. ``None`` when the section is sure to be longer than ``beat`` bytes without its face
    part (whose walks are the costly part to code)."""
    face_count, vertex_count = len(in_faces), len(canonical_to_input)
    user_order_canon = canonical_faces[face_perm]
    rank = _first_appearance_rank(user_order_canon, vertex_count)
    mapped = canonical_to_input[user_order_canon]
    m, _ = _lexmin_rotation(mapped)
    r = np.full(face_count, -1, np.int64)
    for k in (2, 1, 0):
        r = np.where((np.roll(mapped, -k, axis=1) == in_faces).all(axis=1), k, r)
    if face_count and r.min() < 0:
        raise RuntimeError("face permutation lost a face (bug)")
    vertex_part, vertex_part_walk = _vertex_part(rank[input_to_canonical], vertex_walk)
    rotation_part = _code_rotations((r - m) % 3, _rotation_contexts(mapped, m, vertex_count)) if face_count else b""
    if beat is not None and _ORDER_HEADER.size + len(vertex_part) + len(rotation_part) > beat:
        return None
    face_part = _pack_permutation(face_perm)
    face_walk = nearest = False
    if face_count:
        lists = face_neighbours(canonical_faces)
        points = None if canonical_positions is None else face_points(canonical_faces, canonical_positions)
        ranked = None
        if beat is not None and points is not None:
            # Nearest jumps take well under half off a face walk: not tried when even a walk half
            # as long as the rank-jump one would not make this section the shorter.
            ranked = encode_walk(face_perm, lists, version=WALK_VERSION)
            if _ORDER_HEADER.size + len(vertex_part) + len(rotation_part) + len(ranked) // 2 > beat:
                points = None
        walk, nearest = _shorter_walk(face_perm, lists, points, ranked)
        face_walk = len(walk) < len(face_part)
        face_part = walk if face_walk else face_part
    section = (
        _ORDER_HEADER.pack(len(face_part), len(vertex_part), len(rotation_part))
        + face_part
        + vertex_part
        + rotation_part
    )
    return section, face_walk, face_walk and nearest, vertex_part_walk


def decode_base_mesh(payload: bytes, *, max_vertex_count: int, max_face_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Decode a payload of :func:`encode_base_mesh`: (positions float64 (N, 3), faces int32 (F, 3)).

    Raises :class:`TruncatedError`, :class:`CorruptDataError`, :class:`LimitExceededError` or
    :class:`UnsupportedVersionError` on bad bytes, and nothing else.
    """
    data = bytes(payload)
    header = _read_header(data, max_vertex_count, max_face_count)
    sections = _sections(data, header)
    welded_faces, coded_faces, geo_copy = _decode_topology(header, sections)
    positions = _decode_positions(header, sections["geometry"], coded_faces, geo_copy)
    del coded_faces  # an (F, 3) table: not kept while the order decodes
    if header.h.welds_size:
        positions, canonical_faces = _decode_welds(
            sections["welds"],
            positions,
            welded_faces,
            header.h.vertex_count,
            decode_welds_v3 if header.h.version >= WELDS_VERSION else decode_welds_v1,
        )
    else:
        canonical_faces = welded_faces
    if not header.keep_order:
        return positions, canonical_faces.astype(np.int32)
    return _decode_order(header, sections["order"], positions, canonical_faces)


@dataclass(frozen=True)
class _Header:
    """The checked base-mesh header (``h``, spec/base-mesh.md 2) and its flags."""

    h: object
    keep_order: bool
    lossless: bool
    canonical_faces: bool
    face_walk: bool
    vertex_nearest: bool
    face_nearest: bool


_SECTION_SIZES = (
    ("connectivity", "connectivity_size"),
    ("copies", "copies_size"),
    ("remainder", "remainder_size"),
    ("geometry", "geometry_size"),
    ("welds", "welds_size"),
    ("order", "order_size"),
)


def _read_header(data: bytes, max_vertex_count: int, max_face_count: int) -> _Header:
    """Parse the header and make every check of spec/base-mesh.md 2 that needs nothing else."""
    if len(data) < HEADER_SIZE:
        raise TruncatedError(
            describe(
                "base-mesh header",
                expected=f"{HEADER_SIZE} bytes",
                found=f"{len(data)} bytes",
                field="header",
                offset=0,
            )
        )
    h = BASE_MESH_HEADER.parse(data[:HEADER_SIZE])
    version, flags = h.version, h.flags
    if version not in FORMAT_VERSIONS:
        raise UnsupportedVersionError(
            describe(
                "base-mesh version",
                expected=" or ".join(map(str, FORMAT_VERSIONS)),
                found=version,
                field="version",
                offset=_AT["version"],
            )
        )
    known_flags = FLAG_KEEP_ORDER | FLAG_LOSSLESS | FLAG_CANONICAL_FACES | FLAG_FACE_WALK
    if version == NEAREST_VERSION:
        known_flags |= FLAG_NEAREST_VERTEX_JUMPS | FLAG_NEAREST_FACE_JUMPS
    if flags & ~known_flags or h.reserved:
        raise _corrupt("unknown flag bits", "flags", _AT["flags"], found=flags)
    if version == NEAREST_VERSION and not flags & (FLAG_NEAREST_VERTEX_JUMPS | FLAG_NEAREST_FACE_JUMPS):
        raise _corrupt("version 4 without nearest jumps", "flags", _AT["flags"], found=flags)
    header = _Header(
        h=h,
        keep_order=bool(flags & FLAG_KEEP_ORDER),
        lossless=bool(flags & FLAG_LOSSLESS),
        canonical_faces=bool(flags & FLAG_CANONICAL_FACES),
        face_walk=bool(flags & FLAG_FACE_WALK),
        vertex_nearest=bool(flags & FLAG_NEAREST_VERTEX_JUMPS),
        face_nearest=bool(flags & FLAG_NEAREST_FACE_JUMPS),
    )
    if header.canonical_faces and not header.keep_order:
        raise _corrupt("canonical_faces flag without keep_order", "flags", _AT["flags"], found=flags)
    if header.face_walk and (not header.keep_order or header.canonical_faces or h.face_count == 0):
        raise _corrupt("face_walk flag without a face part", "flags", _AT["flags"], found=flags)
    if header.face_nearest and not header.face_walk:
        raise _corrupt("nearest face jumps without face_walk", "flags", _AT["flags"], found=flags)
    if header.vertex_nearest and not header.keep_order:
        raise _corrupt("nearest vertex jumps without keep_order", "flags", _AT["flags"], found=flags)
    _check_counts(h, max_vertex_count, max_face_count)
    _check_grid(h, header.lossless)
    return header


def _check_counts(h, max_vertex_count: int, max_face_count: int) -> None:
    """The counts' limits, before anything they declare is allocated."""
    if h.vertex_count < 1:
        raise _corrupt("vertex count", "vertex_count", _AT["vertex_count"], expected=">= 1", found=0)
    _limit("vertex count", h.vertex_count, max_vertex_count, "vertex_count", _AT["vertex_count"])
    _limit("face count", h.face_count, max_face_count, "face_count", _AT["face_count"])
    if h.welded_vertex_count < 1:
        raise _corrupt(
            "welded vertex count", "welded_vertex_count", _AT["welded_vertex_count"], expected=">= 1", found=0
        )
    _limit(
        "welded vertex count",
        h.welded_vertex_count,
        h.vertex_count,
        "welded_vertex_count",
        _AT["welded_vertex_count"],
    )
    _limit(
        "remainder face count",
        h.remainder_face_count,
        h.face_count,
        "remainder_face_count",
        _AT["remainder_face_count"],
    )
    tg_real_faces = h.face_count - h.remainder_face_count
    # Each boundary edge adds one dummy face: at most 3 per real face.
    _limit("coded face count", h.tg_face_count, 4 * tg_real_faces, "tg_face_count", _AT["tg_face_count"])
    _limit("component count", h.component_count, tg_real_faces, "component_count", _AT["component_count"])
    _limit(
        "coded vertex count",
        h.tg_vertex_count,
        3 * tg_real_faces + h.component_count,
        "tg_vertex_count",
        _AT["tg_vertex_count"],
    )
    _limit("copy count", h.copy_count, h.tg_vertex_count, "copy_count", _AT["copy_count"])
    if (tg_real_faces > 0) != (h.component_count > 0):
        raise _corrupt("component count", "component_count", _AT["component_count"], found=h.component_count)


def _check_grid(h, lossless: bool) -> None:
    """Lossless: 32 coordinate bits, zero origin and step; quantised: a finite grid."""
    (ox, oy, oz), step = h.origin, h.step
    if lossless:
        if h.coordinate_bits != 32 or (ox, oy, oz, step) != (0.0, 0.0, 0.0, 0.0):
            raise _corrupt(
                "lossless header",
                "coordinate_bits",
                _AT["coordinate_bits"],
                expected="32 and zero origin/step",
                found=h.coordinate_bits,
            )
        return
    if h.coordinate_bits > _MAX_COORDINATE_BITS:
        raise _corrupt(
            "coordinate bits",
            "coordinate_bits",
            _AT["coordinate_bits"],
            expected=f"<= {_MAX_COORDINATE_BITS}",
            found=h.coordinate_bits,
        )
    if not (np.isfinite(step) and step > 0 and np.isfinite(ox) and np.isfinite(oy) and np.isfinite(oz)):
        raise _corrupt("grid origin/step", "step", _AT["step"], expected="finite, step > 0", found=step)


def _sections(data: bytes, header: _Header) -> dict[str, tuple[bytes, int]]:
    """The six sections, ``name -> (bytes, offset)``, once their sizes add up to the payload's."""
    h = header.h
    total = HEADER_SIZE + sum(h[field] for _, field in _SECTION_SIZES)
    if total > len(data):
        raise TruncatedError(
            describe(
                "base-mesh payload",
                expected=f"{total} bytes",
                found=f"{len(data)} bytes",
                field="section sizes",
                offset=_AT["connectivity_size"],
            )
        )
    if total < len(data):
        raise _corrupt(
            "base-mesh payload length", "section sizes", _AT["connectivity_size"], expected=total, found=len(data)
        )
    if header.keep_order != (h.order_size > 0):
        raise _corrupt("order section size", "order_size", _AT["order_size"], found=h.order_size)
    if (h.welded_vertex_count != h.vertex_count) != (h.welds_size > 0):
        raise _corrupt("welds section size", "welds_size", _AT["welds_size"], found=h.welds_size)
    off = HEADER_SIZE
    sections = {}
    for name, field in _SECTION_SIZES:
        sections[name] = (data[off : off + h[field]], off)
        off += h[field]
    return sections


def _decode_topology(header: _Header, sections: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Connectivity, copies and remainder (spec/base-mesh.md 4-6): ``(welded_faces, coded_faces,
    geo_copy)``, the faces over welded vertices, the conquest's faces over real coded vertices
    (what the geometry is predicted along) and the copy of each coded vertex (-1: none)."""
    h = header.h
    if h.component_count:
        conn, conn_off = sections["connectivity"]
        res = decode_connectivity(
            conn,
            offset=conn_off,
            component_count=h.component_count,
            vertex_total=h.tg_vertex_count,
            face_total=h.tg_face_count,
        )
        is_dummy, add_faces = res.is_dummy, res.faces
    else:
        if h.connectivity_size or h.tg_vertex_count or h.tg_face_count:
            raise _corrupt("connectivity without components", "connectivity", HEADER_SIZE)
        is_dummy, add_faces = np.zeros(0, bool), np.zeros((0, 3), np.int64)
    tg_real_faces = h.face_count - h.remainder_face_count
    add_to_real = np.where(is_dummy, -1, np.cumsum(~is_dummy) - 1)
    real_count = int((~is_dummy).sum())
    real_faces_mask = ~is_dummy[add_faces].any(axis=1) if len(add_faces) else np.zeros(0, bool)
    if int(real_faces_mask.sum()) != tg_real_faces:
        raise _corrupt(
            "coded real face count",
            "connectivity",
            HEADER_SIZE,
            expected=tg_real_faces,
            found=int(real_faces_mask.sum()),
        )
    if h.copy_count > real_count or real_count - h.copy_count > h.welded_vertex_count:
        raise _corrupt("copy count", "copy_count", _AT["copy_count"], found=h.copy_count)
    copy_of = _decode_copies(sections["copies"], h.copy_count, real_count)
    is_copy = copy_of >= 0
    extra_count = h.welded_vertex_count - (real_count - h.copy_count)
    real_to_canonical = np.cumsum(~is_copy) - 1
    real_to_canonical = np.where(is_copy, real_to_canonical[np.maximum(copy_of, 0)], real_to_canonical)

    rem_data, rem_off = sections["remainder"]
    count = h.remainder_face_count
    rem_flat = np.cumsum(unzigzag(unpack_zpacked(rem_data, 3 * count, field="remainder", offset=rem_off)))
    if rem_flat.size and (rem_flat.min() < 0 or rem_flat.max() >= h.welded_vertex_count):
        raise _corrupt("remainder vertex index", "remainder", rem_off, expected=f"in [0, {h.welded_vertex_count})")
    tg_real = add_faces[real_faces_mask]
    tg_canonical = real_to_canonical[add_to_real[tg_real]] if len(tg_real) else np.zeros((0, 3), np.int64)
    welded_faces = np.concatenate([tg_canonical.reshape(-1, 3), rem_flat.reshape(-1, 3)])
    geo_copy = np.concatenate([copy_of, np.full(extra_count, -1, np.int64)])
    return welded_faces, add_to_real[add_faces], geo_copy


def _decode_copies(section: tuple[bytes, int], copy_count: int, real_count: int) -> np.ndarray:
    """Copies (spec/base-mesh.md 5): the primary of each real coded vertex, -1 where it is one."""
    copies_data, copies_off = section
    copy_values = unpack_zpacked(copies_data, 2 * copy_count, field="copies", offset=copies_off).reshape(-1, 2)
    copy_of = np.full(real_count, -1, np.int64)
    if copy_count:
        gaps = copy_values[:, 0]
        if int(gaps.max()) > real_count:
            raise _corrupt("copy index gap", "copies", copies_off, found=int(gaps.max()))
        copy_index = np.cumsum(gaps.astype(np.int64) + 1) - 1
        primary = copy_values[:, 1]
        if copy_index[-1] >= real_count or int(primary.max()) >= real_count:
            raise _corrupt("copy index", "copies", copies_off, expected=f"< {real_count}")
        primary = primary.astype(np.int64)
        if np.any(primary >= copy_index):
            raise _corrupt("copy refers to a later vertex", "copies", copies_off)
        copy_of[copy_index] = primary
        if np.any(copy_of[primary] >= 0):
            raise _corrupt("copy refers to a copy", "copies", copies_off)
    return copy_of


def _decode_positions(
    header: _Header, section: tuple[bytes, int], coded_faces: np.ndarray, geo_copy: np.ndarray
) -> np.ndarray:
    """Geometry (spec/base-mesh.md 7): the welded vertices' float64 positions."""
    h = header.h
    geo_data, geo_off = section
    coords = decode_coordinates(
        geo_data, offset=geo_off, faces=coded_faces, copy_of=geo_copy, value_bits=h.coordinate_bits
    )
    coords = coords[geo_copy < 0]
    if header.lossless:
        return ordered_to_float32(coords).astype(np.float64)
    if coords.size and (coords.min() < 0 or coords.max() >= (1 << h.coordinate_bits)):
        raise _corrupt("grid coordinate", "geometry", geo_off, expected=f"in [0, 2**{h.coordinate_bits})")
    with np.errstate(over="ignore", invalid="ignore"):
        positions = _dequantise(coords, np.array(list(h.origin)), h.step)
    if not np.all(np.isfinite(positions)):
        raise _corrupt("dequantised position", "step", _AT["step"], expected="finite values", found="overflow")
    return positions


def _decode_order(
    header: _Header, section: tuple[bytes, int], positions: np.ndarray, canonical_faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Order (spec/base-mesh.md 9): the positions and faces in the user's order."""
    h = header.h
    version, face_count, vertex_count = h.version, h.face_count, h.vertex_count
    order_data, order_off = section
    if len(order_data) < _ORDER_HEADER.size:
        raise TruncatedError(
            describe(
                "order header",
                expected=f"{_ORDER_HEADER.size} bytes",
                found=f"{len(order_data)} bytes",
                field="order",
                offset=order_off,
            )
        )
    face_size, vertex_size, rotation_size = _ORDER_HEADER.unpack_from(order_data, 0)
    if _ORDER_HEADER.size + face_size + vertex_size + rotation_size != len(order_data):
        raise _corrupt(
            "order part sizes",
            "order",
            order_off,
            expected=len(order_data) - _ORDER_HEADER.size,
            found=face_size + vertex_size + rotation_size,
        )
    p = _ORDER_HEADER.size
    face_part = order_data[p : p + face_size]
    vertex_part = order_data[p + face_size : p + face_size + vertex_size]
    rotation_part = order_data[p + face_size + vertex_size :]
    if header.canonical_faces:
        if face_size or rotation_size:
            raise _corrupt(
                "face or rotation part with canonical faces",
                "order",
                order_off,
                expected="0 and 0",
                found=(face_size, rotation_size),
            )
        face_perm = np.arange(face_count, dtype=np.int64)
    elif header.face_walk:
        face_perm = decode_walk(
            face_part,
            face_neighbours(canonical_faces),
            face_count,
            field="order.faces",
            offset=order_off + p,
            version=min(version, WALK_VERSION),
            points=face_points(canonical_faces, positions) if header.face_nearest else None,
        )
    else:
        face_perm = _unpack_permutation(face_part, face_count, "face permutation", "order.faces", order_off + p)
    user_order_canon = canonical_faces[face_perm]
    vertex_off = order_off + p + face_size
    coding = VERTEX_CODING_RANKS
    if header.canonical_faces or version >= 2:
        if not vertex_part:
            raise TruncatedError(
                describe(
                    "vertex coding byte", expected="1 byte", found="0 bytes", field="order.vertices", offset=vertex_off
                )
            )
        coding, vertex_part, vertex_off = vertex_part[0], vertex_part[1:], vertex_off + 1
        if coding not in (VERTEX_CODING_RANKS, VERTEX_CODING_WALK):
            raise _corrupt("vertex coding", "order.vertices", vertex_off - 1, expected="0 or 1", found=coding)
    if header.vertex_nearest and coding != VERTEX_CODING_WALK:
        raise _corrupt(
            "nearest vertex jumps without a vertex walk",
            "order.vertices",
            vertex_off - 1,
            expected=VERTEX_CODING_WALK,
            found=coding,
        )
    if coding == VERTEX_CODING_WALK:
        canonical_of_user = decode_walk(
            vertex_part,
            vertex_neighbours(canonical_faces, vertex_count),
            vertex_count,
            field="order.vertices",
            offset=vertex_off,
            version=min(version, WALK_VERSION),
            points=positions if header.vertex_nearest else None,
        )
    else:
        rank = _first_appearance_rank(user_order_canon, vertex_count)
        ranks_by_user = _unpack_permutation(
            vertex_part, vertex_count, "vertex permutation", "order.vertices", vertex_off
        )
        canonical_of_rank = np.empty(vertex_count, np.int64)
        canonical_of_rank[rank] = np.arange(vertex_count)
        canonical_of_user = canonical_of_rank[ranks_by_user]
    user_of_canonical = np.empty(vertex_count, np.int64)
    user_of_canonical[canonical_of_user] = np.arange(vertex_count)
    mapped = user_of_canonical[user_order_canon]
    rot_off = order_off + p + face_size + vertex_size
    if face_count and not header.canonical_faces:
        m, _ = _lexmin_rotation(mapped)
        contexts = _rotation_contexts(mapped, m, vertex_count) if version >= 2 else np.zeros(face_count, np.int64)
        shifts = _decode_rotations(rotation_part, contexts, rot_off)
        faces_out = _roll_rows(mapped, (shifts + m) % 3)
    else:
        if rotation_size:
            raise _corrupt("rotation stream without faces", "order.rotations", rot_off)
        faces_out = mapped.reshape(-1, 3)
    return positions[canonical_of_user], faces_out.astype(np.int32)


def _decode_welds(section, welded_positions, welded_faces, vertex_count, decode_copies):
    """Expand welded vertices into their input vertices (positions repeated, corners re-pointed)."""
    data, off = section
    split_count, corner_copy = decode_copies(data, off, welded_faces, vertex_count, len(welded_positions))
    base = np.concatenate([[0], np.cumsum(split_count)[:-1]])
    corner = base[welded_faces] + corner_copy
    return np.repeat(welded_positions, split_count, axis=0), corner.reshape(-1, 3)


def _is_permutation(values: np.ndarray, count: int) -> bool:
    if values.size != count:
        return False
    if count == 0:
        return True
    if values.min() < 0 or values.max() >= count:
        return False
    return bool(np.all(np.bincount(values, minlength=count) == 1))
