"""Decode-side spatio-temporal smoothing (paper section 7, ALGORITHM.md section 7).

Displacements from the base mesh ``b`` ``(N, 3)`` of the decoded frames
``u[i]`` are averaged over a spatial ring and a temporal window::

    d[i][j]  = u[i][j] - b[j]
    d'[i][j] = mean over k in window(i), l in ring_sigma(j) of d[k][l]
    u'[i][j] = b[j] + d'[i][j]

``ring_sigma(j)``: the vertices within ``sigma`` edge-rings of ``j`` on the
face graph, ``j`` included. Graph edges are the three edges of every face,
duplicates merged, so non-manifold and duplicate faces need no special case;
a degenerate face adds only its distinct edges; a vertex in no face has the
ring ``{j}`` (it is not smoothed in space).
``window(i) = [i - tau, i + tau]`` intersected with ``[0, M)``: the window
*shrinks* at both ends and the mean divides by the frames actually in it.
``sigma = 0`` or ``tau = 0`` turns that part off; with both 0 the output is
the input frame cast to float32, bit for bit.

Both means are linear, so they commute: the reference decoder takes the
temporal mean of the frames first, then one sparse product ``R @ ...`` with
``R = ring_mean_matrix(...)`` per output frame, all in float64.

Summation order (what makes random access exact)
------------------------------------------------
A running sum (add the new frame, subtract the old one) would drift with the
stream position, so a frame decoded at random would differ in its last bits
from the same frame decoded in sequence. Instead each output depends only on
its window's own frames, combined in a fixed order::

    lo, hi = max(0, i - tau), min(M - 1, i + tau)
    U[i]  = u[lo] + u[lo + 1] + ... + u[hi]    float64, left to right (u as float64)
    D[i]  = U[i] / (hi - lo + 1) - b           float64
    u'[i] = float32(b + R @ D[i])              (R left out when sigma = 0)

``R @ D`` is the CSR product: per output coordinate, the row's terms
``R[j, l] * D[l]`` added in increasing ``l`` to 0.0. Mathematically
``b + R (mean_k u[k] - b) = b + mean_k R (u[k] - b)``, the definition above;
in float64 it stays far inside float32 rounding of it.

The streaming smoother keeps the last ``W = 2 tau + 1`` pushed frames as they
came (float32 for float32 input, else float64: summing a float32 copy in
float64 is summing the frame), so its state is ``W`` float32 frames plus one
float64 ``(N, 3)`` accumulator; per output frame it costs ``hi - lo``
float64 additions of ``(N, 3)`` arrays and one sparse product.
:class:`StreamingSmoother`, :func:`smooth_frame` and :func:`smooth_all`
perform exactly these float64 operations, so their results are
**bit-identical** (given a deterministic sparse product, which scipy's CSR
product is). NaN or inf in one decoded frame reaches only the windows that
contain it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from numbers import Integral

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidArgumentError, describe
from ..model import validate_faces

__all__ = [
    "ring_mean_matrix",
    "StreamingSmoother",
    "smooth_frame",
    "smooth_all",
    "smooth_iter",
    "DEFAULT_MAX_RING_ENTRY_COUNT",
]

DEFAULT_MAX_RING_ENTRY_COUNT = 1 << 24
"""Largest ring matrix (stored entries, 12 bytes each) built unless asked otherwise."""


# --- argument checks -----------------------------------------------------------


def _non_negative_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < 0:
        raise InvalidArgumentError(describe(f"{name} must be an integer >= 0", found=repr(value)))
    return int(value)


def _as_base(base: object) -> np.ndarray:
    array = np.asarray(base)
    if array.ndim != 2 or array.shape[1] != 3 or array.dtype.kind not in "fiu":
        raise InvalidArgumentError(
            describe(
                "base mesh has the wrong shape or type", expected="real (N, 3)", found=f"{array.dtype} {array.shape}"
            )
        )
    return np.ascontiguousarray(array, dtype=np.float64)


def _check_frame(frame: object, vertex_count: int, frame_index: int) -> np.ndarray:
    array = np.asarray(frame)
    if array.shape != (vertex_count, 3) or array.dtype.kind not in "fiu":
        raise InvalidArgumentError(
            describe(
                f"frame {frame_index} has the wrong shape or type",
                expected=f"real {(vertex_count, 3)}",
                found=f"{array.dtype} {array.shape}",
            )
        )
    return array


def _check_ring(ring: object, vertex_count: int) -> sp.csr_matrix | None:
    if ring is None:
        return None
    if not sp.issparse(ring) or ring.shape != (vertex_count, vertex_count):
        raise InvalidArgumentError(
            describe(
                "ring must be a sparse matrix from ring_mean_matrix, or None",
                expected=f"shape {(vertex_count, vertex_count)}",
                found=getattr(ring, "shape", type(ring).__name__),
            )
        )
    return ring.tocsr()


def _is_identity(ring: sp.csr_matrix | None) -> bool:
    if ring is None:
        return True
    n = ring.shape[0]
    return (
        ring.nnz == n
        and np.array_equal(ring.indptr, np.arange(n + 1))
        and np.array_equal(ring.indices, np.arange(n))
        and bool(np.all(ring.data == 1.0))
    )


# --- spatial part ----------------------------------------------------------------


def ring_mean_matrix(
    faces: object,
    vertex_count: int,
    sigma: int,
    *,
    max_entry_count: int = DEFAULT_MAX_RING_ENTRY_COUNT,
) -> sp.csr_matrix:
    """float64 CSR ``(N, N)``: row ``j`` is ``1/|ring|`` on ``ring_sigma(j)``, 0 elsewhere.

    ``ring_sigma(j)`` is the pattern of row ``j`` of ``(I + A)^sigma``, ``A``
    the face graph's adjacency (see the module docstring for isolated vertices
    and non-manifold faces). ``sigma = 0`` gives the identity. Indices are
    sorted. Growth stops early once every ring covers its connected component.
    Raises :class:`InvalidArgumentError` when the matrix would hold more than
    ``max_entry_count`` entries (rings grow fast with ``sigma``).
    """
    vertex_count = _non_negative_int(vertex_count, "vertex_count")
    sigma = _non_negative_int(sigma, "sigma")
    faces = validate_faces(faces, vertex_count)
    identity = sp.identity(vertex_count, dtype=np.float64, format="csr")
    if sigma == 0 or faces.shape[0] == 0:
        return identity
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    rows = np.concatenate([a, b, b, c, c, a])
    cols = np.concatenate([b, a, c, b, a, c])
    step = sp.csr_matrix((np.ones(rows.size, dtype=np.float64), (rows, cols)), shape=(vertex_count, vertex_count))
    step = (step + identity).tocsr()
    step.data[:] = 1.0  # merged duplicates and self-loops count once
    reach = step
    for _ in range(sigma - 1):
        grown = (reach @ step).tocsr()
        grown.data[:] = 1.0
        if grown.nnz > max_entry_count:
            raise InvalidArgumentError(
                describe(
                    f"ring matrix for sigma={sigma} is too large",
                    expected=f"at most {max_entry_count} entries",
                    found=f"{grown.nnz} or more",
                )
            )
        if grown.nnz == reach.nnz:
            break  # patterns only grow, so equal size means saturated
        reach = grown
    reach.sum_duplicates()
    reach.sort_indices()
    counts = np.diff(reach.indptr)
    reach.data = np.repeat(1.0 / counts, counts)
    return reach


def _finish_frame(total: np.ndarray, count: int, base: np.ndarray, ring: sp.csr_matrix | None) -> np.ndarray:
    """``float32(b + R @ (total / count - b))`` (``ring is None``: no ``R``); overwrites ``total``."""
    np.divide(total, count, out=total)
    np.subtract(total, base, out=total)
    spatial = total if ring is None else ring @ total
    np.add(spatial, base, out=spatial)
    return spatial.astype(np.float32)


def _storage_dtype(frame: np.ndarray) -> type:
    """float32 when ``frame`` converts to it exactly (so the float64 sums see the same values), else float64."""
    return np.float32 if np.can_cast(frame.dtype, np.float32) else np.float64


# --- streaming -----------------------------------------------------------------------------


class StreamingSmoother:
    """Push decoded frames in order, get smoothed frames out with a look-ahead of tau frames.

    Memory O(tau * N); never O(frame_count * N): the last ``2 tau + 1`` pushed
    frames (:attr:`buffered_frame_count`; float32 while every frame pushed converts
    to float32 exactly, else float64) plus one float64 ``(N, 3)`` accumulator.
    Frame ``i`` is returned by the :meth:`push` of frame ``i + tau``, or by the push
    of the last frame when ``frame_count`` is known, else by :meth:`finish`.
    Outputs are new float32 ``(N, 3)`` arrays, bit-identical to :func:`smooth_frame`
    and :func:`smooth_all`.
    """

    def __init__(self, base: object, faces: object, *, sigma: int, tau: int, frame_count: int | None) -> None:
        self._base = _as_base(base)
        vertex_count = self._base.shape[0]
        self._sigma = _non_negative_int(sigma, "sigma")
        self._tau = _non_negative_int(tau, "tau")
        if frame_count is not None:
            frame_count = _non_negative_int(frame_count, "frame_count")
        self._frame_count = frame_count
        self._ring = ring_mean_matrix(faces, vertex_count, self._sigma) if self._sigma else None
        self._identity = self._sigma == 0 and self._tau == 0
        self._window_size = 2 * self._tau + 1
        # slot k % W holds pushed frame k; float64 from the first frame that float32 cannot hold exactly
        self._slots = np.zeros((0 if self._identity else self._window_size, vertex_count, 3), dtype=np.float32)
        self._total = np.zeros((vertex_count, 3) if not self._identity else (0, 3))
        self._pushed_count = 0
        self._emitted_count = 0
        self._finished = False

    @property
    def vertex_count(self) -> int:
        return int(self._base.shape[0])

    @property
    def buffered_frame_count(self) -> int:
        """Frames of state the smoother holds: ``2 tau + 1`` (0 when sigma = tau = 0)."""
        return int(self._slots.shape[0])

    @property
    def pushed_count(self) -> int:
        return self._pushed_count

    @property
    def emitted_count(self) -> int:
        return self._emitted_count

    def push(self, frame: object) -> list[np.ndarray]:
        """Add decoded frame number :attr:`pushed_count`; return the smoothed frames now complete."""
        index = self._pushed_count
        if self._finished:
            raise InvalidArgumentError(describe("push after finish()", found=f"frame {index}"))
        if self._frame_count is not None and index >= self._frame_count:
            raise InvalidArgumentError(
                describe("too many frames pushed", expected=f"{self._frame_count} frames", found=f"frame {index}")
            )
        frame = _check_frame(frame, self.vertex_count, index)
        self._pushed_count = index + 1
        if self._identity:
            self._emitted_count += 1
            return [np.array(frame, dtype=np.float32, copy=True)]
        if self._slots.dtype != np.float64 and _storage_dtype(frame) == np.float64:
            self._slots = self._slots.astype(np.float64)  # exact: the float32 frames held so far
        self._slots[index % self._window_size] = frame
        out = []
        if index >= self._tau:
            out.append(self._emit(index - self._tau, index))
        if self._frame_count is not None and self._pushed_count == self._frame_count:
            out.extend(self._flush())
        return out

    def finish(self) -> list[np.ndarray]:
        """Flush the last ``tau`` frames (window shrunk at the end); later calls return ``[]``.

        Required when ``frame_count`` is None. With ``frame_count`` known, raises
        :class:`InvalidArgumentError` if fewer frames were pushed.
        """
        if self._finished:
            return []
        if self._frame_count is not None and self._pushed_count != self._frame_count:
            raise InvalidArgumentError(
                describe(
                    "stream ended early", expected=f"{self._frame_count} frames", found=f"{self._pushed_count} frames"
                )
            )
        self._finished = True
        return self._flush()

    def _flush(self) -> list[np.ndarray]:
        last = self._pushed_count - 1
        return [self._emit(i, last) for i in range(self._emitted_count, self._pushed_count)]

    def _emit(self, index: int, hi: int) -> np.ndarray:
        """Smoothed frame ``index`` whose window ends at the newest frame ``hi``."""
        w = self._window_size
        lo = max(0, index - self._tau)
        total, slots = self._total, self._slots
        if hi == lo:
            total[...] = slots[lo % w]
        else:  # float64(u[lo]) + float64(u[lo + 1]) in one call, then the others
            np.add(slots[lo % w], slots[(lo + 1) % w], out=total, dtype=np.float64)
        for k in range(lo + 2, hi + 1):
            np.add(total, slots[k % w], out=total)
        self._emitted_count = index + 1
        return _finish_frame(total, hi - lo + 1, self._base, self._ring)


# --- random access and whole arrays ------------------------------------------------------------


def smooth_frame(
    get_frame: Callable[[int], object],
    index: int,
    frame_count: int,
    base: object,
    ring: sp.csr_matrix | None,
    tau: int,
) -> np.ndarray:
    """Smoothed frame ``index`` as float32 ``(N, 3)``, bit-identical to the streaming result.

    Calls ``get_frame(k)`` once for each ``k`` in the window
    ``max(0, index - tau) .. min(frame_count - 1, index + tau)``, in increasing
    order, and nothing else. ``ring`` is :func:`ring_mean_matrix`'s result
    (``None`` or the identity: no spatial mean).
    """
    base = _as_base(base)
    vertex_count = base.shape[0]
    frame_count = _non_negative_int(frame_count, "frame_count")
    tau = _non_negative_int(tau, "tau")
    index = _non_negative_int(index, "index")
    if index >= frame_count:
        raise InvalidArgumentError(describe("frame index out of range", expected=f"[0, {frame_count})", found=index))
    ring = _check_ring(ring, vertex_count)
    if ring is not None and _is_identity(ring):
        ring = None  # so the bits match a smoother built with sigma = 0
    if ring is None and tau == 0:
        return np.array(_check_frame(get_frame(index), vertex_count, index), dtype=np.float32, copy=True)
    lo, hi = max(0, index - tau), min(frame_count - 1, index + tau)
    total = np.array(_check_frame(get_frame(lo), vertex_count, lo), dtype=np.float64, copy=True)
    for k in range(lo + 1, hi + 1):
        np.add(total, _check_frame(get_frame(k), vertex_count, k), out=total)
    return _finish_frame(total, hi - lo + 1, base, ring)


def smooth_all(frames: object, base: object, faces: object, *, sigma: int, tau: int) -> np.ndarray:
    """Smooth a whole ``(M, N, 3)`` array at once: float32 ``(M, N, 3)``.

    The reference for the other two entry points (same bits), vectorised over
    frames; needs O(M * N) memory.
    """
    base = _as_base(base)
    vertex_count = base.shape[0]
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.shape[1:] != (vertex_count, 3) or frames.dtype.kind not in "fiu":
        raise InvalidArgumentError(
            describe(
                "frames have the wrong shape or type",
                expected=f"real (M, {vertex_count}, 3)",
                found=f"{frames.dtype} {frames.shape}",
            )
        )
    sigma = _non_negative_int(sigma, "sigma")
    tau = _non_negative_int(tau, "tau")
    ring = ring_mean_matrix(faces, vertex_count, sigma) if sigma else None
    frame_count = frames.shape[0]
    if (sigma == 0 and tau == 0) or frame_count == 0:
        return np.array(frames, dtype=np.float32, copy=True)

    index = np.arange(frame_count)
    lo = np.maximum(0, index - tau)
    hi = np.minimum(frame_count - 1, index + tau)
    total = frames[lo].astype(np.float64)
    for offset in range(1, 2 * tau + 1):  # frame lo + offset, for the windows that reach it
        inside = np.flatnonzero(lo + offset <= hi)
        total[inside] += frames[lo[inside] + offset]
    np.divide(total, (hi - lo + 1)[:, None, None].astype(np.float64), out=total)
    np.subtract(total, base, out=total)
    if ring is not None:
        # one product for all frames: column (i, axis) of the (N, 3M) operand is frame i's axis;
        # CSR products accumulate each output entry over the row in the same order either way
        stacked = np.ascontiguousarray(total.transpose(1, 0, 2)).reshape(vertex_count, 3 * frame_count)
        total = (ring @ stacked).reshape(vertex_count, frame_count, 3).transpose(1, 0, 2)
    return (total + base).astype(np.float32)


def smooth_iter(
    frames: Iterable[object], base: object, faces: object, *, sigma: int, tau: int, frame_count: int | None = None
) -> Iterator[np.ndarray]:
    """Yield smoothed frames of an iterable of decoded frames, in order (wraps the smoother)."""
    smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=frame_count)
    for frame in frames:
        yield from smoother.push(frame)
    yield from smoother.finish()
