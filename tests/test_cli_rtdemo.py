"""rtdemo: the Quick start's main job runs, keeps its promise, and tells the truth about sizes."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

import rtcodec
from rtcodec.cli import rtdemo
from rtcodec.samples import sample_animation

pytestmark = pytest.mark.slow  # each test runs the demo (an encode and a decode) in seconds


def _value(text: str, name: str) -> str:
    match = re.search(rf"^{re.escape(name)}\s+(.*)$", text, re.MULTILINE)
    assert match, f"no {name!r} row in\n{text}"
    return match.group(1)


def test_default_demo_is_within_tol(capsys):
    assert rtdemo.main([]) == 0
    text = capsys.readouterr().out
    assert _value(text, "vertices").startswith("3074")
    assert _value(text, "frames") == "120"
    raw_size = int(_value(text, "raw size").split()[0])
    encoded_size = int(_value(text, "encoded size").split()[0])
    assert raw_size == 120 * 3074 * 12
    ratio = float(_value(text, "compression ratio").split()[0])
    assert ratio == pytest.approx(raw_size / encoded_size, abs=0.05)
    assert ratio > 20  # the sample is mostly rigid: far below raw size
    tol = float(_value(text, "tolerance").split()[0])
    diagonal = float(np.linalg.norm(np.ptp(sample_animation(1).vertices[0].astype(np.float64), axis=0)))
    assert tol == pytest.approx(0.005 * diagonal, rel=1e-5)
    error_row = _value(text, "max error, unsmoothed")
    assert float(error_row.split()[0]) <= tol and "within tol" in error_row
    assert "encode time" in text and "frames/s" in _value(text, "decode speed")


def test_demo_numbers_are_measured(tmp_path):
    result = rtdemo.demo(tol=0.01, relative=False, frame_count=6)
    decoded = rtcodec.decode(result["data"], smooth=False)
    original = sample_animation(6)
    errors = np.linalg.norm(decoded.vertices.astype(np.float64) - original.vertices, axis=2)
    assert result["max_error"] == pytest.approx(float(errors.max()))
    assert result["encoded_size"] == len(result["data"])
    assert result["within_tol"] == (result["max_error"] <= 0.01)
    assert result["big_pieces"] > 1


def test_out_file_is_valid_and_needs_force(tmp_path, capsys):
    out = tmp_path / "arm.rtb"
    assert rtdemo.main(["--frames", "6", "--tol", "0.01", "--out", str(out)]) == 0
    assert rtcodec.decode(out.read_bytes()).frame_count == 6
    assert rtdemo.main(["--frames", "6", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_usage_errors():
    assert rtdemo.main(["--tol", "x"]) == 2
    assert rtdemo.main(["--frames", "0"]) == 2


def test_entry_point():
    result = subprocess.run(
        [sys.executable, "-m", "rtcodec.cli.rtdemo", "--frames", "8", "--metric", "l2"],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "within tol" in result.stdout and "L2 (e2) error, unsmoothed" in result.stdout
    assert "L2 (e2) error, default decode" in result.stdout and "max error" not in result.stdout
