"""HEAD: the stream header (spec/rtb-v1.md 4.1)."""

from __future__ import annotations

from dataclasses import dataclass

import construct as cs

from ...errors import CorruptDataError, UnsupportedVersionError, describe
from ..constants import METRIC_CODES, UNKNOWN_FRAME_COUNT, VERTEX_ORDER_CANONICAL, VERTEX_ORDER_USER
from ..limits import Limits
from ._fixed import exact_length, finite_positive, parse_fixed

HEAD_LAYOUT = cs.Struct(
    "vertex_count" / cs.Int32ul,
    "face_count" / cs.Int32ul,
    "frame_count" / cs.Int32ul,
    "fps" / cs.Float64l,
    "tol" / cs.Float64l,
    "metric" / cs.Int8ul,
    "vertex_order" / cs.Int8ul,
    "sigma" / cs.Int8ul,
    "tau" / cs.Int8ul,
    "base_frame_index" / cs.Int32ul,
)


@dataclass(frozen=True)
class StreamHeader:
    """HEAD: what a decoder must know before the first frame."""

    vertex_count: int
    face_count: int
    frame_count: int | None  # None: unknown when the stream started (END has it)
    fps: float
    tol: float
    metric: str
    vertex_order: int = VERTEX_ORDER_USER
    sigma: int = 1
    tau: int = 0
    base_frame_index: int = 0

    def to_payload(self) -> bytes:
        return HEAD_LAYOUT.build(
            dict(
                vertex_count=self.vertex_count,
                face_count=self.face_count,
                frame_count=UNKNOWN_FRAME_COUNT if self.frame_count is None else self.frame_count,
                fps=self.fps,
                tol=self.tol,
                metric=METRIC_CODES[self.metric],
                vertex_order=self.vertex_order,
                sigma=self.sigma,
                tau=self.tau,
                base_frame_index=self.base_frame_index,
            )
        )

    @classmethod
    def from_payload(cls, data: bytes, limits: Limits) -> "StreamHeader":
        name = "HEAD"
        raw = parse_fixed(HEAD_LAYOUT, data, name)
        exact_length(data, HEAD_LAYOUT.sizeof(), name)
        if raw.vertex_count < 1:
            raise CorruptDataError(
                describe("stream has no vertices", expected=">= 1", found=0, chunk=name, field="vertex_count")
            )
        limits.check("vertex_count", raw.vertex_count, "max_vertex_count", chunk=name, field="vertex_count")
        limits.check("face_count", raw.face_count, "max_face_count", chunk=name, field="face_count")
        frame_count = None if raw.frame_count == UNKNOWN_FRAME_COUNT else raw.frame_count
        if frame_count is not None:
            limits.check("frame_count", frame_count, "max_frame_count", chunk=name, field="frame_count")
            limits.check_output(frame_count, raw.vertex_count, chunk=name, field="frame_count")
        finite_positive(raw.fps, name, "fps")
        finite_positive(raw.tol, name, "tol", allow_zero=True)
        metrics = {code: metric for metric, code in METRIC_CODES.items()}
        if raw.metric not in metrics:
            raise UnsupportedVersionError(
                describe("unknown metric code", expected=sorted(metrics), found=raw.metric, chunk=name, field="metric")
            )
        if raw.vertex_order not in (VERTEX_ORDER_USER, VERTEX_ORDER_CANONICAL):
            raise UnsupportedVersionError(
                describe(
                    "unknown vertex_order", expected="0 or 1", found=raw.vertex_order, chunk=name, field="vertex_order"
                )
            )
        if frame_count is not None and raw.base_frame_index >= max(frame_count, 1):
            raise CorruptDataError(
                describe(
                    "base_frame_index past the last frame",
                    expected=f"< {frame_count}",
                    found=raw.base_frame_index,
                    chunk=name,
                    field="base_frame_index",
                )
            )
        return cls(
            vertex_count=raw.vertex_count,
            face_count=raw.face_count,
            frame_count=frame_count,
            fps=raw.fps,
            tol=raw.tol,
            metric=metrics[raw.metric],
            vertex_order=raw.vertex_order,
            sigma=raw.sigma,
            tau=raw.tau,
            base_frame_index=raw.base_frame_index,
        )
