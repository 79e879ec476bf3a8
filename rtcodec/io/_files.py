"""File helpers shared by the format modules: atomic writes and path checks."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import InputFileError, InvalidAnimationError, describe

__all__ = ["atomic_write", "atomic_directory", "require_file", "file_size", "read_exactly"]


def require_file(path: Path) -> Path:
    """Return ``path`` if it is an existing regular file, else raise :class:`InputFileError`."""
    if not path.exists():
        raise InputFileError(describe("file not found", path=path))
    if not path.is_file():
        raise InputFileError(describe("not a regular file", path=path))
    return path


def file_size(path: Path) -> int:
    """Size of ``path`` in bytes; :class:`InputFileError` if it cannot be read."""
    try:
        return os.stat(require_file(path)).st_size
    except OSError as error:
        raise InputFileError(describe(f"cannot stat file ({error.strerror})", path=path)) from error


def iter_point_frames(
    path: Path, *, data_offset: int, frame_count: int, point_count: int, dtype: str, what: str
) -> Iterator[np.ndarray]:
    """Yield float32 ``(point_count, 3)`` frames stored back to back from ``data_offset``, one read
    per frame (PC2 and MDD bodies). A short frame or a non-finite coordinate is an error naming the
    frame (``what`` is its name: "frame" or "sample"), the offset and the file."""
    frame_size = point_count * 12
    try:
        stream = open(path, "rb", buffering=0)  # one read per frame, no read-ahead
    except OSError as error:
        raise InputFileError(describe(f"cannot open file ({error.strerror})", path=path)) from error
    with stream:
        stream.seek(data_offset)
        for index in range(frame_count):
            offset = data_offset + index * frame_size
            raw = read_exactly(stream, frame_size)
            if len(raw) != frame_size:
                raise InputFileError(
                    describe(
                        f"{what} {index} is truncated (file shrank?)",
                        expected=f"{frame_size} bytes",
                        found=f"{len(raw)} bytes",
                        offset=offset,
                        path=path,
                    )
                )
            frame = np.frombuffer(raw, dtype=dtype).astype(np.float32).reshape(-1, 3)
            finite = np.isfinite(frame)
            if not finite.all():
                vertex, axis = divmod(int(np.flatnonzero(~finite)[0]), 3)
                raise InvalidAnimationError(
                    describe(
                        f"frame {index} vertex {vertex} coordinate {'xyz'[axis]} is not finite",
                        expected="a finite float32",
                        found=float(frame[vertex, axis]),
                        offset=offset + 12 * vertex + 4 * axis,
                        path=path,
                    )
                )
            yield frame


def read_exactly(stream: BinaryIO, size: int) -> bytes:
    """Read up to ``size`` bytes, retrying short reads of unbuffered files; shorter only at EOF."""
    parts = []
    remaining = size
    while remaining > 0:
        chunk = stream.read(remaining)
        if not chunk:
            break
        parts.append(chunk)
        remaining -= len(chunk)
    return b"".join(parts)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def give_default_mode(path: Path) -> None:
    """Temporary files and directories are private (0600/0700); give a result the usual mode
    (0666/0777 less the umask), and a directory's files too."""
    mask = _umask()
    if path.is_dir():
        os.chmod(path, 0o777 & ~mask)
        for entry in os.scandir(path):
            if entry.is_file(follow_symlinks=False):
                os.chmod(entry.path, 0o666 & ~mask)
    else:
        os.chmod(path, 0o666 & ~mask)


@contextlib.contextmanager
def atomic_write(
    path: Path,
    *,
    creating: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext,
    committing: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext,
) -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path`` for writing; rename it to ``path`` on success.

    On any exception the temporary file is removed, so ``path`` never holds a partial file.
    ``creating`` and ``committing`` are entered around making the temporary file (and keeping its
    name) and around the rename: the command line holds signals there.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputFileError(describe("output directory does not exist", path=directory))
    temp_name = None
    try:
        with creating():
            handle, temp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
        with os.fdopen(handle, "wb") as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        give_default_mode(Path(temp_name))
        with committing():
            os.replace(temp_name, path)
    except BaseException:
        if temp_name is not None:
            with contextlib.suppress(OSError):
                os.unlink(temp_name)
        raise


@contextlib.contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; rename it to ``path`` on success.

    ``path`` must not exist or be an empty directory (an existing non-empty directory is
    refused rather than mixed with new files). On failure the temporary directory is removed.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputFileError(describe("output path exists and is not a directory", path=path))
        if any(path.iterdir()):
            raise InputFileError(
                describe("output directory is not empty", expected="a new or empty directory", path=path)
            )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputFileError(describe("output directory's parent does not exist", path=parent))
    temp_dir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent))
    try:
        yield temp_dir
        give_default_mode(temp_dir)
        if path.exists():
            path.rmdir()
        os.replace(temp_dir, path)
    except BaseException:
        shutil.rmtree(temp_dir, ignore_errors=True)
        raise
