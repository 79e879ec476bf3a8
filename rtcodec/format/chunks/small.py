"""SMAL: per-frame values of a window's small vertices (spec/rtb-v1.md 4.6)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import construct as cs
import numpy as np
import zstandard

from ...errors import CorruptDataError, InvalidArgumentError, UnsupportedVersionError, describe
from ..constants import (
    BLEND_STEPS,
    CODEC_ZSTD,
    SMALL_CODING_EXACT,
    SMALL_CODING_GRAPH,
    SMALL_CODING_QUANTISED,
    SMALL_CODING_SECTIONS,
    TAG_SMAL,
)
from ..framing import Chunk, ChunkHeader, PayloadReader
from ..intcode import pack_uints, pack_varints, read_packed_uints
from ._fixed import finite_positive, parse_fixed, raw_chunk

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
    mesh's graph by the caller: :func:`rtcodec.graph.predictors.encode_predictors`).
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
        raw = parse_fixed(SMAL_LAYOUT, head, name)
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
            finite_positive(raw.step, name, "step")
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
        reader = SmallReader(raw_chunk(TAG_SMAL, data, None), small_count, frame_count, piece_count, predictor_decoder)
        return cls(
            reader.coding,
            reader.step,
            reader.references,
            reader.all_ints(),
            reader.second_references,
            reader.blend_weights,
            coded_predictors=reader.coded_predictors,
        )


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
