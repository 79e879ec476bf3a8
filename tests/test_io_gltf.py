"""glTF baking: interpolation, hierarchy, skinning, morphing, accessors, errors, samples."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_path

from rtcodec.errors import InputFileError, RtcodecError, UnsupportedInputError
from rtcodec.io import list_clips, open_frames, read_animation

DTYPES = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
TRIANGLE = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


class Builder:
    """Builds a tiny glTF in memory: one buffer, one bufferView per accessor."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.doc: dict = {
            "asset": {"version": "2.0"},
            "buffers": [],
            "bufferViews": [],
            "accessors": [],
            "nodes": [],
            "meshes": [],
            "animations": [],
        }

    def view(self, data: bytes, **extra) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        self.doc["bufferViews"].append({"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data), **extra})
        self.blob += data
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, values, type_: str, component_type: int = 5126, **extra) -> int:
        array = np.asarray(values, dtype=DTYPES[component_type])
        count = len(array)
        view = self.view(array.tobytes())
        self.doc["accessors"].append(
            {"bufferView": view, "componentType": component_type, "count": count, "type": type_, **extra}
        )
        return len(self.doc["accessors"]) - 1

    def triangle_mesh(self, positions=TRIANGLE, **primitive_extra) -> int:
        position = self.accessor(positions, "VEC3")
        self.doc["meshes"].append({"primitives": [{"attributes": {"POSITION": position}, **primitive_extra}]})
        return len(self.doc["meshes"]) - 1

    def node(self, **properties) -> int:
        self.doc["nodes"].append(properties)
        return len(self.doc["nodes"]) - 1

    def channel(
        self, node: int, path: str, times, values, interpolation="LINEAR", type_="VEC3", animation=0, name=None
    ) -> None:
        while len(self.doc["animations"]) <= animation:
            self.doc["animations"].append({"channels": [], "samplers": []})
        clip = self.doc["animations"][animation]
        if name:
            clip["name"] = name
        clip["samplers"].append(
            {
                "input": self.accessor(np.reshape(times, (-1,)), "SCALAR"),
                "output": self.accessor(values, type_),
                "interpolation": interpolation,
            }
        )
        clip["channels"].append({"sampler": len(clip["samplers"]) - 1, "target": {"node": node, "path": path}})

    def write(self, path: Path, *, glb: bool = False, scene_roots=None) -> Path:
        doc = json.loads(json.dumps(self.doc))
        if not doc["animations"]:
            del doc["animations"]
        roots = scene_roots if scene_roots is not None else [0]
        doc["scenes"] = [{"nodes": roots}]
        doc["scene"] = 0
        blob = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
        if glb:
            doc["buffers"] = [{"byteLength": len(blob)}]
            text = json.dumps(doc).encode()
            text += b" " * (-len(text) % 4)
            body = struct.pack("<II", len(text), 0x4E4F534A) + text
            body += struct.pack("<II", len(blob), 0x004E4942) + blob
            path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
        else:
            uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
            doc["buffers"] = [{"byteLength": len(blob), "uri": uri}]
            path.write_text(json.dumps(doc))
        return path


def translated_triangle(interpolation: str, times, values) -> Builder:
    builder = Builder()
    builder.node(mesh=builder.triangle_mesh())
    builder.channel(0, "translation", times, values, interpolation)
    return builder


@pytest.mark.parametrize("glb", [False, True])
def test_linear_translation_matches_hand_values(tmp_path: Path, glb: bool) -> None:
    builder = translated_triangle("LINEAR", [0, 1, 2], [[0, 0, 0], [1, 0, 0], [1, 2, 0]])
    path = builder.write(tmp_path / ("a.glb" if glb else "a.gltf"), glb=glb)
    animation = read_animation(path, fps=4)
    assert animation.frame_count == 9  # t = 0, 0.25, ..., 2.0
    assert animation.vertex_count == 3
    np.testing.assert_allclose(animation.vertices[2, 0], [0.5, 0, 0], atol=1e-6)  # t = 0.5
    np.testing.assert_allclose(animation.vertices[6, 1], [2, 1, 0], atol=1e-6)  # t = 1.5
    np.testing.assert_allclose(animation.vertices[8, 2], [1, 3, 0], atol=1e-6)  # t = 2
    assert animation.faces.tolist() == [[0, 1, 2]]


def test_step_holds_the_previous_key(tmp_path: Path) -> None:
    builder = translated_triangle("STEP", [0, 1, 2], [[0, 0, 0], [1, 0, 0], [1, 2, 0]])
    animation = read_animation(builder.write(tmp_path / "a.gltf"), fps=4)
    x_of_first_vertex = animation.vertices[:, 0, 0]
    np.testing.assert_allclose(x_of_first_vertex, [0, 0, 0, 0, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(animation.vertices[7, 0], [1, 0, 0])  # t = 1.75 still key 1
    np.testing.assert_allclose(animation.vertices[8, 0], [1, 2, 0])  # t = 2 reaches key 2


def test_cubic_spline_uses_scaled_tangents(tmp_path: Path) -> None:
    # keys at t = 0 and 2; (in-tangent, value, out-tangent) per key, x only
    values = [
        [0, 0, 0],
        [0, 0, 0],
        [2, 0, 0],  # key 0: value 0, out-tangent 2
        [0, 0, 0],
        [1, 0, 0],
        [0, 0, 0],
    ]  # key 1: in-tangent 0, value 1
    builder = translated_triangle("CUBICSPLINE", [0, 2], values)
    animation = read_animation(builder.write(tmp_path / "a.gltf"), fps=2)
    x = animation.vertices[:, 0, 0]
    # s = 0.5, span 2: 0.5*0 + 0.125*(2*2) + 0.5*1 - 0.125*(0*2) = 1.0
    # s = 0.25: (s^3 - 2s^2 + s) * 4 + (-2s^3 + 3s^2) = 0.5625 + 0.15625
    assert x.shape == (5,)
    np.testing.assert_allclose(x, [0.0, 0.71875, 1.0, 1.03125, 1.0], atol=1e-6)


def quaternion_z(degrees: float) -> list[float]:
    half = np.radians(degrees) / 2
    return [0.0, 0.0, float(np.sin(half)), float(np.cos(half))]


def test_rotation_is_slerped_and_parent_applied_first(tmp_path: Path) -> None:
    builder = Builder()
    mesh = builder.triangle_mesh()
    builder.node(children=[1], translation=[10, 0, 0])
    builder.node(mesh=mesh)
    builder.channel(1, "rotation", [0, 1], [quaternion_z(0), quaternion_z(90)], type_="VEC4")
    animation = read_animation(builder.write(tmp_path / "a.gltf"), fps=2)
    half = np.sqrt(0.5)
    np.testing.assert_allclose(animation.vertices[1, 1], [10 + half, half, 0], atol=1e-6)
    np.testing.assert_allclose(animation.vertices[2, 1], [10, 1, 0], atol=1e-6)
    np.testing.assert_allclose(animation.vertices[2, 2], [9, 0, 0], atol=1e-6)


def test_normalized_short_rotation_and_column_major_matrix(tmp_path: Path) -> None:
    builder = Builder()
    mesh = builder.triangle_mesh()
    matrix = np.eye(4)
    matrix[:3, 3] = [1, 2, 3]
    builder.node(children=[1], matrix=matrix.T.reshape(-1).tolist())  # glTF stores columns
    builder.node(mesh=mesh)
    quaternions = np.round(np.array([quaternion_z(0), quaternion_z(180)]) * 32767)
    builder.channel(1, "rotation", [0, 1], quaternions, type_="VEC4")
    builder.doc["animations"][0]["samplers"][0]["output"] = builder.accessor(quaternions, "VEC4", 5122, normalized=True)
    animation = read_animation(builder.write(tmp_path / "a.gltf"), fps=1)
    np.testing.assert_allclose(animation.vertices[0, 1], [2, 2, 3], atol=1e-6)
    np.testing.assert_allclose(animation.vertices[1, 1], [0, 2, 3], atol=1e-4)


def two_bone_builder(mesh_node_translation=(5.0, 5.0, 5.0)) -> Builder:
    """Joint 0 at the origin, joint 1 its child at (0, 1, 0), rotating 90 degrees about z."""
    builder = Builder()
    positions = [[0, 1.5, 0], [0, 1.5, 0], [0, 0.5, 0]]
    position = builder.accessor(positions, "VEC3")
    joints = builder.accessor([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]], "VEC4", 5121)
    weights = builder.accessor([[0.5, 0.5, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], "VEC4")
    builder.doc["meshes"].append(
        {"primitives": [{"attributes": {"POSITION": position, "JOINTS_0": joints, "WEIGHTS_0": weights}}]}
    )
    builder.node(children=[1, 2])  # 0: scene root
    builder.node(mesh=0, skin=0, translation=list(mesh_node_translation))  # 1: ignored transform
    builder.node(children=[3])  # 2: joint 0
    builder.node(translation=[0, 1, 0])  # 3: joint 1
    inverse_bind = np.stack([np.eye(4), np.eye(4)])
    inverse_bind[1, :3, 3] = [0, -1, 0]
    ibm = builder.accessor(inverse_bind.transpose(0, 2, 1).reshape(2, 16), "MAT4")
    builder.doc["skins"] = [{"joints": [2, 3], "inverseBindMatrices": ibm, "skeleton": 2}]
    builder.channel(3, "rotation", [0, 1], [quaternion_z(0), quaternion_z(90)], type_="VEC4")
    return builder


def test_two_bone_skinning_matches_hand_computation(tmp_path: Path) -> None:
    animation = read_animation(two_bone_builder().write(tmp_path / "skin.glb", glb=True), fps=1)
    # t = 0: bind pose; the mesh node's translation (5, 5, 5) must be ignored
    np.testing.assert_allclose(animation.vertices[0], [[0, 1.5, 0], [0, 1.5, 0], [0, 0.5, 0]], atol=1e-6)
    # t = 1: J1 = T(0,1,0) Rz(90) T(0,-1,0): (0,1.5,0) -> (-0.5,1,0); half-half blend
    np.testing.assert_allclose(animation.vertices[1, 0], [-0.25, 1.25, 0], atol=1e-6)
    np.testing.assert_allclose(animation.vertices[1, 1], [-0.5, 1.0, 0], atol=1e-6)
    np.testing.assert_allclose(animation.vertices[1, 2], [0, 0.5, 0], atol=1e-6)


def test_skin_weights_are_normalised_with_a_note(tmp_path: Path) -> None:
    builder = two_bone_builder()
    weights = builder.accessor([[0.25, 0.25, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], "VEC4")
    builder.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"] = weights
    source = open_frames(builder.write(tmp_path / "skin.gltf"), fps=1)
    frames = list(source)
    np.testing.assert_allclose(frames[1][0], [-0.25, 1.25, 0], atol=1e-6)
    assert any("normalised" in note for note in source.metadata["notes"])


def test_morph_targets_with_default_and_animated_weights_and_sparse(tmp_path: Path) -> None:
    builder = Builder()
    position = builder.accessor(TRIANGLE, "VEC3")
    target_a = builder.accessor([[0, 0, 1], [0, 0, 1], [0, 0, 1]], "VEC3")
    # target b is sparse: only vertex 2 moves, by (0, 0, 4); no bufferView -> zeros elsewhere
    sparse_indices = builder.view(np.array([2], "<u2").tobytes())
    sparse_values = builder.view(np.array([[0, 0, 4]], "<f4").tobytes())
    builder.doc["accessors"].append(
        {
            "componentType": 5126,
            "count": 3,
            "type": "VEC3",
            "sparse": {
                "count": 1,
                "indices": {"bufferView": sparse_indices, "componentType": 5123},
                "values": {"bufferView": sparse_values},
            },
        }
    )
    target_b = len(builder.doc["accessors"]) - 1
    builder.doc["meshes"].append(
        {
            "weights": [0.5, 0.25],
            "primitives": [
                {"attributes": {"POSITION": position}, "targets": [{"POSITION": target_a}, {"POSITION": target_b}]}
            ],
        }
    )
    builder.node(mesh=0)
    builder.node(mesh=0, translation=[10, 0, 0])
    root = builder.node(children=[0, 1])
    builder.channel(1, "weights", [0, 1], [0, 0, 1, 1], type_="SCALAR")
    animation = read_animation(builder.write(tmp_path / "m.gltf", scene_roots=[root]), fps=1)
    assert animation.vertex_count == 6  # one mesh, two instances, pre-order: node 0, node 1
    # node 0 uses the mesh default weights (0.5, 0.25) in every frame
    np.testing.assert_allclose(animation.vertices[:, 2, 2], [1.5, 1.5])
    np.testing.assert_allclose(animation.vertices[:, 0, 2], [0.5, 0.5])
    # node 1 is animated from (0, 0) to (1, 1)
    np.testing.assert_allclose(animation.vertices[:, 5, 2], [0.0, 5.0])
    np.testing.assert_allclose(animation.vertices[1, 3], [10, 0, 1])
    assert animation.faces.tolist() == [[0, 1, 2], [3, 4, 5]]


def test_indices_kept_and_non_triangle_primitives_skipped(tmp_path: Path) -> None:
    builder = Builder()
    position = builder.accessor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "VEC3")
    indices = builder.accessor([3, 2, 1, 0, 2, 1], "SCALAR", 5123)
    lines = builder.accessor([[0, 0, 0], [1, 0, 0]], "VEC3")
    builder.doc["meshes"].append(
        {
            "primitives": [
                {"attributes": {"POSITION": lines}, "mode": 1},
                {"attributes": {"POSITION": position}, "indices": indices},
            ]
        }
    )
    builder.node(mesh=0)
    builder.channel(0, "scale", [0, 1], [[1, 1, 1], [2, 2, 2]])
    source = open_frames(builder.write(tmp_path / "a.gltf"))
    assert source.vertex_count == 4
    assert source.faces.tolist() == [[3, 2, 1], [0, 2, 1]]
    assert any("mode 1" in note for note in source.metadata["notes"])
    frames = list(source)
    assert len(frames) == 31
    np.testing.assert_allclose(frames[-1][3], [2, 2, 0])


def test_clip_selection_by_name_and_index(tmp_path: Path) -> None:
    builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])
    builder.doc["animations"][0]["name"] = "slide"
    builder.channel(0, "translation", [0, 2], [[0, 0, 0], [0, 3, 0]], animation=1, name="lift")
    path = builder.write(tmp_path / "a.gltf")
    assert list_clips(path) == ["slide", "lift"]
    assert read_animation(path, clip="lift", fps=1).frame_count == 3
    assert read_animation(path, clip=0, fps=1).frame_count == 2
    assert read_animation(path, clip="1", fps=1).metadata["clip"] == "lift"
    with pytest.raises(InputFileError, match=r"no glTF animation has that name.*'slide', 'lift'"):
        read_animation(path, clip="jump")
    with pytest.raises(InputFileError, match=r"index out of range"):
        read_animation(path, clip=5)


def test_no_animation_is_a_clear_error(tmp_path: Path) -> None:
    builder = Builder()
    builder.node(mesh=builder.triangle_mesh())
    path = builder.write(tmp_path / "static.gltf")
    with pytest.raises(UnsupportedInputError, match=r"no animation to bake.*static\.gltf"):
        read_animation(path)
    assert list_clips(path) == []


def test_accessor_past_buffer_end_is_our_error(tmp_path: Path) -> None:
    builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])
    builder.doc["accessors"][0]["count"] = 1000
    with pytest.raises(InputFileError, match=r"accessors\[0\].*reads past the end"):
        read_animation(builder.write(tmp_path / "a.gltf"))


def test_index_out_of_range_is_our_error(tmp_path: Path) -> None:
    builder = Builder()
    position = builder.accessor(TRIANGLE, "VEC3")
    indices = builder.accessor([0, 1, 7], "SCALAR", 5123)
    builder.doc["meshes"].append({"primitives": [{"attributes": {"POSITION": position}, "indices": indices}]})
    builder.node(mesh=0)
    builder.channel(0, "translation", [0, 1], [[0, 0, 0], [1, 0, 0]])
    with pytest.raises(InputFileError, match=r"vertex index out of range.*expected < 3, found 7"):
        read_animation(builder.write(tmp_path / "a.gltf"))


def test_truncated_glb_is_our_error(tmp_path: Path) -> None:
    path = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]]).write(tmp_path / "a.glb", glb=True)
    data = path.read_bytes()
    cut = tmp_path / "cut.glb"
    cut.write_bytes(data[:-10])
    with pytest.raises(InputFileError, match=r"GLB length field does not match.*cut\.glb"):
        read_animation(cut)
    patched = bytearray(data[:-10])
    patched[8:12] = struct.pack("<I", len(patched))
    cut.write_bytes(bytes(patched))
    with pytest.raises(InputFileError, match=r"GLB chunk is truncated"):
        read_animation(cut)


def test_every_truncation_of_a_glb_raises_only_our_errors(tmp_path: Path) -> None:
    data = two_bone_builder().write(tmp_path / "a.glb", glb=True).read_bytes()
    target = tmp_path / "t.glb"
    for length in range(0, len(data), 7):
        target.write_bytes(data[:length])
        with pytest.raises(RtcodecError):
            read_animation(target)


def test_garbage_json_structure_raises_our_errors(tmp_path: Path) -> None:
    builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])
    mutations = [
        lambda d: d.update(nodes=[{"mesh": 3}]),
        lambda d: d.update(nodes=[{"mesh": 0, "children": [0]}]),
        lambda d: d["animations"][0]["channels"][0].update(sampler=9),
        lambda d: d["animations"][0]["samplers"][0].update(interpolation="BEZIER"),
        lambda d: d["accessors"][0].update(type="VEC7"),
        lambda d: d["accessors"][0].update(componentType=1),
        lambda d: d["bufferViews"][0].update(byteStride=3),
        lambda d: d["meshes"][0]["primitives"][0].update(attributes={}),
        lambda d: d.update(extensionsRequired=["KHR_draco_mesh_compression"]),
        lambda d: d.update(asset={"version": "1.0"}),
        lambda d: d.update(nodes="oops"),
    ]
    for index, mutate in enumerate(mutations):
        mutate(builder.doc)
        path = builder.write(tmp_path / f"m{index}.gltf")
        with pytest.raises(RtcodecError):
            read_animation(path)
        builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])


def test_external_buffer_file(tmp_path: Path) -> None:
    builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])
    path = builder.write(tmp_path / "a.gltf")
    doc = json.loads(path.read_text())
    blob = base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])
    (tmp_path / "my data.bin").write_bytes(blob)
    doc["buffers"][0]["uri"] = "my%20data.bin"
    path.write_text(json.dumps(doc))
    assert read_animation(path, fps=1).frame_count == 2
    (tmp_path / "my data.bin").write_bytes(blob[:-4])
    with pytest.raises(InputFileError, match=r"shorter than its byteLength"):
        read_animation(path)


SAMPLES = [
    ("cesiumman/CesiumMan.glb", None, 3273, 4672, 61),
    ("fox/Fox.glb", "Walk", 1728, 576, None),
    ("fox/Fox.glb", "Run", 1728, 576, None),
    ("morph-stress-test/MorphStressTest.gltf", "TheWave", 1528, 2412, None),
    ("animated-morph-cube/AnimatedMorphCube.gltf", None, 24, 12, None),
]


@pytest.mark.parametrize("relative, clip, vertices, faces, frames", SAMPLES)
def test_shared_samples_bake_with_expected_counts(relative, clip, vertices, faces, frames):
    animation = read_animation(shared_path("anim", relative), clip=clip)
    assert animation.vertex_count == vertices
    assert len(animation.faces) == faces
    if frames is not None:
        assert animation.frame_count == frames
    # it moves, and stays the same size (no exploding limbs)
    assert np.abs(animation.vertices - animation.vertices[0]).max() > 1e-3
    extents = animation.vertices.max(axis=1) - animation.vertices.min(axis=1)
    assert extents.max(axis=0).max() < 1.5 * extents[0].max()


def test_cesiumman_stays_a_walking_person():
    animation = read_animation(shared_path("anim", "cesiumman", "CesiumMan.glb"))
    heights = animation.vertices[:, :, 1].max(axis=1) - animation.vertices[:, :, 1].min(axis=1)
    assert np.all((heights > 1.3) & (heights < 1.6))  # about 1.5 m tall, y up, every frame
    assert animation.fps == 30.0
    assert animation.metadata["clip"] == "animation_0"


def test_memory_claims_are_bounded_before_allocating(tmp_path: Path) -> None:
    builder = translated_triangle("LINEAR", [0, 1e9], [[0, 0, 0], [1, 0, 0]])
    with pytest.raises(UnsupportedInputError, match=r"too long to bake"):
        open_frames(builder.write(tmp_path / "long.gltf"))
    builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])
    builder.doc["accessors"].append({"componentType": 5126, "count": 2**40, "type": "VEC3"})
    builder.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 3
    with pytest.raises(UnsupportedInputError, match=r"zero-filled values"):
        open_frames(builder.write(tmp_path / "zeros.gltf"))


def test_animating_a_matrix_node_is_rejected(tmp_path: Path) -> None:
    builder = translated_triangle("LINEAR", [0, 1], [[0, 0, 0], [1, 0, 0]])
    builder.doc["nodes"][0]["matrix"] = np.eye(4).reshape(-1).tolist()
    with pytest.raises(InputFileError, match=r"has a matrix"):
        open_frames(builder.write(tmp_path / "a.gltf"))
