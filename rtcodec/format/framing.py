"""Container framing: the file header and chunks (spec/rtb-v1.md sections 2-3).

A chunk on disk::

    offset  size  field
    0       4     tag           ASCII, e.g. b"HEAD"
    4       2     header_size   u16, >= 28; bytes 28..header_size are extensions, skipped
    6       1     flags         bit 0: critical; other bits must be 0
    7       1     codec         0 raw, 1 zstd (one frame with its content size)
    8       8     payload_size  u64, stored bytes after the header
    16      8     decoded_size  u64, bytes after the codec
    24      4     crc32         CRC-32 of header[0:24] + header[28:header_size] + payload
    28      ...   extensions, then payload

Everything is little-endian. :class:`ChunkParser` is a push parser over a
growing buffer; :func:`read_chunk_at` reads one chunk from a seekable file.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import BinaryIO

import construct as cs
import numpy as np
import zstandard

from ..errors import (
    ChecksumError,
    CorruptDataError,
    RtbFormatError,
    TruncatedError,
    UnsupportedVersionError,
    describe,
)
from .constants import (
    CHUNK_HEADER_SIZE,
    CODEC_RAW,
    CODEC_ZSTD,
    FILE_HEADER_SIZE,
    FLAG_CRITICAL,
    KNOWN_CODECS,
    KNOWN_FLAGS,
    MAGIC,
    TAG_END,
    VERSION_MAJOR,
    VERSION_MINOR,
)
from .intcode import ByteCursor, unpack_varints
from .limits import DEFAULT_LIMITS, Limits

__all__ = [
    "Chunk",
    "PayloadReader",
    "ChunkHeader",
    "ChunkParser",
    "build_file_header",
    "parse_file_header",
    "build_chunk",
    "chunk_crc32",
    "parse_chunk",
    "parse_chunk_header",
    "read_chunk_at",
    "read_exact",
]

FILE_HEADER = cs.Struct("magic" / cs.Bytes(8), "major" / cs.Int16ul, "minor" / cs.Int16ul)
CHUNK_HEADER = cs.Struct(
    "tag" / cs.Bytes(4),
    "header_size" / cs.Int16ul,
    "flags" / cs.Int8ul,
    "codec" / cs.Int8ul,
    "payload_size" / cs.Int64ul,
    "decoded_size" / cs.Int64ul,
    "crc32" / cs.Int32ul,
)
_CRC_FIELD = slice(24, 28)
_READ_BLOCK_SIZE = 1 << 20


def build_file_header(major: int = VERSION_MAJOR, minor: int = VERSION_MINOR) -> bytes:
    return FILE_HEADER.build(dict(magic=MAGIC, major=major, minor=minor))


def parse_file_header(data: bytes) -> tuple[int, int]:
    """Check the 12-byte file header; return ``(major, minor)``."""
    if len(data) < FILE_HEADER_SIZE:
        if MAGIC.startswith(bytes(data[: len(MAGIC)])):
            raise TruncatedError(
                describe("file header is cut short", expected=f"{FILE_HEADER_SIZE} bytes", found=len(data), offset=0)
            )
        raise RtbFormatError(
            describe("not an .rtb stream", expected=f"magic {MAGIC!r}", found=bytes(data[:8]), offset=0)
        )
    header = FILE_HEADER.parse(bytes(data[:FILE_HEADER_SIZE]))
    if header.magic != MAGIC:
        raise RtbFormatError(describe("not an .rtb stream", expected=f"magic {MAGIC!r}", found=header.magic, offset=0))
    if header.major != VERSION_MAJOR:
        raise UnsupportedVersionError(
            describe("unsupported format major version", expected=VERSION_MAJOR, found=header.major, offset=8)
        )
    return header.major, header.minor


@dataclass(frozen=True)
class ChunkHeader:
    tag: bytes
    header_size: int
    flags: int
    codec: int
    payload_size: int
    decoded_size: int
    crc32: int
    offset: int

    @property
    def critical(self) -> bool:
        return bool(self.flags & FLAG_CRITICAL)

    @property
    def total_size(self) -> int:
        return self.header_size + self.payload_size

    @property
    def name(self) -> str:
        return self.tag.decode("ascii", "backslashreplace")


class Chunk:
    """A chunk whose CRC has been checked; its codec is undone on demand.

    ``data()`` decodes the whole payload; ``reader()`` returns a file-like
    object that decodes it block by block (bounded memory for big payloads).
    Either raises :class:`CorruptDataError` if the codec's bytes are bad.
    """

    __slots__ = ("header", "stored")

    def __init__(self, header: "ChunkHeader", stored: bytes):
        self.header = header
        self.stored = stored

    @property
    def tag(self) -> bytes:
        return self.header.tag

    def _where(self) -> dict:
        return dict(chunk=self.header.name, offset=self.header.offset)

    def data(self) -> bytes:
        if self.header.codec == CODEC_RAW:
            return self.stored
        return _zstd_decode(self.stored, self.header.decoded_size, self._where())

    def reader(self) -> "PayloadReader":
        return PayloadReader(self)


_READ_AHEAD_SIZE = 4096  # decoded bytes a PayloadReader pulls from zstd at least, when it must pull


class PayloadReader:
    """Sequential reads of a chunk's decoded payload: ``read_exact(n)``, then ``close()`` checks the end."""

    def __init__(self, chunk: Chunk):
        self._chunk = chunk
        self._where = chunk._where()
        self._position = 0
        if chunk.header.codec == CODEC_RAW:
            self._cursor = ByteCursor(chunk.stored, self._where["chunk"])
            self._stream = None
        else:
            _check_zstd_frame_header(chunk.stored, chunk.header.decoded_size, self._where)
            self._cursor = None
            self._stream = zstandard.ZstdDecompressor().stream_reader(chunk.stored, read_across_frames=False)
        self._pending = b""  # pulled from the stream, not yet read

    @property
    def position(self) -> int:
        """Decoded payload bytes read so far."""
        return self._position

    def _pull(self, size: int) -> bytes:
        """Up to ``size`` more bytes from the zstd stream (fewer only at its end)."""
        parts, remaining = [], size
        try:
            while remaining:
                block = self._stream.read(remaining)
                if not block:
                    break
                parts.append(block)
                remaining -= len(block)
        except zstandard.ZstdError as exc:
            raise CorruptDataError(
                describe(f"zstd payload does not decode ({exc})", field="payload", **self._where)
            ) from None
        return b"".join(parts)

    def read_exact(self, size: int) -> bytes:
        end = self._position + size
        if end > self._chunk.header.decoded_size:
            raise CorruptDataError(
                describe(
                    "read past the decoded payload",
                    expected=f"<= {self._chunk.header.decoded_size} bytes",
                    found=end,
                    field="payload",
                    **self._where,
                )
            )
        if self._cursor is not None:
            out = self._cursor.read_exact(size)
        else:
            out = self._pending[:size]
            self._pending = self._pending[size:]
            if len(out) < size:
                # pull ahead as read_varints does: a zstd read per small read (a SMAL bitmap row) is slow
                more = self._pull(max(size - len(out), _READ_AHEAD_SIZE))
                need = size - len(out)
                out += more[:need]
                self._pending = more[need:]
            if len(out) < size:
                raise CorruptDataError(
                    describe(
                        "zstd payload ended early",
                        expected=f"{size} bytes",
                        found=len(out),
                        field="payload",
                        **self._where,
                    )
                )
        self._position = end
        return out

    def read_varints(self, count: int, *, field: str) -> np.ndarray:
        """The next ``count`` zigzag varints (spec 4.5) as int64; reads ahead at most what they need plus 4 KiB."""
        if self._cursor is not None:
            values = self._cursor.read_varints(count, field=field)
            self._position = self._cursor.position
            return values
        left = self._chunk.header.decoded_size - self._position
        buffered = self._pending
        found = _terminator_count(buffered)
        while found < count and len(buffered) < left:
            more = self._pull(min(left - len(buffered), max(count - found, _READ_AHEAD_SIZE)))
            if not more:
                break
            buffered += more
            found += _terminator_count(more)
        values, used = unpack_varints(buffered, 0, count, chunk=self._where["chunk"], field=field)
        self._pending = buffered[used:]
        self._position += used
        return values

    def close(self) -> None:
        """Raise unless the whole payload was read and the zstd frame ended there."""
        if self._position != self._chunk.header.decoded_size:
            raise CorruptDataError(
                describe(
                    "payload longer than its content",
                    expected=f"{self._position} bytes",
                    found=self._chunk.header.decoded_size,
                    field="payload",
                    **self._where,
                )
            )
        if self._stream is not None:
            if self._pending:
                raise CorruptDataError(describe("zstd frame longer than decoded_size", field="payload", **self._where))
            try:
                extra = self._stream.read(1)
            except zstandard.ZstdError as exc:
                raise CorruptDataError(
                    describe(f"zstd payload does not decode ({exc})", field="payload", **self._where)
                ) from None
            if extra:
                raise CorruptDataError(describe("zstd frame longer than decoded_size", field="payload", **self._where))
            self._stream.close()


def _terminator_count(data: bytes) -> int:
    """Varints ending in ``data``: bytes with the continuation bit clear."""
    return int(np.count_nonzero(np.frombuffer(data, dtype=np.uint8) < 0x80))


def _header_bytes(
    tag: bytes, header_size: int, flags: int, codec: int, payload_size: int, decoded_size: int, crc32: int = 0
) -> bytes:
    """The fixed 28 header bytes (the CRC is computed over the first 24 with crc32 still 0)."""
    return CHUNK_HEADER.build(
        dict(
            tag=tag,
            header_size=header_size,
            flags=flags,
            codec=codec,
            payload_size=payload_size,
            decoded_size=decoded_size,
            crc32=crc32,
        )
    )


def chunk_crc32(header_prefix: bytes, extension: bytes, stored: bytes) -> int:
    """A chunk's CRC-32: over its first 24 header bytes, its header extension, then its stored
    payload (spec 3)."""
    return zlib.crc32(stored, zlib.crc32(extension, zlib.crc32(header_prefix)))


def build_chunk(tag: bytes, payload: bytes, *, critical: bool, zstd_level: int | None = 19) -> bytes:
    """Frame ``payload`` as one chunk; zstd-compressed when that is smaller (``zstd_level=None``: raw)."""
    if len(tag) != 4:
        raise ValueError(f"chunk tag must be 4 bytes, got {tag!r}")
    payload = bytes(payload)
    stored, codec = payload, CODEC_RAW
    if zstd_level is not None and len(payload) > 32:
        packed = zstandard.ZstdCompressor(level=zstd_level, write_content_size=True).compress(payload)
        if len(packed) < len(payload):
            stored, codec = packed, CODEC_ZSTD
    header = bytearray(
        _header_bytes(tag, CHUNK_HEADER_SIZE, FLAG_CRITICAL if critical else 0, codec, len(stored), len(payload))
    )
    header[_CRC_FIELD] = chunk_crc32(bytes(header[:24]), b"", stored).to_bytes(4, "little")
    return bytes(header) + stored


def parse_chunk_header(data: bytes, offset: int, limits: Limits) -> ChunkHeader:
    """Parse and bound the fixed 28 header bytes found at stream ``offset``."""
    raw = CHUNK_HEADER.parse(bytes(data[:CHUNK_HEADER_SIZE]))
    where = dict(chunk=raw.tag.decode("ascii", "backslashreplace"), offset=offset)
    header = ChunkHeader(
        tag=raw.tag,
        header_size=raw.header_size,
        flags=raw.flags,
        codec=raw.codec,
        payload_size=raw.payload_size,
        decoded_size=raw.decoded_size,
        crc32=raw.crc32,
        offset=offset,
    )
    if header.header_size < CHUNK_HEADER_SIZE:
        raise CorruptDataError(
            describe(
                "chunk header_size too small",
                expected=f">= {CHUNK_HEADER_SIZE}",
                found=header.header_size,
                field="header_size",
                **where,
            )
        )
    limits.check("chunk payload_size", header.payload_size, "max_chunk_size", field="payload_size", **where)
    limits.check("chunk decoded_size", header.decoded_size, "max_chunk_size", field="decoded_size", **where)
    return header


def _check_and_decode(header: ChunkHeader, extension: bytes, stored: bytes) -> Chunk:
    where = dict(chunk=header.name, offset=header.offset)
    prefix = _header_bytes(
        header.tag, header.header_size, header.flags, header.codec, header.payload_size, header.decoded_size
    )[:24]
    crc = chunk_crc32(prefix, extension, stored)
    if crc != header.crc32:
        raise ChecksumError(
            describe(
                "chunk CRC-32 mismatch", expected=f"{header.crc32:#010x}", found=f"{crc:#010x}", field="crc32", **where
            )
        )
    # checked after the CRC: a flipped flag bit is a checksum error, an unknown value in a valid chunk is not
    if header.flags & ~KNOWN_FLAGS:
        raise UnsupportedVersionError(
            describe(
                "unknown chunk flags",
                expected=f"bits {KNOWN_FLAGS:#x}",
                found=f"{header.flags:#x}",
                field="flags",
                **where,
            )
        )
    if header.codec not in KNOWN_CODECS:
        raise UnsupportedVersionError(
            describe("unknown chunk codec", expected=KNOWN_CODECS, found=header.codec, field="codec", **where)
        )
    if header.codec == CODEC_RAW:
        if header.decoded_size != header.payload_size:
            raise CorruptDataError(
                describe(
                    "raw chunk sizes differ",
                    expected=f"decoded_size == payload_size {header.payload_size}",
                    found=header.decoded_size,
                    field="decoded_size",
                    **where,
                )
            )
    return Chunk(header, stored)


def _check_zstd_frame_header(stored: bytes, decoded_size: int, where: dict) -> None:
    try:
        params = zstandard.get_frame_parameters(stored)
    except zstandard.ZstdError as exc:
        raise CorruptDataError(describe(f"zstd frame header unreadable ({exc})", field="payload", **where)) from None
    if params.content_size != decoded_size:
        raise CorruptDataError(
            describe(
                "zstd frame content size differs from the chunk's decoded_size",
                expected=decoded_size,
                found=params.content_size,
                field="payload",
                **where,
            )
        )


def _zstd_decode(stored: bytes, decoded_size: int, where: dict) -> bytes:
    _check_zstd_frame_header(stored, decoded_size, where)
    decoder = zstandard.ZstdDecompressor().decompressobj()
    try:
        out = decoder.decompress(stored)
    except zstandard.ZstdError as exc:
        raise CorruptDataError(describe(f"zstd payload does not decode ({exc})", field="payload", **where)) from None
    if not decoder.eof or decoder.unused_data or len(out) != decoded_size:
        raise CorruptDataError(
            describe(
                "zstd payload is not exactly one complete frame",
                expected=f"{decoded_size} bytes",
                found=f"{len(out)} bytes",
                field="payload",
                **where,
            )
        )
    return out


class ChunkParser:
    """Push parser: ``feed(bytes)``, then ``next_chunk()`` until it returns ``None``.

    Checks the file header, every chunk's limits (before buffering its payload
    counts against them), CRC and codec. After the end chunk any further byte is
    an error. ``finish()`` raises :class:`TruncatedError` unless the end chunk was
    seen and nothing is left over.
    """

    def __init__(self, *, limits: Limits = DEFAULT_LIMITS):
        self.limits = limits
        self._buffer = bytearray()
        self._position = 0  # read position inside _buffer
        self._consumed = 0  # stream offset of _buffer[0]
        self.version: tuple[int, int] | None = None
        self.end_seen = False
        self.decoded_total_size = 0

    @property
    def offset(self) -> int:
        """Stream offset of the next unread byte."""
        return self._consumed + self._position

    def feed(self, data: bytes) -> None:
        self._compact()
        self._buffer += data

    def _compact(self) -> None:
        """Drop the bytes already parsed once they are at least half the buffer (amortised O(1) a byte)."""
        if self._position and self._position * 2 >= len(self._buffer):
            del self._buffer[: self._position]
            self._consumed += self._position
            self._position = 0

    def _available(self) -> int:
        return len(self._buffer) - self._position

    def next_chunk(self) -> Chunk | None:
        if self.version is None:
            if self._available() < FILE_HEADER_SIZE:
                if self._available() and not MAGIC.startswith(bytes(self._buffer[self._position : self._position + 8])):
                    parse_file_header(self._buffer[self._position :])
                return None
            self.version = parse_file_header(self._buffer[self._position : self._position + FILE_HEADER_SIZE])
            self._position += FILE_HEADER_SIZE
        if self.end_seen:
            if self._available():
                raise CorruptDataError(
                    describe(
                        "bytes after the end chunk",
                        expected="end of stream",
                        found=f"{self._available()} more bytes",
                        offset=self.offset,
                    )
                )
            return None
        if self._available() < CHUNK_HEADER_SIZE:
            return None
        start = self._position
        header = parse_chunk_header(self._buffer[start : start + CHUNK_HEADER_SIZE], self.offset, self.limits)
        if self._available() < header.total_size:
            return None
        with memoryview(self._buffer) as view:  # one copy of the payload, not a bytearray slice and then bytes
            extension = bytes(view[start + CHUNK_HEADER_SIZE : start + header.header_size])
            stored = bytes(view[start + header.header_size : start + header.total_size])
        self.decoded_total_size += header.decoded_size
        self.limits.check(
            "decoded bytes of the stream",
            self.decoded_total_size,
            "max_total_decoded_size",
            chunk=header.name,
            offset=header.offset,
        )
        chunk = _check_and_decode(header, extension, stored)
        self._position += header.total_size
        self._compact()  # the chunk holds its bytes now: drop the buffer's copy while it is the larger part
        if header.tag == TAG_END:
            self.end_seen = True
        return chunk

    def finish(self) -> None:
        """Raise unless the stream was complete: end chunk seen, no bytes left over."""
        if self.version is None:
            raise TruncatedError(
                describe(
                    "stream ended inside the file header",
                    expected=f"{FILE_HEADER_SIZE} bytes",
                    found=self._available(),
                    offset=0,
                )
            )
        if not self.end_seen:
            where = ""
            if self._available() >= CHUNK_HEADER_SIZE:
                header = parse_chunk_header(
                    self._buffer[self._position : self._position + CHUNK_HEADER_SIZE], self.offset, self.limits
                )
                raise TruncatedError(
                    describe(
                        "stream ended inside a chunk",
                        expected=f"{header.total_size} bytes",
                        found=f"{self._available()} bytes",
                        chunk=header.name,
                        offset=self.offset,
                    )
                )
            raise TruncatedError(
                describe(
                    f"stream ended before the end chunk{where}",
                    expected="an 'END ' chunk",
                    found=f"{self._available()} stray bytes",
                    offset=self.offset,
                )
            )
        if self._available():
            raise CorruptDataError(
                describe(
                    "bytes after the end chunk",
                    expected="end of stream",
                    found=f"{self._available()} more bytes",
                    offset=self.offset,
                )
            )


def parse_chunk(data: bytes, *, offset: int = 0, limits: Limits = DEFAULT_LIMITS) -> Chunk:
    """Check one complete chunk held in ``data`` (exactly its bytes); ``offset`` is only for messages."""
    header = parse_chunk_header(data[:CHUNK_HEADER_SIZE], offset, limits)
    if len(data) != header.total_size:
        raise TruncatedError(
            describe("chunk bytes", expected=header.total_size, found=len(data), chunk=header.name, offset=offset)
        )
    return _check_and_decode(
        header, bytes(data[CHUNK_HEADER_SIZE : header.header_size]), bytes(data[header.header_size :])
    )


def read_exact(stream: BinaryIO, size: int, what: str, offset: int, chunk: str | None = None) -> bytes:
    """Read exactly ``size`` bytes in blocks (memory grows with data actually read)."""
    parts = []
    remaining = size
    while remaining:
        block = stream.read(min(remaining, _READ_BLOCK_SIZE))
        if not block:
            raise TruncatedError(
                describe(
                    f"stream ended inside {what}",
                    expected=f"{size} bytes",
                    found=f"{size - remaining} bytes",
                    chunk=chunk,
                    offset=offset,
                )
            )
        parts.append(block)
        remaining -= len(block)
    return b"".join(parts)


def read_chunk_at(
    stream: BinaryIO, offset: int, *, limits: Limits = DEFAULT_LIMITS, file_size: int | None = None
) -> Chunk:
    """Read, check and decode the chunk at ``offset`` of a seekable binary file."""
    stream.seek(offset)
    raw = read_exact(stream, CHUNK_HEADER_SIZE, "a chunk header", offset)
    header = parse_chunk_header(raw, offset, limits)
    if file_size is not None and offset + header.total_size > file_size:
        raise TruncatedError(
            describe(
                "chunk runs past the end of the file",
                expected=f"{header.total_size} bytes",
                found=f"{file_size - offset} bytes",
                chunk=header.name,
                offset=offset,
            )
        )
    extension = read_exact(
        stream, header.header_size - CHUNK_HEADER_SIZE, "a chunk header extension", offset, header.name
    )
    stored = read_exact(stream, header.payload_size, "a chunk payload", offset, header.name)
    return _check_and_decode(header, extension, stored)
