"""NumPy ``.npz`` animations: keys ``vertices`` (frames, n, 3), ``faces`` (f, 3), optional ``fps``.

Other keys are ignored on reading. Writing stores exactly those three keys, uncompressed
(``np.savez``) so that float32 and int32 values round-trip bit for bit.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import InputFileError, describe
from ._files import atomic_write, require_file

__all__ = ["read_npz", "write_npz"]


_DEFLATE_MAX_RATIO = 1032  # deflate cannot expand input by more than about 1032:1


def _read_array(archive: zipfile.ZipFile, name: str, path: Path, archive_size: int) -> np.ndarray:
    """Member ``name.npy`` as an array, its declared shape checked against its stored size
    (and that size against what the file can hold) before anything is allocated."""
    info = archive.getinfo(name + ".npy")
    where = dict(path=path)
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise InputFileError(describe(f"npz member {name!r} uses an unsupported compression method",
                                      expected="stored or deflated", found=info.compress_type, **where))
    ceiling = info.compress_size if info.compress_type == zipfile.ZIP_STORED else info.compress_size * _DEFLATE_MAX_RATIO + 1024
    if info.compress_size > archive_size or info.file_size > ceiling:
        raise InputFileError(describe(f"npz member {name!r} declares more bytes than the file can hold",
                                      expected=f"<= {min(ceiling, archive_size * _DEFLATE_MAX_RATIO)} bytes",
                                      found=info.file_size, **where))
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
            raise InputFileError(describe(f"npz member {name!r}: declared shape does not match its data",
                                          expected=f"{info.file_size - header_size} bytes",
                                          found=f"shape {shape} of {dtype} = {data_size} bytes", **where))
        data = member.read(data_size)
    if len(data) != data_size:
        raise InputFileError(describe(f"npz member {name!r} is truncated", expected=data_size, found=len(data), **where))
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def read_npz(path: str | Path) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Return ``(vertices, faces, fps or None)`` as stored (no validation beyond presence)."""
    path = Path(path)
    require_file(path)
    try:
        with zipfile.ZipFile(path) as archive:
            members = {name[:-4] for name in archive.namelist() if name.endswith(".npy")}
            missing = [key for key in ("vertices", "faces") if key not in members]
            if missing:
                raise InputFileError(
                    describe("npz animation lacks required arrays",
                             expected="keys 'vertices' and 'faces'",
                             found=f"keys {sorted(members)}", path=path)
                )
            size = path.stat().st_size
            vertices = _read_array(archive, "vertices", path, size)
            faces = _read_array(archive, "faces", path, size)
            fps = None
            if "fps" in members:
                fps_array = _read_array(archive, "fps", path, size)
                if fps_array.size != 1 or not np.issubdtype(fps_array.dtype, np.number):
                    raise InputFileError(describe("npz 'fps' must be one number",
                                                  found=f"shape {fps_array.shape}, dtype "
                                                  f"{fps_array.dtype}", path=path))
                fps = float(fps_array.reshape(()))
    except InputFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError,
            NotImplementedError, zlib.error) as error:
        raise InputFileError(describe(f"cannot read npz file ({type(error).__name__}: {error})", path=path)) from error
    return vertices, faces, fps


def write_npz(path: str | Path, vertices: np.ndarray, faces: np.ndarray, fps: float) -> None:
    """Write ``vertices`` float32, ``faces`` int32 and ``fps`` float64 to ``path`` atomically."""
    with atomic_write(Path(path)) as stream:
        np.savez(stream, vertices=np.asarray(vertices, dtype=np.float32),
                 faces=np.asarray(faces, dtype=np.int32), fps=np.float64(fps))
