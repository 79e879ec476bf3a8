"""Pictures of rtcodec at work, after the paper's figures; PNG, no display needed.

From the repository root, with ../shared/data/anim:

    python tools/pictures.py --out docs/img/                   # all pictures
    python tools/pictures.py --out pictures/ --only segments

- ``segments_<seq>.png``: the base mesh, each rigid piece in its own colour
  (small vertices black) at several tolerances (figures 2, 6, 8), from
  ``rtcodec.rt.segment.segment`` on the sequence's first frames.
- ``error_time_<seq>.png``: per-frame max error and RMSE of the decoded
  animation against the tolerance (figure 9): ``smooth=False``, the default
  decode (the stream's recommended smoothing, drawn when it differs) and the
  paper's smoothing forced (sigma 1, tau 3).
- ``strip_<seq>.png``: a few frames, original (grey) above the default decode
  (coloured by each vertex's error).
"""

from __future__ import annotations

import argparse
import colorsys
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

import rtcodec
from rtcodec import metrics

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "anim"
# name: (file, elevation, azimuth, vertical axis, tolerances for segments, tol for error/strip, segment frames)
VIEWS = {
    "chicken": ("chicken-crossing/chickenCrossing.npz", 15, -60, "y", (1.0, 0.5, 0.1, 0.02), 0.1, 400),
    "horse": ("horse-gallop/horse-gallop.npz", 10, 90, "y", (0.05, 0.02, 0.005), 0.01, 48),
    "cow": ("pcow/pcow.npz", 15, 30, "y", (0.1, 0.04, 0.01), 0.02, 100),
}


def load(name: str):
    with np.load(DATA / VIEWS[name][0]) as archive:
        return rtcodec.Animation(archive["vertices"], archive["faces"])


def piece_colours(count: int) -> np.ndarray:
    """Distinct colours: hues stepped by the golden ratio, two lightness levels."""
    hues = (np.arange(count) * 0.618033988749895) % 1.0
    return np.array([colorsys.hls_to_rgb(h, 0.45 + 0.15 * (i % 2), 0.75) for i, h in enumerate(hues)])


def shade(vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray, light=(0.3, 0.8, 0.5)) -> np.ndarray:
    """Face colours times a Lambert term (two-sided) so the shape reads."""
    triangles = vertices[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    light = np.asarray(light) / np.linalg.norm(light)
    lambert = 0.35 + 0.65 * np.abs(normals @ light)
    return np.clip(colours * lambert[:, None], 0, 1)


def draw_mesh(axis, vertices, faces, face_colours, *, elev, azim, vertical, centre=None, half_size=None) -> None:
    polygons = Poly3DCollection(
        vertices[faces], facecolors=shade(vertices, faces, face_colours), edgecolors="none", linewidths=0
    )
    axis.add_collection3d(polygons)
    centre = vertices.mean(axis=0) if centre is None else centre
    half_size = 0.5 * np.ptp(vertices, axis=0).max() if half_size is None else half_size
    for setter, c in zip((axis.set_xlim, axis.set_ylim, axis.set_zlim), centre, strict=False):
        setter(c - half_size, c + half_size)
    axis.set_box_aspect((1, 1, 1), zoom=1.45)
    axis.view_init(elev=elev, azim=azim, vertical_axis=vertical)
    axis.set_axis_off()


def segments_picture(name: str, animation, out: Path) -> Path:
    from rtcodec.rt.segment import segment

    _, elev, azim, vertical, tols, _, frame_count = VIEWS[name]
    frames = animation.vertices[:frame_count].astype(np.float64)
    base = frames[0]
    faces = animation.faces
    figure = plt.figure(figsize=(3.2 * len(tols), 3.6), dpi=80)
    for index, tol in enumerate(tols):
        basis = segment(frames, base, faces, tol=tol, metric="max")
        labels = basis.labels
        colours = piece_colours(max(basis.piece_count, 1))
        face_labels = labels[faces[:, 0]]
        face_colours = np.where(face_labels[:, None] >= 0, colours[np.maximum(face_labels, 0)], 0.05)
        axis = figure.add_subplot(1, len(tols), index + 1, projection="3d")
        draw_mesh(axis, base, faces, face_colours, elev=elev, azim=azim, vertical=vertical)
        axis.set_title(f"tol {tol:g}: {basis.piece_count} pieces, {basis.small_vertex_count} small", fontsize=9)
    figure.suptitle(
        f"{name}: rigid pieces of frames 0-{len(frames) - 1} on the base mesh (small vertices black)", fontsize=9
    )
    figure.subplots_adjust(left=0, right=1, bottom=0, top=0.88, wspace=0)
    path = out / f"segments_{name}.png"
    figure.savefig(path)
    plt.close(figure)
    return path


PAPER_SMOOTHING = (1, 3)  # sigma (edge rings), tau (frames): inside the paper's range (tau 0..7)


def decoded_versions(animation, tol: float):
    """``(data, default decode, smooth=False, paper's smoothing forced)`` for one tolerance."""
    data = rtcodec.encode(animation, tol=tol, metric="max")
    default = rtcodec.decode(data).vertices
    unsmoothed = rtcodec.decode(data, smooth=False).vertices
    sigma, tau = PAPER_SMOOTHING
    forced = rtcodec.decode(data, smooth=True, sigma=sigma, tau=tau).vertices
    return data, default, unsmoothed, forced


def error_time_picture(name: str, animation, decoded, tol: float, out: Path) -> Path:
    data, default, unsmoothed, forced = decoded
    original = animation.vertices
    figure, axis = plt.subplots(figsize=(8, 3.6), dpi=80)
    frames = np.arange(animation.frame_count)
    same = np.array_equal(default, unsmoothed)
    sigma, tau = PAPER_SMOOTHING
    versions = [
        ("smooth=False" + (" = default decode" if same else ""), unsmoothed, "tab:blue"),
        (f"sigma {sigma} tau {tau} (paper's smoothing)", forced, "tab:red"),
    ]
    if not same:
        versions.insert(0, ("default decode", default, "tab:green"))
    for label, decoded_frames, colour in versions:
        errors = metrics.vertex_errors(original, decoded_frames)
        axis.plot(frames, errors.max(axis=1), color=colour, lw=1.2, label=f"max error, {label}")
        axis.plot(
            frames, metrics.frame_rmse(original, decoded_frames), color=colour, lw=1.0, ls="--", label=f"RMSE, {label}"
        )
    axis.axhline(tol, color="0.3", lw=0.8, ls=":", label=f"tol {tol:g}")
    axis.set(
        xlabel="frame",
        ylabel="error (model units)",
        yscale="log",
        title=f"{name}: error per frame at tol {tol:g} ({len(data) / 1024:.1f} KiB, "
        f"{metrics.bits_per_vertex_frame(len(data), animation.vertex_count, animation.frame_count):.3f} bpvf)",
    )
    axis.grid(True, which="both", color="0.92")
    axis.legend(fontsize=7, ncol=2, loc="lower center")
    figure.tight_layout()
    path = out / f"error_time_{name}.png"
    figure.savefig(path)
    plt.close(figure)
    return path


def strip_picture(name: str, animation, decoded, tol: float, out: Path, count: int = 5) -> Path:
    _, elev, azim, vertical, *_ = VIEWS[name]
    _, smoothed, *_ = decoded
    original = animation.vertices
    faces = animation.faces
    picks = np.linspace(0, animation.frame_count - 1, count).round().astype(int)
    errors = metrics.vertex_errors(original, smoothed)
    scale = max(float(errors[picks].max()), 1e-12)
    cmap = plt.get_cmap("YlOrRd")
    figure = plt.figure(figsize=(2.4 * count, 5.0), dpi=80)
    grey = np.full((len(faces), 3), 0.75)
    for column, frame in enumerate(picks):
        centre = 0.5 * (original[frame].min(axis=0) + original[frame].max(axis=0))
        half_size = 0.5 * np.ptp(original[frame], axis=0).max()
        top = figure.add_subplot(2, count, column + 1, projection="3d")
        draw_mesh(
            top,
            original[frame],
            faces,
            grey,
            elev=elev,
            azim=azim,
            vertical=vertical,
            centre=centre,
            half_size=half_size,
        )
        top.set_title(f"frame {frame} original", fontsize=8)
        bottom = figure.add_subplot(2, count, count + column + 1, projection="3d")
        face_error = errors[frame][faces].mean(axis=1) / scale
        draw_mesh(
            bottom,
            smoothed[frame],
            faces,
            cmap(face_error)[:, :3],
            elev=elev,
            azim=azim,
            vertical=vertical,
            centre=centre,
            half_size=half_size,
        )
        bottom.set_title(f"decoded, max err {errors[frame].max():.3g}", fontsize=8)
    figure.suptitle(
        f"{name} at tol {tol:g}: original (top), default decode (bottom, colour = error, pale 0 to red {scale:.3g})",
        fontsize=9,
    )
    figure.subplots_adjust(left=0, right=1, bottom=0, top=0.9, wspace=0, hspace=0.08)
    path = out / f"strip_{name}.png"
    figure.savefig(path)
    plt.close(figure)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="docs/img/")
    parser.add_argument("--sequences", default="chicken,horse,cow")
    parser.add_argument("--only", default="segments,error,strip", help="comma-separated of segments,error,strip")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kinds = set(args.only.split(","))
    for name in [n for n in args.sequences.split(",") if n]:
        if not (DATA / VIEWS[name][0]).exists():
            print(f"{name}: skipped, data not found")
            continue
        animation = load(name)
        if "segments" in kinds:
            print("wrote", segments_picture(name, animation, out), flush=True)
        if kinds & {"error", "strip"}:
            if not hasattr(rtcodec, "encode"):
                print(f"{name}: error and strip pictures skipped, rtcodec.encode does not exist yet")
                continue
            tol = VIEWS[name][5]
            decoded = decoded_versions(animation, tol)
            if "error" in kinds:
                print("wrote", error_time_picture(name, animation, decoded, tol, out), flush=True)
            if "strip" in kinds:
                print("wrote", strip_picture(name, animation, decoded, tol, out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
