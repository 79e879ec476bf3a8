"""The container and chunk records: build, parse, equal, size; framing errors by cause.

Construct-style: every record is built, parsed back, compared field by field, and its payload
size checked against the layout (fixed records) or against "one byte more or less fails".
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

import rtcodec
from rtcodec.errors import (
    ChecksumError,
    CorruptDataError,
    LimitExceededError,
    RtbFormatError,
    TruncatedError,
    UnsupportedVersionError,
)
from rtcodec.format.chunks import (
    EndRecord,
    FrameIndex,
    LabelRecord,
    MeshRecord,
    MetadataRecord,
    SmallTable,
    StreamHeader,
    TransformTable,
)
from rtcodec.format.constants import (
    CHUNK_HEADER_SIZE,
    CODEC_RAW,
    CODEC_ZSTD,
    FILE_HEADER_SIZE,
    LABEL_TAGS,
    MAGIC,
    MESH_CODEC_RAW,
    TAG_END,
    TAG_FIDX,
    TAG_META,
)
from rtcodec.format.framing import (
    ChunkParser,
    build_chunk,
    build_file_header,
    chunk_crc32,
    parse_file_header,
    read_chunk_at,
)
from rtcodec.format.limits import DEFAULT_LIMITS, Limits
from rtcodec.stream.table_choice import block_frame_count_for, chosen_transform_table

VECTOR = Path(__file__).resolve().parent.parent / "spec" / "vectors" / "two-windows.rtb"


def _fails_with_other_length(payload: bytes, parse) -> None:
    """A payload one byte shorter or longer (or empty) does not parse."""
    for damaged in (payload[:-1], payload + b"\x00", b""):
        with pytest.raises(RtbFormatError):
            parse(damaged)


# --- records ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "header",
    [
        StreamHeader(vertex_count=3, face_count=1, frame_count=1, fps=30.0, tol=0.0, metric="max"),
        StreamHeader(
            vertex_count=1 << 20,
            face_count=0,
            frame_count=None,
            fps=23.976,
            tol=0.5,
            metric="l2",
            vertex_order=1,
            sigma=2,
            tau=7,
            base_frame_index=4,
        ),
    ],
)
def test_head_round_trip(header):
    payload = header.to_payload()
    assert len(payload) == 36  # 3 u32, 2 f64, 4 u8, 1 u32
    assert StreamHeader.from_payload(payload, DEFAULT_LIMITS) == header
    _fails_with_other_length(payload, lambda d: StreamHeader.from_payload(d, DEFAULT_LIMITS))


@pytest.mark.parametrize(
    "changes, error",
    [
        ({"vertex_count": 0}, CorruptDataError),
        ({"fps": 0.0}, CorruptDataError),
        ({"fps": float("nan")}, CorruptDataError),
        ({"tol": -1.0}, CorruptDataError),
        ({"tol": float("inf")}, CorruptDataError),
        ({"vertex_order": 2}, UnsupportedVersionError),
        ({"base_frame_index": 5}, CorruptDataError),  # frame_count 5
        ({"vertex_count": (1 << 24) + 1}, LimitExceededError),
        ({"frame_count": (1 << 20) + 1}, LimitExceededError),
        ({"frame_count": 1 << 20, "vertex_count": 342}, LimitExceededError),  # output 4.0 GiB + 16 MiB
    ],
)
def test_head_rejects_bad_fields(changes, error):
    fields = {"vertex_count": 3, "face_count": 1, "frame_count": 5, "fps": 30.0, "tol": 0.1, "metric": "max"}
    fields.update(changes)
    with pytest.raises(error):
        StreamHeader.from_payload(StreamHeader(**fields).to_payload(), DEFAULT_LIMITS)


def test_head_unknown_metric_code():
    payload = bytearray(
        StreamHeader(vertex_count=3, face_count=1, frame_count=1, fps=30.0, tol=0.1, metric="max").to_payload()
    )
    payload[28] = 7  # metric byte
    with pytest.raises(UnsupportedVersionError):
        StreamHeader.from_payload(bytes(payload), DEFAULT_LIMITS)


def test_mesh_raw_round_trip():
    rng = np.random.default_rng(0)
    positions = rng.normal(size=(5, 3)).astype(np.float32).astype(np.float64)
    faces = np.array([[0, 1, 2], [2, 3, 4]], dtype=np.int32)
    record = MeshRecord(MESH_CODEC_RAW, MeshRecord.raw_body(positions, faces))
    payload = record.to_payload()
    assert len(payload) == 1 + 5 * 12 + 2 * 12
    parsed = MeshRecord.from_payload(payload)
    assert parsed == record
    got_positions, got_faces = MeshRecord.parse_raw_body(parsed.body, 5, 2)
    np.testing.assert_array_equal(got_positions, positions)
    np.testing.assert_array_equal(got_faces, faces)
    for damaged in (parsed.body[:-1], parsed.body + b"\x00"):
        with pytest.raises(CorruptDataError):
            MeshRecord.parse_raw_body(damaged, 5, 2)
    with pytest.raises(CorruptDataError):  # face index 4 out of range for 4 vertices
        MeshRecord.parse_raw_body(MeshRecord.raw_body(positions[:4], faces), 4, 2)
    with pytest.raises(UnsupportedVersionError):
        MeshRecord.from_payload(b"\x09" + parsed.body)
    nan_positions = positions.copy()
    nan_positions[1, 2] = np.nan
    with pytest.raises(CorruptDataError):
        MeshRecord.parse_raw_body(MeshRecord.raw_body(nan_positions, faces), 5, 2)


def test_metadata_round_trip():
    record = MetadataRecord({"name": "walk", "units": "m", "nested": {"a": [1, 2.5, None]}})
    payload = record.to_payload()
    assert MetadataRecord.from_payload(payload, DEFAULT_LIMITS) == record
    for bad in (b"\xff\xfe", b"[1, 2]", b"{", b"[" * 100000):
        with pytest.raises(CorruptDataError):
            MetadataRecord.from_payload(bad, DEFAULT_LIMITS)
    with pytest.raises(LimitExceededError):
        MetadataRecord.from_payload(payload, Limits(max_metadata_size=len(payload) - 1))


def _label(first_frame=3, frame_count=4):
    labels = np.array([0, 0, -1, 1, 1, 2, -1, 2], dtype=np.int32)
    return LabelRecord(first_frame, frame_count, labels, piece_count=3)


def test_label_round_trip():
    record = _label()
    payload = record.to_payload()
    assert len(payload) == 16 + 1 + 8  # fixed fields, width byte, 8 labels at 1 byte
    parsed = LabelRecord.from_payload(payload, 8, DEFAULT_LIMITS)
    assert (parsed.first_frame, parsed.frame_count, parsed.piece_count, parsed.small_count) == (3, 4, 3, 2)
    np.testing.assert_array_equal(parsed.labels, record.labels)
    _fails_with_other_length(payload, lambda d: LabelRecord.from_payload(d, 8, DEFAULT_LIMITS))


@pytest.mark.parametrize(
    "labels, piece_count",
    [
        (np.array([0, 0, 1, 3]), 3),  # label past piece_count
        (np.array([0, 0, 2, 2]), 3),  # piece 1 unused
    ],
)
def test_label_rejects_inconsistent_labels(labels, piece_count):
    record = LabelRecord(0, 2, labels.astype(np.int32), piece_count=piece_count)
    with pytest.raises(CorruptDataError):
        LabelRecord.from_payload(record.to_payload(), 4, DEFAULT_LIMITS)


def test_label_window_end_is_checked_against_the_output_limit():
    record = LabelRecord(1000, 24, np.zeros(4, np.int32), piece_count=1)
    LabelRecord.from_payload(record.to_payload(), 4, Limits(max_output_size=1024 * 4 * 12))
    with pytest.raises(LimitExceededError, match="decoded output"):
        LabelRecord.from_payload(record.to_payload(), 4, Limits(max_output_size=1024 * 4 * 12 - 1))


def test_label_small_count_must_match():
    payload = bytearray(_label().to_payload())
    payload[12] = 3  # small_count field: the labels hold 2
    with pytest.raises(CorruptDataError):
        LabelRecord.from_payload(bytes(payload), 8, DEFAULT_LIMITS)


def _table(order: int = 0) -> TransformTable:
    """Order 0: the encoder's choice (:func:`~rtcodec.stream.table_choice.chosen_transform_table`)."""
    rng = np.random.default_rng(1)
    mask = np.array([[False, True, False, True], [False, False, False, False]])
    key_count = 2 + int(mask.sum())
    fields = dict(
        translation_step=1e-3,
        rotation_steps=np.array([1e-4, 2e-4]),
        change_mask=mask,
        rotation_ints=rng.integers(-5000, 5000, size=(key_count, 3)),
        translation_ints=rng.integers(-(1 << 40), 1 << 40, size=(key_count, 3)),
    )
    if not order:
        return chosen_transform_table(*fields.values())[0]
    return TransformTable(**fields, predictor_order=order, block_frame_count=block_frame_count_for(2))


@pytest.mark.parametrize("order", [0, 1, 2])
def test_transform_table_round_trip(order):
    table = _table(order)
    payload = table.to_payload()
    parsed = TransformTable.from_payload(payload, 2, 5)
    assert parsed.translation_step == table.translation_step
    np.testing.assert_array_equal(parsed.rotation_steps, table.rotation_steps)
    np.testing.assert_array_equal(parsed.change_mask, table.change_mask)
    np.testing.assert_array_equal(parsed.rotation_ints, table.rotation_ints)
    np.testing.assert_array_equal(parsed.translation_ints, table.translation_ints)
    if order:
        assert parsed.predictor_order == order
    _fails_with_other_length(payload, lambda d: TransformTable.from_payload(d, 2, 5))
    with pytest.raises(CorruptDataError):  # LABL says 3 pieces
        TransformTable.from_payload(payload, 3, 5)


def test_transform_table_without_pieces():
    table = TransformTable(
        1.0,
        np.zeros(0),
        np.zeros((0, 3), dtype=bool),
        np.zeros((0, 3), dtype=np.int64),
        np.zeros((0, 3), dtype=np.int64),
        1,
        16,
    )
    parsed = TransformTable.from_payload(table.to_payload(), 0, 4)
    assert parsed.piece_count == 0 and parsed.key_count == 0


@pytest.mark.parametrize(
    "coding, step, references", [(0, 0.001, [1, -1, 0]), (1, 0.0, [-1, -1, -1]), (2, 0.001, [1, -1, 0])]
)
def test_small_table_round_trip(coding, step, references):
    rng = np.random.default_rng(2)
    ints = rng.integers(-300, 300, size=(4, 3, 3))
    ints[2] += 1 << 33  # one wide frame
    table = SmallTable(coding, step, np.array(references, dtype=np.int32), ints)
    payload = table.to_payload()
    parsed = SmallTable.from_payload(payload, 3, 4, 2)
    assert (parsed.coding, parsed.step) == (coding, step)
    np.testing.assert_array_equal(parsed.references, references)
    np.testing.assert_array_equal(parsed.ints, ints)
    _fails_with_other_length(payload, lambda d: SmallTable.from_payload(d, 3, 4, 2))
    with pytest.raises(CorruptDataError):  # shape differs from LABL
        SmallTable.from_payload(payload, 2, 4, 2)
    if coding == 0:
        with pytest.raises(CorruptDataError):  # reference piece 1 with only 1 piece
            SmallTable.from_payload(payload, 3, 4, 1)


def test_small_table_rows_are_a_changed_bitmap_then_varints():
    """spec 4.6: a held small vertex costs one bit; the changed ones' deltas are component-major."""
    import struct

    ints = np.array([[[1, 0, 0], [0, 0, 0], [0, -1, 2]], [[1, 0, 0], [0, 0, 0], [0, -1, 5]]])
    payload = SmallTable(0, 0.5, np.array([-1, 0, -1], dtype=np.int32), ints).to_payload()
    head = struct.pack("<BIId", 0, 3, 2, 0.5) + bytes([1, 0, 1, 0])  # references: width 1, stored ref + 1
    head += bytes([1, 0, 0, 0]) + bytes([1, 0, 0, 0])  # no second references, no blend weights
    row0 = bytes([0b101]) + bytes([2, 0]) + bytes([0, 1]) + bytes([0, 4])  # vertices 0, 2: x, y, z zigzag
    row1 = bytes([0b100]) + bytes([0, 0, 6])  # vertex 2: z delta 3
    assert payload == head + row0 + row1
    np.testing.assert_array_equal(SmallTable.from_payload(payload, 3, 2, 1).ints, ints)


def _sections_payload(
    predictors: bytes, bitmaps: bytes, deltas: bytes, small_count: int, frame_count: int, step: float = 0.5
) -> bytes:
    """A SMAL coding 2 payload built by hand (spec 4.6.1) from the three sections' decoded bytes."""
    import struct

    import zstandard

    frames = [
        zstandard.ZstdCompressor(write_content_size=True).compress(part) for part in (predictors, bitmaps, deltas)
    ]
    return (
        struct.pack("<BIId", 2, small_count, frame_count, step)
        + struct.pack("<III", *map(len, frames))
        + b"".join(frames)
    )


_SECTIONS_EXAMPLE = dict(  # the values of the bitmap-then-varints example above
    predictors=bytes([1, 0, 1, 0]) + bytes([1, 0, 0, 0]) + bytes([1, 0, 0, 0]),
    bitmaps=bytes([0b101, 0b100]),
    deltas=bytes([2, 0, 0, 1, 0, 4]) + bytes([0, 0, 6]),
)


def test_small_table_sections_hold_the_same_rows_in_three_zstd_frames():
    """spec 4.6.1: coding 2 is coding 0's predictors, bitmaps and deltas, each kind in its own zstd frame."""
    ints = np.array([[[1, 0, 0], [0, 0, 0], [0, -1, 2]], [[1, 0, 0], [0, 0, 0], [0, -1, 5]]])
    by_hand = _sections_payload(**_SECTIONS_EXAMPLE, small_count=3, frame_count=2)
    parsed = SmallTable.from_payload(by_hand, 3, 2, 1)
    assert parsed.coding == 2
    np.testing.assert_array_equal(parsed.ints, ints)
    np.testing.assert_array_equal(parsed.references, [-1, 0, -1])
    written = SmallTable(2, 0.5, np.array([-1, 0, -1], dtype=np.int32), ints).to_payload()
    np.testing.assert_array_equal(SmallTable.from_payload(written, 3, 2, 1).ints, ints)


@pytest.mark.parametrize(
    "damage",
    ["bitmaps short", "bitmaps long", "deltas left over", "deltas short", "predictors short", "sizes", "not zstd"],
)
def test_small_table_sections_are_checked(damage):
    parts = dict(_SECTIONS_EXAMPLE)
    if damage == "bitmaps short":
        parts["bitmaps"] = parts["bitmaps"][:1]
    elif damage == "bitmaps long":
        parts["bitmaps"] += b"\x00"
    elif damage == "deltas left over":
        parts["deltas"] += b"\x00"
    elif damage == "deltas short":
        parts["deltas"] = parts["deltas"][:-1]
    elif damage == "predictors short":
        parts["predictors"] = parts["predictors"][:-1]
    payload = _sections_payload(**parts, small_count=3, frame_count=2)
    if damage == "sizes":
        payload = payload[:17] + (int.from_bytes(payload[17:21], "little") + 1).to_bytes(4, "little") + payload[21:]
    elif damage == "not zstd":
        payload = payload[:29] + b"\x00" * (len(payload) - 29)
    with pytest.raises(CorruptDataError):
        SmallTable.from_payload(payload, 3, 2, 1)


def test_exact_small_vertices_have_no_reference_piece():
    table = SmallTable(1, 0.0, np.array([0, -1], dtype=np.int32), np.zeros((2, 2, 3), dtype=np.int64))
    with pytest.raises(CorruptDataError):
        SmallTable.from_payload(table.to_payload(), 2, 2, 1)


def test_frame_index_round_trip():
    index = FrameIndex.build([0, 4, 8], [4, 4, 2], [100, 400, 900])
    payload = index.to_payload()
    assert len(payload) == 4 + 3 * 16
    parsed = FrameIndex.from_payload(payload, 10, 1000)
    np.testing.assert_array_equal(parsed.entries, index.entries)
    _fails_with_other_length(payload, lambda d: FrameIndex.from_payload(d, 10, 1000))
    for frame_count, file_size in ((11, 1000), (10, 900)):  # frames not tiled; offset past the file
        with pytest.raises(CorruptDataError):
            FrameIndex.from_payload(payload, frame_count, file_size)


def test_end_round_trip():
    record = EndRecord(frame_count=10, window_count=3, frame_index_offset=1234)
    payload = record.to_payload()
    assert len(payload) == 16
    assert EndRecord.from_payload(payload) == record
    _fails_with_other_length(payload, EndRecord.from_payload)


# --- framing -------------------------------------------------------------------------


def test_file_header_round_trip():
    header = build_file_header()
    assert header == MAGIC + b"\x01\x00\x08\x00" and len(header) == FILE_HEADER_SIZE
    assert parse_file_header(header) == (1, 8)
    assert parse_file_header(build_file_header(1, 9)) == (1, 9)
    with pytest.raises(UnsupportedVersionError):
        parse_file_header(build_file_header(2, 0))
    with pytest.raises(TruncatedError):
        parse_file_header(header[:7])
    with pytest.raises(RtbFormatError):
        parse_file_header(b"PK\x03\x04" + header[4:])


@pytest.mark.parametrize("payload, codec", [(b"abc", CODEC_RAW), (bytes(1000), CODEC_ZSTD)])
def test_chunk_round_trip(payload, codec):
    chunk_bytes = build_chunk(b"TEST", payload, critical=False)
    parser = ChunkParser()
    parser.feed(build_file_header() + chunk_bytes)
    chunk = parser.next_chunk()
    assert chunk.header.codec == codec and chunk.header.header_size == CHUNK_HEADER_SIZE
    assert chunk.header.total_size == len(chunk_bytes)
    assert chunk.header.decoded_size == len(payload) and not chunk.header.critical
    assert chunk.data() == payload
    reader = chunk.reader()
    assert reader.read_exact(len(payload) // 2) + reader.read_exact(len(payload) - len(payload) // 2) == payload
    reader.close()
    assert read_chunk_at(io.BytesIO(build_file_header() + chunk_bytes), FILE_HEADER_SIZE).data() == payload


def _rebuild_with(tag: bytes, payload: bytes, *, critical: bool, insert_before: bytes = TAG_FIDX) -> bytes:
    """The two-windows vector with one more chunk before its FIDX (offsets in FIDX/END patched)."""
    data = VECTOR.read_bytes()
    extra = build_chunk(tag, payload, critical=critical)
    parser = ChunkParser()
    parser.feed(data)
    out = bytearray(data[:FILE_HEADER_SIZE])
    labels, index, inserted = [], None, False
    while (chunk := parser.next_chunk()) is not None:
        if chunk.tag == insert_before:
            out += extra
            inserted = True
        if chunk.tag in LABEL_TAGS:
            labels.append(len(out))
        if chunk.tag == TAG_FIDX:
            old = FrameIndex.from_payload(chunk.data(), 8, None)
            index = len(out)
            out += build_chunk(
                TAG_FIDX,
                FrameIndex.build(old.entries["first_frame"], old.entries["frame_count"], labels).to_payload(),
                critical=False,
            )
        elif chunk.tag == TAG_END:
            end = EndRecord.from_payload(chunk.data())
            out += build_chunk(
                TAG_END,
                EndRecord(end.frame_count, end.window_count, index).to_payload(),
                critical=True,
                zstd_level=None,
            )
        else:
            out += data[chunk.header.offset : chunk.header.offset + chunk.header.total_size]
    assert inserted, f"no {insert_before!r} chunk in the vector"
    return bytes(out)


def test_unknown_ancillary_chunk_is_skipped():
    expected = rtcodec.decode(VECTOR.read_bytes(), smooth=False).vertices
    for before in (b"MESH", b"LABM", TAG_FIDX, TAG_END):
        data = _rebuild_with(b"zzZZ", b"private data", critical=False, insert_before=before)
        np.testing.assert_array_equal(rtcodec.decode(data, smooth=False).vertices, expected)


def test_unknown_ancillary_chunk_inside_a_window_group_is_out_of_order():
    """spec 3.1: ancillary chunks may appear anywhere after HEAD except between a window's label chunk, RTTC and
    SMAL."""
    data = _rebuild_with(b"zzZZ", b"private data", critical=False, insert_before=b"RTTC")
    with pytest.raises(CorruptDataError, match="out of order"):
        rtcodec.decode(data)
    with rtcodec.open(io.BytesIO(_rebuild_with(b"zzZZ", b"x" * 100, critical=False))) as reader:
        np.testing.assert_array_equal(
            np.stack([reader.frame(i) for i in range(len(reader))]), rtcodec.decode(VECTOR.read_bytes()).vertices
        )


@pytest.mark.parametrize("before", [b"MESH", b"LABM", TAG_FIDX, TAG_END])
def test_unknown_critical_chunk_is_unsupported(before):
    data = _rebuild_with(b"ZZZZ", b"must understand", critical=True, insert_before=before)
    with pytest.raises(UnsupportedVersionError):
        rtcodec.decode(data)


def test_major_version_2_is_unsupported():
    data = bytearray(VECTOR.read_bytes())
    data[8:10] = (2).to_bytes(2, "little")
    with pytest.raises(UnsupportedVersionError):
        rtcodec.decode(bytes(data))
    with pytest.raises(UnsupportedVersionError):
        rtcodec.open(io.BytesIO(bytes(data)))


def test_minor_version_is_accepted():
    data = bytearray(VECTOR.read_bytes())
    data[10:12] = (9).to_bytes(2, "little")
    np.testing.assert_array_equal(
        rtcodec.decode(bytes(data), smooth=False).vertices, rtcodec.decode(VECTOR.read_bytes(), smooth=False).vertices
    )


def _first_chunk_with_header(data: bytes, tag: bytes):
    parser = ChunkParser()
    parser.feed(data)
    while (chunk := parser.next_chunk()) is not None:
        if chunk.tag == tag:
            return chunk
    raise LookupError(tag)


def _refresh_crc(data: bytearray, offset: int) -> None:
    header_size = int.from_bytes(data[offset + 4 : offset + 6], "little")
    payload_size = int.from_bytes(data[offset + 8 : offset + 16], "little")
    crc = chunk_crc32(
        bytes(data[offset : offset + 24]),
        bytes(data[offset + CHUNK_HEADER_SIZE : offset + header_size]),
        bytes(data[offset + header_size : offset + header_size + payload_size]),
    )
    data[offset + 24 : offset + 28] = crc.to_bytes(4, "little")


def test_crc_mismatch_is_a_checksum_error():
    data = bytearray(VECTOR.read_bytes())
    mesh = _first_chunk_with_header(bytes(data), b"MESH")
    data[mesh.header.offset + CHUNK_HEADER_SIZE + 5] ^= 0x40
    with pytest.raises(ChecksumError, match="MESH"):
        rtcodec.decode(bytes(data))
    with pytest.raises(ChecksumError):
        rtcodec.open(io.BytesIO(bytes(data)))


def test_bad_zstd_content_size_is_corrupt_data():
    data = bytearray(VECTOR.read_bytes())
    mesh = _first_chunk_with_header(bytes(data), b"MESH")
    assert mesh.header.codec == CODEC_ZSTD
    # declare one byte more than the zstd frame's content size, CRC repaired
    offset = mesh.header.offset
    data[offset + 16 : offset + 24] = (mesh.header.decoded_size + 1).to_bytes(8, "little")
    _refresh_crc(data, offset)
    with pytest.raises(CorruptDataError, match="content size"):
        rtcodec.decode(bytes(data))


def test_raw_chunk_sizes_must_agree():
    data = bytearray(VECTOR.read_bytes())
    meta = _first_chunk_with_header(bytes(data), TAG_META)
    assert meta.header.codec == CODEC_RAW
    offset = meta.header.offset
    data[offset + 16 : offset + 24] = (meta.header.payload_size + 1).to_bytes(8, "little")
    _refresh_crc(data, offset)
    with pytest.raises(CorruptDataError, match="raw chunk sizes"):
        rtcodec.decode(bytes(data))


@pytest.mark.parametrize(
    "field_offset, value, error",
    [(6, 0x02, UnsupportedVersionError), (7, 0x05, UnsupportedVersionError), (4, 27, CorruptDataError)],
)
def test_bad_chunk_header_fields(field_offset, value, error):
    data = bytearray(VECTOR.read_bytes())
    meta = _first_chunk_with_header(bytes(data), TAG_META)
    data[meta.header.offset + field_offset] = value  # flags bit 1 / codec 5 / header_size 27
    _refresh_crc(data, meta.header.offset)
    with pytest.raises(error):
        rtcodec.decode(bytes(data))


def test_header_extension_bytes_are_skipped_and_checksummed():
    """header_size > 28: the extension is covered by the CRC and otherwise ignored."""
    data = VECTOR.read_bytes()
    meta = _first_chunk_with_header(data, TAG_META)
    offset, end = meta.header.offset, meta.header.offset + meta.header.total_size
    header = bytearray(data[offset : offset + CHUNK_HEADER_SIZE])
    header[4:6] = (CHUNK_HEADER_SIZE + 4).to_bytes(2, "little")
    chunk = bytearray(bytes(header) + b"EXT!" + data[offset + CHUNK_HEADER_SIZE : end])
    _refresh_crc(chunk, 0)
    # inserting before FIDX shifts FIDX/END offsets: put it where the reader is not involved
    stream = data[:offset] + bytes(chunk) + data[end:]
    decoded = rtcodec.Decoder(smooth=False)
    decoded.feed(stream)
    frames = list(decoded)
    decoded.close()
    np.testing.assert_array_equal(np.stack(frames), rtcodec.decode(data, smooth=False).vertices)
    damaged = bytearray(stream)
    damaged[offset + CHUNK_HEADER_SIZE + 1] ^= 1
    with pytest.raises(ChecksumError):
        rtcodec.decode(bytes(damaged))
