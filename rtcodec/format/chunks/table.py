"""RTTB and RTTC: a window's quantised rigid transforms, in blocks of frames (spec/rtb-v1.md 4.5, 4.5.1).

:class:`TransformTable` writes and parses a whole table; :class:`TransformReader` parses one
block at a time. The prediction (per-piece residuals, translation references) is the
format's rule; which order, block length and references to write is the encoder's
(:mod:`rtcodec.stream.table_choice`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import construct as cs
import numpy as np

from ...errors import CorruptDataError, InvalidArgumentError, UnsupportedVersionError, describe
from ...numbers import decode_rotation_step_codes, exact_step_codes
from ..constants import KEYS_HELD, KEYS_LINEAR, TAG_RTTB, TAG_RTTC
from ..intcode import ByteCursor, pack_uints, pack_varints, read_packed_uints
from ._fixed import exact_length, finite_positive, parse_fixed

TABLE_LAYOUT = cs.Struct(
    "piece_count" / cs.Int32ul,
    "key_count" / cs.Int32ul,
    "translation_step" / cs.Float64l,
    "predictor_order" / cs.Int8ul,
    "block_frame_count" / cs.Int16ul,
    "key_interpolation" / cs.Int8ul,
)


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
        raw = parse_fixed(TABLE_LAYOUT, source.read_exact(min(TABLE_LAYOUT.sizeof(), payload_size)), name)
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
        finite_positive(raw.translation_step, name, "translation_step")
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
        codes = exact_step_codes(steps, self.translation_step)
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
        exact_length(data, cursor.position, name)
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
