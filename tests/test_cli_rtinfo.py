"""rtinfo: the table, --json against the encoder's stats, damaged files, the entry point."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import pytest

import rtcodec
from rtcodec.cli import rtinfo
from rtcodec.samples import sample_animation
from rtcodec.stream.inspect import inspect

TOL = 0.004


@pytest.fixture(scope="module")
def encoded():
    animation = sample_animation(9, ring_count=12, side_count=8)
    sink = io.BytesIO()
    encoder = rtcodec.encode_to(animation, sink, tol=TOL, window=4)
    return animation, encoder, sink.getvalue()


@pytest.fixture
def rtb_path(tmp_path, encoded):
    path = tmp_path / "in.rtb"
    path.write_bytes(encoded[2])
    return path


def test_json_keys_and_values(rtb_path, encoded, capsys):
    animation, encoder, data = encoded
    assert rtinfo.main([str(rtb_path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in (
        "vertex_count",
        "frame_count",
        "tol",
        "metric",
        "big_pieces",
        "small_pieces",
        "rts_kept_percent",
        "file_bytes",
        "chunks",
    ):
        assert key in info
    windows = encoder.stats.windows
    assert (info["vertex_count"], info["frame_count"], info["tol"], info["metric"]) == (
        animation.vertex_count,
        9,
        TOL,
        "max",
    )
    assert info["big_pieces"] == sum(w.piece_count for w in windows)
    assert info["big_pieces_per_window"] == [w.piece_count for w in windows]
    assert info["small_pieces"] == sum(w.small_vertex_count for w in windows)
    keys = sum(w.key_count for w in windows)
    cells = sum(w.piece_count * w.frame_count for w in windows)
    assert info["rts_kept_percent"] == pytest.approx(100 * keys / cells)
    assert info["file_bytes"] == len(data) == encoder.stats.total_size
    assert len(info["chunks"]) == 3 + sum(3 if w.small_vertex_count else 2 for w in windows) + 2


def test_table(rtb_path, encoded, capsys):
    _, encoder, data = encoded
    assert rtinfo.main([str(rtb_path)]) == 0
    text = capsys.readouterr().out
    pieces = sum(w.piece_count for w in encoder.stats.windows)
    small = sum(w.small_vertex_count for w in encoder.stats.windows)
    assert f"pieces         {pieces} big, {small} small vertices (sums over 3 windows)" in text
    assert f"size           {len(data)} bytes" in text
    assert "window  first  frames  pieces  small  keys  between  % RTs  bytes" in text
    chunk_lines = [
        line
        for line in text.splitlines()
        if line.startswith(("HEAD ", "MESH ", "LABL ", "LABM ", "END ")) and len(line.split()) >= 7
    ]
    assert chunk_lines and all(line.rstrip().endswith("ok") for line in chunk_lines)


def test_stdin(encoded):
    result = subprocess.run(
        [sys.executable, "-m", "rtcodec.cli.rtinfo", "-", "--json"],
        input=encoded[2],
        capture_output=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["file_bytes"] == len(encoded[2])


@pytest.mark.parametrize("flip", [3, -1])
def test_bad_crc_is_shown_and_exit_1(tmp_path, encoded, capsys, flip):
    """A flip in the payload's middle breaks its parse; one in the CRC field leaves it readable: both are shown."""
    data = bytearray(encoded[2])
    info = inspect(bytes(data))
    chunk = next(c for c in info["chunks"] if c["tag"] == "RTTC")
    position = chunk["offset"] + chunk["header_size"] + 3 if flip > 0 else chunk["offset"] + 24
    data[position] ^= 0xFF
    path = tmp_path / "bad.rtb"
    path.write_bytes(bytes(data))
    assert rtinfo.main([str(path)]) == 1
    captured = capsys.readouterr()
    assert any(line.startswith("RTTC ") and line.rstrip().endswith("BAD") for line in captured.out.splitlines())
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("rtinfo: error: chunk CRC-32 mismatch")


@pytest.mark.parametrize("content", [b"", b"not an rtb file", None])
def test_unreadable_is_exit_1_with_one_line(tmp_path, encoded, content, capsys):
    path = tmp_path / "x.rtb"
    path.write_bytes(encoded[2][:-7] if content is None else content)
    assert rtinfo.main([str(path), "--json"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("rtinfo: error: ") and "x.rtb" in line


def test_missing_file_and_usage(tmp_path, capsys):
    assert rtinfo.main([str(tmp_path / "nope.rtb")]) == 1
    assert "nope.rtb" in capsys.readouterr().err
    assert rtinfo.main([]) == 2
    assert rtinfo.main(["a", "b"]) == 2
    assert rtinfo.main(["--help"]) == 0
    assert "examples:" in capsys.readouterr().out
