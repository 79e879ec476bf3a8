"""META: the ancillary metadata, one JSON object (spec/rtb-v1.md 4.3)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from ...errors import CorruptDataError, describe
from ..limits import Limits


@dataclass(frozen=True)
class MetadataRecord:
    """META: one JSON object, UTF-8."""

    values: dict = field(default_factory=dict)

    def to_payload(self) -> bytes:
        return json.dumps(self.values, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")

    @classmethod
    def from_payload(cls, data: bytes, limits: Limits) -> "MetadataRecord":
        limits.check("META size", len(data), "max_metadata_size", chunk="META")
        try:
            values = json.loads(bytes(data).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise CorruptDataError(describe(f"META is not UTF-8 JSON ({type(exc).__name__})", chunk="META")) from None
        if not isinstance(values, dict):
            raise CorruptDataError(describe("META must hold a JSON object", found=type(values).__name__, chunk="META"))
        return cls(values)
