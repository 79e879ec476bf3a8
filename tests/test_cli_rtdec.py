"""rtdec: outputs by extension, --frames, smoothing options, safe output, exit codes, entry point."""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys

import numpy as np
import pytest

import rtcodec
from rtcodec.cli import rtdec
from rtcodec.cli.rtdec import parse_frame_range
from rtcodec.io import read_animation
from rtcodec.metrics import max_error
from rtcodec.samples import sample_animation
from rtcodec.stream.inspect import inspect

TOL = 0.004


@pytest.fixture(scope="module")
def animation():
    return sample_animation(9, ring_count=12, side_count=8)


@pytest.fixture(scope="module")
def rtb_bytes(animation):
    return rtcodec.encode(animation, tol=TOL, window=4)


@pytest.fixture
def rtb_path(tmp_path, rtb_bytes):
    path = tmp_path / "in.rtb"
    path.write_bytes(rtb_bytes)
    return path


def _only_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


def test_npz_no_smooth_is_within_tol(rtb_path, tmp_path, animation, rtb_bytes, capsys):
    out = tmp_path / "out.npz"
    assert rtdec.main([str(rtb_path), "-o", str(out), "--no-smooth"]) == 0
    decoded = read_animation(out)
    assert max_error(decoded.vertices, animation.vertices) <= TOL
    assert np.array_equal(decoded.vertices, rtcodec.decode(rtb_bytes, smooth=False).vertices)
    assert np.array_equal(decoded.faces, animation.faces) and decoded.fps == animation.fps
    summary = _only_line(capsys.readouterr().err)
    assert summary.startswith("rtdec: 9 frames x 98 vertices") and "smoothing off" in summary


def _with_recommendation(data: bytes, sigma: int, tau: int) -> bytes:
    """``data`` with HEAD rewritten to recommend (sigma, tau) (the chunk right after the 12-byte file header)."""
    import dataclasses

    from rtcodec.format.chunks import StreamHeader
    from rtcodec.format.constants import TAG_HEAD
    from rtcodec.format.framing import build_chunk, parse_chunk

    size = 28 + 36
    header = StreamHeader.from_payload(parse_chunk(data[12 : 12 + size]).data(), rtcodec.Limits())
    head = build_chunk(
        TAG_HEAD, dataclasses.replace(header, sigma=sigma, tau=tau).to_payload(), critical=True, zstd_level=None
    )
    return data[:12] + head + data[12 + size :]


def test_default_applies_the_recommended_smoothing(tmp_path, rtb_bytes):
    data = _with_recommendation(rtb_bytes, 1, 2)
    path = tmp_path / "smooth.rtb"
    path.write_bytes(data)
    out = tmp_path / "out.npz"
    assert rtdec.main([str(path), "-o", str(out), "-q"]) == 0
    assert (inspect(data)["sigma"], inspect(data)["tau"]) == (1, 2)
    assert np.array_equal(read_animation(out).vertices, rtcodec.decode(data, sigma=1, tau=2).vertices)
    assert not np.array_equal(read_animation(out).vertices, rtcodec.decode(data, smooth=False).vertices)


def test_sigma_and_tau_override(rtb_path, tmp_path, rtb_bytes):
    out = tmp_path / "out.npz"
    assert rtdec.main([str(rtb_path), "-o", str(out), "--sigma", "2", "--tau", "1", "-q"]) == 0
    assert np.array_equal(read_animation(out).vertices, rtcodec.decode(rtb_bytes, sigma=2, tau=1).vertices)


def test_pc2_output(rtb_path, tmp_path, animation, rtb_bytes):
    out = tmp_path / "out.pc2"
    assert rtdec.main([str(rtb_path), "-o", str(out), "-q"]) == 0
    decoded = read_animation(out, mesh=animation.faces)
    assert np.array_equal(decoded.vertices, rtcodec.decode(rtb_bytes).vertices)


def test_mdd_output(rtb_path, tmp_path, animation, rtb_bytes):
    out = tmp_path / "out.mdd"
    assert rtdec.main([str(rtb_path), "-o", str(out), "-q", "--no-smooth"]) == 0
    decoded = read_animation(out, mesh=animation.faces)
    assert np.array_equal(decoded.vertices, rtcodec.decode(rtb_bytes, smooth=False).vertices)


@pytest.mark.parametrize("name", ["frames", "frames/"])
def test_obj_directory_output(rtb_path, tmp_path, animation, rtb_bytes, name):
    out = tmp_path / "frames"
    assert rtdec.main([str(rtb_path), "-o", str(tmp_path / name), "-q"]) == 0
    assert out.is_dir() and len(list(out.glob("*.obj"))) == 9
    decoded = read_animation(out)
    assert np.array_equal(decoded.vertices, rtcodec.decode(rtb_bytes).vertices)
    assert np.array_equal(decoded.faces, animation.faces)
    assert sorted(os.listdir(tmp_path)) == ["frames", "in.rtb"]  # no staging directory left


def test_obj_directory_written_into_only_with_force(rtb_path, tmp_path, capsys):
    out = tmp_path / "frames"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert rtdec.main([str(rtb_path), "-o", str(out)]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert os.listdir(out) == ["keep.txt"]
    assert rtdec.main([str(rtb_path), "-o", str(out), "--frames", "0:2", "--force", "-q"]) == 0
    assert sorted(os.listdir(out)) == ["frame_0001.obj", "frame_0002.obj", "keep.txt"]
    assert (out / "keep.txt").read_text() == "mine"
    assert sorted(os.listdir(tmp_path)) == ["frames", "in.rtb"]


@pytest.mark.parametrize("selection", ["2:5", "5:", ":3", "-2:", "0:9:4", "7", "-1", "3:100"])
def test_frames_selects_a_python_slice(rtb_path, tmp_path, rtb_bytes, selection):
    out = tmp_path / "part.npz"
    assert rtdec.main([str(rtb_path), "-o", str(out), f"--frames={selection}", "--no-smooth", "-q"]) == 0
    expected = rtcodec.decode(rtb_bytes, smooth=False).vertices[parse_frame_range(selection)]
    assert np.array_equal(read_animation(out).vertices, expected)


def test_frames_with_smoothing_equals_full_decode_slice(rtb_path, tmp_path, rtb_bytes):
    out = tmp_path / "part.npz"
    assert rtdec.main([str(rtb_path), "-o", str(out), "--frames", "3:7", "-q"]) == 0
    assert np.array_equal(read_animation(out).vertices, rtcodec.decode(rtb_bytes).vertices[3:7])


def test_parse_frame_range():
    assert parse_frame_range("2:5") == slice(2, 5)
    assert parse_frame_range(":") == slice(None, None)
    assert parse_frame_range("4") == slice(4, 5)
    assert parse_frame_range("-1") == slice(-1, None)
    assert parse_frame_range("::2") == slice(None, None, 2)
    for bad in ("", "a:b", "1:2:3:4", "1:2:0", "1.5:3"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_frame_range(bad)


# --- errors and exit codes ------------------------------------------------------------------


def test_missing_input_is_exit_1(tmp_path, capsys):
    assert rtdec.main([str(tmp_path / "nope.rtb"), "-o", str(tmp_path / "o.npz")]) == 1
    line = _only_line(capsys.readouterr().err)
    assert line.startswith("rtdec: error: ") and "nope.rtb" in line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("where", ["MESH", "RTTC", "SMAL", "END "])
@pytest.mark.parametrize("output", ["o.npz", "o.pc2", "frames"])
def test_corrupted_file_is_exit_1_and_leaves_no_output(tmp_path, rtb_bytes, capsys, where, output):
    chunk = next(c for c in inspect(rtb_bytes)["chunks"] if c["tag"] == where)
    damaged = bytearray(rtb_bytes)
    damaged[chunk["offset"] + chunk["header_size"] + chunk["payload_size"] // 2] ^= 0x04
    path = tmp_path / "bad.rtb"
    path.write_bytes(bytes(damaged))
    assert rtdec.main([str(path), "-o", str(tmp_path / output)]) == 1
    line = _only_line(capsys.readouterr().err)
    assert line.startswith("rtdec: error: ") and "CRC" in line
    assert os.listdir(tmp_path) == ["bad.rtb"]


def test_truncated_file_is_exit_1(tmp_path, rtb_bytes, capsys):
    path = tmp_path / "cut.rtb"
    path.write_bytes(rtb_bytes[: len(rtb_bytes) // 2])
    assert rtdec.main([str(path), "-o", str(tmp_path / "o.npz")]) == 1
    assert _only_line(capsys.readouterr().err).startswith("rtdec: error: ")
    assert os.listdir(tmp_path) == ["cut.rtb"]


def test_not_an_rtb_is_exit_1(tmp_path, capsys):
    path = tmp_path / "x.rtb"
    path.write_bytes(b"hello world, this is not a codec stream")
    assert rtdec.main([str(path), "-o", str(tmp_path / "o.npz")]) == 1
    assert "not an .rtb stream" in _only_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    "extra",
    [
        ["--no-smooth", "--sigma", "1"],
        ["--no-smooth", "--tau", "0"],
        ["--frames", "x"],
        ["--frames", "20:30"],  # selects nothing of 9 frames
        ["--sigma", "-1"],
        ["--tau", "256"],
    ],
)
def test_bad_usage_is_exit_2(rtb_path, tmp_path, extra, capsys):
    assert rtdec.main([str(rtb_path), "-o", str(tmp_path / "o.npz"), *extra]) == 2
    assert "usage: rtdec" in capsys.readouterr().err
    assert not (tmp_path / "o.npz").exists()


def test_unknown_output_type_is_exit_2(rtb_path, tmp_path, capsys):
    assert rtdec.main([str(rtb_path), "-o", str(tmp_path / "o.xyz")]) == 2
    assert ".xyz" in capsys.readouterr().err


def test_existing_file_needs_force(rtb_path, tmp_path, rtb_bytes):
    out = tmp_path / "o.npz"
    out.write_bytes(b"precious")
    assert rtdec.main([str(rtb_path), "-o", str(out), "-q"]) == 2
    assert out.read_bytes() == b"precious"
    assert rtdec.main([str(rtb_path), "-o", str(out), "-q", "--force"]) == 0
    assert read_animation(out).frame_count == 9


def test_interrupted_decode_keeps_the_old_output(rtb_path, tmp_path, monkeypatch):
    out = tmp_path / "o.pc2"
    out.write_bytes(b"precious")
    original = rtcodec.Reader.__iter__

    def interrupted(self):
        for index, frame in enumerate(original(self)):
            if index == 4:
                raise KeyboardInterrupt
            yield frame

    monkeypatch.setattr(rtcodec.Reader, "__iter__", interrupted)
    assert rtdec.main([str(rtb_path), "-o", str(out), "--force"]) == 130
    assert out.read_bytes() == b"precious"
    assert sorted(os.listdir(tmp_path)) == ["in.rtb", "o.pc2"]


def test_help_has_examples(capsys):
    assert rtdec.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "examples:" in text and "--frames A:B" in text and "slice" in text


# --- the console script, as a real process ---------------------------------------------------


def test_entry_point_stdin_to_stdout(rtb_bytes, animation):
    result = subprocess.run(
        [sys.executable, "-m", "rtcodec.cli.rtdec", "-", "-o", "-", "--no-smooth"],
        input=rtb_bytes,
        capture_output=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    with np.load(io.BytesIO(result.stdout)) as archive:
        vertices = archive["vertices"]
        assert np.array_equal(archive["faces"], animation.faces)
    assert max_error(vertices, animation.vertices) <= TOL


def test_entry_point_exit_status_for_bad_data(tmp_path):
    path = tmp_path / "x.rtb"
    path.write_bytes(b"\x89RTB\r\n\x1a\n\x01\x00\x00\x00")
    result = subprocess.run(
        [sys.executable, "-m", "rtcodec.cli.rtdec", str(path), "-o", str(tmp_path / "o.npz")],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 1
    assert result.stderr.startswith("rtdec: error: ") and "Traceback" not in result.stderr
