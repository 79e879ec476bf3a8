"""A window's labels as a LABL or a LABM chunk (spec/rtb-v1.md 4.4): writers keep the smaller,
readers take either.

LABL packs the stored labels and lets zstd find what repeats; LABM range-codes each label by its
rank among the labels of the vertex's neighbours already coded (:mod:`rtcodec.graph.labels`), which
needs the base mesh and pays off where pieces are large patches: 2-4x fewer label bytes on the
shared animations.
"""

from __future__ import annotations

from collections.abc import Callable

from ..format.chunks import LABEL_HEAD_SIZE, LabelHead, LabelRecord
from ..format.constants import TAG_LABL, TAG_LABM
from ..format.framing import Chunk, build_chunk
from ..format.limits import Limits
from ..graph.labels import LabelGraph, decode_labels, encode_labels

__all__ = ["label_chunk", "read_label_chunk"]


def label_chunk(record: LabelRecord, graph: LabelGraph | None, zstd_level: int | None) -> bytes:
    """The smaller of the LABL chunk (zstd at ``zstd_level``) and, given the base mesh's ``graph``,
    the LABM chunk (stored raw: a range-coded stream does not compress)."""
    packed = build_chunk(TAG_LABL, record.to_payload(), critical=True, zstd_level=zstd_level)
    if graph is None:
        return packed
    coded = build_chunk(
        TAG_LABM,
        record.head.to_payload() + encode_labels(record.stored, record.piece_count, graph),
        critical=True,
        zstd_level=None,
    )
    return coded if len(coded) < len(packed) else packed


def read_label_chunk(chunk: Chunk, vertex_count: int, limits: Limits, graph: Callable[[], LabelGraph]) -> LabelRecord:
    """The record of a LABL or LABM chunk; ``graph()`` gives the base mesh's graph (called for LABM only)."""
    data = chunk.data()
    if chunk.tag == TAG_LABL:
        return LabelRecord.from_payload(data, vertex_count, limits)
    head = LabelHead.from_payload(data, vertex_count, limits, name="LABM")
    stored = decode_labels(
        bytes(data[LABEL_HEAD_SIZE:]),
        head.piece_count,
        graph(),
        chunk="LABM",
        offset=chunk.header.offset + chunk.header.header_size + LABEL_HEAD_SIZE,
    )
    return LabelRecord.from_stored(head, stored, "LABM")
