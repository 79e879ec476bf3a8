"""rtcodec.open(path, "wb"): a writer that takes frames one at a time, owns the HEAD rewrite, and
leaves a path as it was when it fails."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

import rtcodec
from rtcodec.samples import sample_animation
from rtcodec.stream.writer import Writer


@pytest.fixture(scope="module")
def animation() -> rtcodec.Animation:
    return sample_animation(24, ring_count=12, side_count=8)


def _options(animation: rtcodec.Animation) -> dict:
    return dict(tol=0.01, fps=animation.fps, frame_count=len(animation.vertices), metadata=animation.metadata)


def test_writing_a_path_gives_encode_bytes(tmp_path: Path, animation):
    path = tmp_path / "walk.rtb"
    with rtcodec.open(path, "wb", faces=animation.faces, **_options(animation)) as writer:
        assert isinstance(writer, Writer)
        for frame in animation.vertices:
            writer.write(frame)
    assert path.read_bytes() == rtcodec.encode(animation, tol=0.01)
    assert os.listdir(tmp_path) == ["walk.rtb"]
    assert writer.stats.total_size == path.stat().st_size and writer.stats.max_error <= 0.01
    with rtcodec.open(path) as reader:
        assert len(reader) == len(animation.vertices)


def test_the_head_is_rewritten_on_a_seekable_file_only(animation):
    """On a file that seeks, HEAD holds the smoothing that held over every frame (as encode_to
    writes it); on a pipe, the one written with the first window."""
    seekable = io.BytesIO()
    with rtcodec.open(seekable, "wb", faces=animation.faces, **_options(animation)) as writer:
        for frame in animation.vertices:
            writer.write(frame)
    assert seekable.getvalue() == rtcodec.encode(animation, tol=0.01)
    assert not seekable.closed  # a file object given is left open

    class Pipe(io.BytesIO):
        def seekable(self) -> bool:
            return False

    pipe = Pipe()
    with rtcodec.open(pipe, "wb", faces=animation.faces, **_options(animation)) as writer:
        for frame in animation.vertices:
            writer.write(frame)
    encoder = writer.encoder
    info = rtcodec.inspect(pipe.getvalue())
    assert (info["sigma"], info["tau"]) == encoder.header_smoothing
    info = rtcodec.inspect(seekable.getvalue())
    assert (info["sigma"], info["tau"]) == encoder.final_smoothing
    if encoder.header_smoothing == encoder.final_smoothing:
        assert pipe.getvalue() == seekable.getvalue()
    else:
        assert pipe.getvalue() != seekable.getvalue()


def test_vertex_count_comes_from_the_first_frame(tmp_path: Path, animation):
    path = tmp_path / "a.rtb"
    with rtcodec.open(path, "wb", faces=animation.faces, tol=0.01) as writer:
        assert writer.encoder is None
        writer.write(animation.vertices[0])
        assert writer.encoder.vertex_count == animation.vertices.shape[1]
        writer.write(animation.vertices[1])
    assert rtcodec.decode(path.read_bytes()).vertices.shape == (2, animation.vertices.shape[1], 3)


def test_an_error_leaves_the_path_as_it_was(tmp_path: Path, animation):
    path = tmp_path / "keep.rtb"
    path.write_bytes(b"old")
    with pytest.raises(rtcodec.InvalidAnimationError):
        with rtcodec.open(path, "wb", faces=animation.faces, tol=0.01) as writer:
            writer.write(animation.vertices[0])
            writer.write(animation.vertices[0][:-1])  # one vertex short
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["keep.rtb"]
    with pytest.raises(RuntimeError):
        with rtcodec.open(path, "wb", faces=animation.faces, tol=0.01) as writer:
            writer.write(animation.vertices[0])
            raise RuntimeError("the caller's own failure")
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["keep.rtb"]


def test_a_short_stream_fails_at_close_and_leaves_nothing(tmp_path: Path, animation):
    path = tmp_path / "short.rtb"
    writer = rtcodec.open(path, "wb", faces=animation.faces, tol=0.01, frame_count=5)
    writer.write(animation.vertices[0])
    with pytest.raises(rtcodec.RtcodecError, match="frame"):
        writer.close()
    assert os.listdir(tmp_path) == []
    empty = rtcodec.open(path, "wb", faces=animation.faces, tol=0.01)
    with pytest.raises(rtcodec.InvalidArgumentError, match="first frame"):
        empty.close()
    assert os.listdir(tmp_path) == []


def test_open_refuses_what_its_mode_does_not_take(tmp_path: Path, animation):
    with pytest.raises(rtcodec.InvalidArgumentError, match="faces"):
        rtcodec.open(tmp_path / "x.rtb", "wb", tol=0.01)
    with pytest.raises(rtcodec.InvalidArgumentError, match="tol"):
        rtcodec.open(tmp_path / "x.rtb", "wb", faces=animation.faces)
    with pytest.raises(rtcodec.InvalidArgumentError, match="mode='wb'"):
        rtcodec.open(tmp_path / "x.rtb", faces=animation.faces, tol=0.01)
    with pytest.raises(rtcodec.InvalidArgumentError, match="reader's"):
        rtcodec.open(tmp_path / "x.rtb", "wb", faces=animation.faces, tol=0.01, sigma=1)
    with pytest.raises(rtcodec.InvalidArgumentError, match="unknown mode"):
        rtcodec.open(tmp_path / "x.rtb", "ab")
    with pytest.raises(rtcodec.InvalidArgumentError, match="encode_to"):
        rtcodec.open(tmp_path / "x.rtb", "wb", faces=animation.faces, tol="1%")
    with pytest.raises(rtcodec.OutputFileError, match="folder"):
        rtcodec.open(tmp_path, "wb", faces=animation.faces, tol=0.01)
    assert os.listdir(tmp_path) == []


def test_a_write_after_close_is_refused(tmp_path: Path, animation):
    with rtcodec.open(tmp_path / "a.rtb", "wb", faces=animation.faces, tol=0.01) as writer:
        writer.write(animation.vertices[0])
    with pytest.raises(rtcodec.InvalidArgumentError, match="closed"):
        writer.write(animation.vertices[1])
    assert np.asarray(rtcodec.decode((tmp_path / "a.rtb").read_bytes()).vertices).shape[0] == 1
