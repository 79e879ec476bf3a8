"""Rebuilding the frames of one window from its LABL, RTTB and SMAL chunks."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import scipy.sparse as sp

from ..errors import CorruptDataError, describe
from ..format.chunks import LabelRecord, SmallTable, TransformTable
from ..format.constants import SMALL_CODING_EXACT
from ..format.framing import Chunk
from ..format.intcode import read_packed_uints, unzigzag
from ..rt.basis import rotation_matrices
from ..rt.quantize import key_frames_from_mask, piece_pivots

__all__ = ["WindowDecoder"]

_KEY_BLOCK = 2048


class WindowDecoder:
    """The frames of one window: ``iter_frames()`` in order (bounded memory) or ``frame(f)``.

    Output is float32 ``(N, 3)``, computed in float64 as spec/rtb-v1.md section 5 says.
    """

    def __init__(self, label: LabelRecord, table: TransformTable, small_chunk: Chunk | None, base: np.ndarray):
        self.first_frame = label.first_frame
        self.frame_count = label.frame_count
        self.base = base
        labels = label.labels
        p = label.piece_count
        self._small = np.flatnonzero(labels < 0)
        pivots = piece_pivots(base, labels, p)
        offsets, _ = key_frames_from_mask(table.change_mask)
        piece_of_key = np.repeat(np.arange(p), np.diff(offsets))
        self._key_offsets = offsets
        self._change_mask = table.change_mask
        with np.errstate(over="ignore", invalid="ignore"):  # huge stored values: checked just below, without warnings
            rotations = rotation_matrices(table.rotation_ints * table.rotation_steps[piece_of_key][:, None])
            translations = table.translation_ints * table.translation_step + pivots[piece_of_key]
        if not (np.isfinite(rotations).all() and np.isfinite(translations).all()):
            raise CorruptDataError(describe("transform values are not finite", chunk="RTTB", field="keys"))
        self._affine = np.concatenate([rotations.reshape(-1, 9), translations], axis=1)  # (K, 12)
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
        # vertices moved by a piece: the piece's own, and small vertices with a reference piece
        moved = np.flatnonzero(labels >= 0)
        moved_pieces = labels[moved]
        if self._small.size:
            referenced = references >= 0
            moved = np.concatenate([moved, self._small[referenced]])
            moved_pieces = np.concatenate([moved_pieces, references[referenced]])
            # a small vertex without a reference piece starts from its base position
            self._small_origin = np.where(referenced[:, None], 0.0, base[self._small])
        self._moved_count = moved.size
        relative = base[moved] - pivots[moved_pieces]
        # out[j, i] = sum_c R[p, i, c] rel[j, c] + (t + c)[p, i] for vertex j moved by piece p is linear
        # in the per-piece 12-vector (R row-major, then t + c): one sparse (3N x 12P) product per frame
        rows = (3 * moved[:, None, None] + np.arange(3)[None, :, None]).repeat(4, axis=2)
        rotation_columns = 12 * moved_pieces[:, None, None] + 3 * np.arange(3)[None, :, None] + np.arange(3)[None, None, :]
        translation_columns = 12 * moved_pieces[:, None, None] + 9 + np.arange(3)[None, :, None]
        columns = np.concatenate([rotation_columns, translation_columns], axis=2)
        values = np.concatenate([np.broadcast_to(relative[:, None, :], (moved.size, 3, 3)), np.ones((moved.size, 3, 1))], axis=2)
        self._moves = sp.csr_matrix((values.ravel(), (rows.ravel(), columns.ravel())), shape=(3 * base.shape[0], 12 * p))

    def _rigid(self, keys: np.ndarray) -> np.ndarray:
        """float64 ``(N, 3)``: vertices moved by the keys in force (0 for vertices no piece moves)."""
        if not self._moved_count:
            return np.zeros((self.base.shape[0], 3))
        return (self._moves @ self._affine[keys].ravel()).reshape(-1, 3)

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
        """Yield the window's frames in order, reading SMAL one frame at a time."""
        keys = self._key_offsets[:-1].copy()
        reader = None
        running = None
        if self._small.size:
            reader = self._small_chunk.reader()
            reader.read_exact(self._values_offset)
            value_count = self._small.size * 3
            running = np.zeros((self._small.size, 3), dtype=np.int64)
        for f in range(self.frame_count):
            if f:
                keys += self._change_mask[:, f - 1]
            rigid = self._rigid(keys)
            if reader is not None:
                row = read_packed_uints(reader.read_exact, value_count, chunk="SMAL", field=f"frame {f}", offset=self._small_chunk.header.offset)
                running += unzigzag(row).reshape(-1, 3)
            yield self._with_small(rigid, running)
        if reader is not None:
            reader.close()

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` of the window (0-based), by random access."""
        if not 0 <= index < self.frame_count:
            raise IndexError(index)
        keys = self._key_offsets[:-1] + self._change_mask[:, :index].sum(axis=1)
        ints = None
        if self._small.size:
            if self._small_ints is None:
                table = SmallTable.from_payload(self._small_chunk.data(), self._small.size, self.frame_count, len(self._key_offsets) - 1)
                self._small_ints = table.ints
            ints = self._small_ints[index]
        return self._with_small(self._rigid(keys), ints)
