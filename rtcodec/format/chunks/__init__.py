"""Chunk records: each chunk's payload as a dataclass, built and parsed both ways.

One module per chunk: :mod:`.head` (HEAD), :mod:`.mesh` (MESH), :mod:`.meta` (META),
:mod:`.time` (TIME), :mod:`.labels` (LABL, LABM), :mod:`.table` (RTTB, RTTC; with
:mod:`.step_codes`, RTTC's rotation step codes), :mod:`.small` (SMAL) and :mod:`.index`
(FIDX, END); :mod:`._fixed` holds the checks they share. This package re-exports their public
names.

``Record.to_payload()`` gives the decoded payload bytes (the framing layer compresses and
checksums them) of the record's fields as they are: records choose nothing, the encoder does
(:mod:`rtcodec.stream`). ``Record.from_payload(data, ...)`` parses and validates, raising
:class:`~rtcodec.errors.RtbFormatError` subclasses that name the chunk and field. Array fields are
numpy arrays. Byte layouts are in spec/rtb-v1.md section 4; the field tables there and the
construct structs here must agree.
"""

from __future__ import annotations

from ...numbers import (
    STEP_CODE_EXPONENT_BIAS,
    decode_rotation_step_codes,
    representable_rotation_steps,
    rotation_step_codes,
    steps_have_codes,
)
from .head import HEAD_LAYOUT, StreamHeader
from .index import END_LAYOUT, END_PAYLOAD_SIZE, EndRecord, FrameIndex
from .labels import LABEL_HEAD_SIZE, LABEL_LAYOUT, LabelHead, LabelRecord
from .mesh import MeshRecord
from .meta import MetadataRecord
from .small import SMAL_LAYOUT, SMAL_SECTIONS_LAYOUT, SMALL_CODINGS, SmallReader, SmallRows, SmallTable
from .table import MAX_REFERENCE_DEPTH, TABLE_LAYOUT, TransformBlock, TransformReader, TransformTable, reference_depths
from .time import TIME_LAYOUT, TimeRecord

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
    "reference_depths",
    "SmallTable",
    "SmallReader",
    "SmallRows",
    "FrameIndex",
    "EndRecord",
    "HEAD_LAYOUT",
    "TIME_LAYOUT",
    "LABEL_LAYOUT",
    "LABEL_HEAD_SIZE",
    "TABLE_LAYOUT",
    "STEP_CODE_EXPONENT_BIAS",
    "MAX_REFERENCE_DEPTH",
    "SMAL_LAYOUT",
    "SMAL_SECTIONS_LAYOUT",
    "SMALL_CODINGS",
    "END_LAYOUT",
    "END_PAYLOAD_SIZE",
]
