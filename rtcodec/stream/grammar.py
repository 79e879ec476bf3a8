"""The chunk order of spec/rtb-v1.md section 3.1, written once.

::

    HEAD  META*  TIME?  MESH  ( LABL|LABM  RTTB|RTTC  [SMAL] )+  FIDX?  END

META may come anywhere after HEAD, inside a window group too; TIME only between HEAD and MESH;
SMAL exactly when the window's labels declare small vertices; windows in frame order. FIDX is
accepted between any two window groups, as before (the spec puts it after the last). Unknown
ancillary chunks are skipped anywhere between HEAD and END except inside a window group; an unknown
critical chunk is UnsupportedVersion anywhere before END; a known tag is taken as that tag whatever
its critical flag says (spec 3). Anything else out of place is CorruptData "chunk out of order".

A :class:`ChunkGrammar` is given the chunks of one stream in order (:meth:`ChunkGrammar.accept`).
It raises on a chunk out of place and hands every other chunk to the handler for its tag
(``chunk_HEAD``, ``chunk_labels`` ...), which the decoder, :func:`~rtcodec.stream.inspect.inspect`
and the reader's random access override: handlers parse records and check their fields, never the
order.
"""

from __future__ import annotations

import enum

from ..errors import CorruptDataError, TruncatedError, UnsupportedVersionError, describe
from ..format.chunks import LabelHead
from ..format.constants import (
    LABEL_TAGS,
    TABLE_TAGS,
    TAG_END,
    TAG_FIDX,
    TAG_HEAD,
    TAG_MESH,
    TAG_META,
    TAG_SMAL,
    TAG_TIME,
)
from ..format.framing import Chunk

__all__ = ["ChunkGrammar", "Position", "KNOWN_TAGS"]

KNOWN_TAGS = frozenset((TAG_HEAD, TAG_MESH, TAG_META, TAG_TIME, *LABEL_TAGS, *TABLE_TAGS, TAG_SMAL, TAG_FIDX, TAG_END))


class Position(enum.Enum):
    """Where in the chunk sequence the next chunk is."""

    START = "start"  # before HEAD
    PREAMBLE = "preamble"  # after HEAD, before MESH
    BETWEEN_WINDOWS = "between windows"  # after MESH, outside any window group
    AFTER_LABELS = "after labels"  # a window group's LABL or LABM read, its table next
    AFTER_TABLE = "after table"  # the window's table read, its SMAL next
    ENDED = "ended"  # END read


# what may come next, by position (the "expected" of an out-of-order error)
_EXPECTED = {
    Position.START: "'HEAD' first",
    Position.PREAMBLE: "'MESH' after 'HEAD'",
    Position.BETWEEN_WINDOWS: "a window's 'LABL' or 'LABM', 'FIDX' or 'END '",
    Position.AFTER_LABELS: "'RTTB' or 'RTTC' after the window's labels",
    Position.AFTER_TABLE: "'SMAL' right after 'RTTB' or 'RTTC'",
    Position.ENDED: "nothing after 'END '",
}
_IN_WINDOW_GROUP = (Position.AFTER_LABELS, Position.AFTER_TABLE)


class ChunkGrammar:
    """The order rules of spec 3.1 as a state machine (see the module docstring).

    ``position`` is where the first chunk given to :meth:`accept` stands (a reader that seeks to a
    window starts at :attr:`Position.BETWEEN_WINDOWS`), ``frames_read`` the first frame of the next
    window. After each window, :attr:`frames_read` and :attr:`windows_read` count what was read.
    """

    def __init__(self, position: Position = Position.START, *, frames_read: int = 0):
        self.position = position
        self.frames_read = frames_read
        self.windows_read = 0
        self._time_read = False
        self._window: LabelHead | None = None

    @property
    def in_window_group(self) -> bool:
        return self.position in _IN_WINDOW_GROUP

    def accept(self, chunk: Chunk) -> None:
        """Check that ``chunk`` may come here, then hand it to its handler."""
        tag, position = chunk.tag, self.position
        if position is Position.START:
            if tag != TAG_HEAD:
                self._out_of_order(chunk)
            self.chunk_HEAD(chunk)
            self.position = Position.PREAMBLE
        elif position is Position.ENDED:
            self._out_of_order(chunk)
        elif tag not in KNOWN_TAGS:
            if chunk.header.critical:
                raise UnsupportedVersionError(
                    describe(
                        "unknown critical chunk",
                        found=chunk.header.name,
                        chunk=chunk.header.name,
                        offset=chunk.header.offset,
                    )
                )
            if self.in_window_group:  # nothing else between the chunks of one window group
                self._out_of_order(chunk)
            self.chunk_unknown(chunk)
        elif tag == TAG_HEAD:
            self._out_of_order(chunk, "one 'HEAD', first")
        elif tag == TAG_META:
            self.chunk_META(chunk)
        elif tag == TAG_TIME:
            if position is not Position.PREAMBLE or self._time_read:
                self._out_of_order(chunk, "one 'TIME' between 'HEAD' and 'MESH'")
            self._time_read = True
            self.chunk_TIME(chunk)
        elif tag == TAG_MESH:
            if position is not Position.PREAMBLE:
                self._out_of_order(chunk, "one 'MESH' before the first window")
            self.chunk_MESH(chunk)
            self.position = Position.BETWEEN_WINDOWS
        elif tag == TAG_END and self.in_window_group:
            raise TruncatedError(
                describe(
                    "stream ended inside a window",
                    expected="'RTTB' or 'RTTC', and 'SMAL'",
                    found="'END '",
                    chunk="END ",
                    offset=chunk.header.offset,
                )
            )
        elif tag in LABEL_TAGS:
            self._expect(chunk, Position.BETWEEN_WINDOWS)
            window = self.chunk_labels(chunk)
            if window.first_frame != self.frames_read:
                raise CorruptDataError(
                    describe(
                        "window does not follow the previous one",
                        expected=f"first_frame {self.frames_read}",
                        found=window.first_frame,
                        chunk=chunk.header.name,
                        offset=chunk.header.offset,
                    )
                )
            self._window = window
            self.position = Position.AFTER_LABELS
        elif tag in TABLE_TAGS:
            self._expect(chunk, Position.AFTER_LABELS)
            self.chunk_table(chunk)
            if self._window.small_count:
                self.position = Position.AFTER_TABLE
            else:
                self._complete_window(None)
        elif tag == TAG_SMAL:
            self._expect(chunk, Position.AFTER_TABLE)
            self.chunk_SMAL(chunk)
            self._complete_window(chunk)
        elif tag == TAG_FIDX:
            self._expect(chunk, Position.BETWEEN_WINDOWS)
            self.chunk_FIDX(chunk)
        else:  # END
            self._expect(chunk, Position.BETWEEN_WINDOWS)
            self.chunk_END(chunk)
            self.position = Position.ENDED

    def _expect(self, chunk: Chunk, position: Position) -> None:
        if self.position is not position:
            self._out_of_order(chunk)

    def _out_of_order(self, chunk: Chunk, expected: str | None = None) -> None:
        raise CorruptDataError(
            describe(
                "chunk out of order",
                expected=expected or _EXPECTED[self.position],
                found=chunk.header.name,
                chunk=chunk.header.name,
                offset=chunk.header.offset,
            )
        )

    def _complete_window(self, small_chunk: Chunk | None) -> None:
        window, self._window = self._window, None
        self.position = Position.BETWEEN_WINDOWS
        self.window_complete(small_chunk)
        self.frames_read += window.frame_count
        self.windows_read += 1

    # -- handlers: override those whose chunks matter ------------------------------------------

    def chunk_HEAD(self, chunk: Chunk) -> None:  # noqa: N802  (one handler per tag, named by it)
        pass

    def chunk_META(self, chunk: Chunk) -> None:  # noqa: N802
        pass

    def chunk_TIME(self, chunk: Chunk) -> None:  # noqa: N802
        pass

    def chunk_MESH(self, chunk: Chunk) -> None:  # noqa: N802
        pass

    def chunk_labels(self, chunk: Chunk) -> LabelHead:
        """LABL or LABM: return the window's head (its first frame, frame and small-vertex counts)."""
        raise NotImplementedError

    def chunk_table(self, chunk: Chunk) -> None:
        """RTTB or RTTC."""

    def chunk_SMAL(self, chunk: Chunk) -> None:  # noqa: N802
        pass

    def window_complete(self, small_chunk: Chunk | None) -> None:
        """The window group just read is complete (``small_chunk``: its SMAL, None without small
        vertices); :attr:`frames_read` and :attr:`windows_read` do not count it yet."""

    def chunk_FIDX(self, chunk: Chunk) -> None:  # noqa: N802
        pass

    def chunk_END(self, chunk: Chunk) -> None:  # noqa: N802
        pass

    def chunk_unknown(self, chunk: Chunk) -> None:
        """An unknown ancillary chunk outside a window group: skipped."""
