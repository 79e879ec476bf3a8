"""TIME: the time of frame 0 (spec/rtb-v1.md 4.9; since 1.8)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import construct as cs

from ...errors import CorruptDataError, describe
from ._fixed import exact_length, parse_fixed

TIME_LAYOUT = cs.Struct("start_time" / cs.Float64l)


@dataclass(frozen=True)
class TimeRecord:
    """TIME: the time of frame 0 in seconds (frame ``i`` is at ``start_time + i / fps``; since 1.8)."""

    start_time: float = 0.0

    def to_payload(self) -> bytes:
        return TIME_LAYOUT.build(dict(start_time=self.start_time))

    @classmethod
    def from_payload(cls, data: bytes) -> "TimeRecord":
        name = "TIME"
        raw = parse_fixed(TIME_LAYOUT, data, name)
        exact_length(data, TIME_LAYOUT.sizeof(), name)
        if not math.isfinite(raw.start_time):
            raise CorruptDataError(
                describe("start_time must be finite", found=raw.start_time, chunk=name, field="start_time")
            )
        return cls(float(raw.start_time))
