"""Render a strip of frames of any readable animation to a PNG, to check a bake by eye.

Usage::

    python tools/preview_bake.py INPUT [--clip C] [--fps F] [--mesh BASE] [--frames 6]
                                 [--up y] [--view front|side] -o preview.png

Frames are chosen evenly over the animation (first and last included); all panels share one
bounding box, so motion shows as movement across panels. Triangles are flat-shaded by a
headlight. ``--up`` names the file's up axis (glTF is y-up).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from rtcodec.errors import RtcodecError  # noqa: E402
from rtcodec.io import open_frames  # noqa: E402

_UP_PERMUTATIONS = {"z": (0, 1, 2), "y": (0, 2, 1), "x": (1, 2, 0)}
_VIEWS = {"front": (10, -90), "side": (10, 0), "three-quarter": (15, -60)}


def choose_frames(frame_count: int, panels: int) -> list[int]:
    """Evenly spaced frame indices, first and last included, without repeats."""
    spaced = np.linspace(0, frame_count - 1, min(panels, frame_count)).round().astype(int)
    return sorted(set(spaced.tolist()))


def render(frames: dict[int, np.ndarray], faces: np.ndarray, *, title: str, up: str, view: str, output: Path) -> None:
    axes_order = _UP_PERMUTATIONS[up]
    flip_depth = -1.0 if up == "y" else 1.0  # y-up right-handed: +z towards the viewer
    mapped = {}
    for index, frame in frames.items():
        points = frame[:, axes_order].astype(np.float64)
        points[:, 1] *= flip_depth
        mapped[index] = points
    stacked = np.concatenate(list(mapped.values()))
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    centre, radius = (low + high) / 2, max(float((high - low).max()) / 2, 1e-9)
    elevation, azimuth = _VIEWS[view]
    el, az = np.radians(elevation), np.radians(azimuth)
    light = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    figure = plt.figure(figsize=(3.0 * len(mapped), 3.6), dpi=100)
    for panel, (index, points) in enumerate(mapped.items()):
        axes = figure.add_subplot(1, len(mapped), panel + 1, projection="3d")
        triangles = points[faces]
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        lengths = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = normals / np.where(lengths > 0, lengths, 1)
        shade = 0.25 + 0.75 * np.abs(normals @ light)
        colours = np.clip(shade[:, None] * np.array([0.85, 0.6, 0.35]), 0, 1)
        if len(faces):
            axes.add_collection3d(Poly3DCollection(triangles, facecolors=colours, edgecolors="none", linewidths=0))
        else:
            axes.scatter(points[:, 0], points[:, 1], points[:, 2], s=1)
        for setter, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre, strict=True):
            setter(c - radius, c + radius)
        axes.set_box_aspect((1, 1, 1))
        axes.view_init(elev=elevation, azim=azimuth)
        axes.set_axis_off()
        axes.set_title(f"frame {index}", fontsize=9)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    figure.savefig(output)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("input")
    parser.add_argument("--clip", default=None, help="glTF animation name or index")
    parser.add_argument("--fps", type=float, default=None)
    parser.add_argument("--mesh", default=None, help="base mesh for .pc2/.mdd")
    parser.add_argument("--frames", type=int, default=6, help="panels in the strip")
    parser.add_argument("--up", choices=sorted(_UP_PERMUTATIONS), default="y")
    parser.add_argument("--view", choices=sorted(_VIEWS), default="front")
    parser.add_argument("-o", "--output", required=True, type=Path)
    args = parser.parse_args(argv)
    try:
        source = open_frames(args.input, mesh=args.mesh, clip=args.clip, fps=args.fps)
        frame_count = source.frame_count
        if frame_count is None:
            frames_all = list(source)
            frame_count = len(frames_all)
            wanted = choose_frames(frame_count, args.frames)
            frames = {i: frames_all[i] for i in wanted}
        else:
            wanted = set(choose_frames(frame_count, args.frames))
            frames = {i: f for i, f in enumerate(source) if i in wanted}
    except RtcodecError as error:
        print(f"preview_bake: {error}", file=sys.stderr)
        return 1
    clip = getattr(source, "metadata", {}).get("clip")
    title = (
        f"{Path(args.input).name}"
        + (f" clip {clip!r}" if clip else "")
        + f": {source.vertex_count} vertices, {len(source.faces)} faces, "
        f"{frame_count} frames at {source.fps:g} fps"
    )
    render(frames, source.faces, title=title, up=args.up, view=args.view, output=args.output)
    print(f"wrote {args.output} ({title})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
