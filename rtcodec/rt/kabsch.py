"""Weighted least-squares rigid fits (Kabsch / Procrustes), batched over frames.

A fit is kept in *centred form* ``(rotations, source_centres, target_centres)``::

    u = R @ (b - c_source) + c_target

which stays exact for coordinates far from the origin (an offset of 1e6 costs no
precision, unlike ``R @ b + t``). For weights ``w >= 0`` and points ``b_j``,
``v_j`` it minimises ``sum_j w_j |R b_j + t - v_j|^2`` over proper rotations
(``det R = +1``) and translations:

    c_source = sum w b / sum w,  c_target = sum w v / sum w
    H = sum_j w_j (b_j - c_source) (v_j - c_target)^T = U S V^T       (SVD)
    R = V diag(1, 1, d) U^T,      d = sign(det(V U^T))                (reflection fix)

Degenerate sets (one point, two points, collinear, coplanar, all weights 0)
give a proper rotation, never a reflection or NaN: the SVD factors of a
rank-deficient ``H`` are still orthonormal and the fix forces ``det = +1``.
All weights 0 gives the identity about the origin.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fit_rigid", "proper_rotations", "apply_rigid", "rigid_errors", "rigid_squared_errors"]


def fit_rigid(
    source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best proper rigid transform from ``source`` to ``target``, batched by broadcasting.

    Args:
        source: ``(..., n, 3)`` points (usually ``(n, 3)``: the base mesh's vertices of the set).
        target: ``(..., n, 3)`` the same points moved (usually ``(F, n, 3)``: one set per frame).
        weights: ``(..., n)`` non-negative weights broadcast like the points; ``None`` means all 1.

    Returns:
        ``(rotations (..., 3, 3), source_centres (..., 3), target_centres (..., 3))``,
        float64, in the centred form of the module docstring; ``...`` is the
        broadcast of the operands' leading shapes.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if weights is None:
        w = np.ones(source.shape[:-1])
    else:
        w = np.asarray(weights, dtype=np.float64)
    batch = np.broadcast_shapes(source.shape[:-2], target.shape[:-2], w.shape[:-1])
    weight_sum = w.sum(axis=-1)
    safe_sum = np.where(weight_sum > 0, weight_sum, 1.0)[..., None]
    w3 = w[..., :, None]
    source_centres = (w3 * source).sum(axis=-2) / safe_sum
    target_centres = (w3 * target).sum(axis=-2) / safe_sum
    rel_source = source - source_centres[..., None, :]
    rel_target = target - target_centres[..., None, :]
    cross = np.swapaxes(w3 * rel_source, -1, -2) @ rel_target  # H (..., 3, 3)
    rotations = proper_rotations(np.broadcast_to(cross, batch + (3, 3)))
    return (
        rotations,
        np.broadcast_to(source_centres, batch + (3,)).copy(),
        np.broadcast_to(target_centres, batch + (3,)).copy(),
    )


def proper_rotations(cross: np.ndarray) -> np.ndarray:
    """``R = V diag(1, 1, d) U^T`` for ``H = U S V^T``, with ``d`` making ``det R = +1``.

    Computed as ``V U^T`` and, where that is a reflection, ``V U^T - 2 v_3 u_3^T`` (the same
    matrix); the determinant is written out, not a batched LU.
    """
    u, _, vt = np.linalg.svd(cross)
    rotations = np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)
    reflected = _determinants(rotations) < 0
    if reflected.any():
        rotations[reflected] -= 2.0 * vt[reflected][:, 2, :, None] * u[reflected][:, None, :, 2]
    return rotations


def _determinants(m: np.ndarray) -> np.ndarray:
    """``det`` of ``(..., 3, 3)`` matrices by cofactors."""
    return (
        m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
        - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
        + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
    )


def apply_rigid(
    rotations: np.ndarray, source_centres: np.ndarray, target_centres: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """``(..., n, 3)``: ``R (b - c_source) + c_target`` for points ``b`` ``(..., n, 3)`` (broadcast)."""
    rel = np.asarray(points, dtype=np.float64) - source_centres[..., None, :]
    return rel @ np.swapaxes(rotations, -1, -2) + target_centres[..., None, :]


def rigid_squared_errors(
    rotations: np.ndarray,
    source_centres: np.ndarray,
    target_centres: np.ndarray,
    points: np.ndarray,
    targets: np.ndarray,
) -> np.ndarray:
    """``(..., n)``: ``|R (b_j - c_source) + c_target - v_j|^2`` with ``targets`` ``(..., n, 3)``."""
    diff = apply_rigid(rotations, source_centres, target_centres, points) - targets
    return np.einsum("...i,...i->...", diff, diff)


def rigid_errors(
    rotations: np.ndarray,
    source_centres: np.ndarray,
    target_centres: np.ndarray,
    points: np.ndarray,
    targets: np.ndarray,
) -> np.ndarray:
    """``(..., n)``: the Euclidean error of each point under its transform."""
    return np.sqrt(rigid_squared_errors(rotations, source_centres, target_centres, points, targets))
