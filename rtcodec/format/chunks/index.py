"""FIDX and END: the frame index and the stream's last chunk (spec/rtb-v1.md 4.7, 4.8)."""

from __future__ import annotations

from dataclasses import dataclass

import construct as cs
import numpy as np

from ...errors import CorruptDataError, describe
from ..constants import CHUNK_HEADER_SIZE
from ..framing import Chunk
from ._fixed import exact_length, parse_fixed

_FIDX_ENTRY = np.dtype([("first_frame", "<u4"), ("frame_count", "<u4"), ("offset", "<u8")])


@dataclass(frozen=True, eq=False)
class FrameIndex:
    """FIDX: ``u32 window_count`` then per window ``u32 first_frame, u32 frame_count, u64 offset`` of its LABL chunk."""

    entries: np.ndarray  # structured, dtype _FIDX_ENTRY

    @classmethod
    def build(cls, first_frames, frame_counts, offsets) -> "FrameIndex":
        entries = np.zeros(len(first_frames), dtype=_FIDX_ENTRY)
        entries["first_frame"], entries["frame_count"], entries["offset"] = first_frames, frame_counts, offsets
        return cls(entries)

    def to_payload(self) -> bytes:
        return len(self.entries).to_bytes(4, "little") + self.entries.tobytes()

    @classmethod
    def from_payload(cls, data: bytes, frame_count: int, file_size: int | None) -> "FrameIndex":
        name = "FIDX"
        if len(data) < 4:
            raise CorruptDataError(
                describe("FIDX payload too short", expected=">= 4 bytes", found=len(data), chunk=name)
            )
        count = int.from_bytes(data[:4], "little")
        exact_length(data, 4 + count * _FIDX_ENTRY.itemsize, name)
        entries = np.frombuffer(data, dtype=_FIDX_ENTRY, count=count, offset=4).copy()
        ends = entries["first_frame"].astype(np.int64) + entries["frame_count"]
        starts = np.concatenate([[0], ends[:-1]])
        if count and (
            np.any(entries["first_frame"] != starts) or ends[-1] != frame_count or np.any(entries["frame_count"] == 0)
        ):
            raise CorruptDataError(
                describe(
                    "FIDX windows do not tile the frames",
                    expected=f"consecutive windows covering {frame_count} frames",
                    chunk=name,
                    field="entries",
                )
            )
        if count and (
            np.any(np.diff(entries["offset"].astype(np.int64)) <= 0)
            or (file_size is not None and int(entries["offset"].max()) >= file_size)
        ):
            raise CorruptDataError(describe("FIDX offsets not increasing inside the file", chunk=name, field="offset"))
        return cls(entries)


END_LAYOUT = cs.Struct("frame_count" / cs.Int32ul, "window_count" / cs.Int32ul, "frame_index_offset" / cs.Int64ul)
END_PAYLOAD_SIZE = END_LAYOUT.sizeof()


@dataclass(frozen=True)
class EndRecord:
    """END: totals and where the frame index is (0: none)."""

    frame_count: int
    window_count: int
    frame_index_offset: int

    def to_payload(self) -> bytes:
        return END_LAYOUT.build(
            dict(
                frame_count=self.frame_count, window_count=self.window_count, frame_index_offset=self.frame_index_offset
            )
        )

    @classmethod
    def from_payload(cls, data: bytes) -> "EndRecord":
        raw = parse_fixed(END_LAYOUT, data, "END ")
        exact_length(data, END_LAYOUT.sizeof(), "END ")
        return cls(raw.frame_count, raw.window_count, raw.frame_index_offset)

    @classmethod
    def from_chunk(cls, chunk: Chunk) -> "EndRecord":
        """:meth:`from_payload` of an END chunk, whose header_size must be 28 (spec 4.8: END is the
        file's last 44 bytes, where a seeking reader looks for it)."""
        if chunk.header.header_size != CHUNK_HEADER_SIZE:
            raise CorruptDataError(
                describe(
                    "END chunk header_size",
                    expected=CHUNK_HEADER_SIZE,
                    found=chunk.header.header_size,
                    chunk="END ",
                    field="header_size",
                    offset=chunk.header.offset,
                )
            )
        return cls.from_payload(chunk.data())
