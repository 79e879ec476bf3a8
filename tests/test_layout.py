"""Declared byte layouts: offsets derived from them agree with the spec's tables, and a decoder's
errors name a bad field at its offset."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import trimesh

from rtcodec.errors import CorruptDataError
from rtcodec.format.layout import field_offsets, fixed_fields
from rtcodec.mesh import decode_base_mesh, encode_base_mesh
from rtcodec.mesh.codec import BASE_MESH_HEADER, HEADER_SIZE

# spec/base-mesh.md section 2, as its table gives them
SPEC_BASE_MESH_OFFSETS = {
    "version": 0,
    "flags": 1,
    "coordinate_bits": 2,
    "reserved": 3,
    "vertex_count": 4,
    "face_count": 8,
    "welded_vertex_count": 12,
    "tg_vertex_count": 16,
    "tg_face_count": 20,
    "component_count": 24,
    "copy_count": 28,
    "remainder_face_count": 32,
    "origin": 36,
    "step": 60,
    "connectivity_size": 68,
    "copies_size": 72,
    "remainder_size": 76,
    "geometry_size": 80,
    "welds_size": 84,
    "order_size": 88,
}


def test_base_mesh_header_offsets_are_the_spec_table():
    assert field_offsets(BASE_MESH_HEADER) == SPEC_BASE_MESH_OFFSETS
    assert HEADER_SIZE == 92
    fields = {name: (size, fmt) for name, _, size, fmt in fixed_fields(BASE_MESH_HEADER)}
    assert fields["origin"] == (24, "<ddd") and fields["step"] == (8, "<d") and fields["flags"] == (1, "<B")
    assert sum(size for size, _ in fields.values()) == 92


def _payload() -> bytes:
    box = trimesh.creation.box()
    return encode_base_mesh(np.asarray(box.vertices), np.asarray(box.faces), step=0.01, order="input").payload


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("vertex_count", 0, "vertex count"),
        ("welded_vertex_count", 0, "welded vertex count"),
        ("step", -1.0, "grid origin/step"),
        ("coordinate_bits", 63, "coordinate bits"),
    ],
)
def test_a_bad_header_field_is_named_at_its_offset(name, value, message):
    payload = bytearray(_payload())
    offset = SPEC_BASE_MESH_OFFSETS[name]
    fmt = dict((n, f) for n, _, _, f in fixed_fields(BASE_MESH_HEADER))[name]
    struct.pack_into(fmt, payload, offset, value)
    with pytest.raises(CorruptDataError, match=rf"{message}.*field '{name}'.*byte offset {offset}\b"):
        decode_base_mesh(bytes(payload), max_vertex_count=1000, max_face_count=1000)
