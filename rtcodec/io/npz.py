"""NumPy ``.npz`` animations: keys ``vertices`` (frames, n, 3), ``faces`` (f, 3), optional ``fps``
and ``start_time`` (seconds of frame 0).

Other keys are ignored on reading. Writing stores those keys (``start_time`` only when not 0),
uncompressed (``np.savez``) so that float32 and int32 values round-trip bit for bit.
"""

from __future__ import annotations

import io
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import InputFileError, describe
from ._files import atomic_write, require_file

__all__ = ["NpzAnimation", "read_npz", "save_npz", "write_npz"]


@dataclass(frozen=True)
class NpzAnimation:
    """The arrays of an animation ``.npz`` as stored (no validation beyond presence)."""

    vertices: np.ndarray
    faces: np.ndarray
    fps: float | None  # None: no 'fps' key
    start_time: float  # 0 without a 'start_time' key


_DEFLATE_MAX_RATIO = 1032  # deflate cannot expand input by more than about 1032:1


def _read_array(archive: zipfile.ZipFile, name: str, path: Path, archive_size: int) -> np.ndarray:
    """Member ``name.npy`` as an array, its declared shape checked against its stored size
    (and that size against what the file can hold) before anything is allocated."""
    info = archive.getinfo(name + ".npy")
    where = dict(path=path)
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise InputFileError(
            describe(
                f"npz member {name!r} uses an unsupported compression method",
                expected="stored or deflated",
                found=info.compress_type,
                **where,
            )
        )
    ceiling = (
        info.compress_size
        if info.compress_type == zipfile.ZIP_STORED
        else info.compress_size * _DEFLATE_MAX_RATIO + 1024
    )
    if info.compress_size > archive_size or info.file_size > ceiling:
        raise InputFileError(
            describe(
                f"npz member {name!r} declares more bytes than the file can hold",
                expected=f"<= {min(ceiling, archive_size * _DEFLATE_MAX_RATIO)} bytes",
                found=info.file_size,
                **where,
            )
        )
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
        else:
            raise InputFileError(describe(f"npz member {name!r} has an unknown .npy version", found=version, **where))
        if dtype.hasobject:
            raise InputFileError(describe(f"npz member {name!r} holds Python objects", expected="numbers", **where))
        header_size = member.tell()
        data_size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if data_size != info.file_size - header_size:
            raise InputFileError(
                describe(
                    f"npz member {name!r}: declared shape does not match its data",
                    expected=f"{info.file_size - header_size} bytes",
                    found=f"shape {shape} of {dtype} = {data_size} bytes",
                    **where,
                )
            )
        data = member.read(data_size)
    if len(data) != data_size:
        raise InputFileError(
            describe(f"npz member {name!r} is truncated", expected=data_size, found=len(data), **where)
        )
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _one_number(archive: zipfile.ZipFile, name: str, path: object, size: int) -> float:
    array = _read_array(archive, name, path, size)
    if array.size != 1 or not np.issubdtype(array.dtype, np.number):
        raise InputFileError(
            describe(f"npz {name!r} must be one number", found=f"shape {array.shape}, dtype {array.dtype}", path=path)
        )
    value = float(array.reshape(()))
    if not np.isfinite(value):
        raise InputFileError(describe(f"npz {name!r} must be finite", found=value, path=path))
    return value


def read_npz(source: str | Path | bytes, *, where: str = "<stdin>") -> NpzAnimation:
    """Read an animation ``.npz`` from a path, or from its bytes (``where`` names them in errors)."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        path: object = where
        stream: object = io.BytesIO(source)
        size = len(source)
    else:
        path = stream = Path(source)
        require_file(path)
    try:
        with zipfile.ZipFile(stream) as archive:
            members = {name[:-4] for name in archive.namelist() if name.endswith(".npy")}
            missing = [key for key in ("vertices", "faces") if key not in members]
            if missing:
                raise InputFileError(
                    describe(
                        "npz animation lacks required arrays",
                        expected="keys 'vertices' and 'faces'",
                        found=f"keys {sorted(members)}",
                        path=path,
                    )
                )
            if isinstance(path, Path):
                size = path.stat().st_size
            vertices = _read_array(archive, "vertices", path, size)
            faces = _read_array(archive, "faces", path, size)
            fps = _one_number(archive, "fps", path, size) if "fps" in members else None
            start_time = _one_number(archive, "start_time", path, size) if "start_time" in members else 0.0
    except InputFileError:
        raise
    except (
        OSError,
        ValueError,
        EOFError,
        zipfile.BadZipFile,
        KeyError,
        RuntimeError,
        NotImplementedError,
        zlib.error,
    ) as error:
        what = "file" if isinstance(path, Path) else "data"
        raise InputFileError(
            describe(f"cannot read npz {what} ({type(error).__name__}: {error})", path=path)
        ) from error
    return NpzAnimation(vertices, faces, fps, start_time)


def save_npz(stream: BinaryIO, vertices: np.ndarray, faces: np.ndarray, fps: float, *, start_time: float = 0.0) -> None:
    """Write the ``.npz`` of an animation to a binary ``stream``: ``vertices`` float32, ``faces``
    int32, ``fps`` float64, and ``start_time`` float64 when not 0."""
    arrays = dict(
        vertices=np.asarray(vertices, dtype=np.float32), faces=np.asarray(faces, dtype=np.int32), fps=np.float64(fps)
    )
    if start_time:
        arrays["start_time"] = np.float64(start_time)
    np.savez(stream, **arrays)


def write_npz(
    path: str | Path, vertices: np.ndarray, faces: np.ndarray, fps: float, *, start_time: float = 0.0
) -> None:
    """:func:`save_npz` to ``path`` atomically."""
    with atomic_write(Path(path)) as stream:
        save_npz(stream, vertices, faces, fps, start_time=start_time)
