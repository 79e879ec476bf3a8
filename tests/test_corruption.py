"""Damaged .rtb streams fail with the right error and never allocate what they merely declare.

Truncations and single-bit flips of the golden vectors (spec/vectors/), absurd declared sizes
(checked with tracemalloc), trailing bytes, short reads, and random feed splits.

Sweeps: the smallest vector is cut at every byte and has every bit flipped. The others are cut and
flipped (bit ``offset % 8``) at :func:`sweep_offsets`: every byte of the file header and of each
chunk header, the bytes around each chunk boundary and the file's end, and every
:data:`PAYLOAD_STRIDE`-th payload byte (a payload's bytes are all checked by the same size check
and CRC-32, wherever the cut or flip falls). ``RTCODEC_EXHAUSTIVE=1`` cuts every vector at every
byte and flips every bit. The sweeps are marked ``slow`` except over the smallest vector, so
``pytest -m "not slow"`` still sweeps one vector.
"""

from __future__ import annotations

import io
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import rtcodec
from rtcodec.errors import (
    CorruptDataError,
    LimitExceededError,
    RtbFormatError,
    TruncatedError,
)
from rtcodec.format.chunks import EndRecord, StreamHeader
from rtcodec.format.constants import (
    CHUNK_HEADER_SIZE,
    TAG_END,
    TAG_FIDX,
    TAG_HEAD,
)
from rtcodec.format.framing import ChunkParser, build_chunk, chunk_crc32
from rtcodec.format.limits import Limits
from rtcodec.stream.inspect import inspect

VECTOR_DIR = Path(__file__).resolve().parent.parent / "spec" / "vectors"
VECTOR_PATHS = sorted(VECTOR_DIR.glob("*.rtb"))
SMALLEST = min(VECTOR_PATHS, key=lambda p: p.stat().st_size)
EXHAUSTIVE = os.environ.get("RTCODEC_EXHAUSTIVE") == "1"
MINOR_VERSION_OFFSETS = {10, 11}  # the only bytes no checksum covers whose value a v1 reader ignores
SMALL_PEAK_SIZE = 4 << 20  # bytes: a few MiB of Python/numpy allocations at most
PAYLOAD_STRIDE = 5


def _ids(path: Path) -> str:
    return path.stem


@pytest.fixture(params=VECTOR_PATHS, ids=_ids)
def vector(request) -> tuple[bytes, rtcodec.Animation]:
    data = request.param.read_bytes()
    return data, rtcodec.decode(data, smooth=False)


@pytest.fixture(
    params=[pytest.param(p, id=_ids(p), marks=() if p == SMALLEST else pytest.mark.slow) for p in VECTOR_PATHS]
)
def swept_vector(request) -> tuple[bytes, rtcodec.Animation]:
    """:func:`vector` for the sweeps (a decode per byte): slow but over the smallest vector."""
    data = request.param.read_bytes()
    return data, rtcodec.decode(data, smooth=False)


def _chunks(data: bytes) -> list[tuple[int, object]]:
    """``(offset, chunk)`` of every chunk of a valid stream."""
    parser = ChunkParser()
    parser.feed(data)
    out = []
    while (chunk := parser.next_chunk()) is not None:
        out.append((chunk.header.offset, chunk))
    return out


def _replace_chunk(data: bytes, tag: bytes, new_chunk: bytes) -> bytes:
    for offset, chunk in _chunks(data):
        if chunk.tag == tag:
            return data[:offset] + new_chunk + data[offset + chunk.header.total_size :]
    raise LookupError(tag)


def sweep_offsets(data: bytes) -> list[int]:
    """The byte offsets a sweep cuts or flips (module docstring): all of them for the smallest
    vector or with ``RTCODEC_EXHAUSTIVE=1``."""
    if EXHAUSTIVE or len(data) == SMALLEST.stat().st_size:
        return list(range(len(data)))
    offsets = set(range(0, len(data), PAYLOAD_STRIDE)) | set(range(12)) | set(range(len(data) - 8, len(data)))
    for offset, chunk in _chunks(data):
        offsets |= set(range(max(0, offset - 4), offset + chunk.header.header_size + 4))
    return sorted(offsets)


def test_sweep_offsets_cover_every_header_byte():
    data = (VECTOR_DIR / "two-windows.rtb").read_bytes()
    offsets = set(sweep_offsets(data))
    assert len(offsets) < len(data) and set(range(12)) <= offsets
    for offset, chunk in _chunks(data):
        assert set(range(offset, offset + chunk.header.header_size)) <= offsets


# --- truncation ------------------------------------------------------------------


def test_truncations_fail_in_decode(swept_vector):
    data, _ = swept_vector
    for size in sweep_offsets(data):
        with pytest.raises(TruncatedError):
            rtcodec.decode(data[:size])


def test_truncations_fail_in_the_reader(swept_vector):
    """Reader on a truncated file: TruncatedError, raised by open() when the cut falls in HEAD or
    MESH, else by iteration (at the cut) and by ``frame(i)`` (no END chunk at the tail)."""
    data, _ = swept_vector
    for size in sweep_offsets(data):
        source = io.BytesIO(data[:size])
        try:
            reader = rtcodec.open(source, smooth=False)
        except TruncatedError:
            continue
        with reader:
            with pytest.raises(TruncatedError):
                list(reader)
            with pytest.raises(TruncatedError):
                reader.frame(0)


# --- bit flips -------------------------------------------------------------------------


def _flip_outcomes(data: bytes, original: rtcodec.Animation, flips) -> set[int]:
    """Decode every flipped copy; return the byte offsets whose flip decoded (to the original)."""
    decoded_offsets = set()
    for offset, bit in flips:
        damaged = bytearray(data)
        damaged[offset] ^= 1 << bit
        try:
            result = rtcodec.decode(bytes(damaged), smooth=False)
        except RtbFormatError:
            continue
        np.testing.assert_array_equal(result.vertices, original.vertices, err_msg=f"flip at byte {offset} bit {bit}")
        np.testing.assert_array_equal(result.faces, original.faces)
        assert result.metadata == original.metadata
        decoded_offsets.add(offset)
    return decoded_offsets


def test_bit_flips_fail_or_decode_to_the_original(swept_vector):
    data, original = swept_vector
    if EXHAUSTIVE:
        flips = [(offset, bit) for offset in range(len(data)) for bit in range(8)]
    else:
        flips = [(offset, offset % 8) for offset in sweep_offsets(data)]
    assert _flip_outcomes(data, original, flips) <= MINOR_VERSION_OFFSETS


def test_every_bit_flip_of_the_smallest_vector():
    data = SMALLEST.read_bytes()
    original = rtcodec.decode(data, smooth=False)
    flips = [(offset, bit) for offset in range(len(data)) for bit in range(8)]
    # the 16 minor-version bits decode (a v1 reader accepts any minor); every other flip fails
    assert _flip_outcomes(data, original, flips) == MINOR_VERSION_OFFSETS


def test_flipped_crc_is_a_checksum_error(vector):
    from rtcodec.errors import ChecksumError

    data, _ = vector
    for offset, _chunk in _chunks(data):
        damaged = bytearray(data)
        damaged[offset + 24] ^= 0x01
        with pytest.raises(ChecksumError):
            rtcodec.decode(bytes(damaged))


# --- declared sizes ------------------------------------------------------------------


def _peak_size(function) -> tuple[int, BaseException | None]:
    """Peak bytes traced while ``function()`` runs, and what it raised."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    error = None
    try:
        function()
    except BaseException as exc:  # noqa: BLE001 - returned to the caller to assert on
        error = exc
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak, error


def _with_head(data: bytes, **changes) -> bytes:
    header = rtcodec.Reader(io.BytesIO(data)).info.header
    fields = {name: getattr(header, name) for name in StreamHeader.__dataclass_fields__}
    fields.update(changes)
    head = build_chunk(TAG_HEAD, StreamHeader(**fields).to_payload(), critical=True, zstd_level=None)
    return _replace_chunk(data, TAG_HEAD, head)


HUGE_LIMITS = Limits(
    max_vertex_count=1 << 32,
    max_face_count=1 << 32,
    max_chunk_size=1 << 41,
    max_total_decoded_size=1 << 42,
    max_output_size=1 << 50,
)


@pytest.mark.parametrize("name", ["two-bodies-rigid", "valence-mesh"])
def test_two_to_the_31_vertices_is_rejected_before_allocating(name):
    data = _with_head((VECTOR_DIR / f"{name}.rtb").read_bytes(), vertex_count=1 << 31)
    peak, error = _peak_size(lambda: rtcodec.decode(data))
    assert isinstance(error, LimitExceededError) and "max_vertex_count" in str(error)
    assert peak < SMALL_PEAK_SIZE
    # with limits that admit it, the MESH chunk (far too small for 2^31 vertices) is the error
    peak, error = _peak_size(lambda: rtcodec.decode(data, limits=HUGE_LIMITS))
    assert isinstance(error, CorruptDataError), error
    assert peak < SMALL_PEAK_SIZE
    peak, error = _peak_size(lambda: rtcodec.open(io.BytesIO(data), limits=HUGE_LIMITS))
    assert isinstance(error, CorruptDataError), error
    assert peak < SMALL_PEAK_SIZE


def _with_payload_size(data: bytes, tag: bytes, payload_size: int) -> bytes:
    for offset, chunk in _chunks(data):
        if chunk.tag == tag:
            damaged = bytearray(data)
            damaged[offset + 8 : offset + 16] = payload_size.to_bytes(8, "little")
            damaged[offset + 16 : offset + 24] = payload_size.to_bytes(8, "little")
            return bytes(damaged)
    raise LookupError(tag)


@pytest.mark.parametrize("tag", [b"MESH", b"LABM", TAG_END])
def test_two_to_the_40_byte_payload_is_rejected_before_allocating(tag, tmp_path):
    data = _with_payload_size((VECTOR_DIR / "two-windows.rtb").read_bytes(), tag, 1 << 40)
    peak, error = _peak_size(lambda: rtcodec.decode(data))
    assert isinstance(error, LimitExceededError) and "max_chunk_size" in str(error)
    assert peak < SMALL_PEAK_SIZE
    # admitted by the limits, the stream simply ends inside that chunk
    peak, error = _peak_size(lambda: rtcodec.decode(data, limits=HUGE_LIMITS))
    assert isinstance(error, TruncatedError), error
    assert peak < SMALL_PEAK_SIZE
    path = tmp_path / "big.rtb"
    path.write_bytes(data)

    def read_file():
        with rtcodec.open(path, limits=HUGE_LIMITS) as reader:
            list(reader)

    peak, error = _peak_size(read_file)
    assert isinstance(error, RtbFormatError), error
    assert peak < SMALL_PEAK_SIZE + len(data)


def test_zstd_bomb_is_stopped_by_the_chunk_limit():
    """1 MiB of zeros compresses to a few dozen bytes; the declared decoded_size is checked first."""
    data = (VECTOR_DIR / "two-windows.rtb").read_bytes()
    bomb = build_chunk(b"META", b"{" + b" " * (1 << 20) + b"}", critical=False)
    assert len(bomb) < 200
    stream = _replace_chunk(data, b"META", bomb)
    peak, error = _peak_size(lambda: rtcodec.decode(stream, limits=Limits(max_chunk_size=1 << 16)))
    assert isinstance(error, LimitExceededError), error
    assert peak < 1 << 19


def test_zstd_frame_without_content_size_is_rejected():
    """spec 3: a zstd frame must declare its content size (python-zstandard would otherwise
    grow its output without a bound known in advance)."""
    import zstandard

    data = (VECTOR_DIR / "two-windows.rtb").read_bytes()
    offset, chunk = next((o, c) for o, c in _chunks(data) if c.tag == b"MESH")
    stored = zstandard.ZstdCompressor(write_content_size=False).compress(chunk.data())
    assert zstandard.get_frame_parameters(stored).content_size == zstandard.CONTENTSIZE_UNKNOWN
    header = bytearray(data[offset : offset + CHUNK_HEADER_SIZE])
    header[8:16] = len(stored).to_bytes(8, "little")
    header[24:28] = chunk_crc32(bytes(header[:24]), b"", stored).to_bytes(4, "little")
    stream = data[:offset] + bytes(header) + stored + data[offset + chunk.header.total_size :]
    with pytest.raises(CorruptDataError, match="content size"):
        rtcodec.decode(stream)


def test_frame_index_with_absurd_count_is_rejected():
    data = (VECTOR_DIR / "two-windows.rtb").read_bytes()
    fidx = build_chunk(TAG_FIDX, (0xFFFFFFFF).to_bytes(4, "little") + bytes(16), critical=False)
    offset = next(o for o, c in _chunks(data) if c.tag == TAG_FIDX)
    stream = _replace_chunk(data, TAG_FIDX, fidx)
    end = EndRecord.from_payload(_chunks(stream)[-1][1].data())
    assert end.frame_index_offset == offset  # same size, so END still points at it
    peak, error = _peak_size(lambda: rtcodec.open(io.BytesIO(stream)))
    assert isinstance(error, CorruptDataError), error
    assert peak < SMALL_PEAK_SIZE


# --- trailing bytes, short reads, feed splits ------------------------------------------------


@pytest.mark.parametrize("extra", [b"\x00", b"\x89RTB", bytes(CHUNK_HEADER_SIZE + 12)])
def test_bytes_after_the_end_chunk_are_an_error(vector, extra):
    data, _ = vector
    with pytest.raises(CorruptDataError, match="after the end chunk"):
        rtcodec.decode(data + extra)
    decoder = rtcodec.Decoder()
    decoder.feed(data + extra)
    with pytest.raises(CorruptDataError):
        list(decoder)
        decoder.close()
    # the reader pumps its first block at open(): small files fail there, larger ones when iterated
    with pytest.raises(CorruptDataError, match="after the end chunk"), rtcodec.open(io.BytesIO(data + extra)) as reader:
        list(reader)


def test_an_end_chunk_with_a_header_extension_is_corrupt_data(vector):
    # spec 4.8: END is the file's last 44 bytes, so its header_size is 28; extensions are
    # skippable in every other chunk (this one's CRC is right, so only the size is wrong)
    import struct

    data, _ = vector
    end = data[-(CHUNK_HEADER_SIZE + 16) :]
    header, extension, body = bytearray(end[:CHUNK_HEADER_SIZE]), bytes(4), end[CHUNK_HEADER_SIZE:]
    struct.pack_into("<H", header, 4, CHUNK_HEADER_SIZE + len(extension))
    struct.pack_into("<I", header, 24, chunk_crc32(bytes(header[:24]), extension, body))
    stream = data[: -len(end)] + bytes(header) + extension + body
    with pytest.raises(CorruptDataError, match="END chunk header_size"):
        rtcodec.decode(stream)
    decoder = rtcodec.Decoder()
    decoder.feed(stream)
    with pytest.raises(CorruptDataError, match="END chunk header_size"):
        list(decoder)
        decoder.close()
    with pytest.raises(CorruptDataError, match="END chunk header_size"):
        inspect(stream)


class ShortReads(io.RawIOBase):
    """A binary file that returns 1..7 bytes per read (seeded), optionally not seekable."""

    def __init__(self, data: bytes, seed: int, seekable: bool = True):
        self._data = data
        self._position = 0
        self._rng = np.random.default_rng(seed)
        self._seekable = seekable

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return self._seekable

    def read(self, size: int = -1) -> bytes:
        count = int(self._rng.integers(1, 8))
        if size is not None and size >= 0:
            count = min(count, size)
        out = self._data[self._position : self._position + count]
        self._position += len(out)
        return out

    def tell(self) -> int:
        if not self._seekable:
            raise io.UnsupportedOperation("tell")
        return self._position

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        if not self._seekable:
            raise io.UnsupportedOperation("seek")
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._position, io.SEEK_END: len(self._data)}[whence]
        self._position = base + offset
        return self._position


def test_reader_over_short_reads(vector):
    data, original = vector
    with rtcodec.open(ShortReads(data, seed=1), smooth=False) as reader:
        np.testing.assert_array_equal(np.stack(list(reader)), original.vertices)
        for i in range(len(reader)):
            np.testing.assert_array_equal(reader.frame(i), original.vertices[i])
    with rtcodec.open(ShortReads(data, seed=2, seekable=False), smooth=False) as reader:
        np.testing.assert_array_equal(np.stack(list(reader)), original.vertices)


def test_reader_over_short_reads_without_frame_index(vector):
    """END with frame_index_offset 0: the reader walks the chunk headers, through short reads too."""
    data, original = vector
    end = EndRecord.from_payload(_chunks(data)[-1][1].data())
    end_chunk = build_chunk(
        TAG_END, EndRecord(end.frame_count, end.window_count, 0).to_payload(), critical=True, zstd_level=None
    )
    stripped = _replace_chunk(data, TAG_END, end_chunk)
    with rtcodec.open(ShortReads(stripped, seed=4), smooth=False) as reader:
        for i in range(len(reader)):
            np.testing.assert_array_equal(reader.frame(i), original.vertices[i])


def test_reader_over_short_reads_of_a_truncated_file(vector):
    data, _ = vector
    with pytest.raises(TruncatedError), rtcodec.open(ShortReads(data[:-1], seed=3, seekable=False)) as reader:
        list(reader)


@pytest.mark.parametrize("smooth", [False, True])
def test_streaming_equals_one_shot_for_random_splits(vector, smooth):
    data, _ = vector
    expected = rtcodec.decode(data, smooth=smooth).vertices
    rng = np.random.default_rng(len(data))
    for _ in range(5):
        cuts = np.sort(rng.choice(np.arange(1, len(data)), size=int(rng.integers(1, 12)), replace=False))
        decoder = rtcodec.Decoder(smooth=smooth)
        frames = []
        for piece in np.split(np.frombuffer(data, dtype=np.uint8), cuts):
            decoder.feed(piece.tobytes())
            frames.extend(decoder)
        decoder.close()
        frames.extend(decoder)
        np.testing.assert_array_equal(np.stack(frames), expected)


# --- values that pass every check but overflow the output ---------------------------------------


def _with_payload(data: bytes, tag: bytes, edit) -> bytes:
    """``data`` with the first ``tag`` chunk's decoded payload replaced by ``edit(payload)``."""
    chunk = next(c for _, c in _chunks(data) if c.tag == tag)
    return _replace_chunk(data, tag, build_chunk(tag, edit(bytearray(chunk.data())), critical=True))


def _set_translation_step(payload: bytearray) -> bytes:
    payload[8:16] = np.float64(1e300).tobytes()  # RTTB and RTTC: piece_count u32, key_count u32, translation_step f64
    return bytes(payload)


def _nan_small_vertex(payload: bytearray) -> bytes:
    from rtcodec.format.chunks import SmallTable

    small_count, frame_count = int.from_bytes(payload[1:5], "little"), int.from_bytes(payload[5:9], "little")
    table = SmallTable.from_payload(bytes(payload), small_count, frame_count, 0)
    ints = table.ints.copy()
    ints[:, 0, 0] = 0x7FC00000  # a float32 NaN bit pattern in the exact coding
    return SmallTable(table.coding, table.step, table.references, ints).to_payload()


@pytest.mark.parametrize(
    "name, tag, edit",
    [
        ("two-bodies-rigid", b"RTTC", _set_translation_step),
        ("v1.1/two-bodies-rigid", b"RTTB", _set_translation_step),
        ("lossless", b"SMAL", _nan_small_vertex),
    ],
)
def test_frames_that_are_not_finite_are_corrupt_data(name, tag, edit):
    """Finite float64 transforms can overflow float32, exact small vertices can be NaN: both are errors."""
    data = _with_payload((VECTOR_DIR / f"{name}.rtb").read_bytes(), tag, edit)
    with pytest.raises(CorruptDataError, match="not finite"):
        rtcodec.decode(data, smooth=False)
    decoder = rtcodec.Decoder(smooth=False)
    decoder.feed(data)
    with pytest.raises(CorruptDataError, match="not finite"):
        list(decoder)
    with pytest.raises(RtbFormatError), rtcodec.open(io.BytesIO(data), smooth=False) as reader:
        reader.frame(len(reader) - 1)


@pytest.mark.parametrize("index_offset", [(1 << 64) - 1, 1 << 63, 5])
def test_end_pointing_outside_the_file_is_corrupt_for_the_reader(index_offset):
    """Found by fuzzing: a u64 frame_index_offset past 2^63 made ``seek`` raise OverflowError.
    decode() skips the ancillary index, so only the reader (which needs it) rejects the stream."""
    data = (VECTOR_DIR / "two-windows.rtb").read_bytes()
    end = EndRecord.from_payload(_chunks(data)[-1][1].data())
    stream = _replace_chunk(
        data,
        TAG_END,
        build_chunk(
            TAG_END,
            EndRecord(end.frame_count, end.window_count, index_offset).to_payload(),
            critical=True,
            zstd_level=None,
        ),
    )
    rtcodec.decode(stream)
    with pytest.raises(CorruptDataError, match="frame_index_offset"):
        rtcodec.open(io.BytesIO(stream))
