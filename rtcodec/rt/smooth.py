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

Both means are linear and separable: per frame, one sparse product
``S[k] = R @ d[k]`` with ``R = ring_mean_matrix(...)``, then a sum of ``S``
over the window divided by its length, all in float64.

Summation order (what makes random access exact)
------------------------------------------------
A running sum (add the new frame, subtract the old one) would drift with the
stream position, so a frame decoded at random would differ in its last bits
from the same frame decoded in sequence. Instead the window sum depends only
on the window's own frames, in a fixed order. Frames are cut into blocks of
``W = 2 tau + 1`` aligned at 0 (block ``q`` = frames ``qW .. qW + W - 1``)::

    P[k] = S[start(k)] + ... + S[k]      prefix in k's block, summed left to right
    Q[k] = S[k] + (... + S[end(k)])      suffix in k's block, summed right to left
    lo, hi = max(0, i - tau), min(M - 1, i + tau)
    T[i] = Q[lo] + P[hi]                 lo and hi in different blocks
         = P[hi]                         same block, lo = its start
         = Q[lo]                         same block, hi = its end
         = S[lo] + ... + S[hi]           otherwise, left to right (only the last
                                         tau frames when M - 1 is inside a block)
    u'[i] = float32(b + T[i] / (hi - lo + 1))

A window spans at most two blocks, so the streaming smoother costs, per frame,
one sparse product and about three ``(N, 3)`` additions whatever ``tau`` is,
and keeps ``W`` frames. :class:`StreamingSmoother`, :func:`smooth_frame` and
:func:`smooth_all` perform exactly these float64 operations, so their results
are **bit-identical** (given a deterministic sparse product, which scipy's CSR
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
            describe("base mesh has the wrong shape or type", expected="real (N, 3)",
                     found=f"{array.dtype} {array.shape}")
        )
    return np.ascontiguousarray(array, dtype=np.float64)


def _check_frame(frame: object, vertex_count: int, frame_index: int) -> np.ndarray:
    array = np.asarray(frame)
    if array.shape != (vertex_count, 3) or array.dtype.kind not in "fiu":
        raise InvalidArgumentError(
            describe(f"frame {frame_index} has the wrong shape or type",
                     expected=f"real {(vertex_count, 3)}", found=f"{array.dtype} {array.shape}")
        )
    return array


def _check_ring(ring: object, vertex_count: int) -> sp.csr_matrix | None:
    if ring is None:
        return None
    if not sp.issparse(ring) or ring.shape != (vertex_count, vertex_count):
        raise InvalidArgumentError(
            describe("ring must be a sparse matrix from ring_mean_matrix, or None",
                     expected=f"shape {(vertex_count, vertex_count)}",
                     found=getattr(ring, "shape", type(ring).__name__))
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
    step = sp.csr_matrix(
        (np.ones(rows.size, dtype=np.float64), (rows, cols)), shape=(vertex_count, vertex_count)
    )
    step = (step + identity).tocsr()
    step.data[:] = 1.0  # merged duplicates and self-loops count once
    reach = step
    for _ in range(sigma - 1):
        grown = (reach @ step).tocsr()
        grown.data[:] = 1.0
        if grown.nnz > max_entry_count:
            raise InvalidArgumentError(
                describe(f"ring matrix for sigma={sigma} is too large",
                         expected=f"at most {max_entry_count} entries", found=f"{grown.nnz} or more")
            )
        if grown.nnz == reach.nnz:
            break  # patterns only grow, so equal size means saturated
        reach = grown
    reach.sum_duplicates()
    reach.sort_indices()
    counts = np.diff(reach.indptr)
    reach.data = np.repeat(1.0 / counts, counts)
    return reach


def _spatial(frame: np.ndarray, base: np.ndarray, ring: sp.csr_matrix | None,
             scratch: np.ndarray | None = None) -> np.ndarray:
    """``S = ring @ (frame - base)`` in float64 (``ring is None``: no spatial mean)."""
    disp = np.empty(base.shape) if scratch is None else scratch
    disp[...] = frame
    np.subtract(disp, base, out=disp)
    return disp if ring is None else ring @ disp


# --- temporal part: the block rule ---------------------------------------------------


def _window_sum(spatial: Callable[[int], np.ndarray], lo: int, hi: int, block_size: int) -> np.ndarray:
    """``T`` for the window ``lo..hi`` by the block rule, from ``S[k] = spatial(k)``."""
    lo_block, hi_block = lo // block_size, hi // block_size
    lo_end = lo_block * block_size + block_size - 1
    hi_start = hi_block * block_size
    if lo_block != hi_block:
        total = _suffix(spatial, lo, lo_end)
        np.add(total, _prefix(spatial, hi_start, hi), out=total)
        return total
    if lo == hi_start:
        return _prefix(spatial, lo, hi)
    if hi == lo_end:
        return _suffix(spatial, lo, hi)
    return _prefix(spatial, lo, hi)  # left to right from lo


def _prefix(spatial: Callable[[int], np.ndarray], first: int, last: int) -> np.ndarray:
    total = np.array(spatial(first), dtype=np.float64, copy=True)
    for k in range(first + 1, last + 1):
        np.add(total, spatial(k), out=total)
    return total


def _suffix(spatial: Callable[[int], np.ndarray], first: int, last: int) -> np.ndarray:
    total = np.array(spatial(last), dtype=np.float64, copy=True)
    for k in range(last - 1, first - 1, -1):
        np.add(total, spatial(k), out=total)  # = S[k] + total (addition commutes exactly)
    return total


def _finish_frame(total: np.ndarray, count: int, base: np.ndarray) -> np.ndarray:
    """``float32(base + total / count)``; overwrites ``total``."""
    np.divide(total, count, out=total)
    np.add(total, base, out=total)
    return total.astype(np.float32)


# --- streaming -----------------------------------------------------------------------------


class StreamingSmoother:
    """Push decoded frames in order, get smoothed frames out with a look-ahead of tau frames.

    Memory O(tau * N); never O(frame_count * N): a buffer of ``2 tau + 1``
    spatially smoothed frames (:attr:`buffered_frame_count`) plus three
    ``(N, 3)`` work arrays. Frame ``i`` is returned by the :meth:`push` of
    frame ``i + tau``, or by the push of the last frame when ``frame_count``
    is known, else by :meth:`finish`. Outputs are new float32 ``(N, 3)`` arrays,
    bit-identical to :func:`smooth_frame` and :func:`smooth_all`.
    """

    def __init__(self, base: object, faces: object, *, sigma: int, tau: int,
                 frame_count: int | None) -> None:
        self._base = _as_base(base)
        vertex_count = self._base.shape[0]
        self._sigma = _non_negative_int(sigma, "sigma")
        self._tau = _non_negative_int(tau, "tau")
        if frame_count is not None:
            frame_count = _non_negative_int(frame_count, "frame_count")
        self._frame_count = frame_count
        self._ring = ring_mean_matrix(faces, vertex_count, self._sigma) if self._sigma else None
        self._identity = self._sigma == 0 and self._tau == 0
        self._block_size = 2 * self._tau + 1
        # slot k % W holds S[k] for frames of the newest block, Q[k] for the block before
        buffer_frames = 0 if self._identity else self._block_size
        self._slots = np.zeros((buffer_frames, vertex_count, 3))
        self._prefix = np.zeros((vertex_count, 3))  # P[newest frame]
        self._total = np.zeros((vertex_count, 3))
        self._scratch = np.zeros((vertex_count, 3))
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
                describe("too many frames pushed", expected=f"{self._frame_count} frames",
                         found=f"frame {index}")
            )
        frame = _check_frame(frame, self.vertex_count, index)
        self._pushed_count = index + 1
        if self._identity:
            self._emitted_count += 1
            return [np.array(frame, dtype=np.float32, copy=True)]

        w = self._block_size
        slot = self._slots[index % w]
        slot[...] = _spatial(frame, self._base, self._ring, self._scratch)
        if index % w == 0:
            self._prefix[...] = slot
        else:
            np.add(self._prefix, slot, out=self._prefix)

        out = []
        if index >= self._tau:
            out.append(self._emit(index - self._tau, index))
        if index % w == w - 1:
            for m in range(w - 2, -1, -1):  # the block is complete: S -> Q in place
                np.add(self._slots[m], self._slots[m + 1], out=self._slots[m])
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
                describe("stream ended early", expected=f"{self._frame_count} frames",
                         found=f"{self._pushed_count} frames")
            )
        self._finished = True
        return self._flush()

    def _flush(self) -> list[np.ndarray]:
        last = self._pushed_count - 1
        return [self._emit(i, last) for i in range(self._emitted_count, self._pushed_count)]

    def _emit(self, index: int, hi: int) -> np.ndarray:
        """Smoothed frame ``index`` whose window ends at the newest frame ``hi``."""
        w = self._block_size
        lo = max(0, index - self._tau)
        lo_block, hi_block = lo // w, hi // w
        hi_start = hi_block * w
        total = self._total
        if lo_block != hi_block:
            np.add(self._slots[lo % w], self._prefix, out=total)
        elif lo == hi_start:
            total[...] = self._prefix
        elif hi == lo_block * w + w - 1:
            total[...] = self._slots[lo % w]  # already converted to Q
        else:
            total[...] = self._slots[lo % w]
            for k in range(lo + 1, hi + 1):
                np.add(total, self._slots[k % w], out=total)
        self._emitted_count = index + 1
        return _finish_frame(total, hi - lo + 1, self._base)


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
        raise InvalidArgumentError(
            describe("frame index out of range", expected=f"[0, {frame_count})", found=index)
        )
    ring = _check_ring(ring, vertex_count)
    if ring is not None and _is_identity(ring):
        ring = None  # so the bits match a smoother built with sigma = 0
    if ring is None and tau == 0:
        return np.array(_check_frame(get_frame(index), vertex_count, index), dtype=np.float32, copy=True)
    lo, hi = max(0, index - tau), min(frame_count - 1, index + tau)
    spatial = {
        k: _spatial(_check_frame(get_frame(k), vertex_count, k), base, ring) for k in range(lo, hi + 1)
    }
    total = _window_sum(spatial.__getitem__, lo, hi, 2 * tau + 1)
    return _finish_frame(total, hi - lo + 1, base)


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
            describe("frames have the wrong shape or type", expected=f"real (M, {vertex_count}, 3)",
                     found=f"{frames.dtype} {frames.shape}")
        )
    sigma = _non_negative_int(sigma, "sigma")
    tau = _non_negative_int(tau, "tau")
    ring = ring_mean_matrix(faces, vertex_count, sigma) if sigma else None
    frame_count = frames.shape[0]
    if (sigma == 0 and tau == 0) or frame_count == 0:
        return np.array(frames, dtype=np.float32, copy=True)

    disp = frames.astype(np.float64)
    np.subtract(disp, base, out=disp)
    w = 2 * tau + 1
    block_count = -(-frame_count // w)
    spatial = np.zeros((block_count * w, vertex_count, 3))
    if ring is None:
        spatial[:frame_count] = disp
    else:
        # one product for all frames: column (k, axis) of the (N, 3M) operand is frame k's axis;
        # CSR products accumulate each output entry over the row in the same order either way
        stacked = np.ascontiguousarray(disp.transpose(1, 0, 2)).reshape(vertex_count, 3 * frame_count)
        spatial[:frame_count] = (ring @ stacked).reshape(vertex_count, frame_count, 3).transpose(1, 0, 2)
    blocks = spatial.reshape(block_count, w, vertex_count, 3)
    prefix = np.cumsum(blocks, axis=1).reshape(-1, vertex_count, 3)
    suffix = np.cumsum(blocks[:, ::-1], axis=1)[:, ::-1].reshape(-1, vertex_count, 3)

    index = np.arange(frame_count)
    lo = np.maximum(0, index - tau)
    hi = np.minimum(frame_count - 1, index + tau)
    lo_block, hi_block = lo // w, hi // w
    two_blocks = lo_block != hi_block
    from_start = ~two_blocks & (lo == hi_block * w)
    to_end = ~two_blocks & ~from_start & (hi == lo_block * w + w - 1)
    inside = ~(two_blocks | from_start | to_end)

    total = np.empty((frame_count, vertex_count, 3))
    total[two_blocks] = suffix[lo[two_blocks]] + prefix[hi[two_blocks]]
    total[from_start] = prefix[hi[from_start]]
    total[to_end] = suffix[lo[to_end]]
    for i in np.flatnonzero(inside):
        total[i] = _prefix(spatial.__getitem__, int(lo[i]), int(hi[i]))
    np.divide(total, (hi - lo + 1)[:, None, None].astype(np.float64), out=total)
    np.add(total, base, out=total)
    return total.astype(np.float32)


def smooth_iter(frames: Iterable[object], base: object, faces: object, *, sigma: int, tau: int,
                frame_count: int | None = None) -> Iterator[np.ndarray]:
    """Yield smoothed frames of an iterable of decoded frames, in order (wraps the smoother)."""
    smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=frame_count)
    for frame in frames:
        yield from smoother.push(frame)
    yield from smoother.finish()
