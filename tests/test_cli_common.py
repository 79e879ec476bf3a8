"""rtcodec.cli.common and .output_files: the progress bar, safe outputs, tolerance parsing,
error-to-exit-status mapping."""

from __future__ import annotations

import argparse
import io
import os
import time

import pytest

from rtcodec.cli.common import (
    EXIT_DATA,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    ProgressBar,
    UsageError,
    format_seconds,
    format_size,
    parse_tolerance,
    run,
)
from rtcodec.cli.output_files import staged_file, staged_frames_folder, staged_path
from rtcodec.cli.signals import Terminated
from rtcodec.errors import CorruptDataError, OutputFileError


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_progress_waits_then_draws_at_most_ten_times_a_second():
    stream, clock = Terminal(), Clock()
    bar = ProgressBar(100, label="rtenc", stream=stream, clock=clock)
    for _ in range(10):  # the first 0.4 s: a short job prints nothing
        clock.now += 0.04
        bar.update()
    assert stream.getvalue() == ""
    for _ in range(90):  # 0.01 s a frame for 0.9 s: at most 10 draws
        clock.now += 0.01
        bar.update()
    assert 1 <= bar.draw_count <= 10
    last = stream.getvalue().split("\r")[-1]
    assert last.startswith("rtenc [") and "/100 frames" in last and "frames/s" in last
    bar.close()
    assert stream.getvalue().endswith("\r")
    assert stream.getvalue().split("\r")[-2].strip() == ""  # the line was blanked


def test_progress_line_content():
    clock = Clock()
    bar = ProgressBar(40, label="rtdec", stream=Terminal(), clock=clock)
    bar.done = 10
    assert bar.line(clock.now + 2.0) == "rtdec [######..................] 10/40 frames  5.0 frames/s  0:02 elapsed"
    unknown = ProgressBar(None, label="rtenc", stream=Terminal(), clock=clock)
    unknown.done = 3
    assert unknown.line(clock.now + 1.0) == "rtenc 3 frames  3.0 frames/s  0:01 elapsed"


def test_progress_off_when_not_a_terminal_or_quiet():
    clock = Clock()
    for bar in (
        ProgressBar(5, label="x", stream=io.StringIO(), clock=clock),
        ProgressBar(5, label="x", stream=Terminal(), enabled=False, clock=clock),
    ):
        for _ in range(5):
            clock.now += 1.0
            bar.update()
        bar.close()
        assert bar.stream.getvalue() == "" and bar.done == 5


def test_staged_file_replaces_only_on_success(tmp_path):
    target = tmp_path / "out.rtb"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt), staged_file(str(target)) as sink:
        sink.write(b"partial")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.rtb"]
    with staged_file(str(target)) as sink:
        sink.write(b"new")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["out.rtb"]


def test_staged_path_replaces_a_file_only_on_success(tmp_path):
    target = tmp_path / "o.npz"
    target.write_bytes(b"old")
    with pytest.raises(Terminated), staged_path(str(target)) as staged:
        staged.write_bytes(b"partial")
        raise Terminated(15)
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["o.npz"]
    with staged_path(str(target)) as staged:
        staged.write_bytes(b"new")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["o.npz"]


def _write_frames(staged, count):
    staged.mkdir()
    for index in range(count):
        (staged / f"frame_{index + 1:04d}.obj").write_text(f"new {index}")


def test_staged_frames_folder_new_folder_appears_whole(tmp_path):
    target = tmp_path / "frames"
    with pytest.raises(RuntimeError), staged_frames_folder(str(target)) as staged:
        _write_frames(staged, 2)
        raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []
    with staged_frames_folder(str(target) + "/") as staged:
        _write_frames(staged, 2)
    assert sorted(os.listdir(target)) == ["frame_0001.obj", "frame_0002.obj"] and os.listdir(tmp_path) == ["frames"]


def test_staged_frames_folder_replaces_only_its_frame_files(tmp_path):
    target = tmp_path / "shot"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    (target / "frame_0001.obj").write_text("old")
    with pytest.raises(RuntimeError), staged_frames_folder(str(target)) as staged:
        _write_frames(staged, 2)
        raise RuntimeError("boom")
    assert sorted(os.listdir(target)) == ["frame_0001.obj", "notes.txt"]
    assert (target / "frame_0001.obj").read_text() == "old"
    with staged_frames_folder(str(target)) as staged:
        _write_frames(staged, 2)
    assert sorted(os.listdir(target)) == ["frame_0001.obj", "frame_0002.obj", "notes.txt"]
    assert (target / "notes.txt").read_text() == "mine" and (target / "frame_0002.obj").read_text() == "new 1"


def test_staged_frames_folder_refuses_stray_frames(tmp_path):
    target = tmp_path / "shot"
    target.mkdir()
    (target / "frame_0003.obj").write_text("left from a longer sequence")
    with pytest.raises(UsageError, match="frame_0003.obj"), staged_frames_folder(str(target)) as staged:
        _write_frames(staged, 2)
    assert os.listdir(target) == ["frame_0003.obj"]


def test_output_errors_name_the_output_not_a_temporary_path(tmp_path):
    with pytest.raises(OutputFileError) as caught, staged_file(str(tmp_path / "missing" / "o.rtb")):
        pass
    assert "missing" in str(caught.value) and ".tmp" not in str(caught.value)


def test_parse_tolerance():
    assert parse_tolerance("0.01") == (0.01, False)
    assert parse_tolerance("0.5%") == (0.005, True)
    assert parse_tolerance("0") == (0.0, False)
    for bad in ("-1", "nan", "inf", "x", "%"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_tolerance(bad)


def test_format_seconds():
    assert format_seconds(5.4) == "0:05"
    assert format_seconds(75.2) == "1:15"
    assert format_seconds(3725) == "1:02:05"


def test_progress_shows_stage_elapsed_and_estimate():
    bar = ProgressBar(200, label="rtenc", stream=Terminal(), clock=Clock(), delay_s=0)
    bar.update(200)
    bar.stage("frames 0-199: fitting 32 bones")
    assert "fitting 32 bones" in bar.line(110.0) and "0:10 elapsed" in bar.line(110.0)
    assert "left" not in bar.line(110.0)
    bar.finished(50)
    assert "~0:30 left" in bar.line(110.0)


def test_progress_estimates_a_stage_from_the_share_its_detail_measures():
    clock = Clock()
    bar = ProgressBar(200, label="rtenc", stream=Terminal(), clock=clock, delay_s=0)
    bar.update(200)
    clock.now = 104.0
    bar.stage("frames 0-199: segmenting pieces")  # the stage starts at 4 s
    bar.detail("10/200 vertices in pieces", 0.04)
    assert "left" not in bar.line(106.0)  # below MIN_SHARE: no guess yet
    bar.detail("50/200 vertices in pieces", 0.25)
    line = bar.line(114.0)  # 10 s into the stage, a quarter done
    assert "(50/200 vertices in pieces)" in line and "0:14 elapsed, ~0:30 left in this stage" in line
    bar.stage("frames 0-199: fitting 32 bones")
    assert "left" not in bar.line(115.0)  # a new stage forgets the old share
    bar.detail("merging 12 pieces")
    assert "left" not in bar.line(116.0)
    bar.finished(100)
    assert "~0:16 left" in bar.line(116.0) and "in this stage" not in bar.line(116.0)


def test_format_size():
    assert format_size(1023) == "1023 B"
    assert format_size(1536) == "1.50 KiB"
    assert format_size(3 << 20) == "3.00 MiB"


def _parser():
    parser = argparse.ArgumentParser(prog="tool")
    parser.add_argument("x")
    return parser


@pytest.mark.parametrize(
    ("error", "status", "message"),
    [
        (CorruptDataError("bad\nbytes (chunk 'RTTB')"), EXIT_DATA, "tool: error: bad bytes (chunk 'RTTB')"),
        (
            FileNotFoundError(2, "No such file or directory", "a.npz"),
            EXIT_DATA,
            "tool: error: No such file or directory (a.npz)",
        ),
        (UsageError("nonsense"), EXIT_USAGE, "tool: error: nonsense"),
        (KeyboardInterrupt(), EXIT_INTERRUPTED, "tool: interrupted"),
        (Terminated(15), 143, "tool: terminated by SIGTERM"),
        (Terminated(1), 129, "tool: terminated by SIGHUP"),
    ],
)
def test_run_maps_errors_to_exit_status(capsys, error, status, message):
    def body(args):
        raise error

    assert run("tool", _parser(), body, ["x"]) == status
    assert capsys.readouterr().err.strip().splitlines()[-1] == message


@pytest.mark.parametrize(
    ("signum", "status", "replacement"), [(15, 143, TypeError), (1, 129, OSError), (2, 130, ValueError)]
)
def test_a_signal_whose_exception_a_library_replaced_still_ends_with_its_status(capsys, signum, status, replacement):
    """numpy can catch the exception a signal handler raised inside its code and raise its own:
    the command still exits with 128 + signal, quietly, not with a traceback or exit 1."""

    def body(args):
        try:
            os.kill(os.getpid(), signum)
            time.sleep(5)  # the handler raises here
        except BaseException:
            raise replacement("cannot compare structured arrays") from None
        return 0

    assert run("tool", _parser(), body, ["x"]) == status
    assert "cannot compare" not in capsys.readouterr().err


def test_run_returns_argparse_status(capsys):
    assert run("tool", _parser(), lambda args: 0, []) == EXIT_USAGE
    assert run("tool", _parser(), lambda args: 0, ["--help"]) == 0
    assert run("tool", _parser(), lambda args: 7, ["x"]) == 7


def test_bugs_keep_their_traceback():
    def body(args):
        raise ZeroDivisionError

    with pytest.raises(ZeroDivisionError):
        run("tool", _parser(), body, ["x"])
