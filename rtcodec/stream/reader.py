"""A reader over an .rtb file or stream: ``rtcodec.open(path_or_file)``.

::

    with rtcodec.open("walk.rtb") as reader:
        print(reader.info.vertex_count, len(reader))
        for frame in reader:          # sequential, bounded memory
            ...
        last = reader[-1]             # random access (seekable input), as reader.frame(-1)
        clip = reader[10:20]          # float32 (10, N, 3)

Random access reads the END chunk at the tail, then the frame index (FIDX; when
absent, the chunk headers are walked to rebuild it), and decodes only the
windows it needs (a few are cached). ``frame(i)`` returns the same array as the
i-th frame of sequential decoding, smoothed or not.
"""

from __future__ import annotations

import bisect
import io
import os
from collections import OrderedDict
from collections.abc import Iterator
from typing import BinaryIO

import numpy as np

from ..errors import CorruptDataError, FrameIndexError, InputFileError, InvalidArgumentError, TruncatedError, describe
from ..format.chunks import END_PAYLOAD_SIZE, EndRecord, FrameIndex, LabelHead, LabelRecord
from ..format.constants import CHUNK_HEADER_SIZE, FILE_HEADER_SIZE, LABEL_TAGS, TAG_END, TAG_FIDX
from ..format.framing import Chunk, parse_chunk_header, read_chunk_at, read_exact
from ..format.limits import DEFAULT_LIMITS, Limits
from ..rt.smooth import ring_mean_matrix, smooth_frame
from .decoder import Decoder, StreamInfo, resolve_smoothing
from .grammar import ChunkGrammar, Position
from .labels import read_label_chunk
from .window import WindowDecoder

__all__ = ["Reader", "READ_BLOCK_SIZE"]

READ_BLOCK_SIZE = 1 << 14
_CACHED_WINDOW_COUNT = 3


class Reader:
    """See the module docstring. A path is closed by the reader; a file object is left open."""

    def __init__(
        self,
        source: str | os.PathLike | BinaryIO,
        *,
        smooth: bool = True,
        sigma: int | None = None,
        tau: int | None = None,
        limits: Limits = DEFAULT_LIMITS,
    ):
        if isinstance(source, (str, os.PathLike)):
            try:
                self._file: BinaryIO = open(source, "rb")
            except OSError as exc:
                raise InputFileError(describe(f"cannot open .rtb file ({exc.strerror})", path=source)) from None
            self._owns_file = True
        elif hasattr(source, "read"):
            self._file = source
            self._owns_file = False
        else:
            raise InvalidArgumentError(
                describe("open() needs a path or a binary file object", found=type(source).__name__)
            )
        self._limits = limits
        self._smooth_arguments = (smooth, sigma, tau)
        self._seekable = _is_seekable(self._file)
        self._windows: OrderedDict[int, WindowDecoder] = OrderedDict()
        self._index: FrameIndex | None = None
        self._ring = None
        self._sequential_started = False
        try:
            self._start = self._file.tell() if self._seekable else 0
            self._mesh_cache: dict = {}
            self._read_info(Decoder.sharing_meshes(self._mesh_cache, smooth=False, limits=limits))
            self.sigma, self.tau = resolve_smoothing(self.info.header, smooth, sigma, tau)
            if self._seekable:
                self._read_tail()
        except BaseException:
            self.close()
            raise

    # -- set-up -----------------------------------------------------------------

    def _read_info(self, decoder: Decoder) -> None:
        """Read up to the first window (base mesh and metadata); keep the bytes read only when the input cannot seek
        back."""
        self._prefix = bytearray()
        while not decoder.read_info():
            block = self._file.read(READ_BLOCK_SIZE)
            if not block:
                if decoder.info is not None:
                    break  # cut short after the base mesh: iterating reports it
                decoder.close()  # raises TruncatedError
                raise CorruptDataError("stream has no base mesh")
            if not self._seekable:
                self._prefix += block
            decoder.feed(block)
            del block
        self.info: StreamInfo = decoder.info
        if self._seekable:
            self._prefix = bytearray()

    def _read_tail(self) -> None:
        f = self._file
        f.seek(0, io.SEEK_END)
        self._file_size = f.tell()
        end_offset = self._file_size - (CHUNK_HEADER_SIZE + END_PAYLOAD_SIZE)
        if end_offset < self._start + FILE_HEADER_SIZE:
            raise CorruptDataError(describe("file too short for an end chunk", offset=self._file_size))
        f.seek(end_offset)
        if read_exact(f, len(TAG_END), "the end chunk tag", end_offset - self._start) != TAG_END:
            # not an error yet for streaming reads (sequential decoding reports the truncation);
            # seeking needs the END chunk at the tail. The tag is checked before the header is
            # parsed: the tail of a truncated file is arbitrary bytes, not a chunk header.
            self._end = None
            return
        end_chunk = read_chunk_at(f, end_offset, limits=self._limits, file_size=self._file_size)
        self._end = EndRecord.from_chunk(end_chunk)
        if self.info.header.frame_count is not None and self._end.frame_count != self.info.header.frame_count:
            raise CorruptDataError(
                describe(
                    "END frame_count differs from HEAD",
                    expected=self.info.header.frame_count,
                    found=self._end.frame_count,
                    chunk="END ",
                    offset=end_offset,
                )
            )
        index = None
        if self._end.frame_index_offset:
            if not FILE_HEADER_SIZE <= self._end.frame_index_offset < end_offset - self._start:
                # the index lies between the file header and END; a u64 beyond the file cannot even be seeked to
                raise CorruptDataError(
                    describe(
                        "END frame_index_offset outside the file",
                        expected=f"[{FILE_HEADER_SIZE}, {end_offset - self._start})",
                        found=self._end.frame_index_offset,
                        chunk="END ",
                        field="frame_index_offset",
                        offset=end_offset,
                    )
                )
            chunk = read_chunk_at(
                f, self._start + self._end.frame_index_offset, limits=self._limits, file_size=self._file_size
            )
            if chunk.tag == TAG_FIDX:
                index = FrameIndex.from_payload(chunk.data(), self._end.frame_count, self._file_size - self._start)
        self._index = index if index is not None else self._walk_index(end_offset)
        if len(self._index.entries) != self._end.window_count:
            raise CorruptDataError(
                describe(
                    "frame index window count differs from END",
                    expected=self._end.window_count,
                    found=len(self._index.entries),
                    chunk="FIDX",
                )
            )

    def _walk_index(self, end_offset: int) -> FrameIndex:
        """Rebuild the frame index from the windows' label chunks (LABL or LABM; FIDX missing)."""
        f = self._file
        offset = self._start + FILE_HEADER_SIZE
        firsts, counts, offsets = [], [], []
        for _ in range(self._file_size):  # bounded: every chunk is at least a header long
            if offset >= end_offset:
                break
            f.seek(offset)
            header = parse_chunk_header(
                read_exact(f, CHUNK_HEADER_SIZE, "a chunk header", offset - self._start),
                offset - self._start,
                self._limits,
            )
            if header.tag in LABEL_TAGS:
                label = LabelHead.from_payload(
                    read_chunk_at(f, offset, limits=self._limits).data(),
                    self.info.vertex_count,
                    self._limits,
                    name=header.name,
                )
                firsts.append(label.first_frame)
                counts.append(label.frame_count)
                offsets.append(offset - self._start)
            offset += header.total_size
        return FrameIndex.from_payload(
            FrameIndex.build(firsts, counts, offsets).to_payload(), self._end.frame_count, None
        )

    # -- random access ----------------------------------------------------------

    def __len__(self) -> int:
        count = self.frame_count
        if count is None:
            raise TypeError("frame count unknown: the input is not seekable and HEAD does not declare it")
        return count

    @property
    def frame_count(self) -> int | None:
        if self._seekable and self._end is not None:
            return self._end.frame_count
        return self.info.header.frame_count

    def _window(self, number: int) -> WindowDecoder:
        if number in self._windows:
            self._windows.move_to_end(number)
            return self._windows[number]
        entry = self._index.entries[number]
        offset = self._start + int(entry["offset"])
        chunk = read_chunk_at(self._file, offset, limits=self._limits, file_size=self._file_size)
        if chunk.tag not in LABEL_TAGS:
            raise CorruptDataError(
                describe(
                    "frame index points at the wrong chunk",
                    expected="'LABL' or 'LABM'",
                    found=chunk.header.name,
                    offset=offset,
                )
            )
        group = _WindowGroup(self, entry)
        group.accept(chunk)
        while group.window is None:  # ends: each chunk read is further on, and the file ends
            offset += chunk.header.total_size
            chunk = read_chunk_at(self._file, offset, limits=self._limits, file_size=self._file_size)
            group.accept(chunk)
        window = group.window
        self._windows[number] = window
        if len(self._windows) > _CACHED_WINDOW_COUNT:
            self._windows.popitem(last=False)
        return window

    def __getitem__(self, key: int | slice) -> np.ndarray:
        """``reader[i]``: :meth:`frame` (negative counts from the end); ``reader[a:b:step]``: those
        frames stacked, float32 ``(k, N, 3)``, by Python's slice rules."""
        if isinstance(key, slice):
            indices = range(len(self))[key]
            if not indices:
                return np.zeros((0, self.info.vertex_count, 3), dtype=np.float32)
            return np.stack([self.frame(i) for i in indices])
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            return self.frame(int(key))
        raise InvalidArgumentError(
            describe("a reader is indexed by a frame number or a slice", found=type(key).__name__)
        )

    def _raw_frame(self, index: int) -> np.ndarray:
        firsts = self._index.entries["first_frame"]
        number = bisect.bisect_right(firsts.tolist(), index) - 1
        window = self._window(number)
        return window.frame(index - window.first_frame)

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` (negative counts from the end), float32 ``(N, 3)``."""
        if not self._seekable:
            raise InvalidArgumentError("random access needs a seekable input")
        if self._index is None:
            raise TruncatedError(
                describe(
                    "no end chunk at the tail of the file (truncated?)",
                    expected="'END ' as the last chunk",
                    found=f"{self._file_size} bytes without it",
                )
            )
        count = self.frame_count
        if not isinstance(index, (int, np.integer)):
            raise InvalidArgumentError(describe("frame index must be an integer", found=type(index).__name__))
        if index < 0:
            index += count
        if not 0 <= index < count:
            raise FrameIndexError(describe("frame index out of range", expected=f"[{-count}, {count})", found=index))
        if self.sigma == 0 and self.tau == 0:
            return self._raw_frame(int(index))
        if self._ring is None:
            self._ring = ring_mean_matrix(self.info.faces, self.info.vertex_count, self.sigma)
        return smooth_frame(self._raw_frame, int(index), count, self.info.base, self._ring, self.tau)

    # -- sequential -------------------------------------------------------------

    def __iter__(self) -> Iterator[np.ndarray]:
        smooth, sigma, tau = self._smooth_arguments
        decoder = Decoder.sharing_meshes(self._mesh_cache, smooth=smooth, sigma=sigma, tau=tau, limits=self._limits)
        if self._seekable:
            self._file.seek(self._start)
        else:
            if self._sequential_started:
                raise InvalidArgumentError("a non-seekable input can be read only once")
            decoder.feed(bytes(self._prefix))
        self._sequential_started = True
        yield from decoder
        while True:
            block = self._file.read(READ_BLOCK_SIZE)
            if not block:
                break
            decoder.feed(block)
            del block  # the parser holds what it needs
            yield from decoder
        decoder.close()
        yield from decoder

    # -- context ------------------------------------------------------------------

    def close(self) -> None:
        if self._owns_file and not self._file.closed:
            self._file.close()

    def __enter__(self) -> "Reader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _is_seekable(f) -> bool:
    try:
        return bool(f.seekable())
    except (AttributeError, OSError, ValueError):
        return False


class _WindowGroup(ChunkGrammar):
    """One window group read from its label chunk on, for random access: ``window`` once complete."""

    def __init__(self, reader: Reader, entry):
        super().__init__(Position.BETWEEN_WINDOWS, frames_read=int(entry["first_frame"]))
        self.reader, self.entry = reader, entry
        self.label: LabelRecord | None = None
        self.table: Chunk | None = None
        self.window: WindowDecoder | None = None

    def chunk_labels(self, chunk: Chunk) -> LabelRecord:
        info, entry = self.reader.info, self.entry
        label = read_label_chunk(chunk, info.vertex_count, self.reader._limits, info.label_graph)
        if label.first_frame != entry["first_frame"] or label.frame_count != entry["frame_count"]:
            raise CorruptDataError(
                describe(
                    "window differs from its frame index entry",
                    expected=f"frames {entry['first_frame']}+{entry['frame_count']}",
                    found=f"{label.first_frame}+{label.frame_count}",
                    chunk=chunk.header.name,
                    offset=chunk.header.offset,
                )
            )
        self.label = label
        return label

    def chunk_table(self, chunk: Chunk) -> None:
        self.table = chunk

    def window_complete(self, small_chunk: Chunk | None) -> None:
        info = self.reader.info
        self.window = WindowDecoder(self.label, self.table, small_chunk, info.base, info.label_graph)
