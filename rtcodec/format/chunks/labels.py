"""LABL and LABM: a window's frame range and the piece of every vertex (spec/rtb-v1.md 4.4, 4.4.1)."""

from __future__ import annotations

from dataclasses import dataclass

import construct as cs
import numpy as np

from ...errors import CorruptDataError, describe
from ..intcode import pack_uints, unpack_uints
from ..limits import Limits
from ._fixed import exact_length, parse_fixed

LABEL_LAYOUT = cs.Struct(
    "first_frame" / cs.Int32ul,
    "frame_count" / cs.Int32ul,
    "piece_count" / cs.Int32ul,
    "small_count" / cs.Int32ul,
)
LABEL_HEAD_SIZE = LABEL_LAYOUT.sizeof()


@dataclass(frozen=True)
class LabelHead:
    """The window header that opens LABL and LABM (spec 4.4): frame range, piece and small counts."""

    first_frame: int
    frame_count: int
    piece_count: int
    small_count: int

    def to_payload(self) -> bytes:
        return LABEL_LAYOUT.build(
            dict(
                first_frame=self.first_frame,
                frame_count=self.frame_count,
                piece_count=self.piece_count,
                small_count=self.small_count,
            )
        )

    @classmethod
    def from_payload(cls, data: bytes, vertex_count: int, limits: Limits, name: str = "LABL") -> "LabelHead":
        """The head of a LABL or LABM payload (its first 16 bytes), checked against the stream and ``limits``."""
        raw = parse_fixed(LABEL_LAYOUT, data, name)
        if raw.frame_count < 1:
            raise CorruptDataError(
                describe("window without frames", expected=">= 1", found=0, chunk=name, field="frame_count")
            )
        limits.check("window frame_count", raw.frame_count, "max_frame_count", chunk=name, field="frame_count")
        limits.check(
            "window end frame", raw.first_frame + raw.frame_count, "max_frame_count", chunk=name, field="first_frame"
        )
        limits.check_output(raw.first_frame + raw.frame_count, vertex_count, chunk=name, field="frame_count")
        if raw.piece_count > vertex_count or raw.small_count > vertex_count:
            raise CorruptDataError(
                describe(
                    "more pieces or small vertices than vertices",
                    expected=f"<= {vertex_count}",
                    found=f"{raw.piece_count} pieces, {raw.small_count} small",
                    chunk=name,
                    field="piece_count",
                )
            )
        return cls(raw.first_frame, raw.frame_count, raw.piece_count, raw.small_count)


@dataclass(frozen=True, eq=False)
class LabelRecord:
    """A window's frame range and the piece of every vertex (-1: small vertex).

    Labels are stored as ``label + 1`` (0 = small). LABL packs them at the narrowest width; LABM
    codes them over the base mesh (:mod:`rtcodec.graph.labels`), which this layer does not know:
    it takes and gives the stored values.
    """

    first_frame: int
    frame_count: int
    labels: np.ndarray  # int32 (N,)
    piece_count: int

    @property
    def small_count(self) -> int:
        return int(np.count_nonzero(self.labels < 0))

    @property
    def head(self) -> LabelHead:
        return LabelHead(self.first_frame, self.frame_count, self.piece_count, self.small_count)

    @property
    def stored(self) -> np.ndarray:
        """int64 ``(N,)``: ``label + 1``."""
        return self.labels.astype(np.int64) + 1

    def to_payload(self) -> bytes:
        """The LABL payload."""
        return self.head.to_payload() + pack_uints(self.stored)

    @classmethod
    def from_payload(cls, data: bytes, vertex_count: int, limits: Limits) -> "LabelRecord":
        """A LABL payload."""
        head = LabelHead.from_payload(data, vertex_count, limits)
        stored, used = unpack_uints(data, LABEL_HEAD_SIZE, vertex_count, chunk="LABL", field="labels")
        exact_length(data, LABEL_HEAD_SIZE + used, "LABL")
        return cls.from_stored(head, stored, "LABL")

    @classmethod
    def from_stored(cls, head: LabelHead, stored: np.ndarray, name: str) -> "LabelRecord":
        """The record of ``head`` and the stored labels, checked: every value <= P, S zeros, no piece empty."""
        if stored.size and int(stored.max()) > head.piece_count:
            raise CorruptDataError(
                describe(
                    "label out of range",
                    expected=f"<= {head.piece_count}",
                    found=int(stored.max()),
                    chunk=name,
                    field="labels",
                )
            )
        labels = stored.astype(np.int64) - 1
        counts = np.bincount(labels + 1, minlength=head.piece_count + 1)
        if counts[0] != head.small_count:
            raise CorruptDataError(
                describe(
                    "small vertex count differs from the labels",
                    expected=head.small_count,
                    found=int(counts[0]),
                    chunk=name,
                    field="small_count",
                )
            )
        if head.piece_count and counts[1:].min() < 1:
            raise CorruptDataError(
                describe(
                    "a piece has no vertex",
                    expected="every piece in use",
                    found=f"piece {int(np.argmin(counts[1:]))} empty",
                    chunk=name,
                    field="labels",
                )
            )
        return cls(head.first_frame, head.frame_count, labels.astype(np.int32), head.piece_count)
