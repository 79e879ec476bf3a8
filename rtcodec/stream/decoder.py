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

from ..errors import CorruptDataError, InvalidArgumentError, TruncatedError, describe
from ..format.chunks import EndRecord, LabelRecord, MeshRecord, MetadataRecord, StreamHeader, TimeRecord
from ..format.constants import MESH_CODEC_RAW
from ..format.framing import Chunk, ChunkParser
from ..format.limits import DEFAULT_LIMITS, Limits
from ..graph.labels import LabelGraph, lazy_label_graph
from ..rt.smooth import StreamingSmoother
from .grammar import ChunkGrammar
from .labels import read_label_chunk
from .window import WindowDecoder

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

    positions, faces = decode_base_mesh(
        record.body, max_vertex_count=limits.max_vertex_count, max_face_count=limits.max_face_count
    )
    if positions.shape != (header.vertex_count, 3) or faces.shape != (header.face_count, 3):
        raise CorruptDataError(
            describe(
                "base mesh size differs from HEAD",
                expected=f"{header.vertex_count} vertices, {header.face_count} faces",
                found=f"{positions.shape[0]} vertices, {faces.shape[0]} faces",
                chunk="MESH",
                offset=chunk.header.offset,
            )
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

    def __init__(
        self,
        *,
        smooth: bool = True,
        sigma: int | None = None,
        tau: int | None = None,
        limits: Limits = DEFAULT_LIMITS,
    ):
        self._parser = ChunkParser(limits=limits)
        # decoded base meshes by (stream offset, CRC, size) of their MESH chunk (see sharing_meshes)
        self._mesh_cache: dict = {}
        self._limits = limits
        self._smooth = (smooth, sigma, tau)
        self.info: StreamInfo | None = None
        self._metadata: dict = {}
        self._time: TimeRecord | None = None
        self.end: EndRecord | None = None
        self._header: StreamHeader | None = None
        self._windows: list[WindowDecoder] = []  # complete windows not yet read out
        self._frames: Iterator[np.ndarray] | None = None
        self._smoother: StreamingSmoother | None = None
        self._ready: list[np.ndarray] = []
        self._frames_decoded = 0
        self._frames_out = 0
        self._grammar = _DecoderChunks(self)
        self._closed = False

    @classmethod
    def sharing_meshes(cls, mesh_cache: dict, **options) -> Decoder:
        """A decoder (``options`` as the constructor's) that keeps its decoded base mesh in
        ``mesh_cache`` and takes it from there: a :class:`~rtcodec.stream.reader.Reader` shares one
        between the decoders it starts, so reading again does not decode the base mesh again."""
        decoder = cls(**options)
        decoder._mesh_cache = mesh_cache
        return decoder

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
            hint = (
                "; for a path or a binary file use rtcodec.open()"
                if hasattr(data, "read") or isinstance(data, (str, os.PathLike))
                else ""
            )
            raise InvalidArgumentError(
                describe(
                    f"the .rtb stream's bytes{hint}",
                    expected="bytes, bytearray or memoryview",
                    found=type(data).__name__,
                )
            )
        self._parser.feed(data)

    # -- chunks -----------------------------------------------------------------

    def _handle(self, chunk: Chunk) -> None:
        self._grammar.accept(chunk)

    def read_info(self) -> bool:
        """Parse the bytes fed so far up to the first window's LABL (or END), building no window.

        True once that far: :attr:`info` is set and holds the metadata of every META before the first
        window. False when the bytes stop short (``info`` may already be set)."""
        while not (self.info is not None and (self._grammar.in_window_group or self._windows or self.end is not None)):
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
                if (
                    self.end is not None
                    and self._smoother is not None
                    and self._smoother.pushed_count == self._frames_decoded
                    and self._header.frame_count is None
                    and self._smoother.emitted_count < self._frames_decoded
                ):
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


class _DecoderChunks(ChunkGrammar):
    """The decoder's chunk handlers: each parses its record into ``decoder``'s state."""

    def __init__(self, decoder: Decoder):
        super().__init__()
        self.decoder = decoder
        self.label: LabelRecord | None = None  # the labels of the window group being read
        self.table: Chunk | None = None  # its RTTB or RTTC, parsed as its frames are read

    def chunk_HEAD(self, chunk: Chunk) -> None:  # noqa: N802
        self.decoder._header = StreamHeader.from_payload(chunk.data(), self.decoder._limits)

    def chunk_META(self, chunk: Chunk) -> None:  # noqa: N802
        self.decoder._metadata.update(MetadataRecord.from_payload(chunk.data(), self.decoder._limits).values)

    def chunk_TIME(self, chunk: Chunk) -> None:  # noqa: N802
        self.decoder._time = TimeRecord.from_payload(chunk.data())

    def chunk_MESH(self, chunk: Chunk) -> None:  # noqa: N802
        d = self.decoder
        key = (chunk.header.offset, chunk.header.crc32, chunk.header.payload_size)
        if key not in d._mesh_cache:
            base, faces = decode_mesh(chunk, d._header, d._limits)
            d._mesh_cache[key] = base, faces, lazy_label_graph(base, faces)
        base, faces, label_graph = d._mesh_cache[key]
        start_time = 0.0 if d._time is None else d._time.start_time
        d.info = StreamInfo(d._header, base, faces, d._metadata, start_time, label_graph)
        sigma, tau = resolve_smoothing(d._header, *d._smooth)
        if sigma or tau:
            d._smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=d._header.frame_count)

    def chunk_labels(self, chunk: Chunk) -> LabelRecord:
        d = self.decoder
        label = read_label_chunk(chunk, d._header.vertex_count, d._limits, d.info.label_graph)
        total = label.first_frame + label.frame_count
        if d._header.frame_count is not None and total > d._header.frame_count:
            raise CorruptDataError(
                describe(
                    "window runs past the stream's frame_count",
                    expected=f"<= {d._header.frame_count}",
                    found=total,
                    chunk=chunk.header.name,
                    offset=chunk.header.offset,
                )
            )
        self.label = label
        return label

    def chunk_table(self, chunk: Chunk) -> None:
        self.table = chunk

    def window_complete(self, small_chunk: Chunk | None) -> None:
        info = self.decoder.info
        self.decoder._windows.append(WindowDecoder(self.label, self.table, small_chunk, info.base, info.label_graph))
        self.label = self.table = None

    def chunk_END(self, chunk: Chunk) -> None:  # noqa: N802
        d, where = self.decoder, dict(chunk="END ", offset=chunk.header.offset)
        end = EndRecord.from_chunk(chunk)
        if end.frame_count != self.frames_read or end.window_count != self.windows_read:
            raise CorruptDataError(
                describe(
                    "END totals differ from the windows read",
                    expected=f"{self.frames_read} frames in {self.windows_read} windows",
                    found=f"{end.frame_count} frames in {end.window_count} windows",
                    **where,
                )
            )
        if d._header.frame_count is not None and end.frame_count != d._header.frame_count:
            raise TruncatedError(
                describe(
                    "fewer frames than HEAD declares", expected=d._header.frame_count, found=end.frame_count, **where
                )
            )
        if end.frame_count == 0:
            raise CorruptDataError(describe("stream without frames", expected=">= 1 frame", found=0, **where))
        d.end = end
