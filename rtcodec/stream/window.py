"""Rebuilding the frames of one window from its LABL, RTTB and SMAL chunks."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import scipy.sparse as sp

from ..errors import CorruptDataError, describe
from ..format.chunks import LabelRecord, SmallTable, TransformReader, TransformTable
from ..format.constants import SMALL_CODING_EXACT
from ..format.framing import Chunk
from ..format.intcode import read_packed_uints
from ..rt.basis import rotation_matrices
from ..rt.quantize import piece_pivots

__all__ = ["WindowDecoder"]

_KEY_BATCH = 1024


class WindowDecoder:
    """The frames of one window: ``iter_frames()`` in order or ``frame(f)`` by random access.

    Output is float32 ``(N, 3)``, computed in float64 as spec/rtb-v1.md section 5 says.
    ``iter_frames`` streams both tables: it holds one RTTB block's keys and one SMAL
    row at a time. ``frame`` parses the window's whole RTTB once and keeps its keys.
    The RTTB's fixed part and the SMAL header are checked on construction.
    """

    def __init__(self, label: LabelRecord, table_chunk: Chunk, small_chunk: Chunk | None, base: np.ndarray):
        self.first_frame = label.first_frame
        self.frame_count = label.frame_count
        self.base = base
        labels = label.labels
        p = label.piece_count
        self._piece_count = p
        self._small = np.flatnonzero(labels < 0)
        self._pivots = piece_pivots(base, labels, p)
        self._table_chunk = table_chunk
        fixed = TransformReader(table_chunk.reader(), table_chunk.header.decoded_size, p, self.frame_count)
        self._translation_step = fixed.translation_step
        self._rotation_steps = fixed.rotation_steps
        self._random_access: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (transforms, key offsets, change mask)
        self._small_chunk = small_chunk
        self._small_header = None
        self._small_ints: np.ndarray | None = None  # cumulative ints for random access, on demand
        references = np.zeros(0, dtype=np.int32)
        if self._small.size:
            if small_chunk is None:
                raise CorruptDataError(describe("window with small vertices has no SMAL chunk", expected="a 'SMAL' chunk", found="none", chunk="LABL"))
            reader = small_chunk.reader()
            head = reader.read_exact(min(SmallTable.HEADER_SIZE, small_chunk.header.decoded_size))
            self._small_header = SmallTable.parse_header(head, small_chunk.header.decoded_size, self._small.size, self.frame_count)
            stored = read_packed_uints(reader.read_exact, self._small.size, chunk="SMAL", field="references")
            references = SmallTable.check_references(stored, p, self._small_header[0])
            self._values_offset = reader.position
        elif small_chunk is not None:
            raise CorruptDataError(describe("SMAL chunk in a window without small vertices", chunk="SMAL", offset=small_chunk.header.offset))
        # the piece moving each vertex: its own, or a small vertex's reference piece (-1: none)
        mover = labels.copy()
        if self._small.size:
            referenced = references >= 0
            mover[self._small[referenced]] = references[referenced]
            # a small vertex without a reference piece starts from its base position
            self._small_origin = np.where(referenced[:, None], 0.0, base[self._small])
        moved = np.flatnonzero(mover >= 0)
        self._moved_count = moved.size
        # out[j, i] = sum_c (b[j] - pivot)[c] R[i, c] + (t + pivot)[i] for vertex j moved by piece p is row j of a
        # sparse (N x 4P) matrix, [b - pivot, 1] at columns 4p .. 4p + 3, times the (4P, 3) stack of the
        # per-piece [c, i] blocks of _transforms: one product per frame, 4 values per vertex, each output
        # coordinate accumulated over c = 0, 1, 2, then the translation, in float64
        pieces = mover[moved]
        values = np.empty((moved.size, 4))
        np.subtract(base[moved], self._pivots[pieces], out=values[:, :3])
        values[:, 3] = 1.0
        columns = np.multiply(pieces, 4, dtype=np.int32)[:, None] + np.arange(4, dtype=np.int32)
        row_starts = np.zeros(base.shape[0] + 1, dtype=np.int32)
        np.cumsum(np.where(mover >= 0, np.int32(4), np.int32(0)), dtype=np.int32, out=row_starts[1:])
        self._moves = sp.csr_matrix((values.ravel(), columns.ravel(), row_starts), shape=(base.shape[0], 4 * p))

    def _transforms(self, pieces: np.ndarray, values: np.ndarray) -> np.ndarray:
        """float64 ``(k, 4, 3)`` per key: ``[c, i] = R[i, c]`` for c < 3, then ``t + pivot``.

        Worked out ``_KEY_BATCH`` keys at a time: Rodrigues' temporaries stay small."""
        out = np.empty((pieces.size, 4, 3))
        for start in range(0, pieces.size, _KEY_BATCH):
            batch = slice(start, start + _KEY_BATCH)
            with np.errstate(over="ignore", invalid="ignore"):  # huge stored values: checked just below, without warnings
                rotations = rotation_matrices(values[batch, :3] * self._rotation_steps[pieces[batch]][:, None])
                translations = values[batch, 3:] * self._translation_step + self._pivots[pieces[batch]]
            if not (np.isfinite(rotations).all() and np.isfinite(translations).all()):
                raise CorruptDataError(describe("transform values are not finite", chunk="RTTB", field="keys"))
            out[batch, :3] = rotations.transpose(0, 2, 1)
            out[batch, 3] = translations
        return out

    def _rigid(self, transforms: np.ndarray) -> np.ndarray:
        """float64 ``(N, 3)``: vertices moved by the per-piece ``transforms`` (0 for the others)."""
        if not self._moved_count:
            return np.zeros((self.base.shape[0], 3))
        return self._moves @ transforms.reshape(-1, 3)

    def _with_small(self, rigid: np.ndarray, ints: np.ndarray | None) -> np.ndarray:
        # finite float64 transforms and steps can still overflow float32, and exact small
        # vertices can hold NaN/inf bit patterns: a frame is checked before it is handed out
        with np.errstate(over="ignore", invalid="ignore"):
            frame = self._compose(rigid, ints)
        if not np.isfinite(frame).all():
            raise CorruptDataError(describe("decoded frame is not finite", expected="float32 coordinates", found="inf or NaN", chunk="RTTB" if ints is None else "SMAL", offset=None if self._small_chunk is None else self._small_chunk.header.offset))
        return frame

    def _compose(self, rigid: np.ndarray, ints: np.ndarray | None) -> np.ndarray:
        if ints is not None:
            coding, step = self._small_header
            if coding == SMALL_CODING_EXACT:
                frame = rigid.astype(np.float32)
                frame[self._small] = (ints & 0xFFFFFFFF).astype(np.uint32).view(np.float32)
                return frame
            rigid[self._small] += self._small_origin + ints * step
        return rigid.astype(np.float32)

    def iter_frames(self) -> Iterator[np.ndarray]:
        """Yield the window's frames in order, reading RTTB one block and SMAL one row at a time."""
        table_reader = self._table_chunk.reader()
        table = TransformReader(table_reader, self._table_chunk.header.decoded_size, self._piece_count, self.frame_count)
        in_force = np.zeros((self._piece_count, 4, 3))
        small_reader = None
        running = None
        if self._small.size:
            small_reader = self._small_chunk.reader()
            small_reader.read_exact(self._values_offset)
            running = np.zeros((self._small.size, 3), dtype=np.int64)
        for block in table.blocks():
            pieces = block.pieces
            transforms = self._transforms(pieces, block.values)
            by_frame = np.argsort(block.key_frames, kind="stable")
            bounds = np.searchsorted(block.key_frames[by_frame], np.arange(block.first_frame, block.first_frame + block.frame_count + 1))
            first_frame, frame_count = block.first_frame, block.frame_count
            del block  # one block's keys at a time: drop them before the next block is parsed
            for f in range(frame_count):
                starting = by_frame[bounds[f] : bounds[f + 1]]
                in_force[pieces[starting]] = transforms[starting]
                rigid = self._rigid(in_force)
                if small_reader is not None:
                    SmallTable.read_row(small_reader, self._small.size, first_frame + f, running)
                yield self._with_small(rigid, running)
            del transforms
        table_reader.close()
        if small_reader is not None:
            small_reader.close()

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` of the window (0-based), by random access."""
        if not 0 <= index < self.frame_count:
            raise IndexError(index)
        if self._random_access is None:
            table = TransformTable.from_payload(self._table_chunk.data(), self._piece_count, self.frame_count)
            offsets = table.key_offsets()
            pieces = np.repeat(np.arange(self._piece_count), np.diff(offsets))
            values = np.concatenate([table.rotation_ints, table.translation_ints], axis=1)
            self._random_access = (self._transforms(pieces, values), offsets, table.change_mask)
        transforms, offsets, change_mask = self._random_access
        keys = offsets[:-1] + change_mask[:, :index].sum(axis=1)
        ints = None
        if self._small.size:
            if self._small_ints is None:
                table = SmallTable.from_payload(self._small_chunk.data(), self._small.size, self.frame_count, self._piece_count)
                self._small_ints = table.ints
            ints = self._small_ints[index]
        return self._with_small(self._rigid(transforms[keys]), ints)
