"""The golden vectors in spec/vectors/ decode to their .npz, every way a stream can be read.

The vectors are written only by ``tools/make_vectors.py``; these tests only read them. Those of
``spec/vectors/v1.0/`` are the version 1.0 writer's (LABL labels), ``v1.1/`` the 1.1 writer's
(RTTB tables), ``v1.2/`` the 1.2 writer's (SMAL coding 0 only), ``v1.3/`` the 1.3 writer's
(base-mesh version 1, walks of version 1), ``v1.4/`` the 1.4 writer's (SMAL coding 2, not 3), ``v1.5/``
the 1.5 writer's (welds in base-mesh version 2's section 8.1), ``v1.6/`` the 1.6 writer's (walks with rank
jumps only), frozen: they decode too.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

import rtcodec

VECTOR_DIR = Path(__file__).resolve().parent.parent / "spec" / "vectors"
VECTOR_PATHS = sorted(VECTOR_DIR.glob("*.rtb"))
V1_0_PATHS = sorted((VECTOR_DIR / "v1.0").glob("*.rtb"))
V1_1_PATHS = sorted((VECTOR_DIR / "v1.1").glob("*.rtb"))
V1_2_PATHS = sorted((VECTOR_DIR / "v1.2").glob("*.rtb"))
V1_3_PATHS = sorted((VECTOR_DIR / "v1.3").glob("*.rtb"))
V1_4_PATHS = sorted((VECTOR_DIR / "v1.4").glob("*.rtb"))
V1_5_PATHS = sorted((VECTOR_DIR / "v1.5").glob("*.rtb"))
V1_6_PATHS = sorted((VECTOR_DIR / "v1.6").glob("*.rtb"))
V1_7_PATHS = sorted((VECTOR_DIR / "v1.7").glob("*.rtb"))
FROZEN_PATHS = V1_0_PATHS + V1_1_PATHS + V1_2_PATHS + V1_3_PATHS + V1_4_PATHS + V1_5_PATHS + V1_6_PATHS + V1_7_PATHS
EXPECTED_NAMES = {
    "single-triangle-static",
    "start-time",
    "two-bodies-rigid",
    "small-vertices",
    "small-vertices-sections",
    "blended-skin",
    "blended-skin-graph",
    "lossless",
    "two-windows",
    "l2",
    "valence-mesh",
    "valence-vertex-order",
    "valence-welds",
    "valence-nearest-faces",
    "valence-nearest-vertices",
    "valence-awkward",
    "valence-awkward-lossless",
    "rttc-blocks",
    "valence-sheet-lossless",
    "valence-canonical",
    "valence-sheet-rescale",
    "valence-face-ints",
    "container-extensions",
    "criticality-swapped",
    "flat-shaded-twins",
    "translation-references",
    "streamed-unknown-count",
}


def _expected(path: Path) -> dict[str, np.ndarray]:
    with np.load(path.with_suffix(".npz")) as archive:
        return {name: archive[name] for name in archive.files}


def test_every_vector_is_present():
    assert {p.stem for p in VECTOR_PATHS} == EXPECTED_NAMES
    for path in VECTOR_PATHS:
        assert path.with_suffix(".npz").exists() and path.with_name(path.stem + ".hex.txt").exists()
    before_1_8 = EXPECTED_NAMES - {"start-time"}
    assert {p.stem for p in V1_7_PATHS} == before_1_8
    before_1_7 = before_1_8 - {
        "valence-nearest-faces",
        "valence-nearest-vertices",
        "valence-awkward",
        "valence-awkward-lossless",
        "rttc-blocks",
        "valence-sheet-lossless",
        "valence-canonical",
        "container-extensions",
        "criticality-swapped",
        "valence-sheet-rescale",
        "valence-face-ints",
    }  # the vectors added in format 1.7
    before_1_6 = before_1_7 - {"valence-welds"}
    before_1_5 = before_1_6 - {"blended-skin-graph"}
    assert {p.stem for p in V1_0_PATHS} == before_1_5 - {
        "flat-shaded-twins",
        "translation-references",
        "small-vertices-sections",
    }
    assert {p.stem for p in V1_1_PATHS} == before_1_5 - {"translation-references", "small-vertices-sections"}
    assert {p.stem for p in V1_2_PATHS} == before_1_5 - {"small-vertices-sections"}
    assert {p.stem for p in V1_3_PATHS} == before_1_5
    assert {p.stem for p in V1_4_PATHS} == before_1_5
    assert {p.stem for p in V1_5_PATHS} == before_1_6
    assert {p.stem for p in V1_6_PATHS} == before_1_7
    assert all(p.with_suffix(".npz").exists() for p in FROZEN_PATHS)


def test_versions_and_chunk_kinds():
    """The current vectors are 1.8, use LABM where it is smaller and RTTC tables; the frozen ones
    are 1.0 with LABL only, 1.1 with RTTB only, 1.2 with RTTC and SMAL coding 0 or 1, 1.3 to 1.7."""
    current = [rtcodec.inspect(p) for p in VECTOR_PATHS]
    assert {info["format_version"] for info in current} == {"1.8"}
    assert any("LABM" in info["bytes_per_tag"] for info in current)
    assert all("RTTC" in info["bytes_per_tag"] and "RTTB" not in info["bytes_per_tag"] for info in current)
    for path in V1_0_PATHS:
        info = rtcodec.inspect(path)
        assert (
            info["format_version"] == "1.0" and "LABM" not in info["bytes_per_tag"] and "LABL" in info["bytes_per_tag"]
        )
    for path in V1_1_PATHS:
        info = rtcodec.inspect(path)
        assert (
            info["format_version"] == "1.1" and "RTTC" not in info["bytes_per_tag"] and "RTTB" in info["bytes_per_tag"]
        )
    for path in V1_2_PATHS:
        info = rtcodec.inspect(path)
        assert info["format_version"] == "1.2" and "RTTC" in info["bytes_per_tag"]
    assert {rtcodec.inspect(path)["format_version"] for path in V1_3_PATHS} == {"1.3"}
    assert {rtcodec.inspect(path)["format_version"] for path in V1_4_PATHS} == {"1.4"}
    assert {rtcodec.inspect(path)["format_version"] for path in V1_5_PATHS} == {"1.5"}
    assert {rtcodec.inspect(path)["format_version"] for path in V1_6_PATHS} == {"1.6"}
    assert {rtcodec.inspect(path)["format_version"] for path in V1_7_PATHS} == {"1.7"}


def test_a_vector_codes_blended_predictors_over_the_mesh():
    """spec 4.6.2 has a golden file whose predictors use ranks, blends and weight contexts, not only escapes."""
    path = VECTOR_DIR / "blended-skin-graph.rtb"
    assert [w["small_coding"] for w in rtcodec.inspect(path)["windows"]] == [3]
    with rtcodec.open(path) as reader:
        small = reader._window(0)._small_reader
        assert (small.second_references >= 0).sum() >= 30 and len(set(small.blend_weights.tolist())) >= 5


def test_a_vector_stores_translation_references():
    """spec 4.5's references have a golden file: one piece's translations refer to the other's."""
    windows = rtcodec.inspect(VECTOR_DIR / "translation-references.rtb")["windows"]
    assert [w["referenced_pieces"] for w in windows] == [1] and windows[0]["pieces"] == 2


def test_a_vector_rescales_range_coder_models(monkeypatch):
    """spec base-mesh.md 3's rescaling (total > 65536: every count halved, rounded up) has a golden
    file: decoding valence-sheet-rescale halves some model's counts."""
    from rtcodec.mesh import rangecoder

    halvings = []
    decode = rangecoder.RangeDecoder.decode

    def counting_decode(decoder, model):
        before = model.total
        symbol = decode(decoder, model)
        if model.total < before:
            halvings.append(before + rangecoder.FREQ_INCREMENT)
        return symbol

    monkeypatch.setattr(rangecoder.RangeDecoder, "decode", counting_decode)
    rtcodec.decode((VECTOR_DIR / "valence-sheet-rescale.rtb").read_bytes())
    assert halvings and all(total > rangecoder.FREQ_LIMIT for total in halvings)


def test_known_tags_with_the_other_criticality_are_read_as_those_tags():
    """spec 3: a reader SHOULD read a known tag flagged with the other criticality as that tag; the
    vector is two-windows' stream with META and FIDX flagged critical, its second window ancillary."""

    def criticality(path):
        return [(c["tag"], c["critical"]) for c in rtcodec.inspect(path)["chunks"]]

    swapped, plain = VECTOR_DIR / "criticality-swapped.rtb", VECTOR_DIR / "two-windows.rtb"
    changed = [(a, b) for a, b in zip(criticality(swapped), criticality(plain), strict=False) if a != b]
    assert changed == [
        (("META", True), ("META", False)),
        (("LABM", False), ("LABM", True)),
        (("RTTC", False), ("RTTC", True)),
        (("FIDX", True), ("FIDX", False)),
    ]
    expected = rtcodec.decode(plain.read_bytes())
    assert np.array_equal(rtcodec.decode(swapped.read_bytes()).vertices, expected.vertices)
    with rtcodec.open(swapped) as reader:  # the seeking reader trusts the critical FIDX
        assert np.array_equal(reader.frame(6), expected.vertices[6])


@pytest.fixture(params=VECTOR_PATHS + FROZEN_PATHS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def vector(request) -> tuple[Path, bytes, dict]:
    path = request.param
    return path, path.read_bytes(), _expected(path)


def test_one_shot_decode(vector):
    _, data, expected = vector
    animation = rtcodec.decode(data, smooth=False)
    assert animation.vertices.dtype == np.float32
    np.testing.assert_array_equal(animation.vertices, expected["vertices"], strict=True)
    np.testing.assert_array_equal(animation.faces, expected["faces"], strict=True)
    assert animation.fps == float(expected["fps"])


def test_smoothed_decode(vector):
    # smoothing is float64 arithmetic over rings and frames; allow the last float32 ulp
    _, data, expected = vector
    animation = rtcodec.decode(data)
    np.testing.assert_allclose(animation.vertices, expected["smoothed_vertices"], rtol=0, atol=1e-6)


def test_push_decoder_byte_by_byte(vector):
    _, data, expected = vector
    decoder = rtcodec.Decoder(smooth=False)
    frames = []
    for i in range(len(data)):
        decoder.feed(data[i : i + 1])
        frames.extend(decoder)
        assert not decoder.eof or i == len(data) - 1
    decoder.close()
    frames.extend(decoder)
    assert decoder.eof
    np.testing.assert_array_equal(np.stack(frames), expected["vertices"], strict=True)


def test_reader_over_file(vector):
    path, _, expected = vector
    with rtcodec.open(path, smooth=False) as reader:
        assert reader.info.vertex_count == expected["vertices"].shape[1]
        assert len(reader) == expected["vertices"].shape[0]
        np.testing.assert_array_equal(reader.info.faces, expected["faces"])
        np.testing.assert_array_equal(np.stack(list(reader)), expected["vertices"], strict=True)
        for i in range(len(reader)):
            np.testing.assert_array_equal(reader.frame(i), expected["vertices"][i], strict=True)
        for i in reversed(range(len(reader))):  # out of order: the window cache must not matter
            np.testing.assert_array_equal(reader.frame(i - len(reader)), expected["vertices"][i], strict=True)


def test_reader_random_access_smoothed_equals_sequential(vector):
    _, data, expected = vector
    with rtcodec.open(io.BytesIO(data)) as reader:
        sequential = np.stack(list(reader))
        np.testing.assert_allclose(sequential, expected["smoothed_vertices"], rtol=0, atol=1e-6)
        for i in range(len(reader)):
            np.testing.assert_array_equal(reader.frame(i), sequential[i])


def test_reader_without_frame_index_walks_the_chunks(vector):
    """END with frame_index_offset 0 (no FIDX): the reader rebuilds the index from LABL headers."""
    from rtcodec.format.chunks import EndRecord
    from rtcodec.format.constants import CHUNK_HEADER_SIZE, TAG_END
    from rtcodec.format.framing import build_chunk

    _, data, expected = vector
    end_size = CHUNK_HEADER_SIZE + len(EndRecord(0, 0, 0).to_payload())
    end = EndRecord.from_payload(data[-end_size + CHUNK_HEADER_SIZE :])
    stripped = data[:-end_size] + build_chunk(
        TAG_END, EndRecord(end.frame_count, end.window_count, 0).to_payload(), critical=True, zstd_level=None
    )
    with rtcodec.open(io.BytesIO(stripped), smooth=False) as reader:
        for i in range(len(reader)):
            np.testing.assert_array_equal(reader.frame(i), expected["vertices"][i])


@pytest.mark.parametrize("path", VECTOR_PATHS, ids=lambda p: p.stem)
def test_hex_dump_names_every_header_field(path):
    data = path.read_bytes()
    text = path.with_name(path.stem + ".hex.txt").read_text()
    assert text.count(" tag  = ") == text.count("# chunk ")
    for name in ("magic", "major", "minor", "header_size", "payload_size", "decoded_size", "crc32"):
        assert f" {name}  = " in text
    assert f"({len(data)} bytes," in text
