"""Push encoder: frames in, .rtb bytes out, one window of frames at a time.

::

    encoder = Encoder(faces, vertex_count, tol=0.01)
    with open("out.rtb", "wb") as f:
        for frame in frames:
            f.write(encoder.push(frame))
        f.write(encoder.finish())

Chunk order written: file header, HEAD, MESH, META, then per window LABL or
LABM (whichever is smaller), RTTC (RTTB when a rotation step has no 2-byte code), SMAL (only when
the window has small vertices), then FIDX (with two windows or more) and END.
Windows are segmented independently against the fixed base mesh, by the window search
(:mod:`rtcodec.stream.window_search`).
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidAnimationError, InvalidArgumentError, describe
from ..format.chunks import EndRecord, FrameIndex, MeshRecord, MetadataRecord, StreamHeader, TimeRecord
from ..format.constants import (
    MESH_CODEC_RAW,
    MESH_CODEC_VALENCE,
    TAG_END,
    TAG_FIDX,
    TAG_HEAD,
    TAG_MESH,
    TAG_META,
    TAG_TIME,
    VERTEX_ORDER_CANONICAL,
    VERTEX_ORDER_USER,
)
from ..format.framing import build_chunk, build_file_header
from ..graph.labels import LabelGraph
from ..mesh.codec import NEAREST_VERSION, ORDERS
from ..model import validate_faces, validate_frame
from ..progress import report_finished
from ..rt.quantize import ErrorBudget, split_budget
from .smoothing_check import SmoothingCheck
from .window_search import FIT_SEARCH_MAX_WORK, EncodedWindow, WindowSettings, encode_block

__all__ = ["Encoder", "EncoderOptions", "EncodeStats", "WindowStats", "DEFAULT_MEMORY_BUDGET_SIZE"]

DEFAULT_MEMORY_BUDGET_SIZE = 96 << 20
"""Bytes the encoder plans for one window's working set (about 8 float64 copies of its frames)."""
_WORKING_COPIES = 8

SETTINGS_METADATA_KEYS = ("encoder", "segmenter", "window")
"""META keys the encoder writes itself, beside the caller's keys (spec/rtb-v1.md 4.3)."""
SMALL_MESH_SIZE = 4096
"""A base-mesh payload with nearest jumps below this size is also coded without them, and the
smaller MESH chunk is kept (a few bytes either way, which zstd can reverse)."""


@dataclass
class WindowStats:
    first_frame: int
    frame_count: int
    piece_count: int
    small_vertex_count: int
    key_count: int
    label_size: int
    table_size: int
    small_size: int
    max_error: float
    e2: float
    label_tag: str = "LABL"  # the label chunk written: "LABL" or "LABM"

    @property
    def rts_kept_percent(self) -> float:
        total = self.piece_count * self.frame_count
        return 100.0 * self.key_count / total if total else 0.0


@dataclass
class EncodeStats:
    """What the encoder did; sizes are stored chunk bytes with framing."""

    budget: ErrorBudget | None = (
        None  # the stream's split of tol (its base step); each window splits its own (max) tolerance
    )
    header_size: int = 0
    mesh_size: int = 0
    windows: list[WindowStats] = field(default_factory=list)
    index_size: int = 0
    total_size: int = 0
    smoothing: tuple[int, int] = (0, 0)  # HEAD's recommended (sigma, tau)

    @property
    def max_error(self) -> float:
        return max((w.max_error for w in self.windows), default=0.0)


@dataclass(frozen=True)
class EncoderOptions:
    """The encoder's tuning, for :class:`Encoder` (``options=``); every field has a default.

    Args:
        base: the base mesh ``(n, 3)``; default the frame ``base_frame_index``, which must lie in
            the first window.
        base_frame_index: the frame whose positions are the base mesh (default 0).
        segmenter: ``"grow"`` (default) or ``"paper"``.
        skinning: also try bone bases for each window (a few pieces, most vertices blended
            between two; :mod:`rtcodec.rt.skinning`) and keep them where smaller.
        fit_search: also segment each window within
            :data:`~rtcodec.stream.window_search.FINE_FIT_SCALE` of the fit tolerance and keep the
            better (:func:`~rtcodec.stream.window_search.encode_window`); twice the segmentation
            time. ``None`` (default): only in streams of a known frame count and at most
            :data:`~rtcodec.stream.window_search.FIT_SEARCH_MAX_WORK` vertex-frames.
        mesh_codec: ``"valence"`` (Touma-Gotsman, default) or ``"raw"`` (float32 positions, int32 faces).
        nearest_jumps: let the valence coder's order walks name a jump's target by distance
            (spec/base-mesh.md 9.4) where that is shorter (default); ``False`` keeps rank jumps:
            a few percent more bytes for the order, a faster open (no nearest-neighbour search per
            jump: docs/BASEMESH.md, "Nearest-jump cost").
        zstd_level: the level of every zstd frame written (default 19).
        memory_budget_size: bytes of working memory the default window length is chosen for.
        smoothing: HEAD's recommended ``(sigma, tau)``; default: measured. Then every candidate
            is checked on the decoded stream (see :mod:`.smoothing_check`): HEAD, written with the
            first window, holds the candidate nearest the input among those not failed by then;
            the encoder's ``final_smoothing`` after :meth:`Encoder.finish` is the nearest of those
            that held over the whole stream, which :class:`~rtcodec.stream.writer.Writer` writes
            into HEAD when the file can seek.
        jobs: windows in flight on the :class:`Encoder`'s ``executor`` (ignored without one).
    """

    base: object = None
    base_frame_index: int = 0
    segmenter: str = "grow"
    skinning: bool = True
    fit_search: bool | None = None
    mesh_codec: str | None = None
    nearest_jumps: bool = True
    zstd_level: int = 19
    memory_budget_size: int = DEFAULT_MEMORY_BUDGET_SIZE
    smoothing: tuple[int, int] | None = None
    jobs: int = 1

    def __post_init__(self):
        if self.segmenter not in ("grow", "paper"):
            raise InvalidArgumentError(
                describe("unknown segmenter", expected="'grow' or 'paper'", found=self.segmenter)
            )
        smoothing = self.smoothing
        if smoothing is not None and (len(smoothing) != 2 or min(smoothing) < 0 or max(smoothing) > 255):
            raise InvalidArgumentError(describe("smoothing must be (sigma, tau) in [0, 255]", found=smoothing))
        if self.base_frame_index < 0:
            raise InvalidArgumentError(describe("base_frame_index must be >= 0", found=self.base_frame_index))
        # the encoder's own types: a frame index, flags, a count of windows in flight of at least 1
        object.__setattr__(self, "base_frame_index", int(self.base_frame_index))
        object.__setattr__(self, "skinning", bool(self.skinning))
        object.__setattr__(self, "fit_search", None if self.fit_search is None else bool(self.fit_search))
        object.__setattr__(self, "nearest_jumps", bool(self.nearest_jumps))
        object.__setattr__(self, "jobs", max(1, int(self.jobs)))


class Encoder:
    """Push encoder (see the module docstring).

    Args:
        faces: int ``(f, 3)``, constant over the animation.
        vertex_count: vertices per frame.
        tol: the tolerance, in the animation's units; 0 is lossless.
        metric: ``"max"`` (every vertex of every frame within tol, unsmoothed)
            or ``"l2"`` (the paper's e2 within tol, per window; each window searched over max
            windows at several times tol, about 2.5 times the encode time:
            :func:`~rtcodec.stream.window_search.encode_window`).
        order: what the decoded base mesh keeps of the input's order
            (:data:`rtcodec.mesh.ORDERS`): ``"input"`` (default) vertices and faces;
            ``"vertices"`` the vertex order, faces in the coder's order (smaller);
            ``"canonical"`` neither (smallest; HEAD's ``vertex_order`` says so).
        window: frames per window; default from ``options.memory_budget_size`` (with
            ``frame_count`` known, a last window shorter than a quarter of that joins the one
            before it). ``"auto"``: blocks of that size, each split where that makes the file
            smaller (:func:`~rtcodec.stream.window_search.encode_block`).
        fps: frames per second, stored in HEAD.
        start_time: the time of the first frame in seconds, stored in a TIME chunk when not 0
            (frame ``i`` is at ``start_time + i / fps``).
        frame_count: total frames if known (written to HEAD; checked at finish).
        metadata: JSON-serialisable values for the META chunk, which also names the encoder and
            its segmenter and window (keys :data:`SETTINGS_METADATA_KEYS`, always this encoder's:
            given ones are replaced); without other keys no META is written.
        executor: a ``concurrent.futures`` executor to segment windows in parallel
            (``options.jobs`` windows in flight); ``None`` encodes in this process.
        options: the tuning (:class:`EncoderOptions`); default ``EncoderOptions()``.

    ``window_settings`` (a :class:`~rtcodec.stream.window_search.WindowSettings`, None until the
    base mesh is coded) is what every window is encoded with.
    """

    def __init__(
        self,
        faces: ArrayLike,
        vertex_count: int,
        *,
        tol: float,
        metric: str = "max",
        order: str = "input",
        window: int | str | None = None,
        fps: float = 30.0,
        start_time: float = 0.0,
        frame_count: int | None = None,
        metadata: dict | None = None,
        executor: Executor | None = None,
        options: EncoderOptions | None = None,
    ):
        options = EncoderOptions() if options is None else options
        if not isinstance(options, EncoderOptions):
            raise InvalidArgumentError(describe("options must be an EncoderOptions", found=type(options).__name__))
        if not isinstance(vertex_count, (int, np.integer)) or vertex_count < 1:
            raise InvalidArgumentError(describe("vertex_count must be >= 1", found=vertex_count))
        self.vertex_count = int(vertex_count)
        self.faces = validate_faces(faces, self.vertex_count)
        split_budget(tol, metric, 1.0)  # validates tol and metric early
        if order not in ORDERS:
            raise InvalidArgumentError(describe("unknown order", expected=" or ".join(map(repr, ORDERS)), found=order))
        if not math.isfinite(fps) or fps <= 0:
            raise InvalidArgumentError(describe("fps must be positive", found=fps))
        if not math.isfinite(start_time):
            raise InvalidArgumentError(describe("start_time must be finite", found=start_time))
        if frame_count is not None and frame_count < 1:
            raise InvalidArgumentError(describe("frame_count must be >= 1", found=frame_count))
        self.options = options
        self.adaptive_windows = window == "auto"
        self._absorbs_short_tail = window is None or window == "auto"
        if window is None or window == "auto":
            per_frame = self.vertex_count * 3 * 8 * _WORKING_COPIES
            window = max(1, options.memory_budget_size // per_frame)
            if frame_count is not None and frame_count <= window:
                window = frame_count
        if isinstance(window, str) or isinstance(window, bool) or window < 1:
            raise InvalidArgumentError(describe("window must be a frame count >= 1 or 'auto'", found=window))
        if options.base is None and options.base_frame_index >= window:
            raise InvalidArgumentError(
                describe(
                    "base frame must lie in the first window", expected=f"< {window}", found=options.base_frame_index
                )
            )
        self.tol = float(tol)
        self.metric = metric
        self.fps = float(fps)
        self.start_time = float(start_time)
        self.frame_count = frame_count
        self.window = int(window)
        self.order = order
        self.metadata = dict(metadata or {})
        self.executor = executor
        smoothing = options.smoothing
        self._smoothing = None if smoothing is None else (int(smoothing[0]), int(smoothing[1]))
        self.header_smoothing: tuple[int, int] | None = None  # what the HEAD written so far says
        self.final_smoothing: tuple[int, int] | None = None  # measured on the whole stream, after finish()
        self._user_base = (
            None if options.base is None else validate_frame(options.base, self.vertex_count, frame_index=-1)
        )
        self._base: np.ndarray | None = None  # decoded (quantised) base, in stream order
        self._stream_order: np.ndarray | None = None  # stream vertex i is input vertex _stream_order[i]
        self._pending: list[np.ndarray] = []
        self._frames_seen = 0
        self._first_frame_of_pending = 0
        self._written_size = 0
        self._index: list[tuple[int, int, int]] = []
        self._in_flight: list = []
        self.window_settings: WindowSettings | None = None
        self._finished = False
        self.stats = EncodeStats()

    # -- output bookkeeping -----------------------------------------------------

    def _emit(self, parts: list[bytes]) -> bytes:
        out = b"".join(parts)
        self._written_size += len(out)
        return out

    def _start(self) -> None:
        """Quantise the base mesh and prepare the chunks before the first window.

        They are written with the first window, once HEAD's recommended smoothing
        has been measured on it.
        """
        base = self._user_base if self._user_base is not None else self._pending[self.options.base_frame_index]
        budget = split_budget(self.tol, self.metric, float(np.abs(base).max()))
        self.stats.budget = budget
        codec = self.options.mesh_codec or "valence"
        if codec == "valence":
            from ..mesh import encode_base_mesh

            encoded = encode_base_mesh(
                base,
                self.faces,
                step=budget.base_step or None,
                order=self.order,
                nearest_jumps=self.options.nearest_jumps,
            )
            if encoded.payload[0] == NEAREST_VERSION and len(encoded.payload) < SMALL_MESH_SIZE:
                # A walk's nearest jumps save a few bytes of a small payload, which the chunk's zstd
                # frame can lose again (a shorter payload can store larger): keep the smaller chunk
                encoded = min(
                    encoded,
                    encode_base_mesh(
                        base, self.faces, step=budget.base_step or None, order=self.order, nearest_jumps=False
                    ),
                    key=lambda e: len(
                        build_chunk(
                            TAG_MESH,
                            MeshRecord(MESH_CODEC_VALENCE, e.payload).to_payload(),
                            critical=True,
                            zstd_level=self.options.zstd_level,
                        )
                    ),
                )
            mesh = MeshRecord(MESH_CODEC_VALENCE, encoded.payload)
            self._base = np.asarray(encoded.positions, dtype=np.float64)
            self._stream_order = np.asarray(encoded.vertex_order) if self.order == "canonical" else None
            stream_faces = encoded.faces
        elif codec == "raw":
            if self.order == "canonical":
                raise InvalidArgumentError("order='canonical' needs the valence mesh codec")
            mesh = MeshRecord(MESH_CODEC_RAW, MeshRecord.raw_body(base, self.faces))
            self._base = base.astype(np.float32).astype(np.float64)
            stream_faces = self.faces
        else:
            raise InvalidArgumentError(describe("unknown mesh_codec", expected="'raw' or 'valence'", found=codec))
        self._smoothing_check = SmoothingCheck(self._base, stream_faces, self.tol, self.metric)
        self._mesh_chunk = build_chunk(TAG_MESH, mesh.to_payload(), critical=True, zstd_level=self.options.zstd_level)
        self.window_settings = WindowSettings(
            base=self._base,
            faces=stream_faces,
            tol=self.tol,
            metric=self.metric,
            segmenter=self.options.segmenter,
            zstd_level=self.options.zstd_level,
            skinning=self.options.skinning,
            label_graph=LabelGraph(self._base, stream_faces),
            adaptive=self.adaptive_windows,
            fixed_size_per_frame=self._fixed_size_per_frame(),
        )

    def header_chunk(self, smoothing: tuple[int, int]) -> bytes:
        """The HEAD chunk with this recommended ``(sigma, tau)`` (always 64 bytes, at stream offset 12)."""
        sigma, tau = smoothing
        header = StreamHeader(
            vertex_count=self.vertex_count,
            face_count=int(self.faces.shape[0]),
            frame_count=self.frame_count,
            fps=self.fps,
            tol=self.tol,
            metric=self.metric,
            vertex_order=VERTEX_ORDER_USER if self._stream_order is None else VERTEX_ORDER_CANONICAL,
            sigma=sigma,
            tau=tau,
            base_frame_index=self.options.base_frame_index,
        )
        return build_chunk(TAG_HEAD, header.to_payload(), critical=True, zstd_level=None)

    def _header_chunks(self, smoothing: tuple[int, int]) -> bytes:
        self.header_smoothing = smoothing
        parts = [build_file_header(), self.header_chunk(smoothing)]
        if self.start_time != 0:
            parts.append(
                build_chunk(TAG_TIME, TimeRecord(self.start_time).to_payload(), critical=False, zstd_level=None)
            )
        self.stats.header_size = sum(map(len, parts))
        self.stats.mesh_size = len(self._mesh_chunk)
        parts.append(self._mesh_chunk)
        # The settings keys are always this encoder's (a decoded file's metadata carries its
        # encoder's); without other keys META would hold only them, so it is left out.
        metadata = {key: value for key, value in self.metadata.items() if key not in SETTINGS_METADATA_KEYS}
        if metadata:
            metadata["encoder"] = "rtcodec"
            metadata["segmenter"] = self.options.segmenter
            metadata["window"] = f"auto, blocks of {self.window}" if self.adaptive_windows else self.window
            parts.append(
                build_chunk(
                    TAG_META, MetadataRecord(metadata).to_payload(), critical=False, zstd_level=self.options.zstd_level
                )
            )
        return b"".join(parts)

    # -- windows ------------------------------------------------------------------

    def _stream_frames(self, frames: list[np.ndarray]) -> np.ndarray:
        """float64 ``(F, N, 3)``: ``frames`` with their vertices in stream order."""
        stacked = np.stack(frames).astype(np.float64)
        if self._stream_order is not None:
            stacked = stacked[:, self._stream_order]
        return stacked

    def _fixed_size_per_frame(self) -> float | None:
        """The base mesh chunk's bytes per frame of the stream (of a window when the frame count is
        unknown) if the windows search the fit (``fit_search``), else None."""
        if self.options.fit_search is False:
            return None
        if self.options.fit_search is None and (
            self.frame_count is None or self.frame_count * self.vertex_count > FIT_SEARCH_MAX_WORK
        ):
            return None
        return len(self._mesh_chunk) / (self.frame_count or self.window)

    def _write_block(self, block_first: int, frames: np.ndarray, windows: list[EncodedWindow]) -> bytes:
        """Write a block's windows; ``frames`` are the block's originals (for the smoothing check)."""
        parts = []
        for window in windows:
            start = window.first_frame - block_first
            parts.append(self._write_window(window.first_frame, frames[start : start + window.frame_count], window))
        return b"".join(parts)

    def _write_window(self, first_frame: int, frames: np.ndarray, window: EncodedWindow) -> bytes:
        frame_count = len(frames)
        if self._smoothing is None:
            for decoded_frame, original in zip(window.decoded, frames, strict=False):
                self._smoothing_check.push(decoded_frame, original, len(self._index))
        header = (
            self._header_chunks(self._smoothing or self._smoothing_check.provisional()) if first_frame == 0 else b""
        )
        self._index.append((first_frame, frame_count, self._written_size + len(header)))
        self.stats.windows.append(
            WindowStats(
                first_frame=first_frame,
                frame_count=frame_count,
                piece_count=window.piece_count,
                small_vertex_count=window.small_vertex_count,
                key_count=window.key_count,
                label_size=len(window.label_chunk),
                table_size=len(window.table_chunk),
                small_size=len(window.small_chunk),
                max_error=window.max_error,
                e2=window.e2,
                label_tag=window.label_chunk[:4].decode("ascii"),
            )
        )
        report_finished(first_frame + frame_count)
        return self._emit([header, window.label_chunk, window.table_chunk, window.small_chunk])

    def _flush_window(self, *, drain: bool) -> bytes:
        out = []
        if self._pending:
            first, frames = self._first_frame_of_pending, self._stream_frames(self._pending)
            self._first_frame_of_pending += len(frames)
            self._pending = []
            if self.executor is None:
                out.append(self._write_block(first, frames, encode_block(frames, self.window_settings, first)))
            else:
                self._in_flight.append(
                    (first, frames, self.executor.submit(encode_block, frames, self.window_settings, first))
                )
        while self._in_flight and (drain or len(self._in_flight) >= self.options.jobs):
            first, frames, future = self._in_flight.pop(0)
            out.append(self._write_block(first, frames, future.result()))
        return b"".join(out)

    def push(self, frame: ArrayLike) -> bytes:
        """Add the next frame; return bytes that are ready to write (often empty)."""
        if self._finished:
            raise InvalidArgumentError("push() after finish()")
        frame = validate_frame(frame, self.vertex_count, frame_index=self._frames_seen)
        if self.frame_count is not None and self._frames_seen >= self.frame_count:
            raise InvalidAnimationError(
                describe("more frames than declared", expected=self.frame_count, found=self._frames_seen + 1)
            )
        self._pending.append(frame)
        self._frames_seen += 1
        out = b""
        if self._base is None:
            if self._user_base is None and len(self._pending) <= self.options.base_frame_index:
                return b""
            self._start()
        if len(self._pending) >= self.window and not self._short_tail_follows():
            out += self._flush_window(drain=False)
        return out

    def _short_tail_follows(self) -> bool:
        """With the default (memory-budget) window and a known frame count: are fewer than a
        quarter window's frames left after these? They then join this window (up to 1.25 times the
        budget) instead of making a short last one, which pays a label chunk and every piece's
        first keys, for no lower error."""
        if not self._absorbs_short_tail or self.frame_count is None:
            return False
        left = self.frame_count - self._frames_seen
        return 0 < left < self.window / 4

    def finish(self) -> bytes:
        """Encode what is left and write FIDX (with two windows or more: one window needs no index,
        a reader finds it after MESH) and END. The encoder is closed after."""
        if self._finished:
            raise InvalidArgumentError("finish() called twice")
        if self._frames_seen == 0:
            raise InvalidAnimationError(describe("no frames to encode", expected="at least 1 frame", found=0))
        if self._base is None:
            raise InvalidArgumentError(
                describe(
                    "base frame never arrived",
                    expected=f"frame {self.options.base_frame_index}",
                    found=f"{self._frames_seen} frames",
                )
            )
        if self.frame_count is not None and self._frames_seen != self.frame_count:
            raise InvalidAnimationError(
                describe("fewer frames than declared", expected=self.frame_count, found=self._frames_seen)
            )
        out = self._flush_window(drain=True)
        self.final_smoothing = self._smoothing or self._smoothing_check.finish()
        self.stats.smoothing = self.final_smoothing
        index_chunk, index_offset = b"", 0
        if len(self._index) > 1:
            firsts, counts, offsets = zip(*self._index, strict=False)
            index_offset = self._written_size  # _flush_window already counted its bytes
            index_chunk = build_chunk(
                TAG_FIDX,
                FrameIndex.build(firsts, counts, offsets).to_payload(),
                critical=False,
                zstd_level=self.options.zstd_level,
            )
        end = EndRecord(self._frames_seen, len(self._index), index_offset)
        end_chunk = build_chunk(TAG_END, end.to_payload(), critical=True, zstd_level=None)
        self.stats.index_size = len(index_chunk) + len(end_chunk)
        tail = self._emit([index_chunk, end_chunk])
        self._finished = True
        self.stats.total_size = self._written_size
        return out + tail
