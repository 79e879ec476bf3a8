"""spec/reference/rtb_decode.py, the decoder written from spec/ alone, agrees with rtcodec.

Every golden vector (spec/vectors/ and the frozen spec/vectors/v1.*/) decodes with the reference
decoder to frames bit-identical to ``rtcodec.decode(data, smooth=False)`` and to the vector's
.npz, smoothed frames included, with identical faces; bad data raises the reference decoder's own
``RtbError``; its command line writes the .npz and exits 1 on bad data.
"""

from __future__ import annotations

import ast
import importlib.util
import math
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import zstandard

import rtcodec

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "spec" / "reference" / "rtb_decode.py"
VECTOR_DIR = ROOT / "spec" / "vectors"
VECTOR_PATHS = sorted(VECTOR_DIR.glob("*.rtb")) + sorted(VECTOR_DIR.glob("v1.*/*.rtb"))


def _load_reference():
    spec = importlib.util.spec_from_file_location("rtb_reference_decoder", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


ref = _load_reference()


def _vector_id(path: Path) -> str:
    return str(path.relative_to(VECTOR_DIR))


def test_the_reference_decoder_imports_nothing_from_rtcodec():
    """Its imports: the standard library, numpy and zstandard only."""
    tree = ast.parse(SCRIPT.read_text())
    imported = {
        alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names
    }
    imported |= {
        node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module
    }
    assert "rtcodec" not in imported and "scipy" not in imported
    assert imported - set(sys.stdlib_module_names) == {"numpy", "zstandard"}
    assert len(VECTOR_PATHS) >= 100


@pytest.mark.parametrize("path", VECTOR_PATHS, ids=_vector_id)
def test_vector_decodes_bit_exactly(path: Path):
    data = path.read_bytes()
    out = ref.decode(data, smooth_frames=True)
    with np.load(path.with_suffix(".npz")) as archive:
        expected = {name: archive[name] for name in archive.files}
    theirs = rtcodec.decode(data, smooth=False)
    assert out["vertices"].dtype == np.float32 and out["faces"].dtype == np.int32
    assert out["vertices"].shape == expected["vertices"].shape
    assert out["vertices"].tobytes() == expected["vertices"].tobytes()
    assert out["vertices"].tobytes() == np.ascontiguousarray(theirs.vertices, dtype=np.float32).tobytes()
    assert out["smoothed_vertices"].tobytes() == expected["smoothed_vertices"].tobytes()
    assert np.array_equal(out["faces"], expected["faces"]) and out["faces"].shape == expected["faces"].shape
    assert np.array_equal(out["faces"], np.asarray(theirs.faces))
    assert float(out["fps"]) == float(expected["fps"])
    assert ("start_time" in out) == ("start_time" in expected)
    if "start_time" in expected:
        assert float(out["start_time"]) == float(expected["start_time"]) == theirs.start_time


def _rewrite_payload(data: bytes, tag: bytes, edit) -> bytes:
    """The stream with the decoded payload of its chunk ``tag`` replaced by ``edit(payload)``,
    stored with the chunk's codec, sizes and CRC-32 rewritten (spec 3). The stream must have no
    FIDX (its offsets would move)."""
    out, pos = bytearray(data[:12]), 12
    while pos < len(data):
        header_size, flags, codec, payload_size, _ = struct.unpack_from("<HBBQQ", data, pos + 4)
        extension = data[pos + 28 : pos + header_size]
        stored = data[pos + header_size : pos + header_size + payload_size]
        if data[pos : pos + 4] == tag:
            payload = edit(zstandard.ZstdDecompressor().decompress(stored) if codec else stored)
            stored = zstandard.ZstdCompressor(write_content_size=True).compress(payload) if codec else payload
            head = data[pos : pos + 4] + struct.pack("<HBBQQ", header_size, flags, codec, len(stored), len(payload))
        else:
            head = data[pos : pos + 24]
        crc = zlib.crc32(stored, zlib.crc32(extension, zlib.crc32(head)))
        out += head + struct.pack("<I", crc) + extension + stored
        pos += header_size + payload_size
    return bytes(out)


def test_large_pivots_decode_like_rtcodec():
    """With base positions far apart (three raw MESH coordinates' top bytes flipped, so some
    pieces' pivots are large), the order of float64 additions matters (spec 5): the reference
    decoder's R (b - c) + (c + t) agrees with rtcodec bit for bit."""
    data = (VECTOR_DIR / "blended-skin-graph.rtb").read_bytes()

    def edit(payload: bytes) -> bytes:
        changed = bytearray(payload)
        for i in (72, 264, 1464):  # byte 3 of three float32 coordinates (after the mesh_codec byte)
            changed[i] ^= 0xFF
        return bytes(changed)

    mutant = _rewrite_payload(data, b"MESH", edit)
    out = ref.decode(mutant)["vertices"]
    theirs = np.ascontiguousarray(rtcodec.decode(mutant, smooth=False).vertices, dtype=np.float32)
    assert out.tobytes() == theirs.tobytes()
    assert out.tobytes() != np.load(VECTOR_DIR / "blended-skin-graph.npz")["vertices"].tobytes()


@pytest.mark.parametrize(
    "payload",
    [struct.pack("<d", math.nan), struct.pack("<d", math.inf), struct.pack("<f", 1.0)],
    ids=["nan", "inf", "four-bytes"],
)
def test_a_bad_time_chunk_is_corrupt_for_both_decoders(payload: bytes):
    data = _rewrite_payload((VECTOR_DIR / "start-time.rtb").read_bytes(), b"TIME", lambda _: payload)
    with pytest.raises(ref.Corrupt, match="TIME"):
        ref.decode(data)
    with pytest.raises(rtcodec.CorruptDataError, match="TIME"):
        rtcodec.decode(data)


def test_truncated_and_flipped_crc_raise_the_reference_error():
    data = (VECTOR_DIR / "valence-awkward.rtb").read_bytes()
    for cut in (5, 12, 40, len(data) // 2, len(data) - 44, len(data) - 1):
        with pytest.raises(ref.Truncated):
            ref.decode(data[:cut])
    # the CRC of the first chunk (HEAD) is at file offset 12 + 24
    flipped = bytearray(data)
    flipped[12 + 24] ^= 0x01
    with pytest.raises(ref.Checksum):
        ref.decode(bytes(flipped))
    with pytest.raises(ref.RtbError):
        ref.decode(b"not an rtb stream at all")
    trailing = data + b"\0"
    with pytest.raises(ref.Corrupt):
        ref.decode(trailing)


def test_every_single_byte_flip_of_a_small_vector_is_an_rtb_error():
    """Every byte of a vector, flipped, makes the reference decoder raise its own error, never
    another exception: the CRC-32 covers every chunk byte, the magic and major are checked, and
    only the minor version (bytes 10-11, spec 2: readers accept any) may change freely."""
    data = (VECTOR_DIR / "valence-mesh.rtb").read_bytes()
    assert ref.decode(data[:10] + b"\x63\x00" + data[12:])["vertices"].shape[0] == 5
    for i in range(len(data)):
        if i in (10, 11):
            continue
        flipped = bytearray(data)
        flipped[i] ^= 0x40
        with pytest.raises(ref.RtbError):
            ref.decode(bytes(flipped))


def test_command_line(tmp_path: Path):
    path = VECTOR_DIR / "two-windows.rtb"
    out_path = tmp_path / "out.npz"
    run = subprocess.run([sys.executable, str(SCRIPT), str(path), str(out_path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    with np.load(out_path) as got, np.load(path.with_suffix(".npz")) as expected:
        assert got["vertices"].tobytes() == expected["vertices"].tobytes()
        assert np.array_equal(got["faces"], expected["faces"])
        assert "smoothed_vertices" not in got.files
    bad = tmp_path / "bad.rtb"
    bad.write_bytes(path.read_bytes()[:-3])
    run = subprocess.run(
        [sys.executable, str(SCRIPT), str(bad), str(tmp_path / "bad.npz")], capture_output=True, text=True
    )
    assert run.returncode == 1
    assert run.stderr.count("\n") == 1 and run.stderr.startswith("Truncated")
