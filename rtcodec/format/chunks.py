"""Chunk records: each chunk's payload as a dataclass, built and parsed both ways.

``Record.to_payload()`` gives the decoded payload bytes (the framing layer
compresses and checksums them); ``Record.from_payload(data, ...)`` parses and
validates, raising :class:`~rtcodec.errors.RtbFormatError` subclasses that name
the chunk and field. Array fields are numpy arrays. Byte layouts are in
spec/rtb-v1.md section 4; the field tables there and the construct structs
here must agree.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import construct as cs
import numpy as np
import zstandard

from ..errors import CorruptDataError, InvalidArgumentError, UnsupportedVersionError, describe
from .constants import (
    BLEND_STEPS,
    CHUNK_HEADER_SIZE,
    CODEC_RAW,
    CODEC_ZSTD,
    KEYS_HELD,
    KEYS_LINEAR,
    MESH_CODEC_RAW,
    MESH_CODEC_VALENCE,
    METRIC_CODES,
    SMALL_CODING_EXACT,
    SMALL_CODING_GRAPH,
    SMALL_CODING_QUANTISED,
    SMALL_CODING_SECTIONS,
    TAG_RTTB,
    TAG_RTTC,
    TAG_SMAL,
    UNKNOWN_FRAME_COUNT,
    VERTEX_ORDER_CANONICAL,
    VERTEX_ORDER_USER,
)
from .framing import Chunk, ChunkHeader, PayloadReader
from .intcode import ByteCursor, pack_uints, pack_varints, read_packed_uints, unpack_uints
from .limits import Limits

__all__ = [
    "StreamHeader",
    "MeshRecord",
    "MetadataRecord",
    "TimeRecord",
    "LabelHead",
    "LabelRecord",
    "TransformTable",
    "TransformReader",
    "TransformBlock",
    "rotation_step_codes",
    "decode_rotation_step_codes",
    "representable_rotation_steps",
    "steps_have_codes",
    "SmallTable",
    "FrameIndex",
    "EndRecord",
]


def _parse_fixed(struct: cs.Struct, data: bytes, name: str):
    if len(data) < struct.sizeof():
        raise CorruptDataError(
            describe(f"{name} payload too short", expected=f">= {struct.sizeof()} bytes", found=len(data), chunk=name)
        )
    return struct.parse(bytes(data[: struct.sizeof()]))


def _exact_length(data: bytes, used: int, name: str) -> None:
    if len(data) != used:
        raise CorruptDataError(
            describe(f"{name} payload has trailing bytes", expected=f"{used} bytes", found=len(data), chunk=name)
        )


def _finite_positive(value: float, name: str, field_name: str, *, allow_zero: bool = False) -> None:
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise CorruptDataError(
            describe(f"{field_name} must be a finite positive number", found=value, chunk=name, field=field_name)
        )


# --- HEAD ---------------------------------------------------------------------

HEAD_LAYOUT = cs.Struct(
    "vertex_count" / cs.Int32ul,
    "face_count" / cs.Int32ul,
    "frame_count" / cs.Int32ul,
    "fps" / cs.Float64l,
    "tol" / cs.Float64l,
    "metric" / cs.Int8ul,
    "vertex_order" / cs.Int8ul,
    "sigma" / cs.Int8ul,
    "tau" / cs.Int8ul,
    "base_frame_index" / cs.Int32ul,
)


@dataclass(frozen=True)
class StreamHeader:
    """HEAD: what a decoder must know before the first frame."""

    vertex_count: int
    face_count: int
    frame_count: int | None  # None: unknown when the stream started (END has it)
    fps: float
    tol: float
    metric: str
    vertex_order: int = VERTEX_ORDER_USER
    sigma: int = 1
    tau: int = 0
    base_frame_index: int = 0

    def to_payload(self) -> bytes:
        return HEAD_LAYOUT.build(
            dict(
                vertex_count=self.vertex_count,
                face_count=self.face_count,
                frame_count=UNKNOWN_FRAME_COUNT if self.frame_count is None else self.frame_count,
                fps=self.fps,
                tol=self.tol,
                metric=METRIC_CODES[self.metric],
                vertex_order=self.vertex_order,
                sigma=self.sigma,
                tau=self.tau,
                base_frame_index=self.base_frame_index,
            )
        )

    @classmethod
    def from_payload(cls, data: bytes, limits: Limits) -> "StreamHeader":
        name = "HEAD"
        raw = _parse_fixed(HEAD_LAYOUT, data, name)
        _exact_length(data, HEAD_LAYOUT.sizeof(), name)
        if raw.vertex_count < 1:
            raise CorruptDataError(
                describe("stream has no vertices", expected=">= 1", found=0, chunk=name, field="vertex_count")
            )
        limits.check("vertex_count", raw.vertex_count, "max_vertex_count", chunk=name, field="vertex_count")
        limits.check("face_count", raw.face_count, "max_face_count", chunk=name, field="face_count")
        frame_count = None if raw.frame_count == UNKNOWN_FRAME_COUNT else raw.frame_count
        if frame_count is not None:
            limits.check("frame_count", frame_count, "max_frame_count", chunk=name, field="frame_count")
            limits.check_output(frame_count, raw.vertex_count, chunk=name, field="frame_count")
        _finite_positive(raw.fps, name, "fps")
        _finite_positive(raw.tol, name, "tol", allow_zero=True)
        metrics = {code: metric for metric, code in METRIC_CODES.items()}
        if raw.metric not in metrics:
            raise UnsupportedVersionError(
                describe("unknown metric code", expected=sorted(metrics), found=raw.metric, chunk=name, field="metric")
            )
        if raw.vertex_order not in (VERTEX_ORDER_USER, VERTEX_ORDER_CANONICAL):
            raise UnsupportedVersionError(
                describe(
                    "unknown vertex_order", expected="0 or 1", found=raw.vertex_order, chunk=name, field="vertex_order"
                )
            )
        if frame_count is not None and raw.base_frame_index >= max(frame_count, 1):
            raise CorruptDataError(
                describe(
                    "base_frame_index past the last frame",
                    expected=f"< {frame_count}",
                    found=raw.base_frame_index,
                    chunk=name,
                    field="base_frame_index",
                )
            )
        return cls(
            vertex_count=raw.vertex_count,
            face_count=raw.face_count,
            frame_count=frame_count,
            fps=raw.fps,
            tol=raw.tol,
            metric=metrics[raw.metric],
            vertex_order=raw.vertex_order,
            sigma=raw.sigma,
            tau=raw.tau,
            base_frame_index=raw.base_frame_index,
        )


# --- MESH ---------------------------------------------------------------------


@dataclass(frozen=True)
class MeshRecord:
    """MESH: ``u8 mesh_codec`` then that codec's bytes (raw: float32 positions, int32 faces)."""

    mesh_codec: int
    body: bytes

    def to_payload(self) -> bytes:
        return bytes([self.mesh_codec]) + self.body

    @classmethod
    def from_payload(cls, data: bytes) -> "MeshRecord":
        if not data:
            raise CorruptDataError(
                describe("MESH payload empty", expected="a mesh_codec byte", found="0 bytes", chunk="MESH")
            )
        if data[0] not in (MESH_CODEC_RAW, MESH_CODEC_VALENCE):
            raise UnsupportedVersionError(
                describe("unknown mesh_codec", expected="0 or 1", found=data[0], chunk="MESH", field="mesh_codec")
            )
        return cls(data[0], bytes(data[1:]))

    @staticmethod
    def raw_body(positions: np.ndarray, faces: np.ndarray) -> bytes:
        return (
            np.ascontiguousarray(positions, dtype="<f4").tobytes() + np.ascontiguousarray(faces, dtype="<i4").tobytes()
        )

    @staticmethod
    def parse_raw_body(body: bytes, vertex_count: int, face_count: int) -> tuple[np.ndarray, np.ndarray]:
        expected = vertex_count * 12 + face_count * 12
        if len(body) != expected:
            raise CorruptDataError(
                describe(
                    "raw MESH body size",
                    expected=f"{expected} bytes for {vertex_count} vertices and {face_count} faces",
                    found=len(body),
                    chunk="MESH",
                )
            )
        positions = np.frombuffer(body, dtype="<f4", count=vertex_count * 3).reshape(vertex_count, 3).astype(np.float64)
        faces = np.frombuffer(body, dtype="<i4", offset=vertex_count * 12).reshape(face_count, 3).astype(np.int32)
        if not np.isfinite(positions).all():
            raise CorruptDataError(describe("MESH position is not finite", chunk="MESH", field="positions"))
        if face_count and (faces.min() < 0 or faces.max() >= vertex_count):
            raise CorruptDataError(
                describe(
                    "MESH face index out of range",
                    expected=f"[0, {vertex_count})",
                    found=f"[{faces.min()}, {faces.max()}]",
                    chunk="MESH",
                    field="faces",
                )
            )
        return positions, faces


# --- META ---------------------------------------------------------------------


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


# --- TIME -----------------------------------------------------------------------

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
        raw = _parse_fixed(TIME_LAYOUT, data, name)
        _exact_length(data, TIME_LAYOUT.sizeof(), name)
        if not math.isfinite(raw.start_time):
            raise CorruptDataError(
                describe("start_time must be finite", found=raw.start_time, chunk=name, field="start_time")
            )
        return cls(float(raw.start_time))


# --- LABL / LABM --------------------------------------------------------------

LABEL_LAYOUT = cs.Struct(
    "first_frame" / cs.Int32ul,
    "frame_count" / cs.Int32ul,
    "piece_count" / cs.Int32ul,
    "small_count" / cs.Int32ul,
)
LABEL_HEAD_SIZE = LABEL_LAYOUT.sizeof()


@dataclass(frozen=True)
class LabelHead:
    """The window header that opens LABL and LABM (spec 4.4): frame range, piece and small counts."""

    first_frame: int
    frame_count: int
    piece_count: int
    small_count: int

    def to_payload(self) -> bytes:
        return LABEL_LAYOUT.build(
            dict(
                first_frame=self.first_frame,
                frame_count=self.frame_count,
                piece_count=self.piece_count,
                small_count=self.small_count,
            )
        )

    @classmethod
    def from_payload(cls, data: bytes, vertex_count: int, limits: Limits, name: str = "LABL") -> "LabelHead":
        """The head of a LABL or LABM payload (its first 16 bytes), checked against the stream and ``limits``."""
        raw = _parse_fixed(LABEL_LAYOUT, data, name)
        if raw.frame_count < 1:
            raise CorruptDataError(
                describe("window without frames", expected=">= 1", found=0, chunk=name, field="frame_count")
            )
        limits.check("window frame_count", raw.frame_count, "max_frame_count", chunk=name, field="frame_count")
        limits.check(
            "window end frame", raw.first_frame + raw.frame_count, "max_frame_count", chunk=name, field="first_frame"
        )
        limits.check_output(raw.first_frame + raw.frame_count, vertex_count, chunk=name, field="frame_count")
        if raw.piece_count > vertex_count or raw.small_count > vertex_count:
            raise CorruptDataError(
                describe(
                    "more pieces or small vertices than vertices",
                    expected=f"<= {vertex_count}",
                    found=f"{raw.piece_count} pieces, {raw.small_count} small",
                    chunk=name,
                    field="piece_count",
                )
            )
        return cls(raw.first_frame, raw.frame_count, raw.piece_count, raw.small_count)


@dataclass(frozen=True, eq=False)
class LabelRecord:
    """A window's frame range and the piece of every vertex (-1: small vertex).

    Labels are stored as ``label + 1`` (0 = small). LABL packs them at the narrowest width; LABM
    codes them over the base mesh (:mod:`rtcodec.mesh.labels`), which this layer does not know:
    it takes and gives the stored values.
    """

    first_frame: int
    frame_count: int
    labels: np.ndarray  # int32 (N,)
    piece_count: int

    @property
    def small_count(self) -> int:
        return int(np.count_nonzero(self.labels < 0))

    @property
    def head(self) -> LabelHead:
        return LabelHead(self.first_frame, self.frame_count, self.piece_count, self.small_count)

    @property
    def stored(self) -> np.ndarray:
        """int64 ``(N,)``: ``label + 1``."""
        return self.labels.astype(np.int64) + 1

    def to_payload(self) -> bytes:
        """The LABL payload."""
        return self.head.to_payload() + pack_uints(self.stored)

    @classmethod
    def from_payload(cls, data: bytes, vertex_count: int, limits: Limits) -> "LabelRecord":
        """A LABL payload."""
        head = LabelHead.from_payload(data, vertex_count, limits)
        stored, used = unpack_uints(data, LABEL_HEAD_SIZE, vertex_count, chunk="LABL", field="labels")
        _exact_length(data, LABEL_HEAD_SIZE + used, "LABL")
        return cls.from_stored(head, stored, "LABL")

    @classmethod
    def from_stored(cls, head: LabelHead, stored: np.ndarray, name: str) -> "LabelRecord":
        """The record of ``head`` and the stored labels, checked: every value <= P, S zeros, no piece empty."""
        if stored.size and int(stored.max()) > head.piece_count:
            raise CorruptDataError(
                describe(
                    "label out of range",
                    expected=f"<= {head.piece_count}",
                    found=int(stored.max()),
                    chunk=name,
                    field="labels",
                )
            )
        labels = stored.astype(np.int64) - 1
        counts = np.bincount(labels + 1, minlength=head.piece_count + 1)
        if counts[0] != head.small_count:
            raise CorruptDataError(
                describe(
                    "small vertex count differs from the labels",
                    expected=head.small_count,
                    found=int(counts[0]),
                    chunk=name,
                    field="small_count",
                )
            )
        if head.piece_count and counts[1:].min() < 1:
            raise CorruptDataError(
                describe(
                    "a piece has no vertex",
                    expected="every piece in use",
                    found=f"piece {int(np.argmin(counts[1:]))} empty",
                    chunk=name,
                    field="labels",
                )
            )
        return cls(head.first_frame, head.frame_count, labels.astype(np.int32), head.piece_count)


# --- RTTB ---------------------------------------------------------------------

TABLE_LAYOUT = cs.Struct(
    "piece_count" / cs.Int32ul,
    "key_count" / cs.Int32ul,
    "translation_step" / cs.Float64l,
    "predictor_order" / cs.Int8ul,
    "block_frame_count" / cs.Int16ul,
    "key_interpolation" / cs.Int8ul,
)
STEP_CODE_EXPONENT_BIAS = 136
"""RTTC rotation step codes (spec 4.5.1): code ``c`` (u16) gives ``qr = qt * ldexp(256 + (c & 255), (c >> 8) - 136)``,
a factor ``(1 + m / 256) * 2**(e - 128)`` that float64 holds exactly, so one rounding (the product)."""


def decode_rotation_step_codes(codes: np.ndarray, translation_step: float) -> np.ndarray:
    """float64 rotation steps of RTTC step ``codes`` (spec 4.5.1)."""
    codes = np.asarray(codes, dtype=np.int64)
    factors = np.ldexp(
        (256 + (codes & 255)).astype(np.float64), ((codes >> 8) - STEP_CODE_EXPONENT_BIAS).astype(np.int32)
    )
    return np.float64(translation_step) * factors


def rotation_step_codes(steps: np.ndarray, translation_step: float) -> np.ndarray | None:
    """uint16 codes of the largest RTTC steps ``<= steps`` (each within 1/256 of its step), or None
    when a step is out of the codes' range (factor ``steps / translation_step`` outside about
    ``[2**-128, 2**128]``) or not finite and positive."""
    steps = np.asarray(steps, dtype=np.float64)
    if not (math.isfinite(translation_step) and translation_step > 0) or not np.all(np.isfinite(steps) & (steps > 0)):
        return None
    if not steps.size:
        return np.zeros(0, dtype=np.uint16)
    with np.errstate(over="ignore", under="ignore"):
        factors = steps / translation_step
    if not np.all(np.isfinite(factors)):
        return None
    # factor = mantissa * 2**exponent, mantissa in [0.5, 1), is (512 mantissa) * 2**(exponent - 9):
    # 256 + m = 512 mantissa (rounded down) and e - bias = exponent - 9
    mantissa, exponent = np.frexp(factors)
    codes = (exponent.astype(np.int64) - 9 + STEP_CODE_EXPONENT_BIAS) * 256 + np.floor(512 * mantissa - 256).astype(
        np.int64
    )
    with np.errstate(over="ignore"):  # the quotient's rounding can put the estimate one code off either way
        codes += decode_rotation_step_codes(np.clip(codes + 1, 0, 65535), translation_step) <= steps
        codes -= decode_rotation_step_codes(np.clip(codes, 0, 65535), translation_step) > steps
    if codes.min() < 0 or codes.max() > 65535:
        return None
    return codes.astype(np.uint16)


def _exact_step_codes(steps: np.ndarray, translation_step: float) -> np.ndarray | None:
    """The codes of ``steps`` if they give exactly ``steps``, else None."""
    codes = rotation_step_codes(steps, translation_step)
    return (
        codes
        if codes is not None and np.array_equal(decode_rotation_step_codes(codes, translation_step), steps)
        else None
    )


def steps_have_codes(steps: np.ndarray, translation_step: float) -> bool:
    """Whether RTTC can store ``steps`` exactly (as :func:`representable_rotation_steps` makes them)."""
    return _exact_step_codes(steps, translation_step) is not None


def representable_rotation_steps(steps: np.ndarray, translation_step: float) -> np.ndarray:
    """``steps`` rounded down to RTTC's codes, or unchanged where they have none (then RTTB stores them)."""
    codes = rotation_step_codes(steps, translation_step)
    return np.asarray(steps, dtype=np.float64) if codes is None else decode_rotation_step_codes(codes, translation_step)


MAX_REFERENCE_DEPTH = 8
"""Longest chain of translation references (spec 4.5): a decoder resolves them in that many passes."""


def _predict(values: np.ndarray, starts: np.ndarray, order: int) -> np.ndarray:
    """Residuals of per-piece sequences: order 1 ``v[k] - v[k-1]``, order 2 the difference of that."""
    residual = values.copy()
    for _ in range(order):
        shifted = residual.copy()
        shifted[1:] -= residual[:-1]
        shifted[starts] = residual[starts]
        residual = shifted
        starts = np.unique(np.concatenate([starts, starts + 1]))
        starts = starts[starts < len(values)]
    return residual


def _block_ranges(frame_count: int, block_frame_count: int) -> Iterator[tuple[int, int]]:
    """``(first, end)`` window frames of each block (lazily: a window may declare 2^24 frames)."""
    return ((f, min(f + block_frame_count, frame_count)) for f in range(0, frame_count, block_frame_count))


def _mask_size(piece_count: int, frame_count: int, block_frame_count: int) -> int:
    """Bytes of all the blocks' change masks (spec 4.5), without walking the blocks."""
    if frame_count <= 1:
        return 0
    first = (piece_count * (min(block_frame_count, frame_count) - 1) + 7) // 8
    block_count = -(-frame_count // block_frame_count)
    last_frames = frame_count - (block_count - 1) * block_frame_count
    if block_count == 1:
        return first
    full = (piece_count * block_frame_count + 7) // 8
    return first + (block_count - 2) * full + (piece_count * last_frames + 7) // 8


def reference_depths(references: np.ndarray) -> np.ndarray | None:
    """Depth of each piece in the reference forest (0: no reference); None if a chain is longer
    than :data:`MAX_REFERENCE_DEPTH` or loops."""
    depth = np.where(references < 0, 0, -1)
    for level in range(1, MAX_REFERENCE_DEPTH + 1):
        pending = depth < 0
        if not pending.any():
            return depth
        ready = pending & (depth[np.maximum(references, 0)] == level - 1)
        depth[ready] = level
    return None if (depth < 0).any() else depth


def _reference_keys(
    references: np.ndarray, pieces: np.ndarray, key_frames: np.ndarray, first_frame: int, frame_count: int
) -> np.ndarray:
    """For each key (pieces/key_frames, piece-major), the index of its reference piece's key at the
    same frame among these keys, or -1 (no reference, or the reference has no key there)."""
    grid = np.full((references.size, frame_count), -1, dtype=np.int64)
    grid[pieces, key_frames - first_frame] = np.arange(pieces.size)
    reference = references[pieces]
    found = grid[np.maximum(reference, 0), key_frames - first_frame]
    return np.where(reference >= 0, found, -1)


def _segment_starts(pieces: np.ndarray) -> np.ndarray:
    """Indices where a run of equal ``pieces`` begins (pieces sorted piece-major)."""
    return (
        np.flatnonzero(np.concatenate([[True], pieces[1:] != pieces[:-1]]))
        if pieces.size
        else np.zeros(0, dtype=np.int64)
    )


@dataclass(frozen=True, eq=False)
class TransformBlock:
    """The keys that start inside one RTTB block, piece-major then in time order."""

    first_frame: int  # window frame of the block's first frame
    frame_count: int
    pieces: np.ndarray  # int64 (k,)
    key_frames: np.ndarray  # int64 (k,): window frame where each key starts
    values: np.ndarray  # int64 (k, 6): rx ry rz tx ty tz


class TransformReader:
    """Parse an RTTB payload incrementally: the fixed part on construction, then
    :meth:`blocks` one at a time, so a decoder holds one block's keys, not the window's.

    ``source`` has ``read_exact(n)`` and ``read_varints(count, field=)``: a
    :class:`~rtcodec.format.intcode.ByteCursor` or a chunk's ``PayloadReader``. ``tag``: RTTB
    (float64 rotation steps) or RTTC (2-byte step codes, spec 4.5.1).
    """

    def __init__(self, source, payload_size: int, piece_count: int, frame_count: int, tag: bytes = TAG_RTTB):
        name = tag.decode("ascii")
        step_size = 2 if tag == TAG_RTTC else 8
        raw = _parse_fixed(TABLE_LAYOUT, source.read_exact(min(TABLE_LAYOUT.sizeof(), payload_size)), name)
        if raw.piece_count != piece_count:
            raise CorruptDataError(
                describe(
                    f"{name} piece_count differs from the window's labels",
                    expected=piece_count,
                    found=raw.piece_count,
                    chunk=name,
                    field="piece_count",
                )
            )
        _finite_positive(raw.translation_step, name, "translation_step")
        if raw.predictor_order not in (1, 2):
            raise CorruptDataError(
                describe(
                    "unknown predictor_order",
                    expected="1 or 2",
                    found=raw.predictor_order,
                    chunk=name,
                    field="predictor_order",
                )
            )
        if raw.block_frame_count < 1:
            raise CorruptDataError(
                describe(f"{name} block_frame_count must be at least 1", found=0, chunk=name, field="block_frame_count")
            )
        if raw.key_interpolation not in (KEYS_HELD, KEYS_LINEAR):
            raise UnsupportedVersionError(
                describe(
                    "unknown key_interpolation",
                    expected=f"{KEYS_HELD} or {KEYS_LINEAR}",
                    found=raw.key_interpolation,
                    chunk=name,
                    field="key_interpolation",
                )
            )
        smallest = (
            TABLE_LAYOUT.sizeof()
            + step_size * piece_count
            + 1
            + piece_count
            + _mask_size(piece_count, frame_count, raw.block_frame_count)
            + 6 * raw.key_count
        )
        if payload_size < smallest:
            raise CorruptDataError(
                describe(
                    f"{name} too short for its steps, references, masks and keys",
                    expected=f">= {smallest} bytes",
                    found=payload_size,
                    chunk=name,
                )
            )
        if step_size == 2:
            with np.errstate(over="ignore"):
                steps = decode_rotation_step_codes(
                    np.frombuffer(source.read_exact(2 * piece_count), dtype="<u2"), raw.translation_step
                )
        else:
            steps = np.frombuffer(source.read_exact(8 * piece_count), dtype="<f8").astype(np.float64)
        if piece_count and (not np.isfinite(steps).all() or steps.min() <= 0):
            raise CorruptDataError(
                describe(
                    "rotation step must be finite and positive",
                    chunk=name,
                    field="rotation_step_codes" if step_size == 2 else "rotation_steps",
                )
            )
        stored = read_packed_uints(source.read_exact, piece_count, chunk=name, field="references")
        if stored.size and int(stored.max()) > piece_count:
            raise CorruptDataError(
                describe(
                    "translation reference out of range",
                    expected=f"<= {piece_count}",
                    found=int(stored.max()),
                    chunk=name,
                    field="references",
                )
            )
        references = stored.astype(np.int64) - 1
        if np.any(references == np.arange(piece_count)):
            raise CorruptDataError(describe("a piece references itself", chunk=name, field="references"))
        depths = reference_depths(references)
        if depths is None:
            raise CorruptDataError(
                describe(
                    "translation references loop or chain too deep",
                    expected=f"depth <= {MAX_REFERENCE_DEPTH}",
                    chunk=name,
                    field="references",
                )
            )
        self.references = references.astype(np.int32)
        self._depths = depths
        self._max_depth = int(depths.max(initial=0))
        self._source = source
        self.name = name
        self.piece_count = piece_count
        self.frame_count = frame_count
        self.key_count = raw.key_count
        self.translation_step = raw.translation_step
        self.predictor_order = raw.predictor_order
        self.block_frame_count = raw.block_frame_count
        self.key_interpolation = raw.key_interpolation
        self.rotation_steps = steps

    def blocks(self) -> Iterator[TransformBlock]:
        """Yield each block once, in order; raise if the keys do not add up to ``key_count``."""
        p = self.piece_count
        last_value = np.zeros((p, 6), dtype=np.int64)
        last_diff = np.zeros((p, 6), dtype=np.int64)
        keys_seen = np.zeros(p, dtype=np.int64)
        last_block = np.zeros(p, dtype=np.int64)  # block of each piece's latest key
        total = 0
        for number, (start, end) in enumerate(_block_ranges(self.frame_count, self.block_frame_count)):
            changes_from = max(start, 1)
            bit_count = p * (end - changes_from)
            bits = np.unpackbits(
                np.frombuffer(self._source.read_exact((bit_count + 7) // 8), dtype=np.uint8),
                bitorder="little",
                count=bit_count,
            )
            starts_here = np.zeros((p, end - start), dtype=bool)
            starts_here[:, changes_from - start :] = bits.reshape(p, end - changes_from)
            if start == 0:
                starts_here[:, 0] = True  # every piece has a key at window frame 0
            pieces, offsets = np.nonzero(starts_here)
            total += pieces.size
            if total > self.key_count:
                raise CorruptDataError(
                    describe(
                        f"{self.name} change masks hold more keys than key_count",
                        expected=self.key_count,
                        found=f"> {total - pieces.size}",
                        chunk=self.name,
                        field=f"block {number} mask",
                    )
                )
            if self.key_interpolation == KEYS_LINEAR and pieces.size:
                late = last_block[pieces] < number - 1
                if late.any():
                    piece = int(pieces[np.argmax(late)])
                    raise CorruptDataError(
                        describe(
                            "linear keys: a piece's next key lies more than one block ahead",
                            expected=f"a key of piece {piece} in block {number - 1} or none after block "
                            f"{int(last_block[piece])}",
                            found=f"a key in block {number}",
                            chunk=self.name,
                            field=f"block {number} mask",
                        )
                    )
                last_block[pieces] = number
            values = np.empty((pieces.size, 6), dtype=np.int64)
            if pieces.size:
                layout = _block_layout(pieces, keys_seen)
                levels = self._reference_levels(pieces, offsets + start, start, end - start)
                for part in (
                    slice(0, 3),
                    slice(3, 6),
                ):  # rotation planes, then translation planes: half the block's temporaries
                    residual = self._source.read_varints(3 * pieces.size, field=f"block {number} keys").reshape(3, -1).T
                    if part.start:
                        for keys, reference_keys in levels:  # references first: their depth is lower
                            residual[keys] += residual[reference_keys]
                    values[:, part] = self._unpredict(residual, pieces, layout, last_value[:, part], last_diff[:, part])
                keys_seen[pieces[layout.starts]] += layout.lengths
            yield TransformBlock(start, end - start, pieces.astype(np.int64), offsets.astype(np.int64) + start, values)
        if total != self.key_count:
            raise CorruptDataError(
                describe(
                    f"{self.name} key_count differs from the change masks",
                    expected=total,
                    found=self.key_count,
                    chunk=self.name,
                    field="key_count",
                )
            )

    def _reference_levels(self, pieces, key_frames, first_frame, frame_count) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per reference depth 1, 2, ...: (keys predicted by a reference key, those reference keys)."""
        if not self._max_depth:
            return []
        reference_keys = _reference_keys(self.references, pieces, key_frames, first_frame, frame_count)
        key_depths = np.where(reference_keys >= 0, self._depths[pieces], 0)
        levels = []
        for level in range(1, self._max_depth + 1):
            keys = np.flatnonzero(key_depths == level)
            if keys.size:
                levels.append((keys, reference_keys[keys]))
        return levels

    def _unpredict(self, residual, pieces, layout: "_BlockLayout", last_value, last_diff) -> np.ndarray:
        """Undo the per-piece prediction of spec 4.5 for one component of one block; update the
        carried per-piece state (``last_value``, ``last_diff``: views of one component)."""
        if self.predictor_order == 1:
            difference = residual
        else:
            # d[k] = v[k] - v[k-1] restarts at a piece's keys 0 and 1; a run continuing a piece
            # from the previous block carries that piece's last difference in
            carried = np.where(layout.carries[:, None], last_diff[pieces[layout.restarts]], 0)
            difference = _runs_cumsum(residual, layout.restarts, layout.run_lengths, carried)
            last_diff[pieces[layout.ends]] = difference[layout.ends]
        values = _runs_cumsum(difference, layout.starts, layout.lengths, last_value[pieces[layout.starts]])
        last_value[pieces[layout.ends]] = values[layout.ends]
        return values


def _runs_cumsum(values: np.ndarray, starts: np.ndarray, lengths: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """Cumulative sums along axis 0 restarting at each run (``starts``, ``lengths``), each run
    starting from its row of ``initial``."""
    total = np.cumsum(values, axis=0)
    offset = initial - (total[starts] - values[starts])
    return total + np.repeat(offset, lengths, axis=0)


@dataclass(frozen=True)
class _BlockLayout:
    """Where each piece's keys lie in a block (piece-major), for :meth:`TransformReader._unpredict`."""

    starts: np.ndarray  # first key of each piece present
    lengths: np.ndarray
    ends: np.ndarray  # last key of each piece present
    restarts: np.ndarray  # starts, and every key that is its piece's key 0 or 1 (order 2)
    run_lengths: np.ndarray
    carries: np.ndarray  # bool per restart: continues its piece's run from an earlier block


def _block_layout(pieces: np.ndarray, keys_seen: np.ndarray) -> _BlockLayout:
    starts = _segment_starts(pieces)
    lengths = np.diff(np.append(starts, pieces.size))
    index_in_piece = keys_seen[pieces] + np.arange(pieces.size) - np.repeat(starts, lengths)
    restarts = np.union1d(starts, np.flatnonzero(index_in_piece <= 1))
    return _BlockLayout(
        starts,
        lengths,
        starts + lengths - 1,
        restarts,
        np.diff(np.append(restarts, pieces.size)),
        index_in_piece[restarts] >= 2,
    )


@dataclass(frozen=True, eq=False)
class TransformTable:
    """RTTB: a window's quantised rigid transforms (spec 4.5).

    ``rotation_steps`` float64 (P,): step of piece p's rotation vector (radians).
    ``change_mask`` bool (P, F-1): a new key starts at frame f+1 of piece p.
    ``rotation_ints``/``translation_ints`` int64 (K, 3), keys piece-major in time
    order. Stored as per-piece residuals of ``predictor_order`` (1: difference to
    the previous key, 2: difference of differences), in blocks of
    ``block_frame_count`` frames: per block the change mask of its frames, then
    the residuals of the keys starting in it, one component plane after another,
    as zigzag varints. Values = ints * step. ``key_interpolation`` says how a decoder
    fills the frames between keys: held (KEYS_HELD) or linear (KEYS_LINEAR; a piece's
    next key then lies in the same block or the next). ``compact_steps``: written as RTTC,
    the rotation steps as 2-byte codes (spec 4.5.1; the steps must be exactly what their
    codes give, see :func:`representable_rotation_steps`), else RTTB's float64.
    ``references``: each piece's translation reference (its translation residuals are stored
    less those of the reference's key at the same frame), -1 or None for none.

    The record writes its fields and chooses none of them: the encoder picks the order, the
    block length and the references (:mod:`rtcodec.stream.table_choice`).
    """

    translation_step: float
    rotation_steps: np.ndarray
    change_mask: np.ndarray
    rotation_ints: np.ndarray
    translation_ints: np.ndarray
    predictor_order: int  # 1 or 2
    block_frame_count: int  # 1 to 65535
    references: np.ndarray | None = None  # int32 (P,): translation reference piece, -1 none; None: none
    key_interpolation: int = KEYS_HELD  # KEYS_LINEAR: linear between a piece's keys (spec 4.5)
    compact_steps: bool = False  # True: RTTC (spec 4.5.1)

    @property
    def tag(self) -> bytes:
        return TAG_RTTC if self.compact_steps else TAG_RTTB

    @property
    def piece_count(self) -> int:
        return int(self.rotation_steps.shape[0])

    def _step_bytes(self) -> bytes:
        steps = np.asarray(self.rotation_steps, dtype=np.float64)
        if not self.compact_steps:
            return steps.astype("<f8").tobytes()
        codes = _exact_step_codes(steps, self.translation_step)
        if codes is None:
            raise InvalidArgumentError(
                describe(
                    "RTTC rotation steps must be exactly what their codes give",
                    expected="representable_rotation_steps(steps, translation_step)",
                    found=steps[:4],
                )
            )
        return codes.astype("<u2").tobytes()

    @property
    def key_count(self) -> int:
        return int(self.rotation_ints.shape[0])

    def key_offsets(self) -> np.ndarray:
        per_piece = 1 + self.change_mask.sum(axis=1)
        return np.concatenate([[0], np.cumsum(per_piece)]).astype(np.int64)

    def key_starts(self) -> np.ndarray:
        """bool ``(P, F)``: a key of piece p starts at window frame f (every piece at frame 0)."""
        return np.concatenate([np.ones((self.piece_count, 1), dtype=bool), self.change_mask.astype(bool)], axis=1)

    def temporal_residuals(self, order: int) -> np.ndarray:
        """int64 ``(K, 6)``: the keys' per-piece residuals of predictor ``order`` (spec 4.5),
        before translation references are subtracted."""
        values = np.concatenate([self.rotation_ints, self.translation_ints], axis=1)  # (K, 6)
        return _predict(values, self.key_offsets()[:-1], order) if self.key_count else values

    def to_payload(self) -> bytes:
        """The payload: the fields as they are (spec 4.5); the encoder chooses them
        (:mod:`rtcodec.stream.table_choice`)."""
        p, k = self.piece_count, self.key_count
        frame_count = self.change_mask.shape[1] + 1
        order, block_frame_count = self.predictor_order, self.block_frame_count
        if order not in (1, 2) or not 1 <= block_frame_count <= 65535:
            raise InvalidArgumentError(
                describe(
                    "RTTB predictor_order or block_frame_count out of range",
                    expected="predictor_order 1 or 2, block_frame_count 1 to 65535",
                    found=f"{order}, {block_frame_count}",
                )
            )
        head = TABLE_LAYOUT.build(
            dict(
                piece_count=p,
                key_count=k,
                translation_step=self.translation_step,
                predictor_order=order,
                block_frame_count=block_frame_count,
                key_interpolation=self.key_interpolation,
            )
        )
        starts_at = self.key_starts()
        key_pieces, key_frames = np.nonzero(starts_at)  # row-major: piece-major, then time: the key order
        if self.key_interpolation == KEYS_LINEAR:
            blocks = key_frames // block_frame_count
            same_piece = key_pieces[1:] == key_pieces[:-1]
            if np.any(same_piece & (blocks[1:] - blocks[:-1] > 1)):
                raise InvalidArgumentError(
                    describe(
                        "linear keys: a piece's next key lies more than one block ahead",
                        expected=f"keys of a piece at most one {block_frame_count}-frame block apart",
                    )
                )
        residual = self.temporal_residuals(order)
        references = (
            np.full(p, -1, dtype=np.int64) if self.references is None else np.asarray(self.references, dtype=np.int64)
        )
        reference_keys = _reference_keys(references, key_pieces, key_frames, 0, frame_count)
        predicted = reference_keys >= 0
        stored = residual.copy()
        stored[predicted, 3:] -= residual[reference_keys[predicted], 3:]
        residual = stored
        parts = [head, self._step_bytes(), pack_uints(references + 1)]
        for start, end in _block_ranges(frame_count, block_frame_count):
            parts.append(
                np.packbits(starts_at[:, max(start, 1) : end].astype(np.uint8).ravel(), bitorder="little").tobytes()
            )
            in_block = (key_frames >= start) & (key_frames < end)
            parts.append(pack_varints(residual[in_block].T.ravel()))
        return b"".join(parts)

    @classmethod
    def from_payload(cls, data: bytes, piece_count: int, frame_count: int, tag: bytes = TAG_RTTB) -> "TransformTable":
        name = tag.decode("ascii")
        cursor = ByteCursor(data, name)
        reader = TransformReader(cursor, len(data), piece_count, frame_count, tag)
        blocks = list(reader.blocks())
        _exact_length(data, cursor.position, name)
        pieces = np.concatenate([b.pieces for b in blocks]) if blocks else np.zeros(0, dtype=np.int64)
        key_frames = np.concatenate([b.key_frames for b in blocks]) if blocks else np.zeros(0, dtype=np.int64)
        values = np.concatenate([b.values for b in blocks]) if blocks else np.zeros((0, 6), dtype=np.int64)
        order = np.lexsort((key_frames, pieces))
        mask = np.zeros((piece_count, max(frame_count - 1, 0)), dtype=bool)
        later = key_frames > 0
        mask[pieces[later], key_frames[later] - 1] = True
        values = values[order]
        return cls(
            reader.translation_step,
            reader.rotation_steps,
            mask,
            values[:, :3].copy(),
            values[:, 3:].copy(),
            reader.predictor_order,
            reader.block_frame_count,
            reader.references,
            key_interpolation=reader.key_interpolation,
            compact_steps=tag == TAG_RTTC,
        )


# --- SMAL ---------------------------------------------------------------------

_PREDICTOR_FIELDS = ("references", "second references", "blend weights")

SMAL_LAYOUT = cs.Struct(
    "coding" / cs.Int8ul, "small_count" / cs.Int32ul, "frame_count" / cs.Int32ul, "step" / cs.Float64l
)
SMAL_SECTIONS_LAYOUT = cs.Struct(
    "predictors_size" / cs.Int32ul, "bitmaps_size" / cs.Int32ul, "deltas_size" / cs.Int32ul
)
SMALL_CODINGS = (SMALL_CODING_QUANTISED, SMALL_CODING_EXACT, SMALL_CODING_SECTIONS, SMALL_CODING_GRAPH)
_SECTIONED = (SMALL_CODING_SECTIONS, SMALL_CODING_GRAPH)


@dataclass(frozen=True, eq=False)
class SmallTable:
    """SMAL: per-frame values of a window's small vertices, frame-major (spec 4.6).

    coding 0: ``ints`` (F, S, 3) are residuals on a grid of ``step`` from each
    small vertex's prediction: its base position moved by its reference piece
    (``references``, -1: not moved), or blended between the motions of that piece
    (weight ``blend_weights / BLEND_STEPS``) and a second one (``second_references``,
    -1: none). coding 1: ``ints`` are the float32 bit patterns of the positions
    (exact; no references). Stored as frame deltas
    (frame 0 against 0), one row per frame: a bitmap of the small vertices whose
    value changed, then their deltas, so frames decode one at a time and a held
    vertex costs one bit. coding 2: as coding 0, with the predictors, all the
    bitmaps and all the deltas in three zstd frames of their own (zstd codes each
    kind much better alone than interleaved), read side by side. coding 3: as coding 2, with
    the predictors section the range-coded stream ``coded_predictors`` (coded over the base
    mesh's graph by the caller: :func:`rtcodec.mesh.predictors.encode_predictors`).
    """

    coding: int
    step: float
    references: np.ndarray  # int32 (S,)
    ints: np.ndarray  # int64 (F, S, 3)
    second_references: np.ndarray | None = None  # int32 (S,), -1: none; None: all -1
    blend_weights: np.ndarray | None = None  # (S,): weight of references[s] in 1/BLEND_STEPS, 0 without a second
    coded_predictors: bytes | None = None  # coding 3's predictors section

    HEADER_SIZE = SMAL_LAYOUT.sizeof()
    SECTIONS_SIZE = SMAL_SECTIONS_LAYOUT.sizeof()

    def to_payload(self, zstd_level: int = 19) -> bytes:
        """The payload; ``zstd_level`` compresses coding 2's three sections (its chunk is stored raw)."""
        parts = self._parts()
        frames = self._zstd_frames(parts, zstd_level) if self.coding in _SECTIONED else None
        return self._payload(self.coding, parts, frames)

    def grid_payloads(self, zstd_level: int = 19) -> list[bytes]:
        """Coding 0's payload, coding 2's and (with ``coded_predictors``) coding 3's of the same
        grid residuals, packed and compressed once."""
        parts = self._parts()
        frames = self._zstd_frames(parts, zstd_level)
        codings = [SMALL_CODING_QUANTISED, SMALL_CODING_SECTIONS] + (
            [SMALL_CODING_GRAPH] if self.coded_predictors is not None else []
        )
        return [self._payload(coding, parts, frames) for coding in codings]

    def predictor_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """int64 ``(references, second references, blend weights)``, -1 and 0 where absent."""
        s = self.ints.shape[1]
        second = (
            np.full(s, -1, dtype=np.int64)
            if self.second_references is None
            else np.asarray(self.second_references, dtype=np.int64)
        )
        weights = (
            np.zeros(s, dtype=np.int64)
            if self.blend_weights is None
            else np.asarray(self.blend_weights, dtype=np.int64)
        )
        return np.asarray(self.references, dtype=np.int64), second, weights

    def _parts(self) -> tuple[bytes, list[bytes], list[bytes]]:
        """``(predictors, bitmaps, deltas)``: the packed arrays, and each row's changed bitmap and deltas."""
        delta = self.ints.copy()
        delta[1:] -= self.ints[:-1]
        references, second, weights = self.predictor_arrays()
        predictors = pack_uints(references + 1) + pack_uints(second + 1) + pack_uints(weights)
        changed = np.any(delta != 0, axis=2)
        bitmaps = [np.packbits(row_changed, bitorder="little").tobytes() for row_changed in changed]
        deltas = [pack_varints(row[row_changed].T.ravel()) for row, row_changed in zip(delta, changed, strict=False)]
        return predictors, bitmaps, deltas

    @staticmethod
    def _zstd_frames(parts: tuple[bytes, list[bytes], list[bytes]], zstd_level: int) -> list[bytes]:
        """The predictors, the bitmaps and the deltas of ``parts``, each a zstd frame (codings 2 and 3)."""
        predictors, bitmaps, deltas = parts
        compressor = zstandard.ZstdCompressor(level=zstd_level, write_content_size=True)
        return [compressor.compress(part) for part in (predictors, b"".join(bitmaps), b"".join(deltas))]

    def _payload(self, coding: int, parts: tuple[bytes, list[bytes], list[bytes]], frames: list[bytes] | None) -> bytes:
        """``frames``: :meth:`_zstd_frames` of ``parts``, for codings 2 and 3 (coding 3 keeps
        the last two and its ``coded_predictors``)."""
        f, s, _ = self.ints.shape
        head = SMAL_LAYOUT.build(dict(coding=coding, small_count=s, frame_count=f, step=self.step))
        predictors, bitmaps, deltas = parts
        if coding not in _SECTIONED:
            return b"".join([head, predictors, *(part for pair in zip(bitmaps, deltas, strict=False) for part in pair)])
        if coding == SMALL_CODING_GRAPH and self.coded_predictors is None:
            raise InvalidArgumentError(
                describe(
                    "SMAL coding 3 needs the coded predictors", expected="coded_predictors", found=None, chunk="SMAL"
                )
            )
        sections = [self.coded_predictors if coding == SMALL_CODING_GRAPH else frames[0], frames[1], frames[2]]
        sizes = SMAL_SECTIONS_LAYOUT.build(
            dict(predictors_size=len(sections[0]), bitmaps_size=len(sections[1]), deltas_size=len(sections[2]))
        )
        return b"".join([head, sizes, *sections])

    @classmethod
    def parse_header(cls, head: bytes, payload_size: int, small_count: int, frame_count: int) -> tuple[int, float]:
        """Check the fixed header (``head``: at least its ``HEADER_SIZE`` bytes) against the
        window's shape and the payload's size bounds; return ``(coding, step)``."""
        name = "SMAL"
        raw = _parse_fixed(SMAL_LAYOUT, head, name)
        if raw.coding not in SMALL_CODINGS:
            raise UnsupportedVersionError(
                describe("unknown SMAL coding", expected="0, 1, 2 or 3", found=raw.coding, chunk=name, field="coding")
            )
        if raw.small_count != small_count or raw.frame_count != frame_count:
            raise CorruptDataError(
                describe(
                    "SMAL shape differs from LABL",
                    expected=f"{small_count} small x {frame_count} frames",
                    found=f"{raw.small_count} x {raw.frame_count}",
                    chunk=name,
                    field="small_count",
                )
            )
        if raw.coding != SMALL_CODING_EXACT:
            _finite_positive(raw.step, name, "step")
        if raw.coding in _SECTIONED:
            low, high = (
                SMAL_LAYOUT.sizeof() + SMAL_SECTIONS_LAYOUT.sizeof(),
                math.inf,
            )  # the sections' sizes are checked as they are opened
        else:
            bitmap = (small_count + 7) // 8
            low = SMAL_LAYOUT.sizeof() + 3 * (1 + small_count) + frame_count * bitmap
            high = SMAL_LAYOUT.sizeof() + 3 * (1 + 8 * small_count) + frame_count * (bitmap + 30 * small_count)
        if not low <= payload_size <= high:
            raise CorruptDataError(
                describe(
                    "SMAL size does not fit its shape",
                    expected=f"{low} to {high} bytes",
                    found=payload_size,
                    chunk=name,
                    field="values",
                )
            )
        return raw.coding, raw.step

    @staticmethod
    def read_predictors(
        read_exact, small_count: int, piece_count: int, coding: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three packed arrays after the header (spec 4.6), checked: ``(references,
        second_references, blend_weights)``, int32 pieces or -1 and int32 weights."""
        stored = [read_packed_uints(read_exact, small_count, chunk="SMAL", field=name) for name in _PREDICTOR_FIELDS]
        return SmallTable.checked_predictors(stored, piece_count, coding)

    @staticmethod
    def checked_predictors(
        stored: list[np.ndarray], piece_count: int, coding: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``stored`` (references + 1, second references + 1, blend weights) checked against the
        rules of spec 4.6, as :meth:`read_predictors` returns them."""
        fields = _PREDICTOR_FIELDS
        for name, values in zip(fields[:2], stored[:2], strict=False):
            if values.size and int(values.max()) > piece_count:
                raise CorruptDataError(
                    describe(
                        f"small vertex {name[:-1]} piece out of range",
                        expected=f"<= {piece_count}",
                        found=int(values.max()),
                        chunk="SMAL",
                        field=name,
                    )
                )
            if coding == SMALL_CODING_EXACT and values.size and int(values.max()) > 0:
                raise CorruptDataError(
                    describe("exact small vertices cannot have reference pieces", chunk="SMAL", field=name)
                )
        references, second = (values.astype(np.int32) - 1 for values in stored[:2])
        weights = stored[2]
        blended = second >= 0
        if np.any(blended & ((references < 0) | (references == second))):
            raise CorruptDataError(
                describe(
                    "a second reference needs a first, different reference piece",
                    chunk="SMAL",
                    field="second references",
                )
            )
        if np.any(blended & ((weights < 1) | (weights >= BLEND_STEPS))) or np.any(~blended & (weights != 0)):
            raise CorruptDataError(
                describe(
                    "blend weight out of range",
                    expected=f"1 to {BLEND_STEPS - 1} with a second reference, else 0",
                    found=int(weights.max(initial=0)),
                    chunk="SMAL",
                    field="blend weights",
                )
            )
        return references, second, weights.astype(np.int32)

    @classmethod
    def from_payload(
        cls,
        data: bytes,
        small_count: int,
        frame_count: int,
        piece_count: int,
        predictor_decoder: Callable[[bytes, int | None], list[np.ndarray]] | None = None,
    ) -> "SmallTable":
        reader = SmallReader(_raw_chunk(TAG_SMAL, data, None), small_count, frame_count, piece_count, predictor_decoder)
        return cls(
            reader.coding,
            reader.step,
            reader.references,
            reader.all_ints(),
            reader.second_references,
            reader.blend_weights,
            coded_predictors=reader.coded_predictors,
        )


def _raw_chunk(tag: bytes, data: bytes | memoryview, offset: int | None) -> Chunk:
    """``data`` as the payload of a raw chunk (no CRC: it is read, never written)."""
    return Chunk(ChunkHeader(tag, 0, 0, CODEC_RAW, len(data), len(data), 0, offset), data)


class SmallRows:
    """A SMAL chunk's rows in frame order: ``read(frame, out)`` adds the frame's deltas to ``out``
    (int64 ``(S, 3)``); ``close()`` checks that the values were read to their end. ``bitmaps`` and
    ``deltas`` are sequential readers (``read_exact``, ``read_varints``): one reader for coding 0,
    whose rows interleave the two, or coding 2's two sections."""

    def __init__(self, bitmaps, deltas, small_count: int):
        self._bitmaps, self._deltas, self._small_count = bitmaps, deltas, small_count

    def read(self, frame: int, out: np.ndarray) -> None:
        bits = np.unpackbits(
            np.frombuffer(self._bitmaps.read_exact((self._small_count + 7) // 8), dtype=np.uint8),
            bitorder="little",
            count=self._small_count,
        )
        changed = np.flatnonzero(bits)
        if changed.size:
            out[changed] += self._deltas.read_varints(3 * changed.size, field=f"frame {frame}").reshape(3, -1).T

    def close(self) -> None:
        self._bitmaps.close()
        if self._deltas is not self._bitmaps:
            self._deltas.close()


class SmallReader:
    """A SMAL chunk opened for reading (spec 4.6): the header and the predictors are read and
    checked on opening; :meth:`rows` starts a :class:`SmallRows` at frame 0 (each call anew).

    Coding 2's sections are zstd frames read as streams: each frame's declared content size is
    checked against what the window's shape allows before anything is read from it."""

    def __init__(
        self,
        chunk: Chunk,
        small_count: int,
        frame_count: int,
        piece_count: int,
        predictor_decoder: Callable[[bytes, int | None], list[np.ndarray]] | None = None,
    ):
        """``predictor_decoder(data, offset)`` decodes coding 3's predictors section (``data``, at
        stream ``offset``) to the three stored arrays; without it coding 3 is UnsupportedVersion."""
        self._chunk = chunk
        self._small_count = small_count
        self._frame_count = frame_count
        self.coded_predictors: bytes | None = None  # coding 3's predictors section
        size = chunk.header.decoded_size
        reader = chunk.reader()
        self.coding, self.step = SmallTable.parse_header(
            reader.read_exact(min(SmallTable.HEADER_SIZE, size)), size, small_count, frame_count
        )
        if self.coding in _SECTIONED:
            sizes = SMAL_SECTIONS_LAYOUT.parse(reader.read_exact(SmallTable.SECTIONS_SIZE))
            start = SmallTable.HEADER_SIZE + SmallTable.SECTIONS_SIZE
            stored = (sizes.predictors_size, sizes.bitmaps_size, sizes.deltas_size)
            if start + sum(stored) != size:
                raise CorruptDataError(
                    describe(
                        "SMAL section sizes do not add up to the payload",
                        expected=size - start,
                        found=sum(stored),
                        chunk="SMAL",
                        field="predictors_size",
                        offset=chunk.header.offset,
                    )
                )
            self._section_bounds = np.cumsum((start,) + stored)
            self._payload = memoryview(chunk.data())  # decoded once (a raw chunk: its stored bytes)
            if self.coding == SMALL_CODING_GRAPH:
                if predictor_decoder is None:
                    raise UnsupportedVersionError(
                        describe(
                            "SMAL coding 3 needs the base mesh's graph to decode",
                            chunk="SMAL",
                            field="coding",
                            offset=chunk.header.offset,
                        )
                    )
                offset = None if chunk.header.offset is None else chunk.header.offset + chunk.header.header_size + start
                self.coded_predictors = bytes(self._payload[start : self._section_bounds[1]])
                stored_predictors = predictor_decoder(self.coded_predictors, offset)
                self.references, self.second_references, self.blend_weights = SmallTable.checked_predictors(
                    stored_predictors, piece_count, self.coding
                )
            else:
                predictors = self._section(0, 3 * (1 + small_count), 3 * (1 + 8 * small_count))
                self.references, self.second_references, self.blend_weights = SmallTable.read_predictors(
                    predictors.read_exact, small_count, piece_count, self.coding
                )
                predictors.close()
        else:
            self.references, self.second_references, self.blend_weights = SmallTable.read_predictors(
                reader.read_exact, small_count, piece_count, self.coding
            )
            self._values_offset = reader.position

    def _section(self, index: int, low: int, high: int) -> PayloadReader:
        """Coding 2's section ``index`` (0 predictors, 1 bitmaps, 2 deltas) as a stream, its
        declared content size checked to lie in ``[low, high]``."""
        names = ("predictors", "bitmaps", "deltas")
        where = dict(chunk="SMAL", field=f"{names[index]} section", offset=self._chunk.header.offset)
        payload = self._payload[self._section_bounds[index] : self._section_bounds[index + 1]]
        try:
            declared = zstandard.get_frame_parameters(payload).content_size
        except zstandard.ZstdError as exc:
            raise CorruptDataError(describe(f"zstd frame header unreadable ({exc})", **where)) from None
        if not low <= declared <= high:
            raise CorruptDataError(
                describe(
                    "SMAL section size does not fit the window's shape",
                    expected=f"{low} to {high} bytes",
                    found=declared,
                    **where,
                )
            )
        return PayloadReader(
            Chunk(
                ChunkHeader(TAG_SMAL, 0, 0, CODEC_ZSTD, len(payload), declared, 0, self._chunk.header.offset), payload
            )
        )

    def all_ints(self) -> np.ndarray:
        """int64 ``(F, S, 3)``: every frame's values (the running sums of the rows), read to the end."""
        ints = np.empty((self._frame_count, self._small_count, 3), dtype=np.int64)
        running = np.zeros((self._small_count, 3), dtype=np.int64)
        rows = self.rows()
        for f in range(self._frame_count):
            rows.read(f, running)
            ints[f] = running
        rows.close()
        return ints

    def rows(self) -> SmallRows:
        if self.coding not in _SECTIONED:
            reader = self._chunk.reader()
            reader.read_exact(self._values_offset)
            return SmallRows(reader, reader, self._small_count)
        bitmap_size = self._frame_count * ((self._small_count + 7) // 8)
        return SmallRows(
            self._section(1, bitmap_size, bitmap_size),
            self._section(2, 0, 30 * self._small_count * self._frame_count),
            self._small_count,
        )


# --- FIDX and END -------------------------------------------------------------

_FIDX_ENTRY = np.dtype([("first_frame", "<u4"), ("frame_count", "<u4"), ("offset", "<u8")])


@dataclass(frozen=True, eq=False)
class FrameIndex:
    """FIDX: ``u32 window_count`` then per window ``u32 first_frame, u32 frame_count, u64 offset`` of its LABL chunk."""

    entries: np.ndarray  # structured, dtype _FIDX_ENTRY

    @classmethod
    def build(cls, first_frames, frame_counts, offsets) -> "FrameIndex":
        entries = np.zeros(len(first_frames), dtype=_FIDX_ENTRY)
        entries["first_frame"], entries["frame_count"], entries["offset"] = first_frames, frame_counts, offsets
        return cls(entries)

    def to_payload(self) -> bytes:
        return len(self.entries).to_bytes(4, "little") + self.entries.tobytes()

    @classmethod
    def from_payload(cls, data: bytes, frame_count: int, file_size: int | None) -> "FrameIndex":
        name = "FIDX"
        if len(data) < 4:
            raise CorruptDataError(
                describe("FIDX payload too short", expected=">= 4 bytes", found=len(data), chunk=name)
            )
        count = int.from_bytes(data[:4], "little")
        _exact_length(data, 4 + count * _FIDX_ENTRY.itemsize, name)
        entries = np.frombuffer(data, dtype=_FIDX_ENTRY, count=count, offset=4).copy()
        ends = entries["first_frame"].astype(np.int64) + entries["frame_count"]
        starts = np.concatenate([[0], ends[:-1]])
        if count and (
            np.any(entries["first_frame"] != starts) or ends[-1] != frame_count or np.any(entries["frame_count"] == 0)
        ):
            raise CorruptDataError(
                describe(
                    "FIDX windows do not tile the frames",
                    expected=f"consecutive windows covering {frame_count} frames",
                    chunk=name,
                    field="entries",
                )
            )
        if count and (
            np.any(np.diff(entries["offset"].astype(np.int64)) <= 0)
            or (file_size is not None and int(entries["offset"].max()) >= file_size)
        ):
            raise CorruptDataError(describe("FIDX offsets not increasing inside the file", chunk=name, field="offset"))
        return cls(entries)


END_LAYOUT = cs.Struct("frame_count" / cs.Int32ul, "window_count" / cs.Int32ul, "frame_index_offset" / cs.Int64ul)
END_PAYLOAD_SIZE = END_LAYOUT.sizeof()


@dataclass(frozen=True)
class EndRecord:
    """END: totals and where the frame index is (0: none)."""

    frame_count: int
    window_count: int
    frame_index_offset: int

    def to_payload(self) -> bytes:
        return END_LAYOUT.build(
            dict(
                frame_count=self.frame_count, window_count=self.window_count, frame_index_offset=self.frame_index_offset
            )
        )

    @classmethod
    def from_payload(cls, data: bytes) -> "EndRecord":
        raw = _parse_fixed(END_LAYOUT, data, "END ")
        _exact_length(data, END_LAYOUT.sizeof(), "END ")
        return cls(raw.frame_count, raw.window_count, raw.frame_index_offset)

    @classmethod
    def from_chunk(cls, chunk: Chunk) -> "EndRecord":
        """:meth:`from_payload` of an END chunk, whose header_size must be 28 (spec 4.8: END is the
        file's last 44 bytes, where a seeking reader looks for it)."""
        if chunk.header.header_size != CHUNK_HEADER_SIZE:
            raise CorruptDataError(
                describe(
                    "END chunk header_size",
                    expected=CHUNK_HEADER_SIZE,
                    found=chunk.header.header_size,
                    chunk="END ",
                    field="header_size",
                    offset=chunk.header.offset,
                )
            )
        return cls.from_payload(chunk.data())
