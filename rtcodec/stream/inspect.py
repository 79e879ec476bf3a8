"""What an .rtb file holds, read from its chunk headers and small records only.

:func:`inspect` walks every chunk from the file header to the end chunk,
checks each chunk's CRC-32 with the framing code, parses the records that
describe the stream (HEAD, META, LABL or LABM's head, RTTB or RTTC, the SMAL header,
FIDX, END) and
sums up pieces, keys and bytes. It never decodes a frame, the base mesh or the
small-vertex values, so it is fast on any file and memory stays at one chunk.

Keys of the returned dict (JSON-serialisable)::

    format_version        "major.minor"
    vertex_count, face_count, frame_count, fps, start_time, tol, metric, vertex_order,
    sigma, tau, base_frame_index                      HEAD (frame_count from END)
    mesh_codec            "raw" or "valence"          MESH
    face_order            "input" or "coder"          MESH (base-mesh flags)
    mesh_version          base-mesh version byte      MESH (1, 2 or 3 in the files rtcodec decodes;
                                                      not checked here; None with the raw codec)
    metadata              dict                        META
    window_count
    windows               per window: first_frame, frame_count, pieces,
                          small_vertices, keys, rts_kept_percent, size (bytes
                          of its label, table and SMAL chunks), block_frames,
                          referenced_pieces and keys_between (table: block
                          length, pieces whose translations refer to another
                          piece, "held" or "linear"), small_coding (SMAL
                          coding 0-3, None without small vertices)
    big_pieces            sum over windows of the window's pieces
    big_pieces_per_window list
    small_pieces          sum over windows of the window's small vertices
    small_pieces_per_window list
    key_count             sum over windows of the keys (distinct rigid transforms)
    rts_kept_percent      100 * key_count / sum over windows of pieces * frames
                          (the paper's "% RTs": transforms kept of those a
                          per-frame basis would store; 0 when there is no piece)
    file_header_size      12
    bytes_per_tag         {tag: stored bytes of those chunks, headers included}
    file_bytes            file_header_size + sum(bytes_per_tag.values())
    chunks                per chunk: tag, offset, header_size, payload_size,
                          size (header + payload), decoded_size, codec,
                          critical, crc_ok
    crc_ok                every chunk's CRC matched
    problems              messages about CRC mismatches (``strict=False`` only)

Offsets are from the start of the stream (where the magic number is).
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Iterator
from typing import Any, BinaryIO

from ..errors import (
    ChecksumError,
    CorruptDataError,
    InputFileError,
    InvalidArgumentError,
    RtbFormatError,
    TruncatedError,
    describe,
)
from ..format.chunks import (
    LABEL_HEAD_SIZE,
    EndRecord,
    FrameIndex,
    LabelHead,
    LabelRecord,
    MeshRecord,
    MetadataRecord,
    SmallTable,
    StreamHeader,
    TimeRecord,
    TransformTable,
)
from ..format.constants import (
    CHUNK_HEADER_SIZE,
    CODEC_RAW,
    CODEC_ZSTD,
    FILE_HEADER_SIZE,
    KEYS_LINEAR,
    MESH_CODEC_RAW,
    MESH_CODEC_VALENCE,
    TAG_END,
    TAG_LABL,
    VERTEX_ORDER_CANONICAL,
)
from ..format.framing import Chunk, parse_chunk_header, parse_file_header, read_chunk_at
from ..format.limits import DEFAULT_LIMITS, Limits
from ..mesh.codec import FLAG_CANONICAL_FACES, FLAG_KEEP_ORDER
from .grammar import ChunkGrammar

__all__ = ["inspect", "list_chunks"]

_CODEC_NAMES = {CODEC_RAW: "raw", CODEC_ZSTD: "zstd"}
_MESH_CODEC_NAMES = {MESH_CODEC_RAW: "raw", MESH_CODEC_VALENCE: "valence"}


def inspect(
    source: bytes | bytearray | memoryview | str | os.PathLike | BinaryIO,
    *,
    strict: bool = True,
    limits: Limits = DEFAULT_LIMITS,
) -> dict[str, Any]:
    """Describe an .rtb stream without decoding frames (keys: see the module docstring).

    ``source``: the bytes, a path, or a binary file (read from its current
    position; a non-seekable one is read to its end first). Bad data raises
    :class:`~rtcodec.errors.RtbFormatError` subclasses naming the chunk and
    offset. ``strict=False`` reports a chunk whose CRC does not match in
    ``chunks`` and ``problems`` instead of raising, as long as its bytes still
    parse; every other defect raises either way.
    """
    with _opened(source) as (stream, start, path):
        try:
            return _Walker(stream, start, strict, limits).run()
        except RtbFormatError as exc:
            if path is None:
                raise
            raise type(exc)(f"{exc} (file {str(path)!r})") from None


def list_chunks(
    source: bytes | bytearray | memoryview | str | os.PathLike | BinaryIO, *, limits: Limits = DEFAULT_LIMITS
) -> dict[str, Any]:
    """The chunk table of a possibly damaged stream: ``{"chunks", "problems", "file_bytes"}``.

    Walks chunk headers only (rows as in :func:`inspect`, CRCs checked); payloads
    are not interpreted. Where the framing itself breaks (bad magic, a chunk
    running past the end, a missing end chunk) the walk stops and the reason is
    the last entry of ``problems``. Raises only if ``source`` cannot be opened.
    """
    with _opened(source) as (stream, start, _path):
        walker = _Walker(stream, start, False, limits)
        try:
            walker.walk_headers_only()
        except RtbFormatError as exc:
            walker.problems.append(str(exc))
        return dict(chunks=walker.chunks, problems=walker.problems, file_bytes=walker.size)


@contextlib.contextmanager
def _opened(source) -> Iterator[tuple[BinaryIO, int, object]]:
    """``(seekable stream, start offset, path or None)`` for any source ``inspect`` takes."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        yield io.BytesIO(bytes(source)), 0, None
        return
    if isinstance(source, (str, os.PathLike)):
        try:
            stream = open(source, "rb")  # noqa: SIM115  (closed by the with below)
        except OSError as exc:
            raise InputFileError(describe(f"cannot open .rtb file ({exc.strerror})", path=source)) from None
        with stream:
            yield stream, 0, source
        return
    if hasattr(source, "read"):
        try:
            seekable = bool(source.seekable())
        except (AttributeError, OSError, ValueError):
            seekable = False
        if not seekable:
            yield io.BytesIO(source.read()), 0, None
        else:
            yield source, source.tell(), None
        return
    raise InvalidArgumentError(describe("inspect() needs bytes, a path or a binary file", found=type(source).__name__))


# record parsers: each checks a chunk's payload and returns what the summary needs


def _parse_head(chunk: Chunk, limits: Limits) -> StreamHeader:
    return StreamHeader.from_payload(chunk.data(), limits)


def _parse_mesh_codec(chunk: Chunk) -> tuple[int, str, int | None]:
    """The codec byte, where the faces come back: ``"input"`` (the file's face order is the
    encoder's input's) or ``"coder"`` (base-mesh flags without ``keep_order`` or with
    ``canonical_faces``: spec/base-mesh.md section 2), and the base-mesh version (None for the raw
    codec). Reads at most 3 bytes of the chunk."""
    reader = chunk.reader()
    code = MeshRecord.from_payload(reader.read_exact(1)).mesh_codec
    if code != MESH_CODEC_VALENCE:
        return code, "input", None
    version, flags = reader.read_exact(2)  # payload: version, flags, ...
    kept = flags & FLAG_KEEP_ORDER and not flags & FLAG_CANONICAL_FACES
    return code, "input" if kept else "coder", version


def _parse_metadata(chunk: Chunk, limits: Limits) -> dict:
    return MetadataRecord.from_payload(chunk.data(), limits).values


def _parse_label(chunk: Chunk, vertex_count: int, limits: Limits) -> LabelHead:
    """LABL: the whole record, checked; LABM: its head (the labels need the decoded base mesh,
    which inspecting does not build: decoding checks them)."""
    if chunk.tag == TAG_LABL:
        return LabelRecord.from_payload(chunk.data(), vertex_count, limits).head
    return LabelHead.from_payload(chunk.reader().read_exact(LABEL_HEAD_SIZE), vertex_count, limits, name="LABM")


def _parse_table(chunk: Chunk, label: LabelHead) -> TransformTable:
    return TransformTable.from_payload(chunk.data(), label.piece_count, label.frame_count, chunk.tag)


def _check_small_header(chunk: Chunk, label: LabelHead) -> int:
    """The SMAL fixed header against the window's shape and the payload size (values are not
    decoded): its coding."""
    return SmallTable.parse_header(
        chunk.reader().read_exact(SmallTable.HEADER_SIZE),
        chunk.header.decoded_size,
        label.small_count,
        label.frame_count,
    )[0]


def _parse_index(chunk: Chunk, frame_count: int, stream_size: int) -> FrameIndex:
    return FrameIndex.from_payload(chunk.data(), frame_count, stream_size)


class _Walker(ChunkGrammar):
    """One pass over the chunks of a seekable stream starting at ``start``."""

    def __init__(self, stream: BinaryIO, start: int, strict: bool, limits: Limits):
        super().__init__()
        self.stream = stream
        self.start = start
        self.strict = strict
        self.limits = limits
        stream.seek(0, io.SEEK_END)
        self.size = stream.tell() - start  # bytes of the stream from its start
        self.chunks: list[dict[str, Any]] = []
        self.problems: list[str] = []
        self.bytes_per_tag: dict[str, int] = {}
        self.windows: list[dict[str, Any]] = []
        self.label_offsets: list[int] = []
        # what the records say, filled in by the chunk handlers
        self.header: StreamHeader | None = None
        self.mesh_codec: str | None = None
        self.face_order, self.mesh_version = "input", None
        self.metadata: dict = {}
        self.start_time: float | None = None
        self.label: LabelHead | None = None
        self.table: TransformTable | None = None
        self.small_coding: int | None = None
        self.window_start = 0  # index in chunks of the open window's label chunk
        self.index: FrameIndex | None = None
        self.index_offset = 0
        self.end: EndRecord | None = None

    # -- reading ------------------------------------------------------------------

    def _chunk_at(self, offset: int) -> Chunk:
        """The chunk at stream ``offset``; a CRC mismatch is raised or, if not strict, recorded."""
        if self.size - offset < CHUNK_HEADER_SIZE:
            raise TruncatedError(
                describe(
                    "stream ended inside a chunk header",
                    expected=f"{CHUNK_HEADER_SIZE} bytes",
                    found=f"{self.size - offset} bytes",
                    offset=offset,
                )
            )
        self.stream.seek(self.start + offset)
        header = parse_chunk_header(self.stream.read(CHUNK_HEADER_SIZE), offset, self.limits)
        if offset + header.total_size > self.size:
            raise TruncatedError(
                describe(
                    "chunk runs past the end of the stream",
                    expected=f"{header.total_size} bytes",
                    found=f"{self.size - offset} bytes",
                    chunk=header.name,
                    offset=offset,
                )
            )
        crc_ok = True
        try:
            chunk = read_chunk_at(
                self.stream, self.start + offset, limits=self.limits, file_size=self.start + self.size
            )
            # read_chunk_at reports absolute offsets; keep them relative to the stream
            chunk = Chunk(header, chunk.stored)
        except ChecksumError as exc:
            if self.strict:
                raise
            crc_ok = False
            self.problems.append(str(exc))
            self.stream.seek(self.start + offset + header.header_size)
            chunk = Chunk(header, self.stream.read(header.payload_size))
        self.chunks.append(
            dict(
                tag=header.name,
                offset=offset,
                header_size=header.header_size,
                payload_size=header.payload_size,
                size=header.total_size,
                decoded_size=header.decoded_size,
                codec=_CODEC_NAMES.get(header.codec, header.codec),
                critical=header.critical,
                crc_ok=crc_ok,
            )
        )
        self.bytes_per_tag[header.name] = self.bytes_per_tag.get(header.name, 0) + header.total_size
        return chunk

    def _interpret(self, chunk: Chunk, parse, *arguments):
        """``parse(chunk, *arguments)``; if the chunk failed its CRC, any failure is reported as that mismatch."""
        if self.chunks[-1]["crc_ok"]:
            return parse(chunk, *arguments)
        try:
            return parse(chunk, *arguments)
        except Exception:  # noqa: BLE001  (bytes known to be damaged: the cause is the CRC mismatch)
            raise ChecksumError(self.problems[-1]) from None

    # -- the walk -------------------------------------------------------------------

    def walk_headers_only(self) -> None:
        """Record every chunk header and CRC up to the end chunk, interpreting nothing."""
        self.stream.seek(self.start)
        parse_file_header(self.stream.read(FILE_HEADER_SIZE))
        offset = FILE_HEADER_SIZE
        while True:
            if offset >= self.size:
                raise TruncatedError(
                    describe(
                        "stream ended before the end chunk",
                        expected="an 'END ' chunk",
                        found="end of data",
                        offset=offset,
                    )
                )
            chunk = self._chunk_at(offset)
            offset += chunk.header.total_size
            if chunk.tag == TAG_END:
                break
        if offset != self.size:
            raise CorruptDataError(
                describe(
                    "bytes after the end chunk",
                    expected="end of stream",
                    found=f"{self.size - offset} more bytes",
                    offset=offset,
                )
            )

    def run(self) -> dict[str, Any]:
        self.stream.seek(self.start)
        major, minor = parse_file_header(self.stream.read(FILE_HEADER_SIZE))
        offset = FILE_HEADER_SIZE
        while self.end is None:
            if offset >= self.size:
                raise TruncatedError(
                    describe(
                        "stream ended before the end chunk",
                        expected="an 'END ' chunk",
                        found="end of data",
                        offset=offset,
                    )
                )
            self.accept(self._chunk_at(offset))
            offset += self.chunks[-1]["size"]
        if offset != self.size:
            raise CorruptDataError(
                describe(
                    "bytes after the end chunk",
                    expected="end of stream",
                    found=f"{self.size - offset} more bytes",
                    offset=offset,
                )
            )
        return self._summary(f"{major}.{minor}")

    # -- chunk handlers (the order is ChunkGrammar's) -----------------------------------

    def chunk_HEAD(self, chunk: Chunk) -> None:  # noqa: N802
        self.header = self._interpret(chunk, _parse_head, self.limits)

    def chunk_META(self, chunk: Chunk) -> None:  # noqa: N802
        self.metadata.update(self._interpret(chunk, _parse_metadata, self.limits))

    def chunk_TIME(self, chunk: Chunk) -> None:  # noqa: N802
        self.start_time = self._interpret(chunk, lambda c: TimeRecord.from_payload(c.data()).start_time)

    def chunk_MESH(self, chunk: Chunk) -> None:  # noqa: N802
        code, self.face_order, self.mesh_version = self._interpret(chunk, _parse_mesh_codec)
        self.mesh_codec = _MESH_CODEC_NAMES[code]

    def chunk_labels(self, chunk: Chunk) -> LabelHead:
        self.label = self._interpret(chunk, _parse_label, self.header.vertex_count, self.limits)
        self.label_offsets.append(chunk.header.offset)
        self.window_start = len(self.chunks) - 1
        return self.label

    def chunk_table(self, chunk: Chunk) -> None:
        self.table = self._interpret(chunk, _parse_table, self.label)

    def chunk_SMAL(self, chunk: Chunk) -> None:  # noqa: N802
        self.small_coding = self._interpret(chunk, _check_small_header, self.label)

    def window_complete(self, small_chunk: Chunk | None) -> None:
        label, table = self.label, self.table
        cells = label.piece_count * label.frame_count
        self.windows.append(
            dict(
                first_frame=label.first_frame,
                frame_count=label.frame_count,
                pieces=label.piece_count,
                small_vertices=label.small_count,
                keys=table.key_count,
                rts_kept_percent=100.0 * table.key_count / cells if cells else 0.0,
                size=sum(c["size"] for c in self.chunks[self.window_start :]),
                block_frames=table.block_frame_count,
                referenced_pieces=int((table.references >= 0).sum()),
                keys_between="linear" if table.key_interpolation == KEYS_LINEAR else "held",
                small_coding=None if small_chunk is None else self.small_coding,
            )
        )
        self.label = self.table = None

    def chunk_FIDX(self, chunk: Chunk) -> None:  # noqa: N802
        self.index = self._interpret(chunk, _parse_index, self.frames_read, self.size)
        self.index_offset = chunk.header.offset

    def chunk_END(self, chunk: Chunk) -> None:  # noqa: N802
        self.end = self._interpret(chunk, EndRecord.from_chunk)
        self._check_end(dict(chunk=chunk.header.name, offset=chunk.header.offset))

    def _check_end(self, where: dict) -> None:
        header, end, index, index_offset = self.header, self.end, self.index, self.index_offset
        frame_total = self.frames_read
        if end.frame_count != frame_total or end.window_count != len(self.windows):
            raise CorruptDataError(
                describe(
                    "END totals differ from the windows",
                    expected=f"{frame_total} frames in {len(self.windows)} windows",
                    found=f"{end.frame_count} frames in {end.window_count} windows",
                    **where,
                )
            )
        if frame_total == 0:
            raise CorruptDataError(describe("stream without frames", expected=">= 1 frame", found=0, **where))
        if header.frame_count is not None and header.frame_count != frame_total:
            raise CorruptDataError(
                describe("frame count differs from HEAD", expected=header.frame_count, found=frame_total, **where)
            )
        if end.frame_index_offset and end.frame_index_offset != index_offset:
            raise CorruptDataError(
                describe(
                    "END points at no frame index",
                    expected=f"'FIDX' at byte {end.frame_index_offset}",
                    found=f"'FIDX' at byte {index_offset}" if index else "no 'FIDX'",
                    field="frame_index_offset",
                    **where,
                )
            )
        if index is not None and [int(o) for o in index.entries["offset"]] != self.label_offsets:
            raise CorruptDataError(
                describe(
                    "frame index offsets differ from the windows' LABL chunks",
                    expected=self.label_offsets[:8],
                    found=[int(o) for o in index.entries["offset"][:8]],
                    chunk="FIDX",
                    offset=index_offset,
                )
            )

    def _summary(self, version: str) -> dict[str, Any]:
        header, end = self.header, self.end
        pieces = [w["pieces"] for w in self.windows]
        smalls = [w["small_vertices"] for w in self.windows]
        key_count = sum(w["keys"] for w in self.windows)
        cells = sum(w["pieces"] * w["frame_count"] for w in self.windows)
        return dict(
            format_version=version,
            vertex_count=header.vertex_count,
            face_count=header.face_count,
            frame_count=end.frame_count,
            fps=header.fps,
            start_time=self.start_time or 0.0,
            tol=header.tol,
            metric=header.metric,
            vertex_order="canonical" if header.vertex_order == VERTEX_ORDER_CANONICAL else "user",
            face_order=self.face_order,
            sigma=header.sigma,
            tau=header.tau,
            base_frame_index=header.base_frame_index,
            mesh_codec=self.mesh_codec,
            mesh_version=self.mesh_version,
            metadata=self.metadata,
            window_count=len(self.windows),
            windows=self.windows,
            big_pieces=sum(pieces),
            big_pieces_per_window=pieces,
            small_pieces=sum(smalls),
            small_pieces_per_window=smalls,
            key_count=key_count,
            rts_kept_percent=100.0 * key_count / cells if cells else 0.0,
            file_header_size=FILE_HEADER_SIZE,
            bytes_per_tag=self.bytes_per_tag,
            file_bytes=self.size,
            chunks=self.chunks,
            crc_ok=all(c["crc_ok"] for c in self.chunks),
            problems=self.problems,
        )
