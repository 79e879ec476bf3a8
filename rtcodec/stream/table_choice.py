"""The encoder's choices for a window's RTTB/RTTC table: block length, predictor order and
translation references (spec/rtb-v1.md 4.5).

:class:`~rtcodec.format.chunks.TransformTable` writes whatever it is given; this module decides
what to give it. Decoders never need it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import zstandard

from ..format.chunks import MAX_REFERENCE_DEPTH, TransformTable
from ..format.constants import KEYS_HELD

__all__ = [
    "MIN_BLOCK_FRAME_COUNT",
    "BLOCK_KEY_BUDGET",
    "PREDICTOR_ORDERS",
    "block_frame_count_for",
    "choose_translation_references",
    "chosen_transform_table",
]

MIN_BLOCK_FRAME_COUNT = 16
BLOCK_KEY_BUDGET = 2048
"""RTTB blocks chosen by the encoder: ``max(16, ceil(2048 / P))`` frames (at most 65535), so a
streaming decoder holds at most ``max(16 P, 2048 + P)`` keys (twice that with linear keys), and few-piece windows keep
long blocks (short blocks make the tables of few-piece windows larger; spec/rtb-v1.md section 9)."""

PREDICTOR_ORDERS = (1, 2)
"""The predictor orders the encoder tries; it keeps the one whose payload zstd packs smaller."""

CHOICE_ZSTD_LEVEL = 9
"""zstd level at which the candidate payloads are compared (not the level the chunk is written at)."""


def block_frame_count_for(piece_count: int) -> int:
    """The encoder's RTTB block length for a window of ``piece_count`` pieces (see :data:`BLOCK_KEY_BUDGET`)."""
    return int(min(65535, max(MIN_BLOCK_FRAME_COUNT, -(-BLOCK_KEY_BUDGET // max(piece_count, 1)))))


def choose_translation_references(residual: np.ndarray, starts_at: np.ndarray, piece_pairs: np.ndarray) -> np.ndarray:
    """Greedy translation references (spec 4.5): int32 ``(P,)``, -1 for none.

    ``residual`` (K, 6) temporal residuals piece-major, ``starts_at`` (P, F) key
    starts, ``piece_pairs`` (E, 2) pieces adjacent on the mesh. In piece order,
    piece q takes the earlier adjacent piece (depth below the limit) whose
    residuals, subtracted where both have a key, leave the smallest sum of
    absolute values, if that beats no reference.
    """
    p, frame_count = starts_at.shape
    references = np.full(p, -1, dtype=np.int32)
    if p < 2 or len(piece_pairs) == 0:
        return references
    dense = np.zeros((p, frame_count, 3), dtype=np.int64)
    dense[starts_at] = residual[:, 3:]
    own_cost = np.abs(dense).sum(axis=(1, 2))
    pairs = np.unique(np.sort(np.asarray(piece_pairs, dtype=np.int64), axis=1), axis=0)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    pairs = pairs[np.lexsort((pairs[:, 0], pairs[:, 1]))]  # by the later piece, then the earlier
    cost = np.empty(len(pairs), dtype=np.int64)
    for start in range(0, len(pairs), 256):  # (pairs, F, 3) temporaries in batches
        earlier, later = pairs[start : start + 256, 0], pairs[start : start + 256, 1]
        cost[start : start + 256] = np.abs(dense[later] - dense[earlier] * starts_at[later][:, :, None]).sum(
            axis=(1, 2)
        )
    bounds = np.searchsorted(pairs[:, 1], np.arange(p + 1))
    depth = np.zeros(p, dtype=np.int64)
    for q in np.flatnonzero(bounds[1:] > bounds[:-1]):
        candidates, candidate_cost = pairs[bounds[q] : bounds[q + 1], 0], cost[bounds[q] : bounds[q + 1]]
        allowed = depth[candidates] < MAX_REFERENCE_DEPTH
        if not allowed.any():
            continue
        best = int(np.argmin(np.where(allowed, candidate_cost, np.iinfo(np.int64).max)))
        if candidate_cost[best] < own_cost[q]:
            references[q] = candidates[best]
            depth[q] = depth[candidates[best]] + 1
    return references


def chosen_transform_table(
    translation_step: float,
    rotation_steps: np.ndarray,
    change_mask: np.ndarray,
    rotation_ints: np.ndarray,
    translation_ints: np.ndarray,
    *,
    piece_pairs: np.ndarray | None = None,
    key_interpolation: int = KEYS_HELD,
    compact_steps: bool = False,
    block_frame_count: int | None = None,
    predictor_order: int | None = None,
) -> tuple[TransformTable, bytes]:
    """``(table, payload)``: the table with the encoder's choices made, and its payload.

    Block length: ``block_frame_count`` or :func:`block_frame_count_for`. For each predictor order
    (``predictor_order``, or each of :data:`PREDICTOR_ORDERS`), translation references are chosen
    among ``piece_pairs`` (:func:`choose_translation_references`; none without pairs); of the
    candidates, the one whose payload zstd packs smallest is kept (the first on a tie).
    """
    pairs = np.zeros((0, 2), dtype=np.int64) if piece_pairs is None else np.asarray(piece_pairs)
    table = TransformTable(
        translation_step,
        rotation_steps,
        change_mask,
        rotation_ints,
        translation_ints,
        predictor_order=PREDICTOR_ORDERS[0],
        block_frame_count=block_frame_count or block_frame_count_for(int(np.asarray(rotation_steps).shape[0])),
        key_interpolation=key_interpolation,
        compact_steps=compact_steps,
    )
    starts_at = table.key_starts()
    candidates = []
    for order in PREDICTOR_ORDERS if predictor_order is None else (predictor_order,):
        references = choose_translation_references(table.temporal_residuals(order), starts_at, pairs)
        candidate = replace(table, predictor_order=order, references=references)
        candidates.append((candidate, candidate.to_payload()))
    if len(candidates) == 1:
        return candidates[0]
    compressor = zstandard.ZstdCompressor(level=CHOICE_ZSTD_LEVEL)
    sizes = [len(compressor.compress(payload)) for _, payload in candidates]
    return candidates[int(np.argmin(sizes))]
