"""The command line never loses a file: outputs that are inputs, folders of other files, signals,
full disks and read-only folders; and what users of such tools expect (version, default names,
messages in the command line's words, timing kept through rtenc -> rtdec)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rtcodec
from rtcodec.cli import rtdec, rtdemo, rtenc, rtinfo
from rtcodec.cli.signals import Terminated
from rtcodec.format.constants import VERSION_MAJOR, VERSION_MINOR
from rtcodec.io import read_animation, write_animation
from rtcodec.samples import sample_animation

TOL = 0.004


@pytest.fixture(scope="module")
def animation():
    return sample_animation(9, ring_count=12, side_count=8)


@pytest.fixture(scope="module")
def rtb_bytes(animation):
    return rtcodec.encode(animation, tol=TOL)


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` (relative path -> content hash, or 'dir', or 'link -> target')."""
    entries = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            path = Path(root) / name
            key = str(path.relative_to(folder))
            if path.is_symlink():
                entries[key] = f"link -> {os.readlink(path)}"
            elif path.is_dir():
                entries[key] = "dir"
            else:
                entries[key] = hashlib.sha1(path.read_bytes()).hexdigest()
    return entries


# --- outputs that are inputs ----------------------------------------------------------------------


def test_rtdec_force_into_a_folder_keeps_the_users_files(tmp_path, rtb_bytes, capsys):
    source = tmp_path / "cow.rtb"
    source.write_bytes(rtb_bytes)
    shot = tmp_path / "shot"
    shot.mkdir()
    (shot / "notes.txt").write_text("mine")
    assert rtdec.main([str(source), "-o", str(shot), "--force", "-q"]) == 0
    assert (shot / "notes.txt").read_text() == "mine"
    assert sorted(os.listdir(shot)) == [f"frame_{i:04d}.obj" for i in range(1, 10)] + ["notes.txt"]
    # decoding fewer frames into the same folder would leave frames 4..9 mixed in: refused
    before = snapshot(tmp_path)
    assert rtdec.main([str(source), "-o", str(shot), "--force", "--frames", "0:3"]) == 2
    assert "frame_0004.obj" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_rtdec_into_the_folder_holding_its_input_is_refused(tmp_path, rtb_bytes, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    (work / "in.rtb").write_bytes(rtb_bytes)
    before = snapshot(tmp_path)
    monkeypatch.chdir(work)
    assert rtdec.main(["in.rtb", "-o", "../work", "--force"]) == 2
    assert "holds the input" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("how", ["same", "symlink", "hardlink"])
def test_rtenc_output_that_is_its_input_is_refused(tmp_path, animation, how, capsys):
    source = tmp_path / "walk.npz"
    write_animation(source, animation)
    output = source
    if how == "symlink":
        output = tmp_path / "alias.npz"
        output.symlink_to(source)
    elif how == "hardlink":
        output = tmp_path / "alias.npz"
        os.link(source, output)
    before = snapshot(tmp_path)
    assert rtenc.main([str(source), "-o", str(output), "--tol", "1%", "--force", "-q"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_rtdec_output_linked_to_its_input_is_refused(tmp_path, rtb_bytes, capsys):
    source = tmp_path / "in.rtb"
    source.write_bytes(rtb_bytes)
    (tmp_path / "out.npz").symlink_to(source)
    before = snapshot(tmp_path)
    assert rtdec.main([str(source), "-o", str(tmp_path / "out.npz"), "--force"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_rtenc_base_mesh_is_an_input_too(tmp_path, animation, capsys):
    cache = tmp_path / "walk.pc2"
    write_animation(cache, animation)
    base = tmp_path / "base.rtb"
    base.write_bytes(b"not really")  # the mesh file named as the output
    assert rtenc.main([str(cache), "--mesh", str(base), "-o", str(base), "--tol", "1%", "--force"]) == 2
    assert "is the input" in capsys.readouterr().err and base.read_bytes() == b"not really"


@pytest.mark.parametrize("name", ["newdir/", "existing"])
def test_rtenc_folder_output_is_refused_in_plain_words(tmp_path, animation, name, capsys):
    source = tmp_path / "walk.npz"
    write_animation(source, animation)
    (tmp_path / "existing").mkdir()
    before = snapshot(tmp_path)
    assert rtenc.main([str(source), "-o", f"{tmp_path}/{name}", "--tol", "1%"]) == 2
    err = capsys.readouterr().err
    assert "is a folder: rtenc writes one .rtb file" in err and ".tmp" not in err
    assert snapshot(tmp_path) == before


def test_rtenc_missing_output_folder_is_named(tmp_path, animation, capsys):
    source = tmp_path / "walk.npz"
    write_animation(source, animation)
    assert rtenc.main([str(source), "-o", str(tmp_path / "nowhere" / "w.rtb"), "--tol", "1%"]) == 2
    assert "the folder" in capsys.readouterr().err and not (tmp_path / "nowhere").exists()


# --- signals ------------------------------------------------------------------------------------------


def _wait_for(predicate, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.01)


def _temporary_entries(folder: Path) -> list[str]:
    return [name for name in os.listdir(folder) if name.endswith(".tmp")]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_rtenc_signal_leaves_no_temporary_file(tmp_path, signum):
    source = tmp_path / "long.npz"
    write_animation(source, sample_animation(240, ring_count=40, side_count=24))
    output = tmp_path / "long.rtb"
    output.write_bytes(b"old output")
    before = snapshot(tmp_path)
    process = subprocess.Popen(
        [sys.executable, "-m", "rtcodec.cli.rtenc", str(source), "-o", str(output), "--tol", "0.1%", "--force", "-q"],
        stderr=subprocess.PIPE,
    )
    try:
        _wait_for(lambda: _temporary_entries(tmp_path) or process.poll() is not None)
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            process.kill()
    assert process.returncode == 128 + signum, err
    assert snapshot(tmp_path) == before


def _staged_frame_written(folder: Path) -> bool:
    for name in os.listdir(folder):
        if name.endswith(".tmp"):
            with contextlib.suppress(FileNotFoundError):
                if any(os.scandir(folder / name)):
                    return True
    return False


def test_rtdec_sigterm_while_writing_obj_frames_leaves_nothing(tmp_path):
    source = tmp_path / "in.rtb"
    source.write_bytes(rtcodec.encode(sample_animation(600, ring_count=40, side_count=24), tol=0.05))
    shot = tmp_path / "shot"
    shot.mkdir()
    (shot / "notes.txt").write_text("mine")
    before = snapshot(tmp_path)
    process = subprocess.Popen(
        [sys.executable, "-m", "rtcodec.cli.rtdec", str(source), "-o", str(shot), "--force", "-q"],
        stderr=subprocess.PIPE,
    )
    try:
        # the staging folder inside shot/ appears, then frames go into it: signal after the first
        _wait_for(lambda: _staged_frame_written(shot) or process.poll() is not None)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            process.kill()
    assert process.returncode == 143, err
    assert snapshot(tmp_path) == before


def test_a_signal_during_the_commit_lets_the_command_complete(tmp_path, rtb_bytes, monkeypatch):
    """From the rename on, a signal is held: the output is complete and the exit status 0."""
    from rtcodec.cli import output_files

    source = tmp_path / "in.rtb"
    source.write_bytes(rtb_bytes)
    real_committing = output_files.committing

    @contextlib.contextmanager
    def committing_then_signalled():
        with real_committing():
            os.kill(os.getpid(), signal.SIGTERM)
            yield

    handler_before = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(output_files, "committing", committing_then_signalled)
    assert rtdec.main([str(source), "-o", str(tmp_path / "o.npz"), "-q"]) == 0
    assert read_animation(tmp_path / "o.npz").frame_count == 9
    assert sorted(os.listdir(tmp_path)) == ["in.rtb", "o.npz"]
    assert signal.getsignal(signal.SIGTERM) is handler_before  # the command's handler is gone again


@pytest.mark.parametrize("output", ["o.npz", "frames/"])
def test_a_signal_as_the_temporary_output_is_made_leaves_nothing(tmp_path, rtb_bytes, monkeypatch, output):
    """A signal that lands while the temporary file or folder is being created acts once its name
    is kept, so it is removed on the way out (the gap between creating and keeping it is held)."""
    import tempfile

    source = tmp_path / "in.rtb"
    source.write_bytes(rtb_bytes)
    real = {"mkstemp": tempfile.mkstemp, "mkdtemp": tempfile.mkdtemp}

    def signalled(name):
        def create(*args, **kwargs):
            made = real[name](*args, **kwargs)
            os.kill(os.getpid(), signal.SIGTERM)  # after the file exists, before its name is returned
            return made

        return create

    monkeypatch.setattr(tempfile, "mkstemp", signalled("mkstemp"))
    monkeypatch.setattr(tempfile, "mkdtemp", signalled("mkdtemp"))
    assert rtdec.main([str(source), "-o", str(tmp_path / output), "-q"]) == 143
    assert os.listdir(tmp_path) == ["in.rtb"]


# --- any failure or signal, any output path ---------------------------------------------------------

SCENARIOS = st.fixed_dictionaries(
    {
        "tool": st.sampled_from(["rtenc", "rtdec"]),
        "kind": st.sampled_from(["file", "folder"]),
        "existing": st.sampled_from(["none", "file", "empty folder", "folder with files", "input", "link to input"]),
        "force": st.booleans(),
        "failure": st.sampled_from(["none", "error", "terminated", "interrupted"]),
    }
)


def _run_scenario(root: Path, scenario: dict, animation, rtb_bytes, monkeypatch) -> tuple[int, dict, dict, Path]:
    tool = scenario["tool"]
    source = root / ("walk.npz" if tool == "rtenc" else "walk.rtb")
    if tool == "rtenc":
        write_animation(source, animation)
    else:
        source.write_bytes(rtb_bytes)
    suffix = ".rtb" if tool == "rtenc" else ".npz"
    output = root / ("out" + suffix if scenario["kind"] == "file" or tool == "rtenc" else "frames")
    existing = scenario["existing"]
    if existing == "file":
        output.write_bytes(b"precious")
    elif existing in ("empty folder", "folder with files"):
        output.mkdir()
        if existing == "folder with files":
            (output / "notes.txt").write_text("mine")
            (output / "frame_0001.obj").write_text("an old frame")
    elif existing == "input":
        output = source
    elif existing == "link to input":
        output.symlink_to(source)
    before = snapshot(root)
    failure = scenario["failure"]
    raised = {
        "error": rtcodec.CorruptDataError("injected"),
        "terminated": Terminated(signal.SIGTERM),
        "interrupted": KeyboardInterrupt(),
    }.get(failure)
    with monkeypatch.context() as patch:
        if raised is not None:

            def fail(*args, **kwargs):
                raise raised

            target = rtcodec.Encoder if tool == "rtenc" else rtcodec.Reader
            patch.setattr(target, "finish" if tool == "rtenc" else "__iter__", fail)
        argv = (
            [str(source), "-o", str(output), "-q"]
            + (["--tol", "1%"] if tool == "rtenc" else [])
            + (["--force"] if scenario["force"] else [])
        )
        status = (rtenc if tool == "rtenc" else rtdec).main(argv)
    return status, before, snapshot(root), output


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(scenario=SCENARIOS)
def test_after_any_outcome_the_folder_holds_what_it_held_or_that_plus_the_output(
    tmp_path_factory, animation, rtb_bytes, monkeypatch, scenario
):
    root = tmp_path_factory.mktemp("scenario")
    status, before, after, output = _run_scenario(root, scenario, animation, rtb_bytes, monkeypatch)
    expected_status = {"none": 0, "error": 1, "terminated": 143, "interrupted": 130}[scenario["failure"]]
    existing, tool, kind = scenario["existing"], scenario["tool"], scenario["kind"]
    refused = (
        existing in ("input", "link to input")
        or (not scenario["force"] and existing in ("file", "folder with files"))
        or (tool == "rtenc" and "folder" in existing)  # rtenc writes one file
        or (tool == "rtdec" and kind == "folder" and existing == "file")
    )  # frames need a folder
    if refused:
        assert status == 2
    else:
        assert status == expected_status
    if status != 0:
        assert after == before
        return
    added = {key: value for key, value in after.items() if before.get(key) != value}
    removed = set(before) - set(after)
    assert not removed
    name = output.name
    assert added and all(key == name or key.startswith(name + os.sep) for key in added)
    if scenario["existing"] == "folder with files":
        assert after[f"{name}/notes.txt"] == before[f"{name}/notes.txt"]


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs (root only; skipped where mounting is not allowed)."""
    mount = tmp_path / "small"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def test_full_disk_leaves_the_folder_as_it_was(small_tmpfs, tmp_path, capsys):
    source = tmp_path / "in.rtb"
    source.write_bytes(rtcodec.encode(sample_animation(30, ring_count=20, side_count=12), tol=0.05))
    (small_tmpfs / "notes.txt").write_text("mine")
    before = snapshot(small_tmpfs)
    for output in ("frames", "out.npz"):
        assert rtdec.main([str(source), "-o", str(small_tmpfs / output), "-q"]) == 1
        err = capsys.readouterr().err
        assert "No space left on device" in err and output in err and ".tmp" not in err
        assert snapshot(small_tmpfs) == before


def test_read_only_folder_is_a_clear_error(small_tmpfs, tmp_path, rtb_bytes, capsys):
    source = tmp_path / "in.rtb"
    source.write_bytes(rtb_bytes)
    (small_tmpfs / "notes.txt").write_text("mine")
    subprocess.run(["mount", "-o", "remount,ro", str(small_tmpfs)], check=True)
    before = snapshot(small_tmpfs)
    assert rtdec.main([str(source), "-o", str(small_tmpfs / "o.npz"), "-q"]) == 1
    assert "Read-only file system" in capsys.readouterr().err
    assert snapshot(small_tmpfs) == before


# --- what users expect of the command line ---------------------------------------------------------------


@pytest.mark.parametrize("tool", [rtenc, rtdec, rtinfo, rtdemo])
def test_version_names_package_and_format(tool, capsys):
    assert tool.main(["--version"]) == 0
    out = capsys.readouterr().out
    assert rtcodec.__version__ in out and f".rtb format {VERSION_MAJOR}.{VERSION_MINOR}" in out


def test_rtenc_usage_shows_required_arguments(capsys):
    assert rtenc.main([]) == 2
    assert "usage: rtenc INPUT --tol TOL [-o OUT.rtb]" in capsys.readouterr().err


def test_rtenc_default_output_name(tmp_path, animation, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    write_animation(tmp_path / "walk.npz", animation)
    assert rtenc.main(["walk.npz", "--tol", "1%", "-q"]) == 0
    assert rtcodec.decode((tmp_path / "walk.rtb").read_bytes()).frame_count == 9
    assert rtenc.main(["walk.npz", "--tol", "1%", "-q"]) == 2  # walk.rtb exists now
    assert "use --force" in capsys.readouterr().err
    write_animation(tmp_path / "frames", animation)
    assert rtenc.main(["frames/", "--tol", "1%", "-q"]) == 0 and (tmp_path / "frames.rtb").is_file()
    assert rtenc.main(["walk.rtb", "--tol", "1%"]) == 2
    assert "already an .rtb file" in capsys.readouterr().err


def test_rtenc_warns_about_a_name_without_rtb(tmp_path, animation, capsys):
    write_animation(tmp_path / "walk.npz", animation)
    assert rtenc.main([str(tmp_path / "walk.npz"), "-o", str(tmp_path / "x.foo"), "--tol", "1%"]) == 0
    assert "warning: the output" in capsys.readouterr().err and (tmp_path / "x.foo").is_file()


def test_rtenc_prints_reader_notes_as_warnings(tmp_path, capsys):
    frames = tmp_path / "quads"
    frames.mkdir()
    for index in range(3):
        (frames / f"f{index}.obj").write_text(f"v 0 0 {index}\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    assert rtenc.main([str(frames), "-o", str(tmp_path / "q.rtb"), "--tol", "0.01"]) == 0
    err = capsys.readouterr().err
    assert "rtenc: warning:" in err and "triangulated" in err


def test_standard_input_names_the_format_it_found(tmp_path):
    glb = b"glTF" + struct.pack("<II", 2, 20) + bytes(8)
    result = subprocess.run(
        [sys.executable, "-m", "rtcodec.cli.rtenc", "-", "-o", str(tmp_path / "o.rtb"), "--tol", "1"],
        input=glb,
        capture_output=True,
        timeout=120,
    )
    assert result.returncode == 1
    err = result.stderr.decode()
    assert "standard input takes .npz only" in err and "binary glTF" in err and "pickle" not in err


def test_obj_frames_that_differ_are_counted(tmp_path, capsys):
    frames = tmp_path / "seq"
    frames.mkdir()
    faces = "f 1 2 3\nf 1 3 4\nf 2 3 4\n"
    (frames / "a1.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n" + faces)
    (frames / "a2.obj").write_text("v 0 0 1\nv 1 0 0\nv 1 1 0\nv 0 1 0\n" + faces.replace("f 1 3 4", "f 1 4 3"))
    assert rtenc.main([str(frames), "-o", str(tmp_path / "o.rtb"), "--tol", "0.01", "-q"]) == 1
    err = capsys.readouterr().err
    assert "1 of 3 triangles differ, the first is triangle 1" in err


@pytest.mark.parametrize("name", ["cm.rtb.d/", "existing.d"])
def test_rtdec_folder_names_with_a_dot(tmp_path, rtb_bytes, name):
    source = tmp_path / "in.rtb"
    source.write_bytes(rtb_bytes)
    (tmp_path / "existing.d").mkdir()
    assert rtdec.main([str(source), "-o", f"{tmp_path}/{name}", "-q"]) == 0
    assert len(list((tmp_path / name.rstrip("/")).glob("frame_*.obj"))) == 9


# --- timing kept ------------------------------------------------------------------------------------------


def _pc2_header(path: Path) -> tuple[float, float, int]:
    _, _, _, start, rate, count = struct.unpack("<12siiffi", path.read_bytes()[:32])
    return start, rate, count


def test_pc2_start_frame_and_rate_survive_the_round_trip(tmp_path, animation):
    cache = tmp_path / "shot.pc2"
    frames = animation.vertices
    header = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, animation.vertex_count, 101.0, 1.0, len(frames))
    cache.write_bytes(header + frames.astype("<f4").tobytes())
    base = tmp_path / "base"
    write_animation(base, rtcodec.Animation(frames[:1], animation.faces))
    assert (
        rtenc.main(
            [str(cache), "--mesh", str(next(base.iterdir())), "-o", str(tmp_path / "s.rtb"), "--tol", "1%", "-q"]
        )
        == 0
    )
    assert rtcodec.open(tmp_path / "s.rtb").info.start_time == pytest.approx(101 / 30)
    assert rtdec.main([str(tmp_path / "s.rtb"), "-o", str(tmp_path / "back.pc2"), "-q"]) == 0
    assert _pc2_header(tmp_path / "back.pc2") == (101.0, 1.0, 9)
    assert rtdec.main([str(tmp_path / "s.rtb"), "-o", str(tmp_path / "part.pc2"), "--frames", "2::3", "-q"]) == 0
    assert _pc2_header(tmp_path / "part.pc2") == (103.0, 3.0, 3)


def test_mdd_and_npz_times_survive_the_round_trip(tmp_path, animation):
    shifted = rtcodec.Animation(animation.vertices, animation.faces, fps=24.0, start_time=2.5)
    write_animation(tmp_path / "in.npz", shifted)
    assert rtenc.main([str(tmp_path / "in.npz"), "-o", str(tmp_path / "s.rtb"), "--tol", "1%", "-q"]) == 0
    assert rtdec.main([str(tmp_path / "s.rtb"), "-o", str(tmp_path / "out.npz"), "--frames", "4:8:2", "-q"]) == 0
    part = read_animation(tmp_path / "out.npz")
    assert part.start_time == pytest.approx(2.5 + 4 / 24) and part.fps == pytest.approx(12.0)
    assert rtdec.main([str(tmp_path / "s.rtb"), "-o", str(tmp_path / "out.mdd"), "-q"]) == 0
    times = np.frombuffer((tmp_path / "out.mdd").read_bytes()[8 : 8 + 4 * 9], dtype=">f4")
    assert np.allclose(times, 2.5 + np.arange(9) / 24)
    assert read_animation(tmp_path / "out.mdd", mesh=animation.faces).start_time == pytest.approx(2.5)


def test_time_chunk_only_when_the_start_is_not_zero(animation):
    assert "TIME" not in rtcodec.inspect(rtcodec.encode(animation, tol=TOL))["bytes_per_tag"]
    shifted = rtcodec.Animation(animation.vertices, animation.faces, start_time=-1.0)
    data = rtcodec.encode(shifted, tol=TOL)
    assert rtcodec.inspect(data)["start_time"] == -1.0 and rtcodec.decode(data).start_time == -1.0


# --- progress ------------------------------------------------------------------------------------------


def test_encoder_reports_the_stages_of_a_window(animation):
    from rtcodec.progress import reporting

    class Log:
        def __init__(self):
            self.stages, self.details, self.shares, self.finished_frames = [], [], [], []

        def stage(self, text):
            self.stages.append(text)

        def detail(self, text, share):
            self.details.append(text)
            self.shares.append(share)

        def finished(self, frames):
            self.finished_frames.append(frames)

    log = Log()
    with reporting(log):
        rtcodec.encode(animation, tol=TOL, window=4)
    assert any("segmenting pieces" in text for text in log.stages)
    assert log.finished_frames == [4, 8, 9]
    assert any(text.endswith(f"/{animation.vertex_count} vertices in pieces") for text in log.details)
    for text, share in zip(log.details, log.shares, strict=False):
        if text.endswith("vertices in pieces"):  # the share is the count the text gives
            placed, total = map(int, text.split()[0].split("/"))
            assert share == placed / total and 0 < share <= 1
