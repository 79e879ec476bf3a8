"""Write an .rtb file frame by frame: :class:`Writer` (``rtcodec.open(path, "wb", ...)``).

A writer wraps an :class:`~rtcodec.stream.encoder.Encoder`: ``write(frame)`` pushes a frame and
writes whatever chunks that completes, ``close()`` finishes the stream and, when the file can seek,
rewrites HEAD's smoothing recommendation with the one that held over every frame (spec 4.2). Given
a path, it writes a temporary file beside it and renames it over the path on a successful close;
an error, or leaving a ``with`` block by an exception, removes the temporary file and leaves the
path as it was.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidArgumentError, OutputFileError, describe
from ..format.constants import FILE_HEADER_SIZE
from .encoder import Encoder, EncodeStats

__all__ = ["Writer"]


class Writer:
    """An .rtb stream written frame by frame to ``sink`` (a path or a binary file).

    ``faces``: int ``(f, 3)``. ``vertex_count``: vertices per frame (default: the first frame's).
    The other keyword arguments are :class:`~rtcodec.stream.encoder.Encoder`'s (``tol`` among
    them, required). A file object given as ``sink`` is written from where it stands and left
    open; a path is owned (see the module docstring).
    """

    def __init__(
        self,
        sink: str | os.PathLike | BinaryIO,
        faces: ArrayLike,
        *,
        vertex_count: int | None = None,
        **encoder_options,
    ):
        if "tol" not in encoder_options:
            raise InvalidArgumentError(describe("a writer needs a tolerance", expected="tol=...", found="none"))
        self._faces = faces
        self._options = encoder_options
        self._path: Path | None = None
        self._staging: Path | None = None
        self.encoder: Encoder | None = None
        if vertex_count is not None:
            self.encoder = Encoder(faces, vertex_count, **encoder_options)
        if isinstance(sink, (str, os.PathLike)):
            self._path = Path(sink)
            self._sink, self._staging = _create_beside(self._path)
        else:
            self._sink = sink
        self._start = _tell(self._sink)
        self.closed = False

    def write(self, frame: ArrayLike) -> None:
        """Encode one frame ``(n, 3)``."""
        if self.closed:
            raise InvalidArgumentError("write() on a closed writer")
        try:
            if self.encoder is None:
                shape = np.shape(frame)
                if len(shape) != 2 or shape[1] != 3:
                    raise InvalidArgumentError(describe("a frame must be (n, 3)", found=shape, field="frame 0"))
                self.encoder = Encoder(self._faces, shape[0], **self._options)
            self._sink.write(self.encoder.push(frame))
        except BaseException:
            self.abort()
            raise

    def close(self) -> None:
        """Finish the stream (every frame written; a ``frame_count`` given must have been met)."""
        if self.closed:
            return
        try:
            if self.encoder is None:
                raise InvalidArgumentError("a writer closed before its first frame: an .rtb file holds at least one")
            self._sink.write(self.encoder.finish())
            encoder = self.encoder
            if self._start is not None and encoder.final_smoothing != encoder.header_smoothing:
                # HEAD was written with the first window; put in the recommendation that held for all frames
                end = self._sink.tell()
                self._sink.seek(self._start + FILE_HEADER_SIZE)
                self._sink.write(encoder.header_chunk(encoder.final_smoothing))
                self._sink.seek(end)
            if self._staging is not None:
                self._sink.close()
                os.replace(self._staging, self._path)
                self._staging = None
        except BaseException:
            self.abort()
            raise
        self.closed = True

    def abort(self) -> None:
        """Stop without finishing: a path's temporary file is removed, the path left as it was."""
        self.closed = True
        if self._staging is not None:
            with contextlib.suppress(OSError):
                self._sink.close()
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._staging)
            self._staging = None

    @property
    def stats(self) -> EncodeStats | None:
        """The encoder's :class:`~rtcodec.stream.encoder.EncodeStats` (complete after close)."""
        return None if self.encoder is None else self.encoder.stats

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _create_beside(path: Path) -> tuple[BinaryIO, Path]:
    """A new temporary file in ``path``'s folder (mode 0666 less the umask, as a plain create)."""
    if path.is_dir():
        raise OutputFileError(describe("the output is a folder", expected="a file name", found=str(path)))
    for attempt in range(100):
        staging = path.with_name(f".{path.name}.{os.getpid()}.{attempt}.tmp")
        try:
            descriptor = os.open(staging, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputFileError(describe(f"cannot create the output ({exc.strerror})", field=str(path))) from None
        return os.fdopen(descriptor, "w+b"), staging
    raise OutputFileError(describe("no free temporary name beside the output", field=str(path)))


def _tell(sink: BinaryIO) -> int | None:
    """Where ``sink`` stands, or None when it cannot seek (a pipe)."""
    try:
        return sink.tell() if sink.seekable() else None
    except (AttributeError, OSError):
        return None
