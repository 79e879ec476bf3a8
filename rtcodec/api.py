"""One-call entry points: ``encode``, ``encode_to``, ``decode``, ``open`` (``inspect`` lives in stream/inspect.py)."""

from __future__ import annotations

import os
from typing import BinaryIO

import numpy as np

from .errors import InvalidAnimationError, describe
from .format.constants import FILE_HEADER_SIZE
from .format.limits import DEFAULT_LIMITS, Limits
from .model import Animation, FrameSource
from .stream.decoder import Decoder
from .stream.encoder import Encoder
from .stream.reader import Reader

__all__ = ["encode", "decode", "open", "encode_to"]


def _encoder_for(source: Animation | FrameSource, options: dict) -> Encoder:
    frame_count = source.frame_count if isinstance(source.frame_count, int) else None
    metadata = dict(getattr(source, "metadata", {}) or {})
    metadata.update(options.pop("metadata", {}) or {})
    return Encoder(source.faces, source.vertex_count, fps=source.fps, frame_count=frame_count, metadata=metadata, **options)


def encode_to(source: Animation | FrameSource, sink: BinaryIO, **options) -> Encoder:
    """Encode ``source`` frame by frame into the binary file ``sink``; return the finished encoder
    (its ``stats`` say what was written). Options are :class:`~rtcodec.stream.encoder.Encoder`'s.

    When ``sink`` can seek, HEAD's smoothing recommendation is rewritten at the end with the one
    measured on the whole stream; on a pipe it stays as checked on the frames up to the first window.
    """
    encoder = _encoder_for(source, options)
    start = _tell(sink)
    for frame in source:
        sink.write(encoder.push(frame))
    sink.write(encoder.finish())
    if start is not None and encoder.final_smoothing != encoder.header_smoothing:
        # HEAD was written with the first window; put in the recommendation that held for all frames
        end = sink.tell()
        sink.seek(start + FILE_HEADER_SIZE)
        sink.write(encoder.header_chunk(encoder.final_smoothing))
        sink.seek(end)
    return encoder


def _tell(sink: BinaryIO) -> int | None:
    """The sink's position if it can seek back, else None."""
    try:
        return sink.tell() if sink.seekable() else None
    except (AttributeError, OSError, ValueError):
        return None


def encode(source: Animation | FrameSource, *, tol: float, **options) -> bytes:
    """Encode an animation (or frame source) to .rtb bytes.

    ``tol`` is the tolerance in the animation's units (0: lossless); other
    options are :class:`~rtcodec.stream.encoder.Encoder`'s (``metric``,
    ``window``, ``segmenter``, ``order``, ...).
    """
    import io

    sink = io.BytesIO()
    encode_to(source, sink, tol=tol, **options)
    return sink.getvalue()


def decode(data: bytes, *, smooth: bool = True, sigma: int | None = None, tau: int | None = None, limits: Limits = DEFAULT_LIMITS) -> Animation:
    """Decode complete .rtb bytes to an :class:`Animation` (raises on any defect, truncation included)."""
    decoder = Decoder(smooth=smooth, sigma=sigma, tau=tau, limits=limits)
    decoder.feed(data)
    frames = list(decoder)
    decoder.close()
    frames.extend(decoder)
    if not frames:
        raise InvalidAnimationError(describe("stream holds no frames", expected=">= 1 frame", found=0))
    info = decoder.info
    return Animation(np.stack(frames), info.faces, fps=info.fps, metadata=info.metadata)


def open(source: str | os.PathLike | BinaryIO, *, smooth: bool = True, sigma: int | None = None, tau: int | None = None, limits: Limits = DEFAULT_LIMITS) -> Reader:  # noqa: A001
    """A :class:`~rtcodec.stream.reader.Reader` over a path or binary file (a context manager)."""
    return Reader(source, smooth=smooth, sigma=sigma, tau=tau, limits=limits)
