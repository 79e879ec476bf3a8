"""Bake one glTF 2.0 animation clip into a vertex sequence with constant connectivity.

What is baked:

* Geometry: every primitive of mode 4 (TRIANGLES) of every mesh reached from the scene
  (``scene``, else scene 0, else every root node), in depth-first pre-order of the node
  hierarchy (roots in listed order, children in listed order), and within a mesh, primitives in
  listed order. A mesh used by two nodes appears twice. Primitives of other modes are skipped
  and named in the notes. Vertices of primitive k follow those of primitive k-1; indices (or
  the implicit ``0 .. count-1`` of an unindexed primitive) are kept as given: nothing is
  welded, reordered or dropped.
* Times: the clip runs from the smallest to the largest keyframe time of its samplers;
  frame k is at ``t0 + k / fps`` for ``k = 0 .. floor((t1 - t0) * fps + 1e-6)``, so both ends
  are included when the duration is a multiple of ``1 / fps``. Before its first key a channel
  holds the first value, after its last key the last value.
* Interpolation: STEP, LINEAR (rotations by shortest-path slerp) and CUBICSPLINE (Hermite
  with tangents scaled by the key interval; rotations normalised afterwards).
* Transforms: local = T * R * S (or the node's ``matrix``); world = parent world * local.
  Positions come out in world space.
* Morph targets: ``p = base + sum_i w_i * target_i.POSITION``, weights from the node's
  animated ``weights``, else ``node.weights``, else ``mesh.weights``, else 0.
* Skinning (after morphing): ``p' = sum_j w_j * (world(joint_j) * inverseBind_j) * p`` over
  every JOINTS_n / WEIGHTS_n set; the skinned mesh node's own transform is ignored, as the spec
  requires. ``skin.skeleton`` is only a hint for the hierarchy root and does not change the
  result. Weights are normalised to sum to 1 per vertex (as three.js does; exported files hold
  rows summing well below 1); an all-zero row gets weight 1 on its first
  influence. A note is recorded when any row needed it.

``extensionsRequired`` naming a geometry extension this reader does not decode (Draco,
meshopt, GPU instancing) raises :class:`~rtcodec.errors.UnsupportedInputError`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputFileError, UnsupportedInputError, describe
from .gltf_container import GltfDocument, get_index, get_item, get_list, load_gltf, read_accessor

__all__ = ["GltfBake", "bake_gltf", "list_gltf_clips", "DEFAULT_BAKE_FPS"]

DEFAULT_BAKE_FPS = 30.0
TRIANGLES = 4
MAX_BAKED_NODE_FRAMES = 2**22  # node transforms kept for the whole clip: 128 bytes each
MAX_MORPH_VALUES = 2**26  # morph targets x vertices held in memory, per primitive
APPLIED_EXTENSIONS = {
    "KHR_mesh_quantization": "required extension 'KHR_mesh_quantization' applied (integer and normalized "
    "attributes read as floats)",
}
"""Required extensions this reader implements, with the note it makes of each."""

UNSUPPORTED_EXTENSIONS = {
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "EXT_mesh_gpu_instancing",
}
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


@dataclass
class _Primitive:
    node_index: int
    mesh_index: int
    primitive_index: int
    positions: np.ndarray  # float64 (n, 3)
    targets: np.ndarray  # float64 (t, n, 3)
    default_weights: np.ndarray  # float64 (t,)
    joints: np.ndarray | None  # int64 (n, k), indices into skin.joints
    weights: np.ndarray | None  # float64 (n, k)
    skin_index: int | None
    vertex_offset: int


@dataclass
class GltfBake:
    """A baked clip: faces fixed, frames computed on demand by :meth:`frame`."""

    faces: np.ndarray  # int32 (f, 3)
    vertex_count: int
    times: np.ndarray  # float64 (frames,), seconds
    fps: float
    clip_name: str
    clip_index: int
    notes: list[str]
    primitives: list[dict[str, int]]
    path: str
    _world: np.ndarray = field(repr=False)  # float64 (frames, nodes, 4, 4)
    _node_weights: dict[int, np.ndarray] = field(repr=False)  # node -> (frames, t)
    _primitives: list[_Primitive] = field(repr=False)
    _joint_matrices: dict[int, np.ndarray] = field(repr=False)  # skin -> (frames, j, 4, 4)

    @property
    def frame_count(self) -> int:
        return len(self.times)

    def frame(self, frame_index: int) -> np.ndarray:
        """World-space float32 ``(vertex_count, 3)`` positions at frame ``frame_index``."""
        out = np.empty((self.vertex_count, 3), dtype=np.float64)
        for primitive in self._primitives:
            positions = primitive.positions
            if len(primitive.targets):
                weights = self._node_weights.get(primitive.node_index)
                w = weights[frame_index] if weights is not None else primitive.default_weights
                positions = positions + np.tensordot(w, primitive.targets, axes=1)
            if primitive.skin_index is not None and primitive.joints is not None:
                joint_matrices = self._joint_matrices[primitive.skin_index][frame_index, :, :3]
                blended = np.zeros((len(positions), 3, 4))
                for influence in range(primitive.joints.shape[1]):  # a few (4 per set)
                    blended += (
                        primitive.weights[:, influence, None, None] * joint_matrices[primitive.joints[:, influence]]
                    )
                moved = np.einsum("nij,nj->ni", blended[:, :, :3], positions) + blended[:, :, 3]
            else:
                matrix = self._world[frame_index, primitive.node_index]
                moved = positions @ matrix[:3, :3].T + matrix[:3, 3]
            out[primitive.vertex_offset : primitive.vertex_offset + len(positions)] = moved
        frame = out.astype(np.float32)
        if not np.isfinite(frame).all():
            raise InputFileError(
                describe(
                    f"baked frame {frame_index} has non-finite positions (overflow or bad transforms)", path=self.path
                )
            )
        return frame

    def __iter__(self) -> Iterator[np.ndarray]:
        for index in range(self.frame_count):
            yield self.frame(index)


# --- maths -----------------------------------------------------------------------------


def quaternion_matrices(quaternions: np.ndarray) -> np.ndarray:
    """(m, 3, 3) rotation matrices of (m, 4) quaternions (x, y, z, w), normalised first."""
    q = np.asarray(quaternions, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(norm > 0, q / np.where(norm > 0, norm, 1), np.array([0, 0, 0, 1.0]))
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def trs_matrices(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(m, 4, 4) matrices T * R * S."""
    count = len(translation)
    matrices = np.zeros((count, 4, 4))
    matrices[:, :3, :3] = quaternion_matrices(rotation) * scale[:, None, :]
    matrices[:, :3, 3] = translation
    matrices[:, 3, 3] = 1.0
    return matrices


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of (m, 4) unit quaternions at fractions (m,)."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True).clip(1e-300)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True).clip(1e-300)
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    a = np.where(near, 1 - s, np.sin((1 - s) * theta) / safe)
    b = np.where(near, s, np.sin(s * theta) / safe)
    result = a[:, None] * q0 + b[:, None] * q1
    return result / np.linalg.norm(result, axis=1, keepdims=True).clip(1e-300)


def sample_channel(
    key_times: np.ndarray, values: np.ndarray, interpolation: str, times: np.ndarray, *, rotation: bool
) -> np.ndarray:
    """Values (m, c) at ``times`` of a sampler with keys ``key_times`` (k,).

    ``values`` is (k, c), or (k, 3, c) = (in-tangent, value, out-tangent) for CUBICSPLINE.
    """
    cubic = interpolation == "CUBICSPLINE"
    points = values[:, 1] if cubic else values
    key_count = len(key_times)
    if key_count == 1:
        return np.repeat(points[:1], len(times), axis=0)
    segment = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, key_count - 2)
    t0, t1 = key_times[segment], key_times[segment + 1]
    span = t1 - t0
    s = np.where(span > 0, (times - t0) / np.where(span > 0, span, 1), 0.0).clip(0.0, 1.0)
    before, after = times <= key_times[0], times >= key_times[-1]
    if interpolation == "STEP":
        result = points[np.where(s >= 1.0, segment + 1, segment)]
    elif interpolation == "LINEAR":
        if rotation:
            result = slerp(points[segment], points[segment + 1], s)
        else:
            result = points[segment] * (1 - s)[:, None] + points[segment + 1] * s[:, None]
    else:
        s2, s3 = s * s, s * s * s
        out_tangent = values[segment, 2] * span[:, None]
        in_tangent = values[segment + 1, 0] * span[:, None]
        result = (
            (2 * s3 - 3 * s2 + 1)[:, None] * points[segment]
            + (s3 - 2 * s2 + s)[:, None] * out_tangent
            + (-2 * s3 + 3 * s2)[:, None] * points[segment + 1]
            + (s3 - s2)[:, None] * in_tangent
        )
        if rotation:
            result = result / np.linalg.norm(result, axis=1, keepdims=True).clip(1e-300)
    result = np.where(before[:, None], points[0], result)
    result = np.where(after[:, None], points[-1], result)
    return result


# --- document walking ------------------------------------------------------------------


def _number_list(value: Any, length: int, doc: GltfDocument, where: str) -> np.ndarray:
    if (
        not isinstance(value, list)
        or len(value) != length
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise doc.error(f"{where} must be {length} numbers", found=repr(value)[:80])
    array = np.array(value, dtype=np.float64)
    if not np.isfinite(array).all():
        raise doc.error(f"{where} holds non-finite numbers")
    return array


def _check_extensions(doc: GltfDocument) -> list[str]:
    required = get_list(doc.json, "extensionsRequired", doc, "glTF")
    unsupported = sorted(set(map(str, required)) & UNSUPPORTED_EXTENSIONS)
    if unsupported:
        raise UnsupportedInputError(
            describe(
                "glTF requires extensions this reader does not decode", found=", ".join(unsupported), path=doc.path
            )
        )
    return [
        APPLIED_EXTENSIONS.get(str(name), f"required extension {name!r} ignored (does not affect positions)")
        for name in required
    ]


def _hierarchy(doc: GltfDocument) -> tuple[list[int], list[int | None], list[list[int]]]:
    """(scene roots, parent of each node, children of each node); checks it is a forest."""
    nodes = get_list(doc.json, "nodes", doc, "glTF")
    parent: list[int | None] = [None] * len(nodes)
    children: list[list[int]] = []
    for index in range(len(nodes)):
        node = get_item(doc, "nodes", index)
        kids = get_list(node, "children", doc, f"nodes[{index}]")
        checked = []
        for position in range(len(kids)):
            child = get_index({"c": kids[position]}, "c", doc, f"nodes[{index}].children[{position}]", "nodes")
            if parent[child] is not None or child == index:
                raise doc.error(
                    f"node {child} has more than one parent or is its own child (the node hierarchy must be a forest)"
                )
            parent[child] = index
            checked.append(child)
        children.append(checked)
    scenes = get_list(doc.json, "scenes", doc, "glTF")
    if scenes:
        scene_index = doc.json.get("scene", 0)
        scene = get_item(doc, "scenes", scene_index)
        roots = [
            get_index({"n": n}, "n", doc, f"scenes[{scene_index}].nodes", "nodes")
            for n in get_list(scene, "nodes", doc, f"scenes[{scene_index}]")
        ]
        for root in roots:
            if parent[root] is not None:
                raise doc.error(f"scene root node {root} has a parent")
    else:
        roots = [i for i in range(len(nodes)) if parent[i] is None]
    # a cycle leaves nodes unreachable from any parentless node
    seen = set()
    stack = [i for i in range(len(nodes)) if parent[i] is None]
    while stack:
        node = stack.pop()
        seen.add(node)
        stack.extend(children[node])
    if len(seen) != len(nodes):
        raise doc.error("the node hierarchy has a cycle", found=f"nodes {sorted(set(range(len(nodes))) - seen)[:8]}")
    return roots, parent, children


def _preorder(roots: list[int], children: list[list[int]]) -> list[int]:
    order = []
    stack = list(reversed(roots))
    while stack:
        node = stack.pop()
        order.append(node)
        stack.extend(reversed(children[node]))
    return order


def list_gltf_clips(path: str | Path) -> list[str]:
    """Names of the animations in a glTF file, in order (``animation_<i>`` when unnamed)."""
    doc = load_gltf(path)
    return _clip_names(doc)


def _clip_names(doc: GltfDocument) -> list[str]:
    animations = get_list(doc.json, "animations", doc, "glTF")
    names = []
    for index in range(len(animations)):
        name = get_item(doc, "animations", index).get("name")
        names.append(name if isinstance(name, str) and name else f"animation_{index}")
    return names


def _select_clip(doc: GltfDocument, clip: str | int | None) -> int:
    names = _clip_names(doc)
    if not names:
        raise UnsupportedInputError(
            describe(
                "glTF file has no animation to bake",
                expected="at least 1 entry in 'animations'",
                found=0,
                path=doc.path,
            )
        )
    if clip is None:
        return 0
    if isinstance(clip, str):
        if clip in names:
            return names.index(clip)
        if clip.strip().lstrip("-").isdigit():
            clip = int(clip)
        else:
            raise InputFileError(
                describe("no glTF animation has that name", expected=f"one of {names}", found=repr(clip), path=doc.path)
            )
    if isinstance(clip, bool) or not isinstance(clip, (int, np.integer)) or not 0 <= clip < len(names):
        raise InputFileError(
            describe(
                "glTF animation index out of range", expected=f"[0, {len(names)})", found=repr(clip), path=doc.path
            )
        )
    return int(clip)


def _read_primitives(
    doc: GltfDocument, order: list[int], notes: list[str]
) -> tuple[list[_Primitive], np.ndarray, list[dict[str, int]]]:
    primitives: list[_Primitive] = []
    faces_parts = []
    table = []
    offset = 0
    for node_index in order:
        node = get_item(doc, "nodes", node_index)
        mesh_index = get_index(node, "mesh", doc, f"nodes[{node_index}]", "meshes", required=False)
        if mesh_index is None:
            continue
        skin_index = get_index(node, "skin", doc, f"nodes[{node_index}]", "skins", required=False)
        mesh = get_item(doc, "meshes", mesh_index)
        mesh_prims = get_list(mesh, "primitives", doc, f"meshes[{mesh_index}]")
        for prim_index in range(len(mesh_prims)):
            where = f"meshes[{mesh_index}].primitives[{prim_index}]"
            prim = mesh_prims[prim_index]
            if not isinstance(prim, dict):
                raise doc.error(f"{where} must be an object")
            mode = prim.get("mode", TRIANGLES)
            if mode != TRIANGLES:
                notes.append(f"{where} (node {node_index}) skipped: mode {mode!r} is not TRIANGLES (4)")
                continue
            attributes = prim.get("attributes")
            if not isinstance(attributes, dict) or "POSITION" not in attributes:
                raise doc.error(f"{where} has no POSITION attribute")
            positions = _vec3(doc, attributes["POSITION"], f"{where}.POSITION")
            vertex_count = len(positions)
            if "indices" in prim:
                indices_index = get_index(prim, "indices", doc, where, "accessors")
                indices = read_accessor(doc, indices_index, where=f"{where}.indices", as_float=False)
                if indices.shape[1] != 1 or indices.dtype.kind != "u":
                    raise doc.error(f"{where}.indices must be unsigned integer scalars")
                indices = indices[:, 0].astype(np.int64)
            else:
                indices = np.arange(vertex_count, dtype=np.int64)
            if len(indices) % 3:
                raise doc.error(f"{where}: index count is not a multiple of 3", found=len(indices))
            if len(indices) and int(indices.max()) >= vertex_count:
                raise doc.error(
                    f"{where}: vertex index out of range", expected=f"< {vertex_count}", found=int(indices.max())
                )
            targets_json = get_list(prim, "targets", doc, where)
            if len(targets_json) * vertex_count > MAX_MORPH_VALUES:
                raise UnsupportedInputError(
                    describe(
                        f"{where}: too many morph target values",
                        expected=f"targets x vertices <= {MAX_MORPH_VALUES}",
                        found=f"{len(targets_json)} x {vertex_count}",
                        path=doc.path,
                    )
                )
            targets = np.zeros((len(targets_json), vertex_count, 3))
            for target_index, target in enumerate(targets_json):
                if not isinstance(target, dict):
                    raise doc.error(f"{where}.targets[{target_index}] must be an object")
                if "POSITION" in target:
                    displacement = _vec3(doc, target["POSITION"], f"{where}.targets[{target_index}].POSITION")
                    if len(displacement) != vertex_count:
                        raise doc.error(
                            f"{where}.targets[{target_index}].POSITION count differs from POSITION",
                            expected=vertex_count,
                            found=len(displacement),
                        )
                    targets[target_index] = displacement
            default_weights = np.zeros(len(targets_json))
            for owner, label in ((node, f"nodes[{node_index}]"), (mesh, f"meshes[{mesh_index}]")):
                if "weights" in owner:
                    default_weights = _number_list(owner["weights"], len(targets_json), doc, f"{label}.weights")
                    break
            joints, weights = _skin_attributes(doc, attributes, vertex_count, where)
            if skin_index is not None and joints is None:
                notes.append(
                    f"{where}: node {node_index} has a skin but the primitive has no "
                    "JOINTS_0/WEIGHTS_0; node transform used"
                )
            if skin_index is None and joints is not None:
                notes.append(f"{where}: JOINTS/WEIGHTS ignored, node {node_index} has no skin")
                joints = weights = None
            if joints is not None:
                weights = _normalised_weights(weights, where, notes)
            primitives.append(
                _Primitive(
                    node_index,
                    mesh_index,
                    prim_index,
                    positions,
                    targets,
                    default_weights,
                    joints,
                    weights,
                    skin_index if joints is not None else None,
                    offset,
                )
            )
            faces_parts.append(indices.reshape(-1, 3) + offset)
            table.append(
                {
                    "node": node_index,
                    "mesh": mesh_index,
                    "primitive": prim_index,
                    "vertex_offset": offset,
                    "vertex_count": vertex_count,
                }
            )
            offset += vertex_count
    if not primitives:
        raise UnsupportedInputError(
            describe(
                "glTF scene has no triangle mesh primitive to bake",
                expected="a primitive with mode 4",
                found=0,
                path=doc.path,
            )
        )
    faces = np.concatenate(faces_parts).astype(np.int32) if faces_parts else np.zeros((0, 3))
    return primitives, faces, table


def _vec3(doc: GltfDocument, index: Any, where: str) -> np.ndarray:
    accessor_index = get_index({"a": index}, "a", doc, where, "accessors")
    values = read_accessor(doc, accessor_index, where=where)
    if values.shape[1] != 3:
        raise doc.error(f"{where} must be VEC3", found=f"{values.shape[1]} components")
    if not np.isfinite(values).all():
        raise doc.error(f"{where} holds non-finite values")
    return values


def _skin_attributes(
    doc: GltfDocument, attributes: dict[str, Any], vertex_count: int, where: str
) -> tuple[np.ndarray | None, np.ndarray | None]:
    joint_sets, weight_sets = [], []
    set_index = 0
    while f"JOINTS_{set_index}" in attributes and f"WEIGHTS_{set_index}" in attributes:
        for name, sets, as_float in (
            (f"JOINTS_{set_index}", joint_sets, False),
            (f"WEIGHTS_{set_index}", weight_sets, True),
        ):
            accessor_index = get_index(attributes, name, doc, where, "accessors")
            values = read_accessor(doc, accessor_index, where=f"{where}.{name}", as_float=as_float)
            if values.shape != (vertex_count, 4):
                raise doc.error(
                    f"{where}.{name} must be VEC4 with one element per vertex",
                    expected=(vertex_count, 4),
                    found=values.shape,
                )
            if not as_float and values.dtype.kind != "u":
                raise doc.error(f"{where}.{name} must be unsigned integers", found=str(values.dtype))
            sets.append(values)
        set_index += 1
    if not joint_sets:
        return None, None
    weights = np.concatenate(weight_sets, axis=1)
    if not np.isfinite(weights).all():
        raise doc.error(f"{where}: skin weights are not finite")
    return np.concatenate(joint_sets, axis=1).astype(np.int64), weights


def _normalised_weights(weights: np.ndarray, where: str, notes: list[str]) -> np.ndarray:
    """Weights scaled to sum to 1 per vertex; an all-zero row becomes (1, 0, ...)."""
    sums = weights.sum(axis=1)
    if np.any(weights < 0):
        raise InputFileError(describe(f"{where}: negative skin weights"))
    off = np.abs(sums - 1) > 1e-3
    if off.any():
        notes.append(
            f"{where}: {int(off.sum())} vertices' skin weights did not sum to 1 (largest "
            f"deviation {float(np.abs(sums - 1).max()):.3g}); normalised"
        )
    zero = sums <= 0
    weights = weights / np.where(zero, 1.0, sums)[:, None]
    weights[zero, 0] = 1.0
    return weights


def _channels(doc: GltfDocument, clip_index: int, notes: list[str]) -> list[tuple]:
    animation = get_item(doc, "animations", clip_index)
    where = f"animations[{clip_index}]"
    samplers = get_list(animation, "samplers", doc, where)
    channels = []
    for channel_index, channel in enumerate(get_list(animation, "channels", doc, where)):
        channel_where = f"{where}.channels[{channel_index}]"
        if not isinstance(channel, dict) or not isinstance(channel.get("target"), dict):
            raise doc.error(f"{channel_where} must be an object with a target")
        target = channel["target"]
        path = target.get("path")
        if path not in ("translation", "rotation", "scale", "weights"):
            notes.append(f"{channel_where}: target path {path!r} ignored")
            continue
        node_index = get_index(target, "node", doc, f"{channel_where}.target", "nodes", required=False)
        if node_index is None:
            notes.append(f"{channel_where}: no target node, ignored")
            continue
        sampler_index = channel.get("sampler")
        if (
            isinstance(sampler_index, bool)
            or not isinstance(sampler_index, int)
            or not 0 <= sampler_index < len(samplers)
            or not isinstance(samplers[sampler_index], dict)
        ):
            raise doc.error(
                f"{channel_where}.sampler is not a valid sampler index",
                expected=f"[0, {len(samplers)})",
                found=repr(sampler_index),
            )
        sampler = samplers[sampler_index]
        sampler_where = f"{where}.samplers[{sampler_index}]"
        interpolation = sampler.get("interpolation", "LINEAR")
        if interpolation not in INTERPOLATIONS:
            raise UnsupportedInputError(
                describe(
                    f"{sampler_where}: unknown interpolation",
                    expected=" ".join(INTERPOLATIONS),
                    found=repr(interpolation),
                    path=doc.path,
                )
            )
        input_index = get_index(sampler, "input", doc, sampler_where, "accessors")
        output_index = get_index(sampler, "output", doc, sampler_where, "accessors")
        key_times = read_accessor(doc, input_index, where=f"{sampler_where}.input")
        if key_times.shape[1] != 1:
            raise doc.error(f"{sampler_where}.input must be SCALAR")
        key_times = key_times[:, 0]
        if not np.isfinite(key_times).all() or np.any(np.diff(key_times) < 0):
            raise doc.error(f"{sampler_where}.input times must be finite and increasing")
        output = read_accessor(doc, output_index, where=f"{sampler_where}.output")
        channels.append((node_index, path, interpolation, key_times, output, sampler_where))
    if not channels:
        raise UnsupportedInputError(describe(f"{where} has no channel that moves nodes", path=doc.path))
    return channels


def bake_gltf(path: str | Path, *, clip: str | int | None = None, fps: float | None = None) -> GltfBake:
    """Bake clip ``clip`` (name or index; default the first) of a ``.gltf``/``.glb`` at ``fps``."""
    doc = load_gltf(path)
    fps = DEFAULT_BAKE_FPS if fps is None else float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise InputFileError(describe("bake fps must be positive", found=fps, path=doc.path))
    try:
        return _bake(doc, clip, fps)
    except (KeyError, TypeError, AttributeError, IndexError) as error:
        # structure errors our checks did not foresee still become the project's own error
        raise InputFileError(describe(f"malformed glTF ({type(error).__name__}: {error})", path=doc.path)) from error


def _bake(doc: GltfDocument, clip: str | int | None, fps: float) -> GltfBake:
    notes = _check_extensions(doc)
    clip_index = _select_clip(doc, clip)
    roots, parent, children = _hierarchy(doc)
    order = _preorder(roots, children)
    primitives, faces, table = _read_primitives(doc, order, notes)
    channels = _channels(doc, clip_index, notes)
    times = _sample_times(doc, channels, len(parent), fps)
    pose = _rest_pose(doc, len(parent), len(times))
    node_weights = _sample_channels(doc, channels, primitives, times, pose, notes)
    world = _world_matrices(pose, parent, children)
    names = _clip_names(doc)
    return GltfBake(
        faces=faces,
        vertex_count=sum(len(p.positions) for p in primitives),
        times=times,
        fps=fps,
        clip_name=names[clip_index],
        clip_index=clip_index,
        notes=notes,
        primitives=table,
        path=str(doc.path),
        _world=world,
        _node_weights=node_weights,
        _primitives=primitives,
        _joint_matrices=_joint_matrices(doc, primitives, world),
    )


def _sample_times(doc: GltfDocument, channels: list, node_count: int, fps: float) -> np.ndarray:
    """The baked frames' times: from the clip's first key to its last at ``fps`` (at most
    :data:`MAX_BAKED_NODE_FRAMES` frames x nodes)."""
    start = min(float(c[3][0]) for c in channels)
    end = max(float(c[3][-1]) for c in channels)
    frames_wanted = np.floor((end - start) * fps + 1e-6) + 1
    if frames_wanted * max(node_count, 1) > MAX_BAKED_NODE_FRAMES:
        raise UnsupportedInputError(
            describe(
                f"clip of {end - start:g} s at {fps:g} fps is too long to bake for {node_count} nodes",
                expected=f"frames x nodes <= {MAX_BAKED_NODE_FRAMES}",
                found=f"{frames_wanted:g} x {node_count}",
                path=doc.path,
            )
        )
    return start + np.arange(int(frames_wanted)) / fps


@dataclass
class _Pose:
    """Every node's translation, rotation and scale per frame ``(nodes, frames, 3 or 4)``, and the
    fixed matrices of the nodes that have one instead."""

    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    fixed_matrix: dict[int, np.ndarray]


def _rest_pose(doc: GltfDocument, node_count: int, frame_count: int) -> _Pose:
    """The nodes' own TRS (or matrix) at every frame, before the clip's channels are applied."""
    pose = _Pose(
        translation=np.zeros((node_count, frame_count, 3)),
        rotation=np.zeros((node_count, frame_count, 4)),
        scale=np.ones((node_count, frame_count, 3)),
        fixed_matrix={},
    )
    for index in range(node_count):
        node = get_item(doc, "nodes", index)
        where = f"nodes[{index}]"
        if "matrix" in node:
            pose.fixed_matrix[index] = _number_list(node["matrix"], 16, doc, f"{where}.matrix").reshape(4, 4).T
        pose.translation[index] = _number_list(node.get("translation", [0, 0, 0]), 3, doc, f"{where}.translation")
        pose.rotation[index] = _number_list(node.get("rotation", [0, 0, 0, 1]), 4, doc, f"{where}.rotation")
        pose.scale[index] = _number_list(node.get("scale", [1, 1, 1]), 3, doc, f"{where}.scale")
    return pose


def _sample_channels(
    doc: GltfDocument, channels: list, primitives: list, times: np.ndarray, pose: _Pose, notes: list[str]
) -> dict[int, np.ndarray]:
    """Sample the clip's channels at ``times``: TRS channels into ``pose``; return the morph
    weights by node, ``(frames, targets)``."""
    target_counts: dict[int, int] = {}
    for primitive in primitives:
        previous = target_counts.setdefault(primitive.node_index, len(primitive.targets))
        if previous != len(primitive.targets):
            raise doc.error(f"mesh {primitive.mesh_index}: primitives have different morph target counts")
    node_weights: dict[int, np.ndarray] = {}
    for node_index, path, interpolation, key_times, output, where in channels:
        cubic = interpolation == "CUBICSPLINE"
        keys = len(key_times) * (3 if cubic else 1)
        if not np.isfinite(output).all():
            raise doc.error(f"{where}.output holds non-finite values")
        if path == "weights":
            target_count = target_counts.get(node_index)
            if not target_count:
                notes.append(f"{where}: weights for node {node_index}, which has no baked morph targets, ignored")
                continue
            if output.shape[1] != 1 or len(output) != keys * target_count:
                raise doc.error(
                    f"{where}.output has the wrong size for {target_count} morph weights",
                    expected=keys * target_count,
                    found=output.size,
                )
            values = (
                output.reshape(len(key_times), 3, target_count)
                if cubic
                else output.reshape(len(key_times), target_count)
            )
            node_weights[node_index] = sample_channel(key_times, values, interpolation, times, rotation=False)
            continue
        width = 4 if path == "rotation" else 3
        if output.shape != (keys, width):
            raise doc.error(
                f"{where}.output has the wrong shape for {path}", expected=(keys, width), found=output.shape
            )
        if node_index in pose.fixed_matrix:
            raise doc.error(
                f"{where}: animates node {node_index}, which has a matrix (the spec "
                "allows only translation/rotation/scale on animated nodes)"
            )
        values = output.reshape(len(key_times), 3, width) if cubic else output
        sampled = sample_channel(key_times, values, interpolation, times, rotation=path == "rotation")
        getattr(pose, path)[node_index] = sampled
    return node_weights


def _world_matrices(pose: _Pose, parent: list, children: list) -> np.ndarray:
    """Every node's world matrix per frame ``(frames, nodes, 4, 4)``, parents before children."""
    node_count, frame_count = pose.translation.shape[:2]
    world = np.zeros((frame_count, node_count, 4, 4))
    for node_index in _preorder([i for i in range(node_count) if parent[i] is None], children):
        if node_index in pose.fixed_matrix:
            local = np.broadcast_to(pose.fixed_matrix[node_index], (frame_count, 4, 4))
        else:
            local = trs_matrices(pose.translation[node_index], pose.rotation[node_index], pose.scale[node_index])
        up = parent[node_index]
        world[:, node_index] = local if up is None else world[:, up] @ local
    return world


def _joint_matrices(doc: GltfDocument, primitives: list, world: np.ndarray) -> dict[int, np.ndarray]:
    """By skin that a primitive uses: ``world(joint) @ inverseBind`` per frame and joint."""
    joint_matrices: dict[int, np.ndarray] = {}
    for skin_index in {p.skin_index for p in primitives if p.skin_index is not None}:
        skin = get_item(doc, "skins", skin_index)
        where = f"skins[{skin_index}]"
        joints = [
            get_index({"j": j}, "j", doc, f"{where}.joints", "nodes") for j in get_list(skin, "joints", doc, where)
        ]
        if not joints:
            raise doc.error(f"{where} has no joints")
        get_index(skin, "skeleton", doc, where, "nodes", required=False)
        if "inverseBindMatrices" in skin:
            ibm_index = get_index(skin, "inverseBindMatrices", doc, where, "accessors")
            ibm = read_accessor(doc, ibm_index, where=f"{where}.inverseBindMatrices")
            if ibm.shape != (len(joints), 16):
                raise doc.error(
                    f"{where}.inverseBindMatrices must be one MAT4 per joint",
                    expected=(len(joints), 16),
                    found=ibm.shape,
                )
            inverse_bind = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major storage
        else:
            inverse_bind = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
        joint_matrices[skin_index] = world[:, joints] @ inverse_bind
        for primitive in primitives:
            if primitive.skin_index == skin_index and int(primitive.joints.max()) >= len(joints):
                raise doc.error(
                    f"meshes[{primitive.mesh_index}].primitives[{primitive.primitive_index}]: joint index out of range",
                    expected=f"< {len(joints)}",
                    found=int(primitive.joints.max()),
                )
    return joint_matrices
