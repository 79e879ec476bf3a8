"""Error and rate measures of the field, one definition each.

Notation: ``A`` original, ``B`` approximation, both ``(M, N, 3)`` (frames,
vertices, xyz); ``d[i, j] = |B[i, j] - A[i, j]|`` the Euclidean error of vertex
``j`` at frame ``i``. All results are Python floats (or float64 arrays) computed
in float64 whatever the input dtype.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidArgumentError, describe

__all__ = [
    "vertex_errors",
    "max_error",
    "frame_rmse",
    "e2_error",
    "rmse",
    "bbox_diagonal",
    "snr_db",
    "kg_error",
    "bits_per_vertex_frame",
]


def _pair(original, approximation) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(original, dtype=np.float64)
    b = np.asarray(approximation, dtype=np.float64)
    if a.ndim == 2:
        a = a[None]
        if b.ndim == 2:
            b = b[None]
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3:
        raise InvalidArgumentError(describe("animations to compare differ in shape", expected=a.shape, found=b.shape))
    return a, b


def vertex_errors(original: ArrayLike, approximation: ArrayLike) -> np.ndarray:
    """``d[i, j] = |B[i, j] - A[i, j]|``, float64 ``(M, N)``."""
    a, b = _pair(original, approximation)
    return np.sqrt(np.sum((b - a) ** 2, axis=2))


def max_error(original: ArrayLike, approximation: ArrayLike) -> float:
    """The paper's max metric (eq. 3): ``max_i max_j d[i, j]``."""
    return float(vertex_errors(original, approximation).max())


def frame_rmse(original: ArrayLike, approximation: ArrayLike) -> np.ndarray:
    """Per-frame RMSE, float64 ``(M,)``: ``sqrt( (1/N) sum_j d[i, j]^2 )``."""
    a, b = _pair(original, approximation)
    return np.sqrt(np.mean(np.sum((b - a) ** 2, axis=2), axis=1))


def e2_error(original: ArrayLike, approximation: ArrayLike) -> float:
    """The paper's L2 metric (eq. 2): mean over frames of the per-frame RMSE."""
    return float(np.mean(frame_rmse(original, approximation)))


def rmse(original: ArrayLike, approximation: ArrayLike) -> float:
    """RMSE over all vertices of all frames: ``sqrt( (1/(M N)) sum_ij d[i, j]^2 )``."""
    a, b = _pair(original, approximation)
    return float(np.sqrt(np.mean(np.sum((b - a) ** 2, axis=2))))


def bbox_diagonal(frame: ArrayLike) -> float:
    """Length of the diagonal of the axis-aligned bounding box of one ``(N, 3)`` frame."""
    f = np.asarray(frame, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(f.max(axis=0) - f.min(axis=0)))


def snr_db(original: ArrayLike, approximation: ArrayLike, *, base_frame_index: int = 0) -> float:
    """SNR as in the paper (after Khodakovsky): ``20 log10(diag / RMSE)`` in dB.

    ``diag`` is the bounding-box diagonal of the base frame of the original (not
    of the whole animation's travel); ``RMSE`` is :func:`rmse`. ``inf`` when exact.
    """
    a, b = _pair(original, approximation)
    error = rmse(a, b)
    diag = bbox_diagonal(a[base_frame_index])
    return float("inf") if error == 0 else float(20.0 * np.log10(diag / error))


def kg_error(original: ArrayLike, approximation: ArrayLike) -> float:
    """Karni-Gotsman error in percent: ``100 |A - B|_F / |A - E(A)|_F``.

    ``E(A)`` repeats each frame's centroid at every vertex of that frame.
    """
    a, b = _pair(original, approximation)
    centred = a - a.mean(axis=1, keepdims=True)
    denominator = np.sqrt(np.sum(centred**2))
    if denominator == 0:
        raise InvalidArgumentError("KG error is undefined: every frame of the original is a single point")
    return float(100.0 * np.sqrt(np.sum((a - b) ** 2)) / denominator)


def bits_per_vertex_frame(size_bytes: int, vertex_count: int, frame_count: int) -> float:
    """Rate in bits per vertex per frame: ``8 * size_bytes / (N * M)``."""
    if vertex_count < 1 or frame_count < 1:
        raise InvalidArgumentError(
            describe("bpvf needs a vertex and a frame", found=f"N={vertex_count}, M={frame_count}")
        )
    return 8.0 * size_bytes / (vertex_count * frame_count)
