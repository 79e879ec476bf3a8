"""rtcodec.stream.inspect.inspect: chunk walk, CRC checks, totals against the encoder's own stats."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

import rtcodec
from rtcodec.errors import (
    ChecksumError,
    CorruptDataError,
    InvalidArgumentError,
    RtbFormatError,
    TruncatedError,
)
from rtcodec.format.constants import VERSION_MAJOR, VERSION_MINOR
from rtcodec.model import Animation
from rtcodec.samples import sample_animation
from rtcodec.stream.inspect import inspect, list_chunks
from rtcodec.stream.table_choice import block_frame_count_for

TOL = 0.004


@pytest.fixture(scope="module")
def encoded():
    """An animation encoded in three windows, with the encoder that wrote it."""
    animation = sample_animation(10, ring_count=14, side_count=8)
    sink = io.BytesIO()
    encoder = rtcodec.encode_to(animation, sink, tol=TOL, window=4)
    return animation, encoder, sink.getvalue()


def test_header_fields(encoded):
    animation, _, data = encoded
    info = inspect(data)
    assert info["format_version"] == f"{VERSION_MAJOR}.{VERSION_MINOR}"
    assert info["vertex_count"] == animation.vertex_count
    assert info["face_count"] == animation.faces.shape[0]
    assert info["frame_count"] == animation.frame_count
    assert info["fps"] == animation.fps
    assert info["tol"] == TOL
    assert info["metric"] == "max"
    assert info["mesh_codec"] == "valence"
    assert info["face_order"] == "input"
    assert info["metadata"]["window"] == 4


@pytest.mark.parametrize(
    "order, mesh_codec, face_order, mesh_version",
    [
        ("vertices", "valence", "coder", 2),
        ("canonical", "valence", "coder", 1),
        ("input", "valence", "input", 2),
        ("input", "raw", "input", None),
    ],
)
def test_face_order_and_base_mesh_version_are_read_from_the_base_mesh_header(
    order, mesh_codec, face_order, mesh_version
):
    animation = sample_animation(3, ring_count=6, side_count=5)
    shuffled = Animation(animation.vertices, animation.faces[::-1].copy(), animation.fps)
    data = rtcodec.encode(shuffled, tol=TOL, order=order, mesh_codec=mesh_codec)
    assert inspect(data)["face_order"] == face_order
    assert inspect(data)["mesh_version"] == mesh_version
    assert (rtcodec.decode(data).faces.tolist() == shuffled.faces.tolist()) == (face_order == "input")


def test_totals_match_encoder_stats(encoded):
    _, encoder, data = encoded
    info = inspect(data)
    windows = encoder.stats.windows
    assert info["window_count"] == len(windows) == 3
    assert info["big_pieces_per_window"] == [w.piece_count for w in windows]
    assert info["small_pieces_per_window"] == [w.small_vertex_count for w in windows]
    assert info["big_pieces"] == sum(w.piece_count for w in windows)
    assert info["small_pieces"] == sum(w.small_vertex_count for w in windows)
    assert info["key_count"] == sum(w.key_count for w in windows)
    cells = sum(w.piece_count * w.frame_count for w in windows)
    assert info["rts_kept_percent"] == pytest.approx(100.0 * info["key_count"] / cells)
    for row, stats in zip(info["windows"], windows, strict=False):
        assert (row["first_frame"], row["frame_count"], row["keys"]) == (
            stats.first_frame,
            stats.frame_count,
            stats.key_count,
        )
        assert row["size"] == stats.label_size + stats.table_size + stats.small_size
        assert row["rts_kept_percent"] == pytest.approx(stats.rts_kept_percent)
        assert row["block_frames"] == block_frame_count_for(row["pieces"])
        assert 0 <= row["referenced_pieces"] < max(row["pieces"], 1)


def test_chunk_table_tiles_the_file(encoded):
    _, encoder, data = encoded
    info = inspect(data)
    assert info["file_bytes"] == len(data) == encoder.stats.total_size
    assert info["file_header_size"] + sum(info["bytes_per_tag"].values()) == len(data)
    offset = info["file_header_size"]
    for chunk in info["chunks"]:
        assert chunk["offset"] == offset
        assert chunk["size"] == chunk["header_size"] + chunk["payload_size"]
        assert chunk["crc_ok"]
        offset += chunk["size"]
    assert offset == len(data)
    tags = [c["tag"] for c in info["chunks"]]
    assert tags[:3] == ["HEAD", "MESH", "META"] and tags[-2:] == ["FIDX", "END "]
    window_tags = [t for t in tags[3:-2] if t != "SMAL"]
    assert window_tags[1::2] == ["RTTC"] * 3 and set(window_tags[::2]) <= {"LABL", "LABM"}
    assert window_tags[::2] == [w.label_tag for w in encoder.stats.windows]
    assert tags.count("SMAL") == sum(1 for w in encoder.stats.windows if w.small_vertex_count)
    assert info["crc_ok"] and info["problems"] == []
    json.dumps(info)  # JSON-serialisable as is


def test_rigid_motion_has_no_small_chunk():
    rest = sample_animation(1, ring_count=6, side_count=5)
    shift = np.array([0.01, 0.0, 0.0], dtype=np.float32)
    moving = Animation(np.stack([rest.vertices[0] + k * shift for k in range(6)]), rest.faces)
    info = inspect(rtcodec.encode(moving, tol=1e-3))
    assert info["small_pieces"] == 0
    assert "SMAL" not in info["bytes_per_tag"]
    assert info["big_pieces"] >= 1


def test_meta_only_with_the_callers_metadata():
    """META holds the caller's metadata plus the encoder's settings; with none it is left out."""
    rest = sample_animation(3, ring_count=6, side_count=5)
    bare = Animation(rest.vertices, rest.faces)
    without = rtcodec.encode(bare, tol=1e-3)
    with_name = rtcodec.encode(bare, tol=1e-3, metadata={"name": "tube"})
    assert "META" not in inspect(without)["bytes_per_tag"] and inspect(without)["metadata"] == {}
    info = inspect(with_name)
    assert info["metadata"]["name"] == "tube" and info["metadata"]["encoder"] == "rtcodec"
    assert len(with_name) == len(without) + info["bytes_per_tag"]["META"]
    np.testing.assert_array_equal(rtcodec.decode(without).vertices, rtcodec.decode(with_name).vertices)


def test_meta_settings_are_the_writing_encoders():
    """A decoded file's settings keys are replaced on re-encoding, and alone write no META."""
    rest = sample_animation(3, ring_count=6, side_count=5)
    bare = Animation(rest.vertices, rest.faces)
    first = rtcodec.decode(rtcodec.encode(bare, tol=1e-3, metadata={"name": "tube"}, segmenter="grow", window=2))
    assert first.metadata["segmenter"] == "grow" and first.metadata["window"] == 2
    again = inspect(rtcodec.encode(first, tol=1e-3, segmenter="paper", window=3))["metadata"]
    assert again == {"name": "tube", "encoder": "rtcodec", "segmenter": "paper", "window": 3}
    settings_only = {key: first.metadata[key] for key in ("encoder", "segmenter", "window")}
    assert "META" not in inspect(rtcodec.encode(bare, tol=1e-3, metadata=settings_only))["bytes_per_tag"]


def test_path_and_file_sources_agree(encoded, tmp_path):
    _, _, data = encoded
    path = tmp_path / "x.rtb"
    path.write_bytes(data)
    expected = inspect(data)
    assert inspect(path) == expected
    assert inspect(str(path)) == expected
    prefixed = io.BytesIO(b"junk before the stream" + data)
    prefixed.seek(len(b"junk before the stream"))
    assert inspect(prefixed) == expected  # offsets are from the stream's start

    class Pipe(io.RawIOBase):
        def __init__(self, payload):
            self._inner = io.BytesIO(payload)

        def readable(self):
            return True

        def readinto(self, buffer):
            block = self._inner.read(min(len(buffer), 97))
            buffer[: len(block)] = block
            return len(block)

    assert inspect(io.BufferedReader(Pipe(data))) == expected


def _payload_middle(info, tag):
    chunk = next(c for c in info["chunks"] if c["tag"] == tag)
    return chunk["offset"] + chunk["header_size"] + chunk["payload_size"] // 2


def test_flipped_payload_byte_is_a_checksum_error(encoded):
    _, _, data = encoded
    info = inspect(data)
    damaged = bytearray(data)
    damaged[_payload_middle(info, "RTTC")] ^= 0x10
    with pytest.raises(ChecksumError, match="RTTC"):
        inspect(bytes(damaged))
    # lenient mode reports a mismatch when the bytes still parse: damage the stored CRC itself
    damaged = bytearray(data)
    rttb = next(c for c in info["chunks"] if c["tag"] == "RTTC")
    damaged[rttb["offset"] + 24] ^= 0x10
    lenient = inspect(bytes(damaged), strict=False)
    bad = [c for c in lenient["chunks"] if not c["crc_ok"]]
    assert [c["tag"] for c in bad] == ["RTTC"]
    assert not lenient["crc_ok"] and len(lenient["problems"]) == 1


def test_every_single_byte_flip_is_caught():
    """Only the minor version (bytes 10-11) may change without an error; all else is covered by magic or CRC."""
    animation = sample_animation(3, ring_count=4, side_count=3)
    data = rtcodec.encode(animation, tol=0.01)
    for position in range(len(data)):
        damaged = bytearray(data)
        damaged[position] ^= 0x01
        if position in (10, 11):
            assert inspect(bytes(damaged))["format_version"] != "1.1"
            continue
        with pytest.raises(RtbFormatError):
            inspect(bytes(damaged))


@pytest.mark.parametrize("cut", [0, 5, 12, 13, 40, -45, -1])
def test_truncation_raises(encoded, cut):
    _, _, data = encoded
    with pytest.raises(RtbFormatError):
        inspect(data[:cut])


def test_truncation_at_chunk_boundary_is_truncated_error(encoded):
    _, _, data = encoded
    end = inspect(data)["chunks"][-1]
    with pytest.raises(TruncatedError, match="end chunk"):
        inspect(data[: end["offset"]])


def test_trailing_bytes_and_wrong_magic(encoded):
    _, _, data = encoded
    with pytest.raises(CorruptDataError, match="after the end chunk"):
        inspect(data + b"\0")
    with pytest.raises(RtbFormatError, match="not an .rtb"):
        inspect(b"PK\x03\x04" + data[4:])


def test_missing_file_and_bad_argument(tmp_path):
    with pytest.raises(rtcodec.InputFileError):
        inspect(tmp_path / "missing.rtb")
    with pytest.raises(InvalidArgumentError):
        inspect(12345)


def test_every_truncation_raises():
    data = rtcodec.encode(sample_animation(3, ring_count=4, side_count=3), tol=0.01)
    for cut in range(len(data)):
        with pytest.raises(RtbFormatError):
            inspect(data[:cut])


def test_list_chunks_survives_a_payload_that_no_longer_parses(encoded):
    _, _, data = encoded
    info = inspect(data)
    label = next(c for c in info["chunks"] if c["tag"] in ("LABL", "LABM"))
    damaged = bytearray(data)
    damaged[label["offset"] + label["header_size"] : label["offset"] + label["size"]] = bytes(label["payload_size"])
    with pytest.raises(ChecksumError):
        inspect(bytes(damaged), strict=False)  # zeroed bytes do not parse: reported as the CRC mismatch
    listing = list_chunks(bytes(damaged))
    assert [c["tag"] for c in listing["chunks"]] == [c["tag"] for c in info["chunks"]]
    assert [c["crc_ok"] for c in listing["chunks"]] == [c["offset"] != label["offset"] for c in info["chunks"]]
    assert len(listing["problems"]) == 1 and "CRC" in listing["problems"][0]
    assert listing["file_bytes"] == len(data)


def test_list_chunks_stops_where_the_framing_breaks(encoded):
    _, _, data = encoded
    listing = list_chunks(data[:-10])
    assert listing["chunks"][-1]["tag"] == "FIDX"
    assert "past the end" in listing["problems"][-1]
    assert list_chunks(b"nonsense")["chunks"] == []
