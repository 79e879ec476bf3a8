"""Rebuilding the frames of one window from its LABL, RTTB and SMAL chunks."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import CorruptDataError, describe
from ..format.chunks import LabelRecord, SmallReader, SmallRows, TransformReader, TransformTable
from ..format.constants import BLEND_STEPS, KEYS_LINEAR, SMALL_CODING_EXACT
from ..format.framing import Chunk
from ..graph.labels import LabelGraph
from ..graph.predictors import decode_predictors
from ..rt.basis import rotation_matrices
from ..rt.quantize import key_frames_from_mask, piece_pivots

__all__ = ["WindowDecoder"]

_KEY_BATCH = 1024
_BLOCK_FRAMES = 8
"""At most this many frames are worked out together by ``iter_frames`` (one sparse product)."""
_BLOCK_BYTES = 1 << 20
"""... and at most this many bytes of their float64 coordinates (a block: a few frames of a large mesh)."""


@dataclass(frozen=True)
class _RandomAccess:
    """A window's whole RTTB, parsed once for :meth:`WindowDecoder.frame`; keys piece-major."""

    offsets: np.ndarray  # (P + 1,) first key of each piece
    change_mask: np.ndarray  # bool (P, F - 1)
    transforms: np.ndarray | None  # held keys: float64 (K, 4, 3), as WindowDecoder._transforms; else None
    key_frames: np.ndarray | None  # linear keys: (K,) and the key values, interpolated per frame; else None
    values: np.ndarray | None  # int64 (K, 6)


def _frame_major(vertex_major: np.ndarray) -> np.ndarray:
    """float32 ``(N, k, 3)`` -> C-contiguous ``(k, N, 3)``: a transpose of 12-byte points (one
    copy with long inner loops, not one per coordinate triple)."""
    n, k = vertex_major.shape[:2]
    points = np.ascontiguousarray(vertex_major).view(np.dtype((np.void, 12))).reshape(n, k)
    return np.ascontiguousarray(points.T).view(np.float32).reshape(k, n, 3)


class WindowDecoder:
    """The frames of one window: ``iter_frames()`` in order or ``frame(f)`` by random access.

    Output is float32 ``(N, 3)``, computed in float64 as spec/rtb-v1.md section 5 says.
    ``iter_frames`` streams both tables: it holds one RTTB block's keys (two with linear keys) and the
    SMAL rows of one block of frames (:meth:`_block_size`). ``frame`` parses the window's whole RTTB
    once and keeps its keys. Both give the same frames, bit for bit.
    The RTTB's fixed part and the SMAL header are checked on construction. ``label_graph()``
    gives the base mesh's graph, which SMAL coding 3 needs (spec 4.6.2).
    """

    def __init__(
        self,
        label: LabelRecord,
        table_chunk: Chunk,
        small_chunk: Chunk | None,
        base: np.ndarray,
        label_graph: Callable[[], LabelGraph] | None = None,
    ):
        self.first_frame = label.first_frame
        self.frame_count = label.frame_count
        self.base = base
        labels = label.labels
        p = label.piece_count
        self._piece_count = p
        self._small = np.flatnonzero(labels < 0)
        self._pivots = piece_pivots(base, labels, p)
        self._table_chunk = table_chunk
        fixed = TransformReader(
            table_chunk.reader(), table_chunk.header.decoded_size, p, self.frame_count, table_chunk.tag
        )
        self._translation_step = fixed.translation_step
        self._rotation_steps = fixed.rotation_steps
        self._random_access: _RandomAccess | None = None
        self._small_chunk = small_chunk
        self._small_reader: SmallReader | None = None
        self._small_ints: np.ndarray | None = None  # cumulative ints for random access, on demand
        references = second = np.zeros(0, dtype=np.int32)
        if self._small.size:
            if small_chunk is None:
                raise CorruptDataError(
                    describe(
                        "window with small vertices has no SMAL chunk",
                        expected="a 'SMAL' chunk",
                        found="none",
                        chunk="LABL",
                    )
                )
            decoder = (
                None
                if label_graph is None
                else (
                    lambda data, offset: decode_predictors(data, labels, p, label_graph(), chunk="SMAL", offset=offset)
                )
            )
            self._small_reader = SmallReader(small_chunk, self._small.size, self.frame_count, p, decoder)
            references, second, weights = (
                self._small_reader.references,
                self._small_reader.second_references,
                self._small_reader.blend_weights,
            )
        elif small_chunk is not None:
            raise CorruptDataError(
                describe(
                    "SMAL chunk in a window without small vertices", chunk="SMAL", offset=small_chunk.header.offset
                )
            )
        # (vertex, piece, weight) for each piece moving a vertex: its own; a small vertex's reference piece;
        # for a blended small vertex also its second piece, the two weighted w and 1 - w (spec 4.6)
        moved = np.flatnonzero(labels >= 0)
        pieces = labels[moved]
        weights_of = np.ones(moved.size)
        if self._small.size:
            referenced, blended = references >= 0, second >= 0
            share = np.where(blended, weights / BLEND_STEPS, 1.0)
            moved = np.concatenate([moved, self._small[referenced], self._small[blended]])
            pieces = np.concatenate([pieces, references[referenced], second[blended]])
            weights_of = np.concatenate([weights_of, share[referenced], 1.0 - share[blended]])
            # a small vertex without a reference piece starts from its base position
            self._small_origin = np.where(referenced[:, None], 0.0, base[self._small])
            by_vertex = np.argsort(moved, kind="stable")
            moved, pieces, weights_of = moved[by_vertex], pieces[by_vertex], weights_of[by_vertex]
        self._moved_count = moved.size
        # out[j, i] = sum_c (b[j] - pivot)[c] R[i, c] + (t + pivot)[i] for vertex j moved by piece p is row j of a
        # sparse (N x 4P) matrix, [b - pivot, 1] at columns 4p .. 4p + 3, times the (4P, 3) stack of the
        # per-piece [c, i] blocks of _transforms: one product per frame, 4 values per vertex and moving piece
        # (each scaled by the piece's weight), each output coordinate accumulated over c = 0, 1, 2, then the
        # translation, in float64
        values = np.empty((moved.size, 4))
        np.subtract(base[moved], self._pivots[pieces], out=values[:, :3])
        values[:, 3] = 1.0
        values *= weights_of[:, None]
        columns = np.multiply(pieces, 4, dtype=np.int32)[:, None] + np.arange(4, dtype=np.int32)
        row_starts = np.zeros(base.shape[0] + 1, dtype=np.int32)
        np.cumsum(4 * np.bincount(moved, minlength=base.shape[0]).astype(np.int32), dtype=np.int32, out=row_starts[1:])
        self._moves = sp.csr_matrix((values.ravel(), columns.ravel(), row_starts), shape=(base.shape[0], 4 * p))

    def _transforms(self, pieces: np.ndarray, values: np.ndarray) -> np.ndarray:
        """float64 ``(k, 4, 3)`` per key: ``[c, i] = R[i, c]`` for c < 3, then ``t + pivot``.

        Worked out ``_KEY_BATCH`` keys at a time: Rodrigues' temporaries stay small."""
        out = np.empty((pieces.size, 4, 3))
        for start in range(0, pieces.size, _KEY_BATCH):
            batch = slice(start, start + _KEY_BATCH)
            with np.errstate(
                over="ignore", invalid="ignore"
            ):  # huge stored values: checked just below, without warnings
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
            raise self._not_finite(ints is not None)
        return frame

    def _not_finite(self, small: bool) -> CorruptDataError:
        return CorruptDataError(
            describe(
                "decoded frame is not finite",
                expected="float32 coordinates",
                found="inf or NaN",
                chunk="SMAL" if small else "RTTB",
                offset=None if self._small_chunk is None else self._small_chunk.header.offset,
            )
        )

    def _compose(self, rigid: np.ndarray, ints: np.ndarray | None) -> np.ndarray:
        if ints is not None:
            coding, step = self._small_reader.coding, self._small_reader.step
            if coding == SMALL_CODING_EXACT:
                frame = rigid.astype(np.float32)
                frame[self._small] = (ints & 0xFFFFFFFF).astype(np.uint32).view(np.float32)
                return frame
            rigid[self._small] += self._small_origin + ints * step
        return rigid.astype(np.float32)

    def _small_rows(self) -> tuple[SmallRows | None, np.ndarray | None]:
        """The SMAL rows from frame 0, and the running ints they add to (None, None without small vertices)."""
        if not self._small.size:
            return None, None
        return self._small_reader.rows(), np.zeros((self._small.size, 3), dtype=np.int64)

    @staticmethod
    def _interpolated(frame, start_frames, start_values, end_frames, end_values, moving) -> np.ndarray:
        """float64 ``(k, 6)`` key values at window frames ``frame`` (spec 4.5, linear keys):
        ``x = va + (vb - va) w`` with ``w = (f - fa) / (fb - fa)`` where ``moving`` (a next key
        exists), else ``w = 0``, so ``x = va`` exactly."""
        start = start_values.astype(np.float64)
        weight = np.where(moving, (frame - start_frames) / np.where(moving, end_frames - start_frames, 1), 0.0)[:, None]
        return start + (end_values.astype(np.float64) - start) * weight

    def _block_size(self) -> int:
        """Frames worked out per numpy call in ``iter_frames``: up to :data:`_BLOCK_FRAMES`, with
        at most :data:`_BLOCK_BYTES` of float64 coordinates (at least one frame)."""
        return max(1, min(_BLOCK_FRAMES, _BLOCK_BYTES // max(1, 24 * self.base.shape[0])))

    def _rigid_block(self, transforms: np.ndarray) -> np.ndarray:
        """float64 ``(N, k, 3)``: :meth:`_rigid` of each of the ``(k, P, 4, 3)`` ``transforms``,
        vertex-major (as the product gives it).

        One sparse product with ``3 k`` columns: each output element is the same sum, in the same
        order, as in the product of one frame (scipy's CSR product sums each row's entries in order, for every column
        alike)."""
        k = transforms.shape[0]
        n = self.base.shape[0]
        if not self._moved_count:
            return np.zeros((n, k, 3))
        stacked = transforms.transpose(1, 2, 0, 3).reshape(4 * self._piece_count, 3 * k)
        return (self._moves @ stacked).reshape(n, k, 3)

    def _emit_block(
        self, transforms: np.ndarray, small_reader: SmallRows | None, running: np.ndarray | None, first_frame: int
    ) -> Iterator[np.ndarray]:
        """Yield the frames (float32 ``(N, 3)`` views of one block) of window frames ``first_frame``
        onwards, one per entry of ``transforms``; reads their SMAL rows. Frames come out as
        frame by frame: a SMAL row or a frame that fails is raised after the frames before it."""
        k = transforms.shape[0]
        ints = failure = None
        if small_reader is not None:
            ints = np.empty((self._small.size, k, 3), dtype=np.int64)
            for f in range(k):
                try:
                    small_reader.read(first_frame + f, running)
                except Exception as error:  # raised once the frames before it are out
                    k, failure = f, error
                    break
                ints[:, f] = running
            ints = ints[:, :k]
        if k:
            with np.errstate(over="ignore", invalid="ignore"):
                frames = self._compose_block(transforms[:k], ints)
            del ints
            finite = np.isfinite(frames).all(axis=(1, 2))
            good = k if finite.all() else int(np.argmin(finite))
            for f in range(good):
                yield frames[f]
            del frames  # the consumer's frames keep the block, this generator does not
            if good < k:
                raise self._not_finite(small_reader is not None)
        if failure is not None:
            raise failure

    def _compose_block(self, transforms: np.ndarray, ints: np.ndarray | None) -> np.ndarray:
        """:meth:`_compose` of :meth:`_rigid_block` for each frame of a block (``ints``
        ``(S, k, 3)``): float32 ``(k, N, 3)``, C-contiguous; the float64 block is freed before the
        float32 copy in frame order is made."""
        rigid = self._rigid_block(transforms)
        if ints is not None:
            coding, step = self._small_reader.coding, self._small_reader.step
            if coding == SMALL_CODING_EXACT:
                vertex_major = rigid.astype(np.float32)
                del rigid
                vertex_major[self._small] = (ints & 0xFFFFFFFF).astype(np.uint32).view(np.float32)
                return _frame_major(vertex_major)
            shift = ints * step
            shift += self._small_origin[:, None]  # origin + ints * step, as one frame's (addition commutes exactly)
            rigid[self._small] += shift
            del shift
        vertex_major = rigid.astype(np.float32)
        del rigid
        return _frame_major(vertex_major)

    def iter_frames(self) -> Iterator[np.ndarray]:
        """Yield the window's frames in order, reading RTTB one block at a time.

        Frames are worked out :meth:`_block_size` at a time (one sparse product) and handed out as
        views of that block's array, a new array per block: a frame kept keeps its block."""
        table_reader = self._table_chunk.reader()
        table = TransformReader(
            table_reader,
            self._table_chunk.header.decoded_size,
            self._piece_count,
            self.frame_count,
            self._table_chunk.tag,
        )
        if table.key_interpolation == KEYS_LINEAR:
            yield from self._iter_linear(table)
            table_reader.close()
            return
        p = self._piece_count
        in_force = np.zeros((p, 4, 3))
        small_reader, running = self._small_rows()
        size = self._block_size()
        for block in table.blocks():
            pieces = block.pieces
            transforms = self._transforms(pieces, block.values)
            by_frame = np.argsort(block.key_frames, kind="stable")
            bounds = np.searchsorted(
                block.key_frames[by_frame], np.arange(block.first_frame, block.first_frame + block.frame_count + 1)
            )
            first_frame, frame_count = block.first_frame, block.frame_count
            del block  # one block's keys at a time: drop them before the next block is parsed
            for j in range(0, frame_count, size):
                count = min(size, frame_count - j)
                stack = np.empty((count, p, 4, 3))
                for f in range(count):
                    starting = by_frame[bounds[j + f] : bounds[j + f + 1]]
                    in_force[pieces[starting]] = transforms[starting]
                    stack[f] = in_force
                yield from self._emit_block(stack, small_reader, running, first_frame + j)
            del transforms
        table_reader.close()
        if small_reader is not None:
            small_reader.close()

    def _iter_linear(self, table: TransformReader) -> Iterator[np.ndarray]:
        """``iter_frames`` for linear keys: each block is read out with the next one parsed, where
        the pieces' next keys lie (the reader checks that none lies further ahead). Key values are
        interpolated for a block of frames at a time (:meth:`_block_size`)."""
        p = self._piece_count
        small_reader, running = self._small_rows()
        blocks = table.blocks()
        block = next(blocks, None)
        upcoming = next(blocks, None)
        carried_frames = np.zeros(0, dtype=np.int64)  # the key in force of every piece when a block starts
        carried_values = np.zeros((0, 6), dtype=np.int64)
        batch = self._block_size()
        while block is not None:
            later = [block] if upcoming is None else [block, upcoming]
            pieces = np.concatenate([np.arange(p)[: carried_frames.size]] + [b.pieces for b in later])
            frames = np.concatenate([carried_frames] + [b.key_frames for b in later])
            values = np.concatenate([carried_values] + [b.values for b in later])
            order = np.lexsort((frames, pieces))
            pieces, frames, values = pieces[order], frames[order], values[order]
            following = np.append(pieces[1:] == pieces[:-1], False)  # key k + 1 is the piece's next key
            first_frame, frame_count = block.first_frame, block.frame_count
            # the key in force of piece q at frame f: the last key with (piece, frame) <= (q, f), found
            # by bisection in a batch of frames at a time (no piece x frame table for the whole block)
            stride = self.frame_count + 1
            ordered = pieces * stride + frames
            every_piece = np.arange(p) * stride
            for j in range(0, frame_count, batch):
                count = min(batch, frame_count - j)
                at = np.repeat(np.arange(first_frame + j, first_frame + j + count), p)
                a = np.searchsorted(ordered, np.tile(every_piece, count) + at, side="right") - 1
                m = following[a]
                b = np.where(m, a + 1, a)
                values_now = self._interpolated(at, frames[a], values[a], frames[b], values[b], m)
                transforms = self._transforms(np.tile(np.arange(p), count), values_now).reshape(count, p, 4, 3)
                yield from self._emit_block(transforms, small_reader, running, first_frame + j)
            last = np.searchsorted(ordered, every_piece + first_frame + frame_count - 1, side="right") - 1
            carried_frames, carried_values = frames[last], values[last]
            block, upcoming = upcoming, next(blocks, None)
        if small_reader is not None:
            small_reader.close()

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` of the window (0-based), by random access."""
        if not 0 <= index < self.frame_count:
            raise IndexError(index)
        if self._random_access is None:
            table = TransformTable.from_payload(
                self._table_chunk.data(), self._piece_count, self.frame_count, self._table_chunk.tag
            )
            offsets, key_frames = key_frames_from_mask(table.change_mask)
            values = np.concatenate([table.rotation_ints, table.translation_ints], axis=1)
            if table.key_interpolation == KEYS_LINEAR:  # evaluated per frame
                self._random_access = _RandomAccess(
                    offsets, table.change_mask, None, key_frames.astype(np.int64), values
                )
            else:
                held = self._transforms(np.repeat(np.arange(self._piece_count), np.diff(offsets)), values)
                self._random_access = _RandomAccess(offsets, table.change_mask, held, None, None)
        keys_of = self._random_access
        keys = keys_of.offsets[:-1] + keys_of.change_mask[:, :index].sum(axis=1)
        if keys_of.transforms is not None:
            transforms = keys_of.transforms[keys]
        else:
            moving = keys + 1 < keys_of.offsets[1:]
            ending = np.where(moving, keys + 1, keys)
            values_now = self._interpolated(
                np.full(keys.size, index),
                keys_of.key_frames[keys],
                keys_of.values[keys],
                keys_of.key_frames[ending],
                keys_of.values[ending],
                moving,
            )
            transforms = self._transforms(np.arange(self._piece_count), values_now)
        ints = None
        if self._small.size:
            if self._small_ints is None:
                self._small_ints = self._small_reader.all_ints()
            ints = self._small_ints[index]
        return self._with_small(self._rigid(transforms), ints)
