"""Small synthetic animations for tests: rigid bodies on a grid mesh, with optional noise."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rtcodec import Animation


def grid_mesh(rows: int, cols: int, origin=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A flat ``rows x cols`` vertex grid in the xy plane, two triangles per cell."""
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1) + origin
    index = np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int32)
    return vertices, faces


def rigid_bodies(
    body_count: int = 3, frame_count: int = 12, *, noise: float = 0.0, seed: int = 0, size: int = 4
) -> Animation:
    """``body_count`` grids, each tumbling with its own smooth rigid motion."""
    rng = np.random.default_rng(seed)
    parts, faces, offset = [], [], 0
    for body in range(body_count):
        v, f = grid_mesh(size, size, origin=(body * (size + 2.0), 0.0, 0.0))
        parts.append(v)
        faces.append(f + offset)
        offset += len(v)
    base = np.concatenate(parts)
    frames = np.empty((frame_count, len(base), 3))
    start = 0
    for part in parts:
        centre = part.mean(axis=0)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        speed, drift = rng.uniform(0.05, 0.3), rng.normal(size=3) * 0.2
        for i in range(frame_count):
            rotation = Rotation.from_rotvec(axis * speed * i)
            frames[i, start : start + len(part)] = rotation.apply(part - centre) + centre + drift * i
        start += len(part)
    frames += rng.normal(size=frames.shape) * noise
    return Animation(frames.astype(np.float32), np.concatenate(faces), fps=24.0)


def seamed_sphere(subdivisions=3, extra_copies=True):
    """An icosphere cut along its x = 0 meridian as a UV seam cuts a mesh: the faces with x > 0 use
    copies of the seam's vertices; with ``extra_copies`` also one vertex split into four copies around
    its fan, a copy used by no face and a degenerate face."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    vertices = np.asarray(sphere.vertices)
    faces = np.asarray(sphere.faces, np.int64).copy()
    seam = np.flatnonzero(np.abs(vertices[:, 0]) < 1e-9)
    copy_of = np.arange(len(vertices))
    copy_of[seam] = len(vertices) + np.arange(len(seam))
    right = vertices[faces].mean(axis=1)[:, 0] > 0
    faces[right] = copy_of[faces[right]]
    vertices = np.concatenate([vertices, vertices[seam]])
    if extra_copies:
        far = int(np.argmax(vertices[:, 0]))  # in no seam; its copies take scattered faces of its fan
        fan = np.flatnonzero((faces == far).any(axis=1))
        for i, f in enumerate(fan[2:]):
            faces[f][faces[f] == far] = len(vertices) + (i * 3) // len(fan[2:])
        vertices = np.concatenate([vertices, vertices[[far, far, far, 0]]])  # the last one unused
        faces = np.concatenate([faces, [[far, far, 5]]])
    return vertices, faces
