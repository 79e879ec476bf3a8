"""What a reader accepts before it allocates anything a file declares."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import LimitExceededError, describe

__all__ = ["Limits", "DEFAULT_LIMITS"]


@dataclass(frozen=True)
class Limits:
    """Upper bounds checked against every size a file declares.

    Defaults admit any animation rtcodec can reasonably encode on one machine
    while keeping a hostile file from asking for more than about 1 GiB at once.
    """

    max_vertex_count: int = 1 << 24
    max_face_count: int = 1 << 25
    max_frame_count: int = 1 << 20
    """Frames of the stream (HEAD) and window ends (LABL): 9.7 hours at 30 fps."""
    max_output_size: int = 1 << 32
    """float32 bytes of all decoded frames, ``frame_count * vertex_count * 12`` (HEAD's frame
    count when it is known, else each window's end): what a one-shot decode returns."""
    max_chunk_size: int = 1 << 30
    """Stored payload bytes and decoded bytes of one chunk."""
    max_total_decoded_size: int = 1 << 34
    """Decoded bytes of all chunks of one stream together."""
    max_metadata_size: int = 1 << 20

    def check(self, what: str, value: int, limit_name: str, **where) -> int:
        """Return ``value`` if it is within ``getattr(self, limit_name)``, else raise."""
        limit = getattr(self, limit_name)
        if value < 0 or value > limit:
            raise LimitExceededError(
                describe(f"{what} exceeds the reader's {limit_name}", expected=f"<= {limit}", found=value, **where)
            )
        return value

    def check_output(self, frame_count: int, vertex_count: int, **where) -> None:
        """Raise unless ``frame_count`` frames of ``vertex_count`` vertices fit :attr:`max_output_size`."""
        self.check(
            f"decoded output ({frame_count} frames x {vertex_count} vertices x 12 bytes)",
            frame_count * vertex_count * 12,
            "max_output_size",
            **where,
        )


DEFAULT_LIMITS = Limits()
