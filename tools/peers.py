"""The codecs compared by ``tools/rd_eval.py`` and the parameters each one sweeps.

Every sweep yields :class:`Point` (real bytes and the decoded frames) or
:class:`Notice` (why a codec or a point is missing: package absent, failure).
Nothing here measures error: ``rd_eval`` does that with ``rtcodec.metrics``,
the same code for every codec.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from baselines import dembones, draco, framewise, meshopt, pca

import rtcodec
from rtcodec.metrics import bbox_diagonal


@dataclass
class Point:
    """One encoded version of a sequence."""

    codec: str
    parameter: str
    size_bytes: int
    decoded: np.ndarray
    encode_s: float
    decode_s: float
    unsmoothed: np.ndarray | None = None  # rtcodec only: decode(smooth=False)
    stats: dict = field(default_factory=dict)  # rtcodec only: tol, pieces, % RTs


@dataclass
class Notice:
    codec: str
    message: str


def _timed(function, *args, **kwargs):
    start = time.perf_counter()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - start


def _diagonal(animation) -> float:
    return bbox_diagonal(animation.vertices[0])


def sweep_raw(animation, quick: bool) -> Iterator[Point | Notice]:
    data, encode_s = _timed(framewise.encode_raw, animation, level=19)
    decoded, decode_s = _timed(framewise.decode_raw, data)
    yield Point("raw-f32+zstd", "level 19", len(data), decoded, encode_s, decode_s)


def sweep_quantised(animation, quick: bool) -> Iterator[Point | Notice]:
    for bits in (8, 16) if quick else (6, 8, 10, 12, 14, 16):
        data, encode_s = _timed(framewise.encode_quantised, animation, bits=bits)
        decoded, decode_s = _timed(framewise.decode_quantised, data)
        yield Point("quant+zstd", f"{bits} bits", len(data), decoded, encode_s, decode_s)


def sweep_meshopt(animation, quick: bool) -> Iterator[Point | Notice]:
    if not meshopt.available():
        yield Notice("meshopt", "not run: meshoptimizer is not installed (pip install .[peers])")
        return
    diagonal = _diagonal(animation)
    for divisor in (128, 2048) if quick else (64, 128, 256, 512, 1024, 2048, 4096, 16384):
        step = diagonal / divisor
        data, encode_s = _timed(meshopt.encode, animation, step=step)
        decoded, decode_s = _timed(meshopt.decode, data)
        yield Point("meshopt-delta", f"step diag/{divisor}", len(data), decoded, encode_s, decode_s)


def sweep_draco(animation, quick: bool) -> Iterator[Point | Notice]:
    if not draco.available():
        yield Notice("draco", "not run: DracoPy is not installed (pip install .[peers])")
        return
    for bits in (8, 12) if quick else (6, 7, 8, 10, 12, 14, 16):
        data, encode_s = _timed(
            draco.encode, animation.vertices, animation.faces, quantization_bits=bits, compression_level=7
        )
        decoded, decode_s = _timed(draco.decode, data)
        yield Point("draco", f"{bits} bits", len(data), decoded, encode_s, decode_s)


def sweep_pca(animation, quick: bool) -> Iterator[Point | Notice]:
    frame_count, vertex_count = animation.frame_count, animation.vertex_count
    rank = min(frame_count, 3 * vertex_count)
    faces = animation.faces if len(animation.faces) else None  # mesh prediction of mean and basis
    motions = ("centroid", "affine") if quick else ("centroid", "rigid", "affine")
    counts = (4, 16, 48) if quick else (2, 4, 8, 12, 16, 24, 32, 48, 64, 96, 128)
    ratios = (0.5,) if quick else (0.35, 0.7, 1.0, 1.4, 2.0)  # quantisation error / truncation error
    for motion in motions:
        fitted, fit_s = _timed(pca.fit, animation.vertices, motion=motion, faces=faces)
        for components in sorted({min(c, rank) for c in counts}):
            for ratio in ratios:
                step = pca.step_for_ratio(fitted, components, ratio)
                data, encode_s = _timed(pca.encode_fit, fitted, components=components, step=step)
                decoded, decode_s = _timed(pca.decode, data, faces=faces)
                yield Point("pca", f"{motion} k={components} q={ratio}", len(data), decoded, encode_s + fit_s, decode_s)


def sweep_dembones(animation, quick: bool) -> Iterator[Point | Notice]:
    if not dembones.available():
        yield Notice("dembones", "not run: py-dem-bones is not installed (pip install .[peers])")
        return
    if len(animation.faces) == 0:
        yield Notice("dembones", "not run: Dem Bones needs faces to initialise bones")
        return
    diagonal = _diagonal(animation)
    bone_counts = (8,) if quick else (4, 6, 8, 12, 16, 24, 32)
    for bones in sorted({min(b, animation.vertex_count) for b in bone_counts}):
        try:
            (weights, transforms), solve_s = _timed(
                dembones.solve, animation.vertices, animation.faces, bones=bones, iterations=10 if quick else 20
            )
        except Exception as error:  # noqa: BLE001  the native solver's failures are its own types
            yield Notice("dembones", f"{bones} bones failed: {type(error).__name__}: {error}")
            continue
        for divisor in (4096,) if quick else (64, 128, 256, 1024, 8192):
            data, encode_s = _timed(
                dembones.encode_solution,
                animation.vertices,
                weights,
                transforms,
                step=diagonal / divisor,
                faces=animation.faces,
            )
            decoded, decode_s = _timed(dembones.decode, data, faces=animation.faces)
            yield Point(
                "dembones",
                f"B={weights.shape[0]} step diag/{divisor}",
                len(data),
                decoded,
                encode_s + solve_s,
                decode_s,
            )


def rtcodec_available() -> bool:
    return hasattr(rtcodec, "encode") and hasattr(rtcodec, "decode")


def sweep_rtcodec(
    animation, quick: bool, tols, *, order: str = "input", label: str = "rtcodec", unsmoothed: bool = True
) -> Iterator[Point | Notice]:
    """rtcodec at each tolerance (max metric), encoded with ``order``; points named ``label``, each
    with its unsmoothed decode too when ``unsmoothed``."""
    if not rtcodec_available():
        yield Notice(label, "not run: rtcodec.encode / rtcodec.decode do not exist yet")
        return
    import io

    # no peer stores metadata, so rtcodec gets none either: an animation without metadata, which
    # the encoder writes without a META chunk (the source path and glTF notes would be counted)
    animation = rtcodec.Animation(animation.vertices, animation.faces, fps=animation.fps)
    for tol in tols:
        encoder = None
        try:
            if hasattr(rtcodec, "encode_to"):  # same bytes as encode(), plus the encoder's stats
                sink = io.BytesIO()
                encoder, encode_s = _timed(rtcodec.encode_to, animation, sink, tol=tol, metric="max", order=order)
                data = sink.getvalue()
            else:
                data, encode_s = _timed(rtcodec.encode, animation, tol=tol, metric="max", order=order)
            smoothed, decode_s = _timed(rtcodec.decode, data)
            raw = rtcodec.decode(data, smooth=False) if unsmoothed else None
        except Exception as error:  # noqa: BLE001  report, keep sweeping: a failed point is a result too
            yield Notice(label, f"tol {tol:g} failed: {type(error).__name__}: {error}")
            continue
        stats = {"tol": tol}
        windows = getattr(getattr(encoder, "stats", None), "windows", None)
        if windows:
            stats["windows"] = len(windows)
            stats["big"] = sum(w.piece_count for w in windows)
            stats["small"] = sum(w.small_vertex_count for w in windows)
            slots = sum(w.piece_count * w.frame_count for w in windows)
            stats["rts_percent"] = 100.0 * sum(w.key_count for w in windows) / slots if slots else 0.0
            stats["mesh_size"] = encoder.stats.mesh_size
            stats["label_size"] = sum(w.label_size for w in windows)
            stats["table_size"] = sum(w.table_size for w in windows)
            stats["small_size"] = sum(w.small_size for w in windows)
        yield Point(
            label,
            f"tol {tol:g}",
            len(data),
            np.asarray(getattr(smoothed, "vertices", smoothed)),
            encode_s,
            decode_s,
            unsmoothed=None if raw is None else np.asarray(getattr(raw, "vertices", raw)),
            stats=stats,
        )


PEER_SWEEPS = {
    "pca": sweep_pca,
    "meshopt": sweep_meshopt,
    "draco": sweep_draco,
    "quant": sweep_quantised,
    "raw": sweep_raw,
    "dembones": sweep_dembones,
}
