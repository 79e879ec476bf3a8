"""MESH: the base mesh, its codec byte then that codec's bytes (spec/rtb-v1.md 4.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import CorruptDataError, UnsupportedVersionError, describe
from ..constants import MESH_CODEC_RAW, MESH_CODEC_VALENCE


@dataclass(frozen=True)
class MeshRecord:
    """MESH: ``u8 mesh_codec`` then that codec's bytes (raw: float32 positions, int32 faces)."""

    mesh_codec: int
    body: bytes

    def to_payload(self) -> bytes:
        return bytes([self.mesh_codec]) + self.body

    @classmethod
    def from_payload(cls, data: bytes) -> "MeshRecord":
        if not data:
            raise CorruptDataError(
                describe("MESH payload empty", expected="a mesh_codec byte", found="0 bytes", chunk="MESH")
            )
        if data[0] not in (MESH_CODEC_RAW, MESH_CODEC_VALENCE):
            raise UnsupportedVersionError(
                describe("unknown mesh_codec", expected="0 or 1", found=data[0], chunk="MESH", field="mesh_codec")
            )
        return cls(data[0], bytes(data[1:]))

    @staticmethod
    def raw_body(positions: np.ndarray, faces: np.ndarray) -> bytes:
        return (
            np.ascontiguousarray(positions, dtype="<f4").tobytes() + np.ascontiguousarray(faces, dtype="<i4").tobytes()
        )

    @staticmethod
    def parse_raw_body(body: bytes, vertex_count: int, face_count: int) -> tuple[np.ndarray, np.ndarray]:
        expected = vertex_count * 12 + face_count * 12
        if len(body) != expected:
            raise CorruptDataError(
                describe(
                    "raw MESH body size",
                    expected=f"{expected} bytes for {vertex_count} vertices and {face_count} faces",
                    found=len(body),
                    chunk="MESH",
                )
            )
        positions = np.frombuffer(body, dtype="<f4", count=vertex_count * 3).reshape(vertex_count, 3).astype(np.float64)
        faces = np.frombuffer(body, dtype="<i4", offset=vertex_count * 12).reshape(face_count, 3).astype(np.int32)
        if not np.isfinite(positions).all():
            raise CorruptDataError(describe("MESH position is not finite", chunk="MESH", field="positions"))
        if face_count and (faces.min() < 0 or faces.max() >= vertex_count):
            raise CorruptDataError(
                describe(
                    "MESH face index out of range",
                    expected=f"[0, {vertex_count})",
                    found=f"[{faces.min()}, {faces.max()}]",
                    chunk="MESH",
                    field="faces",
                )
            )
        return positions, faces
