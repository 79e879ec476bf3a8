"""A procedural animation that ships with the package: no data file needed.

:func:`sample_animation` builds a capped tube (an "arm") of three segments
joined at an elbow and a wrist, skinned by linear blending so that the skin
bends smoothly across each joint, with a soft twist growing towards the tip.
The joints follow ease-in/ease-out key poses with holds between them, so an
encoder sees:

- big pieces: the rigid middles of the three segments;
- small vertices (or many thin pieces): the blended skin at the joints, the
  twisted tip, and a tremor of the last rings whose vertices each move in their
  own phase (no three of them stay rigid);
- temporal holds: spans of frames where a segment does not move, so a piece
  can keep one transform across them.

Everything is computed with numpy from fixed constants: the result is the same
array bit for bit on every run.
"""

from __future__ import annotations

import numpy as np

from .model import Animation

__all__ = ["sample_animation", "SAMPLE_FPS"]

SAMPLE_FPS = 30.0

_LENGTH = 1.0  # tube length along z, in the animation's units
_RADIUS = 0.07
_JOINTS_Z = (1.0 / 3.0, 2.0 / 3.0)  # elbow, wrist
_BLEND_HALF_WIDTH = 0.04  # skin blends between segments over joint +- this
_TWIST_START_Z = 0.82  # the soft twist acts on z in [start, length]
_TREMOR_RING_COUNT = 2  # the last rings and the tip centre tremble, each vertex in its own phase
_TREMOR_AMPLITUDE = 0.012  # radial, in the animation's units (about 1.2% of the diagonal)

# key poses: (frame, shoulder swing about y, elbow bend about x, wrist bend about x, tip twist), radians
_KEY_POSES = (
    (0, 0.00, 0.00, 0.00, 0.00),
    (15, 0.00, 0.00, 0.00, 0.00),  # hold
    (40, 0.35, 1.10, 0.00, 0.00),
    (55, 0.35, 1.10, 0.00, 0.00),  # hold
    (75, 0.35, 1.10, -0.70, 0.90),
    (90, 0.35, 1.10, -0.70, 0.90),  # hold
    (110, -0.20, 0.40, 0.30, -0.50),
    (119, -0.20, 0.40, 0.30, -0.50),  # hold
)


def _tube(ring_count: int, side_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Rest positions ``(ring_count * side_count + 2, 3)`` and faces of a capped tube along z.

    Vertex ``r * side_count + s`` is ring ``r``, side ``s``; the last two are the cap centres
    (z = 0, then z = length). Faces are wound outwards.
    """
    z = np.linspace(0.0, _LENGTH, ring_count)
    # a slight bulge in each segment so the shape is not a plain cylinder
    radius = _RADIUS * (1.0 + 0.18 * np.sin(np.pi * 3.0 * z / _LENGTH) ** 2)
    angle = 2.0 * np.pi * np.arange(side_count) / side_count
    ring_xyz = np.stack(
        [
            radius[:, None] * np.cos(angle)[None, :],
            radius[:, None] * np.sin(angle)[None, :],
            np.repeat(z[:, None], side_count, axis=1),
        ],
        axis=-1,
    ).reshape(-1, 3)
    caps = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, _LENGTH]])
    positions = np.concatenate([ring_xyz, caps])

    ring = np.arange(ring_count - 1)[:, None]
    side = np.arange(side_count)[None, :]
    a = ring * side_count + side
    b = ring * side_count + (side + 1) % side_count
    c = a + side_count
    d = b + side_count
    walls = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    bottom_centre, top_centre = ring_count * side_count, ring_count * side_count + 1
    s = np.arange(side_count)
    bottom = np.stack([np.full(side_count, bottom_centre), (s + 1) % side_count, s], -1)
    top_first = (ring_count - 1) * side_count
    top = np.stack([np.full(side_count, top_centre), top_first + s, top_first + (s + 1) % side_count], -1)
    faces = np.concatenate([walls, bottom, top]).astype(np.int32)
    return positions, faces


def _rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about a coordinate axis by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "x":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(row, -1) for row in rows], -2)


def _pose_curves(frame_count: int) -> np.ndarray:
    """``(frame_count, 4)`` joint values, smoothstep-interpolated between the key poses."""
    keys = np.array(_KEY_POSES, dtype=np.float64)
    if frame_count == 1:
        return keys[:1, 1:].copy()
    key_frames = keys[:, 0] * (frame_count - 1) / keys[-1, 0]
    t = np.arange(frame_count, dtype=np.float64)
    segment = np.clip(np.searchsorted(key_frames, t, side="right") - 1, 0, len(keys) - 2)
    span = key_frames[segment + 1] - key_frames[segment]
    u = np.clip((t - key_frames[segment]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    ease = u * u * (3.0 - 2.0 * u)
    return keys[segment, 1:] + ease[:, None] * (keys[segment + 1, 1:] - keys[segment, 1:])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def sample_animation(frame_count: int = 120, *, ring_count: int = 96, side_count: int = 32) -> Animation:
    """The packaged sample: a bending, twisting three-segment arm.

    Default size: ``96 * 32 + 2 = 3074`` vertices, 6144 faces, 120 frames at 30 fps,
    about one unit long (bounding-box diagonal about 1.1). The key poses are spread
    over ``frame_count`` frames, so a shorter sample shows the same motion faster.
    Deterministic: the same arguments give the same arrays bit for bit.
    """
    if frame_count < 1 or ring_count < 2 or side_count < 3:
        from .errors import InvalidArgumentError, describe

        raise InvalidArgumentError(
            describe(
                "sample size too small",
                expected="frame_count >= 1, ring_count >= 2, side_count >= 3",
                found=(frame_count, ring_count, side_count),
            )
        )
    rest, faces = _tube(ring_count, side_count)
    z = rest[:, 2]
    elbow_z, wrist_z = _JOINTS_Z
    # skin weights of the forearm and hand bones (the upper arm takes the rest)
    forearm_or_more = _smoothstep((z - (elbow_z - _BLEND_HALF_WIDTH)) / (2 * _BLEND_HALF_WIDTH))
    hand = _smoothstep((z - (wrist_z - _BLEND_HALF_WIDTH)) / (2 * _BLEND_HALF_WIDTH))
    weights = np.stack([1.0 - forearm_or_more, forearm_or_more - hand, hand], axis=1)  # (n, 3)

    poses = _pose_curves(frame_count)
    swing, elbow, wrist, twist = poses.T
    elbow_pivot = np.array([0.0, 0.0, elbow_z])
    wrist_pivot = np.array([0.0, 0.0, wrist_z])

    # bone transforms x -> R x + t, chained: shoulder, then elbow about its pivot, then wrist
    shoulder_rotation = _rotation("y", swing)  # (F, 3, 3)
    shoulder_translation = np.zeros((frame_count, 3))
    elbow_local = _rotation("x", elbow)
    forearm_rotation = shoulder_rotation @ elbow_local
    forearm_translation = (
        shoulder_translation
        + np.einsum("fij,j->fi", shoulder_rotation, elbow_pivot)
        - np.einsum("fij,j->fi", forearm_rotation, elbow_pivot)
    )
    hand_rotation = forearm_rotation @ _rotation("x", wrist)
    hand_translation = (
        forearm_translation
        + np.einsum("fij,j->fi", forearm_rotation, wrist_pivot)
        - np.einsum("fij,j->fi", hand_rotation, wrist_pivot)
    )

    # the soft twist: about the tube's own axis, growing smoothly from 0 to `twist` along the tip
    twist_amount = _smoothstep((z - _TWIST_START_Z) / (_LENGTH - _TWIST_START_Z))  # (n,)
    twist_angle = twist[:, None] * twist_amount[None, :]  # (F, n)
    c, s = np.cos(twist_angle), np.sin(twist_angle)
    twisted = np.stack(
        [c * rest[:, 0] - s * rest[:, 1], s * rest[:, 0] + c * rest[:, 1], np.broadcast_to(rest[:, 2], c.shape)], -1
    )  # (F, n, 3)

    # the tremor: radial, per-vertex phase from the golden ratio (deterministic, not random)
    trembling = np.zeros(rest.shape[0], dtype=bool)
    trembling[(ring_count - _TREMOR_RING_COUNT) * side_count : ring_count * side_count] = True
    trembling[-1] = True
    phase = 2.0 * np.pi * ((np.arange(rest.shape[0]) * 0.6180339887498949) % 1.0)
    frame_time = np.arange(frame_count, dtype=np.float64)[:, None]
    radial = np.zeros_like(rest)
    radial[:, :2] = rest[:, :2] / np.maximum(np.linalg.norm(rest[:, :2], axis=1, keepdims=True), 1e-12)
    radial[-1] = (0.0, 0.0, 1.0)  # the tip centre trembles along the axis
    tremor = _TREMOR_AMPLITUDE * np.sin(0.7 * frame_time + phase[None, :]) * trembling[None, :]  # (F, n)
    twisted = twisted + tremor[:, :, None] * radial[None]

    rotations = np.stack([shoulder_rotation, forearm_rotation, hand_rotation], axis=1)  # (F, 3, 3, 3)
    translations = np.stack([shoulder_translation, forearm_translation, hand_translation], axis=1)  # (F, 3, 3)
    # only the hand bone sees the twisted rest pose; the other bones skin the plain rest pose
    per_bone = np.einsum("fbij,nj->fbni", rotations[:, :2], rest) + translations[:, :2, None, :]
    hand_posed = np.einsum("fij,fnj->fni", rotations[:, 2], twisted) + translations[:, 2, None, :]
    vertices = np.einsum("fbni,nb->fni", per_bone, weights[:, :2]) + hand_posed * weights[:, 2, None]
    return Animation(
        vertices.astype(np.float32), faces, fps=SAMPLE_FPS, metadata={"source": "rtcodec.samples.sample_animation"}
    )
