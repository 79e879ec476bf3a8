"""One-call entry points: ``encode``, ``encode_to``, ``decode``, ``open`` (``inspect`` lives in stream/inspect.py)."""

from __future__ import annotations

import io
import itertools
import math
import os
from collections.abc import Iterator
from concurrent.futures import Executor
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidAnimationError, InvalidArgumentError, describe
from .format.limits import DEFAULT_LIMITS, Limits
from .model import Animation, FrameSource, start_time_of
from .stream.decoder import Decoder
from .stream.encoder import DEFAULT_MEMORY_BUDGET_SIZE, Encoder, EncoderOptions
from .stream.reader import Reader
from .stream.writer import Writer

__all__ = ["encode", "decode", "open", "encode_to", "parse_tolerance", "bbox_diagonal", "as_frame_source"]


def parse_tolerance(text: str) -> tuple[float, bool]:
    """``"0.01"`` -> ``(0.01, False)``; ``"0.5%"`` -> ``(0.005, True)``: a share of the base frame's
    bounding-box diagonal. Raises :class:`InvalidArgumentError` for anything else."""
    relative = text.strip().endswith("%")
    number = text.strip()[:-1] if relative else text.strip()
    try:
        value = float(number)
    except ValueError:
        raise InvalidArgumentError(
            describe("tol must be a number or a percentage such as '0.5%'", found=repr(text))
        ) from None
    if not math.isfinite(value) or value < 0:
        raise InvalidArgumentError(describe("tol must be a finite number >= 0", found=repr(text)))
    return (value / 100.0 if relative else value), relative


def bbox_diagonal(frame: np.ndarray) -> float:
    """Length of the diagonal of ``frame``'s axis-aligned bounding box."""
    frame = np.asarray(frame, dtype=np.float64)
    return float(np.linalg.norm(frame.max(axis=0) - frame.min(axis=0)))


class _PeekedSource:
    """A frame source whose first frames were read ahead (to measure a relative tolerance)."""

    def __init__(self, source: FrameSource, ahead: list[np.ndarray], rest: Iterator[np.ndarray]):
        self._source, self._ahead, self._rest = source, ahead, rest

    def __getattr__(self, name: str):
        return getattr(self._source, name)

    def __iter__(self) -> Iterator[np.ndarray]:
        return itertools.chain(self._ahead, self._rest)


def as_frame_source(source: object) -> Animation | FrameSource:
    """``source`` as a frame source: an :class:`Animation` or :class:`FrameSource` as it is, a
    ``(vertices, faces)`` pair as an :class:`Animation`; anything else is an
    :class:`InvalidArgumentError` naming what is accepted."""
    if isinstance(source, FrameSource):
        return source
    if isinstance(source, tuple) and len(source) == 2:
        vertices, faces = source
        return Animation(vertices, faces)
    hint = " (an array alone has no faces: pass (vertices, faces))" if isinstance(source, np.ndarray) else ""
    raise InvalidArgumentError(
        describe(
            f"cannot encode this source{hint}",
            expected="an Animation, a frame source (rtcodec.io.open_frames) or (vertices, faces)",
            found=type(source).__name__,
        )
    )


def _resolved_tolerance(
    source: Animation | FrameSource, tol: float | str, base_frame_index: int
) -> tuple[Animation | FrameSource, float]:
    """``tol`` in the animation's units; a percentage is measured on frame ``base_frame_index``."""
    if isinstance(tol, str):
        value, relative = parse_tolerance(tol)
    else:
        value, relative = tol, False
    if not relative:
        return source, value
    if isinstance(source, Animation):
        if base_frame_index >= source.frame_count:
            raise InvalidArgumentError(
                describe(
                    "base_frame_index is past the last frame",
                    expected=f"< {source.frame_count}",
                    found=base_frame_index,
                )
            )
        return source, value * bbox_diagonal(source.vertices[base_frame_index])
    frames = iter(source)
    ahead = list(itertools.islice(frames, base_frame_index + 1))
    if len(ahead) <= base_frame_index:
        raise InvalidArgumentError(
            describe("base_frame_index is past the last frame", expected=f"< {len(ahead)}", found=base_frame_index)
        )
    return _PeekedSource(source, ahead, frames), value * bbox_diagonal(ahead[base_frame_index])


def encode_to(
    source: Animation | FrameSource | tuple,
    sink: BinaryIO,
    *,
    tol: float | str,
    metric: str = "max",
    order: str = "input",
    window: int | str | None = None,
    fps: float | None = None,
    metadata: dict | None = None,
    jobs: int = 1,
    executor: Executor | None = None,
    base: ArrayLike | None = None,
    base_frame_index: int = 0,
    segmenter: str = "grow",
    skinning: bool = True,
    fit_search: bool | None = None,
    mesh_codec: str | None = None,
    nearest_jumps: bool = True,
    memory_budget_size: int = DEFAULT_MEMORY_BUDGET_SIZE,
    zstd_level: int = 19,
    smoothing: tuple[int, int] | None = None,
) -> Encoder:
    """Encode ``source`` frame by frame into the binary file ``sink``; return the finished encoder
    (its ``stats`` say what was written).

    ``source``: an :class:`Animation`, a frame source, or ``(vertices, faces)``. ``tol``: a length
    in the animation's units (0: lossless), or a string such as ``"0.5%"``, a share of the bounding
    box diagonal of frame ``base_frame_index``. ``fps`` overrides the source's; ``metadata`` is
    added to the source's. The other parameters are :class:`~rtcodec.stream.encoder.Encoder`'s and,
    from ``base`` on, :class:`~rtcodec.stream.encoder.EncoderOptions`'s.

    Written through a :class:`~rtcodec.stream.writer.Writer`: when ``sink`` can seek, HEAD's
    smoothing recommendation is rewritten at the end with the one measured on the whole stream; on
    a pipe it stays as checked on the frames up to the first window.
    """
    source = as_frame_source(source)
    source, tolerance = _resolved_tolerance(source, tol, base_frame_index)
    frame_count = source.frame_count if isinstance(source.frame_count, int) else None
    merged = dict(getattr(source, "metadata", {}) or {})
    merged.update(metadata or {})
    tuning = EncoderOptions(
        base=base,
        base_frame_index=base_frame_index,
        segmenter=segmenter,
        skinning=skinning,
        fit_search=fit_search,
        mesh_codec=mesh_codec,
        nearest_jumps=nearest_jumps,
        zstd_level=zstd_level,
        memory_budget_size=memory_budget_size,
        smoothing=smoothing,
        jobs=jobs,
    )
    with Writer(
        sink,
        source.faces,
        vertex_count=source.vertex_count,
        tol=tolerance,
        metric=metric,
        order=order,
        window=window,
        fps=source.fps if fps is None else fps,
        start_time=start_time_of(source),
        frame_count=frame_count,
        metadata=merged,
        executor=executor,
        options=tuning,
    ) as writer:
        for frame in source:
            writer.write(frame)
    return writer.encoder


def encode(
    source: Animation | FrameSource | tuple,
    *,
    tol: float | str,
    metric: str = "max",
    order: str = "input",
    window: int | str | None = None,
    fps: float | None = None,
    metadata: dict | None = None,
    jobs: int = 1,
    executor: Executor | None = None,
    base: ArrayLike | None = None,
    base_frame_index: int = 0,
    segmenter: str = "grow",
    skinning: bool = True,
    fit_search: bool | None = None,
    mesh_codec: str | None = None,
    nearest_jumps: bool = True,
    memory_budget_size: int = DEFAULT_MEMORY_BUDGET_SIZE,
    zstd_level: int = 19,
    smoothing: tuple[int, int] | None = None,
) -> bytes:
    """Encode an animation (or frame source, or ``(vertices, faces)``) to .rtb bytes.

    Parameters as :func:`encode_to`'s: ``tol`` is the tolerance in the animation's units (0:
    lossless) or a share of the bounding-box diagonal such as ``"0.5%"``; ``metric="max"`` keeps
    every vertex of every decoded frame within it (unsmoothed), ``"l2"`` the paper's e2 per window.
    """
    sink = io.BytesIO()
    encode_to(
        source,
        sink,
        tol=tol,
        metric=metric,
        order=order,
        window=window,
        fps=fps,
        metadata=metadata,
        jobs=jobs,
        executor=executor,
        base=base,
        base_frame_index=base_frame_index,
        segmenter=segmenter,
        skinning=skinning,
        fit_search=fit_search,
        mesh_codec=mesh_codec,
        nearest_jumps=nearest_jumps,
        memory_budget_size=memory_budget_size,
        zstd_level=zstd_level,
        smoothing=smoothing,
    )
    return sink.getvalue()


def decode(
    data: bytes,
    *,
    smooth: bool = True,
    sigma: int | None = None,
    tau: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Animation:
    """Decode complete .rtb bytes to an :class:`Animation` (raises on any defect, truncation included)."""
    decoder = Decoder(smooth=smooth, sigma=sigma, tau=tau, limits=limits)
    decoder.feed(data)
    frames = list(decoder)
    decoder.close()
    frames.extend(decoder)
    if not frames:
        raise InvalidAnimationError(describe("stream holds no frames", expected=">= 1 frame", found=0))
    info = decoder.info
    return Animation(np.stack(frames), info.faces, fps=info.fps, metadata=info.metadata, start_time=info.start_time)


def open(  # noqa: A001
    file: str | os.PathLike | BinaryIO,
    mode: str = "rb",
    *,
    smooth: bool = True,
    sigma: int | None = None,
    tau: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
    faces: ArrayLike | None = None,
    **encoder_options,
) -> Reader | Writer:
    """Open an .rtb file (a path or binary file) as ``lzma.open`` does; both results are context managers.

    ``mode="rb"``: a :class:`~rtcodec.stream.reader.Reader` (``smooth``, ``sigma``, ``tau``,
    ``limits``). ``mode="wb"``: a :class:`~rtcodec.stream.writer.Writer` taking frames one at a
    time; ``faces`` and ``tol`` are required, the other keywords are
    :class:`~rtcodec.stream.encoder.Encoder`'s (``vertex_count`` defaults to the first frame's).
    """
    if mode in ("r", "rb"):
        if faces is not None or encoder_options:
            given = sorted(encoder_options) + (["faces"] if faces is not None else [])
            raise InvalidArgumentError(
                describe("encoder options given to a reader", expected="mode='wb' to write", found=", ".join(given))
            )
        return Reader(file, smooth=smooth, sigma=sigma, tau=tau, limits=limits)
    if mode in ("w", "wb"):
        if faces is None:
            raise InvalidArgumentError(describe("a writer needs the faces", expected="faces=(f, 3) ints", found="none"))
        if sigma is not None or tau is not None or limits is not DEFAULT_LIMITS or smooth is not True:
            raise InvalidArgumentError(
                "smooth, sigma, tau and limits are a reader's: a writer takes the encoder's options"
            )
        tol = encoder_options.get("tol")
        if isinstance(tol, str):
            raise InvalidArgumentError(
                describe(
                    "a writer's tol is a length",
                    expected="a number",
                    found=repr(tol),
                    field="tol (a share such as '0.5%' needs the frames: use encode_to)",
                )
            )
        return Writer(file, faces, **encoder_options)
    raise InvalidArgumentError(describe("unknown mode", expected="'rb' or 'wb'", found=repr(mode)))
