"""Push decoder: ``feed(bytes)``, then iterate the frames that are complete.

::

    decoder = Decoder(smooth=False)
    for block in blocks:
        decoder.feed(block)
        for frame in decoder:
            show(frame)
    decoder.close()          # raises TruncatedError if the stream was cut short

Frames come out in order as float32 ``(N, 3)`` arrays. Smoothing (spec/rtb-v1.md
section 6) delays output by ``tau`` frames. A truncated stream raises when the
missing part is noticed: frames already handed out stay handed out, so a
consumer that must not act on partial data should use :func:`rtcodec.decode`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from ..errors import CorruptDataError, InvalidArgumentError, TruncatedError, UnsupportedVersionError, describe
from ..format.chunks import EndRecord, LabelRecord, MeshRecord, MetadataRecord, StreamHeader, TimeRecord
from ..format.constants import (
    MESH_CODEC_RAW,
    TAG_END,
    TAG_FIDX,
    TAG_HEAD,
    LABEL_TAGS,
    TAG_MESH,
    TAG_META,
    TAG_TIME,
    TABLE_TAGS,
    TAG_SMAL,
)
from ..format.framing import Chunk, ChunkParser
from ..format.limits import DEFAULT_LIMITS, Limits
from ..mesh.labels import LabelGraph, lazy_label_graph
from ..rt.smooth import StreamingSmoother
from .labels import read_label_chunk
from .window import WindowDecoder

_KNOWN_TAGS = frozenset((TAG_HEAD, TAG_MESH, TAG_META, TAG_TIME, *LABEL_TAGS, *TABLE_TAGS, TAG_SMAL, TAG_FIDX, TAG_END))

__all__ = ["Decoder", "StreamInfo", "decode_mesh", "resolve_smoothing"]


@dataclass
class StreamInfo:
    """What a decoder knows once HEAD and MESH are read."""

    header: StreamHeader
    base: np.ndarray  # float64 (N, 3), the decoded base mesh
    faces: np.ndarray  # int32 (F, 3)
    metadata: dict = field(default_factory=dict)
    start_time: float = 0.0  # seconds, of frame 0 (TIME; 0 without it)
    _label_graph: Callable[[], LabelGraph] | None = field(default=None, repr=False, compare=False)

    def label_graph(self) -> LabelGraph:
        """The base mesh's graph for LABM labels (built at the first call, then kept, also by the
        decoders that share this base mesh through a Reader)."""
        if self._label_graph is None:
            self._label_graph = lazy_label_graph(self.base, self.faces)
        return self._label_graph()

    @property
    def vertex_count(self) -> int:
        return self.header.vertex_count

    @property
    def frame_count(self) -> int | None:
        return self.header.frame_count

    @property
    def fps(self) -> float:
        return self.header.fps


def decode_mesh(chunk: Chunk, header: StreamHeader, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    record = MeshRecord.from_payload(chunk.data())
    if record.mesh_codec == MESH_CODEC_RAW:
        return MeshRecord.parse_raw_body(record.body, header.vertex_count, header.face_count)
    from ..mesh import decode_base_mesh

    positions, faces = decode_base_mesh(record.body, max_vertex_count=limits.max_vertex_count, max_face_count=limits.max_face_count)
    if positions.shape != (header.vertex_count, 3) or faces.shape != (header.face_count, 3):
        raise CorruptDataError(
            describe("base mesh size differs from HEAD", expected=f"{header.vertex_count} vertices, {header.face_count} faces", found=f"{positions.shape[0]} vertices, {faces.shape[0]} faces", chunk="MESH", offset=chunk.header.offset)
        )
    return np.asarray(positions, dtype=np.float64), np.asarray(faces, dtype=np.int32)


def resolve_smoothing(header: StreamHeader, smooth: bool, sigma: int | None, tau: int | None) -> tuple[int, int]:
    """``(sigma, tau)`` to apply: the header's recommendation, overridden by the caller; (0, 0) when off."""
    if not smooth:
        return 0, 0
    s = header.sigma if sigma is None else sigma
    t = header.tau if tau is None else tau
    for name, value in (("sigma", s), ("tau", t)):
        if not isinstance(value, (int, np.integer)) or value < 0 or value > 255:
            raise InvalidArgumentError(describe(f"{name} must be an integer in [0, 255]", found=value))
    return int(s), int(t)


class Decoder:
    """Push decoder (see the module docstring).

    Args:
        smooth: apply the stream's recommended smoothing (HEAD sigma/tau).
        sigma, tau: override the recommendation (edge rings, frames).
        limits: bounds checked before anything a stream declares is allocated.
    """

    def __init__(self, *, smooth: bool = True, sigma: int | None = None, tau: int | None = None, limits: Limits = DEFAULT_LIMITS, mesh_cache: dict | None = None):
        self._parser = ChunkParser(limits=limits)
        # decoded base meshes by (stream offset, CRC) of their MESH chunk: a Reader shares one between
        # the decoders it starts, so iterating again does not decode the base mesh again
        self._mesh_cache = {} if mesh_cache is None else mesh_cache
        self._limits = limits
        self._smooth = (smooth, sigma, tau)
        self.info: StreamInfo | None = None
        self._metadata: dict = {}
        self._time: TimeRecord | None = None
        self.end: EndRecord | None = None
        self._header: StreamHeader | None = None
        self._label: LabelRecord | None = None
        self._table: Chunk | None = None  # the window's RTTB, parsed as its frames are read
        self._windows: list[WindowDecoder] = []  # complete windows not yet read out
        self._frames: Iterator[np.ndarray] | None = None
        self._smoother: StreamingSmoother | None = None
        self._ready: list[np.ndarray] = []
        self._frames_decoded = 0
        self._frames_out = 0
        self._next_first_frame = 0
        self._window_count = 0
        self._closed = False

    # -- state ------------------------------------------------------------------

    @property
    def end_seen(self) -> bool:
        return self.end is not None

    @property
    def eof(self) -> bool:
        """The end chunk was read and every frame has been handed out."""
        return self.end is not None and not self._ready and self._frames is None and not self._windows

    @property
    def needs_input(self) -> bool:
        return not self.end_seen

    @property
    def frames_out(self) -> int:
        return self._frames_out

    def feed(self, data: bytes) -> None:
        """Append ``data`` (bytes, bytearray or memoryview: the stream's next bytes)."""
        if self._closed:
            raise InvalidArgumentError("feed() after close()")
        if not isinstance(data, (bytes, bytearray, memoryview)):
            hint = "; for a path or a binary file use rtcodec.open()" if hasattr(data, "read") or isinstance(data, (str, os.PathLike)) else ""
            raise InvalidArgumentError(describe(f"the .rtb stream's bytes{hint}", expected="bytes, bytearray or memoryview", found=type(data).__name__))
        self._parser.feed(data)

    # -- chunks -----------------------------------------------------------------

    def _expect(self, chunk: Chunk, allowed: str) -> None:
        raise CorruptDataError(describe("chunk out of order", expected=allowed, found=chunk.header.name, chunk=chunk.header.name, offset=chunk.header.offset))

    def _handle(self, chunk: Chunk) -> None:
        tag = chunk.tag
        if self._header is None:
            if tag != TAG_HEAD:
                self._expect(chunk, "'HEAD' first")
            self._header = StreamHeader.from_payload(chunk.data(), self._limits)
            return
        if self.info is None:
            if tag == TAG_MESH:
                key = (chunk.header.offset, chunk.header.crc32, chunk.header.payload_size)
                if key not in self._mesh_cache:
                    base, faces = decode_mesh(chunk, self._header, self._limits)
                    self._mesh_cache[key] = base, faces, lazy_label_graph(base, faces)
                base, faces, label_graph = self._mesh_cache[key]
                start_time = 0.0 if self._time is None else self._time.start_time
                self.info = StreamInfo(self._header, base, faces, self._metadata, start_time, label_graph)
                sigma, tau = resolve_smoothing(self._header, *self._smooth)
                if sigma or tau:
                    self._smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=self._header.frame_count)
                return
            if tag == TAG_META:
                return self._read_metadata(chunk)
            if tag == TAG_TIME:
                if self._time is not None:
                    raise CorruptDataError(describe("second TIME chunk", expected="at most one", chunk="TIME", offset=chunk.header.offset))
                self._time = TimeRecord.from_payload(chunk.data())
                return
            if chunk.header.critical:
                if tag not in _KNOWN_TAGS:  # spec 3: an unknown critical tag is UnsupportedVersion wherever it is
                    raise UnsupportedVersionError(describe("unknown critical chunk", found=chunk.header.name, chunk=chunk.header.name, offset=chunk.header.offset))
                self._expect(chunk, "'MESH' after 'HEAD'")
            return
        if tag == TAG_META:
            return self._read_metadata(chunk)
        if tag == TAG_TIME:  # spec 3.1: between HEAD and MESH only
            self._expect(chunk, "'TIME' before 'MESH'")
        if tag in LABEL_TAGS:
            if self._label is not None:
                self._expect(chunk, "'RTTB' or 'RTTC' after the window's labels")
            label = read_label_chunk(chunk, self._header.vertex_count, self._limits, self.info.label_graph)
            where = dict(chunk=chunk.header.name, offset=chunk.header.offset)
            if label.first_frame != self._next_first_frame:
                raise CorruptDataError(describe("window does not follow the previous one", expected=f"first_frame {self._next_first_frame}", found=label.first_frame, **where))
            total = label.first_frame + label.frame_count
            if self._header.frame_count is not None and total > self._header.frame_count:
                raise CorruptDataError(describe("window runs past the stream's frame_count", expected=f"<= {self._header.frame_count}", found=total, **where))
            self._label = label
            return
        if tag in TABLE_TAGS:
            if self._label is None or self._table is not None:
                self._expect(chunk, f"'{chunk.header.name}' right after 'LABL' or 'LABM'")
            self._table = chunk
            if self._label.small_count == 0:
                self._close_window(None)
            return
        if tag == TAG_SMAL:
            if self._table is None:
                self._expect(chunk, "'SMAL' right after 'RTTB' or 'RTTC'")
            self._close_window(chunk)
            return
        if tag == TAG_END:
            if self._label is not None:
                raise TruncatedError(describe("stream ended inside a window", expected="'RTTB' or 'RTTC', and 'SMAL'", found="'END '", chunk="END ", offset=chunk.header.offset))
            end = EndRecord.from_chunk(chunk)
            if end.frame_count != self._next_first_frame or end.window_count != self._window_count:
                raise CorruptDataError(
                    describe("END totals differ from the windows read", expected=f"{self._next_first_frame} frames in {self._window_count} windows", found=f"{end.frame_count} frames in {end.window_count} windows", chunk="END ", offset=chunk.header.offset)
                )
            if self._header.frame_count is not None and end.frame_count != self._header.frame_count:
                raise TruncatedError(describe("fewer frames than HEAD declares", expected=self._header.frame_count, found=end.frame_count, chunk="END ", offset=chunk.header.offset))
            if end.frame_count == 0:
                raise CorruptDataError(describe("stream without frames", expected=">= 1 frame", found=0, chunk="END ", offset=chunk.header.offset))
            self.end = end
            return
        if tag == TAG_FIDX or not chunk.header.critical:
            if self._label is not None:  # spec 3.1: nothing else between the chunks of one window group
                self._expect(chunk, "'RTTB', 'RTTC' or 'SMAL' inside a window group")
            return
        raise UnsupportedVersionError(describe("unknown critical chunk", found=chunk.header.name, chunk=chunk.header.name, offset=chunk.header.offset))

    def _read_metadata(self, chunk: Chunk) -> None:
        self._metadata.update(MetadataRecord.from_payload(chunk.data(), self._limits).values)

    def _close_window(self, small_chunk: Chunk | None) -> None:
        window = WindowDecoder(self._label, self._table, small_chunk, self.info.base, self.info.label_graph)
        self._next_first_frame += self._label.frame_count
        self._window_count += 1
        self._label = self._table = None
        self._windows.append(window)

    def read_info(self) -> bool:
        """Parse the bytes fed so far up to the first window's LABL (or END), building no window.

        True once that far: :attr:`info` is set and holds the metadata of every META before the first
        window. False when the bytes stop short (``info`` may already be set)."""
        while not (self.info is not None and (self._label is not None or self._windows or self.end is not None)):
            chunk = self._parser.next_chunk()
            if chunk is None:
                return False
            self._handle(chunk)
        return True

    def _pump(self, *, everything: bool = False) -> None:
        """Parse buffered chunks until a window is ready to read out (memory: one window's tables)."""
        while everything or not self._windows:
            chunk = self._parser.next_chunk()
            if chunk is None:
                return
            self._handle(chunk)

    # -- frames -----------------------------------------------------------------

    def _next_raw_frame(self) -> np.ndarray | None:
        while True:
            if self._frames is None:
                if not self._windows:
                    return None
                self._frames = self._windows.pop(0).iter_frames()
            frame = next(self._frames, None)
            if frame is not None:
                self._frames_decoded += 1
                return frame
            self._frames = None

    def __iter__(self) -> Iterator[np.ndarray]:
        """Yield every frame that the bytes fed so far complete."""
        while True:
            if self._ready:
                self._frames_out += 1
                yield self._ready.pop(0)
                continue
            frame = self._next_raw_frame()
            if frame is None:
                self._pump()
                if self._windows:
                    continue
                if self.end is not None and self._smoother is not None and self._smoother.pushed_count == self._frames_decoded and self._header.frame_count is None and self._smoother.emitted_count < self._frames_decoded:
                    self._ready.extend(self._smoother.finish())
                    if self._ready:
                        continue
                return
            if self._smoother is None:
                self._frames_out += 1
                yield frame
            else:
                self._ready.extend(self._smoother.push(frame))

    def close(self) -> None:
        """Check that the stream was complete (end chunk, nothing after it); raise if not."""
        self._closed = True
        self._pump(everything=True)
        self._parser.finish()
        if self.end is None:
            raise TruncatedError("stream ended before the end chunk")
