"""rtenc: inputs, options, safe output, exit codes, the console-script entry point."""

from __future__ import annotations

import functools
import io
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import shared_path

import rtcodec
from rtcodec.cli import rtenc
from rtcodec.io import read_animation, write_animation
from rtcodec.metrics import max_error
from rtcodec.model import Animation
from rtcodec.samples import sample_animation
from rtcodec.stream.encoder import Encoder, EncoderOptions
from rtcodec.stream.inspect import inspect

TOL = 0.004


@pytest.fixture
def animation():
    return sample_animation(8, ring_count=12, side_count=8)


@pytest.fixture
def npz_path(tmp_path, animation):
    path = tmp_path / "in.npz"
    write_animation(path, animation)
    return path


def _only_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


def test_npz_round_trip_within_tol(npz_path, tmp_path, animation, capsys):
    out = tmp_path / "out.rtb"
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL)]) == 0
    decoded = rtcodec.decode(out.read_bytes(), smooth=False)
    assert max_error(decoded.vertices, animation.vertices) <= TOL
    assert np.array_equal(decoded.faces, animation.faces)
    summary = _only_line(capsys.readouterr().err)
    assert summary.startswith("rtenc: 8 frames x 98 vertices")
    assert f"{8 * 98 * 12 / 1024:.2f} KiB" in summary and "max error" in summary and "pieces" in summary


def test_summary_numbers_match_the_file(npz_path, tmp_path, capsys):
    out = tmp_path / "out.rtb"
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL), "--mesh-codec", "raw"]) == 0
    summary = capsys.readouterr().err
    info = inspect(out)
    assert f"{info['big_pieces']} pieces + {info['small_pieces']} small vertices" in summary
    assert info["mesh_codec"] == "raw"
    ratio = 8 * 98 * 12 / out.stat().st_size
    assert f"({ratio:.1f}:1)" in summary


def test_quiet_prints_nothing(npz_path, tmp_path, capsys):
    assert rtenc.main([str(npz_path), "-o", str(tmp_path / "o.rtb"), "--tol", str(TOL), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_relative_tolerance_uses_the_base_frame_diagonal(npz_path, tmp_path, animation):
    out = tmp_path / "o.rtb"
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", "0.5%", "--base-frame", "2", "-q"]) == 0
    diagonal = float(np.linalg.norm(np.ptp(animation.vertices[2].astype(np.float64), axis=0)))
    header = rtcodec.open(out).info.header
    assert header.tol == pytest.approx(0.005 * diagonal, rel=1e-12)
    assert header.base_frame_index == 2


def test_options_reach_the_encoder(npz_path, tmp_path):
    out = tmp_path / "o.rtb"
    argv = [
        str(npz_path),
        "-o",
        str(out),
        "--tol",
        str(TOL),
        "--metric",
        "l2",
        "--window",
        "3",
        "--segmenter",
        "paper",
        "--order",
        "canonical",
        "-q",
    ]
    assert rtenc.main(argv) == 0
    info = inspect(out)
    assert info["metric"] == "l2"
    assert [w["frame_count"] for w in info["windows"]] == [3, 3, 2]
    assert info["metadata"]["segmenter"] == "paper"
    assert info["vertex_order"] == "canonical"


def _soft_tube_file(tmp_path, frame_count: int):
    """``(npz path, faces, frames, tol)``: test_skinning's soft-bending tube, saved, at 0.3% of its diagonal."""
    from test_skinning import _soft_tube

    base, faces, frames = _soft_tube(frame_count)
    source = tmp_path / "soft.npz"
    np.savez(source, vertices=frames.astype(np.float32), faces=faces)
    return source, faces, frames, 0.003 * float(np.linalg.norm(base.max(axis=0) - base.min(axis=0)))


@pytest.mark.slow
def test_no_skinning_reaches_the_encoder(tmp_path):
    """A soft-bending tube, where the encoder keeps a bone basis: --no-skinning writes the pieces-only file."""
    source, faces, frames, tol = _soft_tube_file(tmp_path, 120)
    pieces = {}
    for flag, skinning in ((["--no-skinning"], False), ([], True)):
        out = tmp_path / f"{skinning}.rtb"
        assert rtenc.main([str(source), "-o", str(out), "--tol", repr(tol), "-q", "--no-fit-search", *flag]) == 0
        pieces[skinning] = inspect(out)["big_pieces"]
        direct = Encoder(
            faces,
            frames.shape[1],
            tol=tol,
            frame_count=len(frames),
            options=EncoderOptions(skinning=skinning, fit_search=False),
        )
        for frame in frames.astype(np.float32):
            direct.push(frame)
        direct.finish()
        assert pieces[skinning] == sum(w.piece_count for w in direct.stats.windows)
    assert pieces[True] < pieces[False]


def _without_metadata(data: bytes) -> list[tuple[bytes, bytes]]:
    """The stream's chunks as (tag, decoded payload), META left out (the CLI records the source path)."""
    from rtcodec.format.framing import ChunkParser

    parser = ChunkParser()
    parser.feed(data)
    chunks = []
    while (chunk := parser.next_chunk()) is not None:
        if chunk.tag != b"META":
            chunks.append((chunk.tag, chunk.data()))
    return chunks


@pytest.mark.slow
def test_fit_search_flags_reach_the_encoder(tmp_path):
    """--fit-search / --no-fit-search / neither give the files Encoder(fit_search=True / False / None) writes."""
    source, faces, frames, tol = _soft_tube_file(tmp_path, 40)
    written = {}
    for flag, fit_search in ((["--no-fit-search"], False), (["--fit-search"], True), ([], None)):
        out = tmp_path / f"{fit_search}.rtb"
        assert rtenc.main([str(source), "-o", str(out), "--tol", repr(tol), "-q", *flag]) == 0
        direct = rtcodec.encode(rtcodec.Animation(frames.astype(np.float32), faces), tol=tol, fit_search=fit_search)
        assert _without_metadata(out.read_bytes()) == _without_metadata(direct)
        written[fit_search] = out.read_bytes()
    assert (
        _without_metadata(written[None]) == _without_metadata(written[True]) != _without_metadata(written[False])
    )  # a short stream: searched by default


def test_no_metadata_writes_the_apis_file_without_meta(npz_path, tmp_path, animation):
    """--no-metadata leaves META out: the file is what encode() writes without metadata."""
    plain, bare = tmp_path / "plain.rtb", tmp_path / "bare.rtb"
    assert rtenc.main([str(npz_path), "-o", str(plain), "--tol", str(TOL), "-q"]) == 0
    assert rtenc.main([str(npz_path), "-o", str(bare), "--tol", str(TOL), "-q", "--no-metadata"]) == 0
    assert "META" in inspect(plain)["bytes_per_tag"] and "META" not in inspect(bare)["bytes_per_tag"]
    assert bare.read_bytes() == rtcodec.encode(
        rtcodec.Animation(animation.vertices, animation.faces, fps=animation.fps), tol=TOL
    )
    assert _without_metadata(plain.read_bytes()) == _without_metadata(bare.read_bytes())


def test_parallel_jobs_give_the_same_bytes(npz_path, tmp_path):
    one, two = tmp_path / "one.rtb", tmp_path / "two.rtb"
    assert rtenc.main([str(npz_path), "-o", str(one), "--tol", str(TOL), "--window", "3", "-q"]) == 0
    assert rtenc.main([str(npz_path), "-o", str(two), "--tol", str(TOL), "--window", "3", "--jobs", "2", "-q"]) == 0
    assert one.read_bytes() == two.read_bytes()


def test_obj_directory_and_glob_inputs(tmp_path, animation):
    frames = tmp_path / "frames"
    write_animation(frames, animation)
    for source in (str(frames), str(frames / "frame_*.obj")):
        out = tmp_path / "o.rtb"
        assert rtenc.main([source, "-o", str(out), "--tol", str(TOL), "-q", "--force"]) == 0
        decoded = rtcodec.decode(out.read_bytes(), smooth=False)
        assert max_error(decoded.vertices, animation.vertices) <= TOL
        assert rtcodec.open(out).info.metadata["format"] == "obj-sequence"
        assert "files" not in rtcodec.open(out).info.metadata  # per-frame lists stay out of META


def test_pc2_input_needs_its_mesh(tmp_path, animation, capsys):
    cache = tmp_path / "in.pc2"
    write_animation(cache, animation)
    base_dir = tmp_path / "base"
    write_animation(base_dir, Animation(animation.vertices[:1], animation.faces))
    base = next(base_dir.iterdir())
    out = tmp_path / "o.rtb"
    assert rtenc.main([str(cache), "-o", str(out), "--tol", str(TOL), "--mesh", str(base), "-q"]) == 0
    assert max_error(rtcodec.decode(out.read_bytes(), smooth=False).vertices, animation.vertices) <= TOL
    capsys.readouterr()
    assert rtenc.main([str(cache), "-o", str(tmp_path / "p.rtb"), "--tol", str(TOL), "-q"]) == 2
    assert "--mesh BASE" in capsys.readouterr().err and "mesh=" not in capsys.readouterr().err


def test_gltf_clip_and_list_clips(tmp_path, capsys):
    cube = shared_path("anim", "animated-morph-cube", "AnimatedMorphCube.gltf")
    assert rtenc.main([str(cube), "--list-clips"]) == 0
    clips = capsys.readouterr().out.split()
    assert clips
    out = tmp_path / "cube.rtb"
    assert rtenc.main([str(cube), "--clip", clips[0], "--fps", "24", "-o", str(out), "--tol", "0.5%", "-q"]) == 0
    info = inspect(out)
    assert info["fps"] == 24 and info["metadata"]["clip"] == clips[0]


# --- errors and exit codes ---------------------------------------------------------------


def test_missing_input_is_exit_1_with_one_line(tmp_path, capsys):
    assert rtenc.main([str(tmp_path / "nope.npz"), "-o", str(tmp_path / "o.rtb"), "--tol", "0.1"]) == 1
    line = _only_line(capsys.readouterr().err)
    assert line.startswith("rtenc: error: ") and "nope.npz" in line and "not found" in line
    assert not (tmp_path / "o.rtb").exists()


def test_nan_in_npz_is_exit_1(tmp_path, animation, capsys):
    vertices = animation.vertices.copy()
    vertices[3, 5, 1] = np.nan
    path = tmp_path / "nan.npz"
    np.savez(path, vertices=vertices, faces=animation.faces)
    assert rtenc.main([str(path), "-o", str(tmp_path / "o.rtb"), "--tol", "0.1"]) == 1
    line = _only_line(capsys.readouterr().err)
    assert "frame 3 vertex 5 coordinate y is not finite" in line
    assert os.listdir(tmp_path) == ["nan.npz"]


def _write_raw_pc2(path, vertices: np.ndarray) -> None:
    frames, points, _ = vertices.shape
    header = (
        b"POINTCACHE2\0"
        + np.array([1, points], "<i4").tobytes()
        + np.array([0.0, 1.0], "<f4").tobytes()
        + np.array([frames], "<i4").tobytes()
    )
    path.write_bytes(header + vertices.astype("<f4").tobytes())


def test_nan_late_in_a_stream_leaves_no_output(tmp_path, animation, capsys):
    """The PC2 is streamed: the NaN is met after windows were already written to the temporary file."""
    vertices = animation.vertices.copy()
    vertices[6, 0, 0] = np.inf
    cache = tmp_path / "bad.pc2"
    _write_raw_pc2(cache, vertices)
    write_animation(tmp_path / "base", Animation(animation.vertices[:1], animation.faces))
    base = next((tmp_path / "base").iterdir())
    before = sorted(os.listdir(tmp_path))
    assert (
        rtenc.main([str(cache), "--mesh", str(base), "-o", str(tmp_path / "o.rtb"), "--tol", "0.1", "--window", "2"])
        == 1
    )
    assert "frame 6 vertex 0 coordinate x is not finite" in _only_line(capsys.readouterr().err)
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    "argv",
    [
        ["IN", "-o", "OUT"],  # no --tol
        ["IN", "-o", "OUT", "--tol", "-1"],
        ["IN", "-o", "OUT", "--tol", "abc"],
        ["IN", "-o", "OUT", "--tol", "0.1", "--metric", "rms"],
        ["IN", "-o", "OUT", "--tol", "0.1", "--jobs", "0"],
        ["IN", "-o", "OUT", "--tol", "0.1", "--order", "canonical", "--mesh-codec", "raw"],
        ["IN", "-o", "OUT", "--tol", "0.1", "--order", "faces"],
        [],
    ],
)
def test_bad_usage_is_exit_2(npz_path, tmp_path, argv, capsys):
    argv = [str(npz_path) if a == "IN" else str(tmp_path / "o.rtb") if a == "OUT" else a for a in argv]
    assert rtenc.main(argv) == 2
    assert "usage: rtenc" in capsys.readouterr().err
    assert not (tmp_path / "o.rtb").exists()


def test_help_has_examples(capsys):
    assert rtenc.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "examples:" in text and "rtenc walk.npz -o walk.rtb" in text


def test_existing_output_needs_force(npz_path, tmp_path, capsys):
    out = tmp_path / "o.rtb"
    out.write_bytes(b"precious")
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL)]) == 2
    assert "exists (use --force" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL), "--force", "-q"]) == 0
    assert rtcodec.decode(out.read_bytes()).frame_count == 8


def _interrupt_after(monkeypatch, frame_count: int):
    original = Encoder.push
    calls = {"n": 0}

    def push(self, frame):
        calls["n"] += 1
        if calls["n"] > frame_count:
            raise KeyboardInterrupt
        return original(self, frame)

    monkeypatch.setattr(Encoder, "push", push)
    return calls


def test_interrupted_encode_leaves_nothing(npz_path, tmp_path, monkeypatch, capsys):
    calls = _interrupt_after(monkeypatch, 5)
    out = tmp_path / "o.rtb"
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL), "--window", "2"]) == 130
    assert calls["n"] == 6  # it was interrupted midway, after windows had been written
    assert "interrupted" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["in.npz"]  # no output, no temporary file


def test_interrupted_encode_keeps_an_existing_output(npz_path, tmp_path, monkeypatch):
    out = tmp_path / "o.rtb"
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL), "-q"]) == 0
    before = out.read_bytes()
    _interrupt_after(monkeypatch, 3)
    assert rtenc.main([str(npz_path), "-o", str(out), "--tol", "0.01", "--window", "2", "--force"]) == 130
    assert out.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["in.npz", "o.rtb"]


def test_output_mode_follows_umask(npz_path, tmp_path):
    out = tmp_path / "o.rtb"
    mask = os.umask(0o022)
    try:
        assert rtenc.main([str(npz_path), "-o", str(out), "--tol", str(TOL), "-q"]) == 0
    finally:
        os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o644


# --- the console script, as a real process ------------------------------------------------


def test_entry_point_reads_stdin_and_writes_stdout(npz_path, animation):
    result = subprocess.run(
        [sys.executable, "-m", "rtcodec.cli.rtenc", "-", "-o", "-", "--tol", str(TOL)],
        stdin=npz_path.open("rb"),
        capture_output=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr.decode().startswith("rtenc: 8 frames")
    decoded = rtcodec.decode(result.stdout, smooth=False)
    assert max_error(decoded.vertices, animation.vertices) <= TOL


def test_entry_point_exit_status_for_bad_input(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "rtcodec.cli.rtenc",
            str(tmp_path / "x.npz"),
            "-o",
            str(tmp_path / "y.rtb"),
            "--tol",
            "1",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 1
    assert result.stderr.startswith("rtenc: error: ") and "Traceback" not in result.stderr


def test_read_animation_agrees_with_encoded_input(npz_path, animation):
    # guard: the fixture file holds what the tests think it holds
    assert np.array_equal(read_animation(npz_path).vertices, animation.vertices)


def test_progress_bar_on_a_terminal(npz_path, tmp_path, monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    monkeypatch.setattr(rtenc, "ProgressBar", functools.partial(rtenc.ProgressBar, delay_s=0.0, min_interval_s=0.0))
    assert rtenc.main([str(npz_path), "-o", str(tmp_path / "o.rtb"), "--tol", str(TOL)]) == 0
    text = terminal.getvalue()
    assert "\rrtenc [" in text and "8/8 frames" in text
    assert text.splitlines()[-1].split("\r")[-1].startswith("rtenc: 8 frames")  # bar cleared, then the summary
    quiet = Terminal()
    monkeypatch.setattr(sys, "stderr", quiet)
    assert rtenc.main([str(npz_path), "-o", str(tmp_path / "q.rtb"), "--tol", str(TOL), "-q"]) == 0
    assert quiet.getvalue() == ""


def test_rank_jumps_flag_keeps_the_base_mesh_walks_to_rank_jumps(tmp_path):
    # squares with vertices of their own, faces in a random order: nearest jumps pay (spec base-mesh 9.4)
    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    base = (np.array([[x, y, 0.0] for y in range(10) for x in range(10)])[:, None] + corners).reshape(-1, 3)
    quads = np.arange(len(base)).reshape(-1, 4)
    pairs = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1)
    faces = pairs[np.random.default_rng(1).permutation(len(pairs))].reshape(-1, 3)
    source = tmp_path / "squares.npz"
    write_animation(source, Animation(np.stack([base, base + 0.1]).astype(np.float32), faces))
    versions = []
    for extra in ([], ["--rank-jumps"]):
        out = tmp_path / f"out{len(extra)}.rtb"
        assert rtenc.main([str(source), "-o", str(out), "--tol", "0.01", "--order", "vertices", *extra]) == 0
        versions.append(inspect(out)["mesh_version"])
    assert versions == [4, 2]
