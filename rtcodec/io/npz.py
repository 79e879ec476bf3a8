"""NumPy ``.npz`` animations: keys ``vertices`` (frames, n, 3), ``faces`` (f, 3), optional ``fps``.

Other keys are ignored on reading. Writing stores exactly those three keys, uncompressed
(``np.savez``) so that float32 and int32 values round-trip bit for bit.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputFileError, describe
from ._files import atomic_write, require_file

__all__ = ["read_npz", "write_npz"]


def read_npz(path: str | Path) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Return ``(vertices, faces, fps or None)`` as stored (no validation beyond presence)."""
    path = Path(path)
    require_file(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            missing = [key for key in ("vertices", "faces") if key not in archive.files]
            if missing:
                raise InputFileError(
                    describe("npz animation lacks required arrays",
                             expected="keys 'vertices' and 'faces'",
                             found=f"keys {sorted(archive.files)}", path=path)
                )
            vertices = archive["vertices"]
            faces = archive["faces"]
            fps = None
            if "fps" in archive.files:
                fps_array = archive["fps"]
                if fps_array.size != 1 or not np.issubdtype(fps_array.dtype, np.number):
                    raise InputFileError(describe("npz 'fps' must be one number",
                                                  found=f"shape {fps_array.shape}, dtype "
                                                  f"{fps_array.dtype}", path=path))
                fps = float(fps_array.reshape(()))
    except InputFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise InputFileError(describe(f"cannot read npz file ({error})", path=path)) from error
    return vertices, faces, fps


def write_npz(path: str | Path, vertices: np.ndarray, faces: np.ndarray, fps: float) -> None:
    """Write ``vertices`` float32, ``faces`` int32 and ``fps`` float64 to ``path`` atomically."""
    with atomic_write(Path(path)) as stream:
        np.savez(stream, vertices=np.asarray(vertices, dtype=np.float32),
                 faces=np.asarray(faces, dtype=np.int32), fps=np.float64(fps))
