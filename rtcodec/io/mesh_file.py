"""Base meshes for point caches: faces (and rest vertices) from OBJ, PLY, OFF or STL.

OBJ uses this package's own reader (:mod:`.obj`); PLY, OFF and STL use trimesh with
``process=False, maintain_order=True`` so that the vertex count and order stay as stored
(an STL stores 3 unshared corners per triangle, so its vertex count is 3 x faces).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError, UnsupportedInputError, describe
from ._files import require_file
from .obj import read_obj

__all__ = ["read_base_mesh", "BASE_MESH_SUFFIXES"]

BASE_MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl")


def read_base_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices float32 (n, 3), faces int32 (f, 3))`` of a mesh file."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in BASE_MESH_SUFFIXES:
        raise UnsupportedInputError(
            describe("unknown base mesh format", expected=" ".join(BASE_MESH_SUFFIXES), found=repr(suffix), path=path)
        )
    require_file(path)
    if suffix == ".obj":
        mesh = read_obj(path)
        return mesh.vertices, mesh.faces
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type=suffix[1:], process=False, maintain_order=True, force="mesh")
    except Exception as error:  # trimesh raises many unrelated types on bad files
        raise InputFileError(describe(f"cannot read mesh ({type(error).__name__}: {error})", path=path)) from error
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float32)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(vertices) == 0:
        raise InputFileError(describe("base mesh has no vertices", path=path))
    return vertices, faces.astype(np.int32).reshape(-1, 3)
