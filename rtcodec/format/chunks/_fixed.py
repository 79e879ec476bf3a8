"""Helpers the chunk records share: fixed-layout parsing and payload checks."""

from __future__ import annotations

import construct as cs
import numpy as np

from ...errors import CorruptDataError, describe
from ..constants import CODEC_RAW
from ..framing import Chunk, ChunkHeader


def parse_fixed(struct: cs.Struct, data: bytes, name: str):
    """``struct`` parsed from the start of ``data``; CorruptData (chunk ``name``) if ``data`` is shorter."""
    if len(data) < struct.sizeof():
        raise CorruptDataError(
            describe(f"{name} payload too short", expected=f">= {struct.sizeof()} bytes", found=len(data), chunk=name)
        )
    return struct.parse(bytes(data[: struct.sizeof()]))


def exact_length(data: bytes, used: int, name: str) -> None:
    """CorruptData (chunk ``name``) unless ``data`` is exactly ``used`` bytes."""
    if len(data) != used:
        raise CorruptDataError(
            describe(f"{name} payload has trailing bytes", expected=f"{used} bytes", found=len(data), chunk=name)
        )


def finite_positive(value: float, name: str, field_name: str, *, allow_zero: bool = False) -> None:
    """CorruptData unless ``value`` is finite and positive (or zero, with ``allow_zero``)."""
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise CorruptDataError(
            describe(f"{field_name} must be a finite positive number", found=value, chunk=name, field=field_name)
        )


def raw_chunk(tag: bytes, data: bytes | memoryview, offset: int | None) -> Chunk:
    """``data`` as the payload of a raw chunk (no CRC: it is read, never written)."""
    return Chunk(ChunkHeader(tag, 0, 0, CODEC_RAW, len(data), len(data), 0, offset), data)
