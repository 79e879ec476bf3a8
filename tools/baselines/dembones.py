"""Skinning decomposition (Dem Bones, Le & Deng 2012) as a codec (optional: ``py-dem-bones``).

Encoder: Dem Bones fits ``B`` rigid bones, sparse convex weights (at most
``max_influences`` per vertex) and one rigid transform per bone per frame, so
that ``x_ij ~ sum_b w_bj (R_ib r_j + t_ib)`` with ``r`` the rest pose (frame 0).
Stored, quantised at one step ``step`` (positions) and ``step / radius``
(rotation vectors; ``radius`` is the largest distance of a rest vertex from the
rest centroid ``c``):

- rest pose ``r`` (integers; predicted over the mesh's spanning tree when
  faces are given, else along the vertex order; decode then needs the faces);
- per frame and bone the rotation vector and ``u = R c + t`` (the image of the
  centroid, so a rotation error moves vertices by at most ``radius`` times it),
  predicted along time (order 0, 1 or 2, the smallest stream wins);
- per vertex the count of nonzero weights, their bone indices and the weights
  at ``weight_bits`` (decoder renormalises each vertex's weights to sum 1).

Decoder: ``x_ij = sum_b w_bj (R_ib (r_j - c) + u_ib)`` with the dequantised values.
"""

from __future__ import annotations

import struct

import numpy as np

from rtcodec.errors import (
    CorruptDataError,
    InvalidArgumentError,
    LimitExceededError,
    describe,
)
from rtcodec.rt.basis import rotation_matrices, rotation_vectors

from ._pack import (
    MAX_STREAM_VALUES,
    SectionReader,
    SectionWriter,
    SpanningTree,
    pack_ints,
    quantise,
    unpack_ints,
)
from .pca import (
    _pack_predicted,
    _unpack_predicted,
)

__all__ = ["available", "decode", "encode", "encode_solution", "solve"]

_MAGIC = b"RDEM"
_HEADER = struct.Struct("<IIIBBxxddd3d")  # M, N, B, weight_bits, mesh prediction, step, angular_step, unused, centroid

try:
    from py_dem_bones import solve_skinning as _solve_skinning
except ImportError:  # optional peer
    _solve_skinning = None


def available() -> bool:
    return _solve_skinning is not None


def solve(animation, faces: np.ndarray, *, bones: int, iterations: int = 20, max_influences: int = 4):
    """Run Dem Bones; returns ``(weights (B, N), transforms (M, B, 4, 4))`` float64."""
    if _solve_skinning is None:
        raise ImportError("py-dem-bones is not installed (pip install rtcodec[peers])")
    frames = np.asarray(getattr(animation, "vertices", animation), dtype=np.float64)
    if not 1 <= bones <= frames.shape[1]:
        raise InvalidArgumentError(describe("Dem Bones bone count", expected=f"1..{frames.shape[1]}", found=bones))
    result = _solve_skinning(
        frames[0], frames, int(bones), faces=np.asarray(faces), max_influences=max_influences, iterations=iterations
    )
    return np.asarray(result.weights), np.asarray(result.transforms)


def _rest_tree(faces, vertex_count: int) -> SpanningTree:
    faces = np.asarray(faces).reshape(-1, 3)
    if faces.size and (faces.min() < 0 or faces.max() >= vertex_count):
        raise InvalidArgumentError(
            describe("Dem Bones faces", expected=f"indices below {vertex_count}", found=int(faces.max()))
        )
    return SpanningTree(faces, vertex_count)


def encode_solution(
    animation,
    weights: np.ndarray,
    transforms: np.ndarray,
    *,
    step: float,
    weight_bits: int = 10,
    faces: np.ndarray | None = None,
    level: int = 19,
) -> bytes:
    """Quantise and code a Dem Bones solution (see module doc)."""
    frames = np.asarray(getattr(animation, "vertices", animation), dtype=np.float64)
    if not (np.isfinite(step) and step > 0) or not 2 <= weight_bits <= 16:
        raise InvalidArgumentError(
            describe("Dem Bones step / weight bits", expected="step > 0, bits 2..16", found=(step, weight_bits))
        )
    frame_count, vertex_count, _ = frames.shape
    bone_count = weights.shape[0]
    rest = frames[0]
    centroid = rest.mean(axis=0)
    radius = float(np.sqrt(np.sum((rest - centroid) ** 2, axis=1)).max()) or 1.0
    angular_step = step / radius
    rotations = transforms[:, :, :3, :3].reshape(-1, 3, 3)
    rotvecs = rotation_vectors(rotations).reshape(frame_count, bone_count, 3)
    images = np.einsum("fbij,j->fbi", transforms[:, :, :3, :3], centroid) + transforms[:, :, :3, 3]
    rest_integers = quantise(rest, step)
    motion_integers = np.concatenate([quantise(rotvecs, angular_step), quantise(images, step)], axis=2).reshape(
        frame_count, bone_count * 6
    )
    nonzero = weights > 0
    counts = nonzero.sum(axis=0)
    vertex_index, bone_index = np.nonzero(nonzero.T)  # sorted by vertex, then bone
    weight_integers = np.rint(weights[bone_index, vertex_index] * ((1 << weight_bits) - 1)).astype(np.int64)
    writer = SectionWriter(_MAGIC)
    writer.add(
        _HEADER.pack(
            frame_count,
            vertex_count,
            bone_count,
            weight_bits,
            int(faces is not None),
            step,
            angular_step,
            0.0,
            *centroid,
        )
    )
    if faces is None:
        rest_residuals = np.concatenate([rest_integers[:1], np.diff(rest_integers, axis=0)])
    else:
        rest_residuals = _rest_tree(faces, vertex_count).residuals(rest_integers, axis=0)
    writer.add(pack_ints(rest_residuals.T, level=level))
    writer.add(_pack_predicted(motion_integers, level=level))
    writer.add(pack_ints(counts, level=level))
    writer.add(pack_ints(bone_index, level=level))
    writer.add(pack_ints(weight_integers, level=level))
    return writer.getvalue()


def encode(
    animation,
    faces: np.ndarray,
    *,
    bones: int,
    step: float,
    iterations: int = 20,
    max_influences: int = 4,
    weight_bits: int = 10,
) -> bytes:
    weights, transforms = solve(animation, faces, bones=bones, iterations=iterations, max_influences=max_influences)
    return encode_solution(animation, weights, transforms, step=step, weight_bits=weight_bits, faces=faces)


def decode(data: bytes, *, faces: np.ndarray | None = None) -> np.ndarray:
    """Decode to float32 ``(M, N, 3)``; ``faces`` as given to the encoder, if any."""
    reader = SectionReader(data, _MAGIC, what="Dem Bones stream")
    header = reader.next("header")
    if len(header) != _HEADER.size:
        raise CorruptDataError(describe("Dem Bones header", expected=f"{_HEADER.size} bytes", found=len(header)))
    frame_count, vertex_count, bone_count, weight_bits, mesh_prediction, step, angular_step, _, *centroid = (
        _HEADER.unpack(header)
    )
    if (
        frame_count < 1
        or vertex_count < 1
        or bone_count < 1
        or frame_count * vertex_count * 3 > MAX_STREAM_VALUES
        or frame_count * bone_count * 6 > MAX_STREAM_VALUES
    ):
        raise LimitExceededError(describe("Dem Bones sizes", found=f"M={frame_count} N={vertex_count} B={bone_count}"))
    if mesh_prediction and faces is None:
        raise InvalidArgumentError(
            "Dem Bones stream uses mesh prediction: decode needs the faces given to the encoder (faces=...)"
        )
    if not (step > 0 and angular_step > 0 and 2 <= weight_bits <= 16 and mesh_prediction <= 1):
        raise CorruptDataError(describe("Dem Bones steps", found=(step, angular_step, weight_bits)))
    rest_residuals = (
        unpack_ints(reader.next("rest"), expected_count=vertex_count * 3, what="Dem Bones rest pose")
        .reshape(3, vertex_count)
        .T
    )
    if mesh_prediction:
        rest = _rest_tree(faces, vertex_count).values(rest_residuals, axis=0) * step
    else:
        rest = np.cumsum(rest_residuals, axis=0) * step
    motion = _unpack_predicted(reader.next("motion"), (frame_count, bone_count * 6), what="Dem Bones motion").reshape(
        frame_count, bone_count, 6
    )
    counts = unpack_ints(reader.next("counts"), expected_count=vertex_count, what="Dem Bones weight counts")
    if counts.min() < 0 or counts.max() > bone_count:
        raise CorruptDataError(describe("Dem Bones weight count", expected=f"0..{bone_count}", found=int(counts.max())))
    total = int(counts.sum())
    bone_index = unpack_ints(reader.next("bones"), expected_count=total, what="Dem Bones bone indices")
    weight_values = unpack_ints(reader.next("weights"), expected_count=total, what="Dem Bones weights") / (
        (1 << weight_bits) - 1
    )
    reader.finish()
    if total and (bone_index.min() < 0 or bone_index.max() >= bone_count):
        raise CorruptDataError(
            describe("Dem Bones bone index", expected=f"< {bone_count}", found=int(bone_index.max()))
        )
    vertex_index = np.repeat(np.arange(vertex_count), counts)
    sums = np.bincount(vertex_index, weights=weight_values, minlength=vertex_count)
    weight_values = weight_values / np.where(sums > 0, sums, 1.0)[vertex_index]
    rotations = rotation_matrices(motion[:, :, :3].reshape(-1, 3) * angular_step).reshape(frame_count, bone_count, 3, 3)
    images = motion[:, :, 3:] * step
    local = rest - np.asarray(centroid)
    output = np.zeros((frame_count, vertex_count, 3))
    # one pass per weight slot keeps memory at (M, N, 3), not (M, B, N, 3)
    for bone in range(bone_count):
        selected = bone_index == bone
        if not selected.any():
            continue
        vertices = vertex_index[selected]
        moved = np.einsum("fij,vj->fvi", rotations[:, bone], local[vertices]) + images[:, bone, None, :]
        output[:, vertices] += weight_values[selected][None, :, None] * moved
    return output.astype(np.float32)
