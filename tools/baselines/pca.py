"""PCA animation coding after Alexa & Mueller (2000), the paper's own peer.

Encoder, per animation ``A`` of ``M`` frames by ``N`` vertices:

1. Motion removal (``motion``): each frame ``x_i`` is mapped back to the base
   frame's pose by a per-frame transform fitted by least squares from the
   centred base frame ``b = x_0 - mean(x_0)``: ``"none"``; ``"centroid"``
   (translation ``t_i``); ``"rigid"`` (Kabsch ``R_i b + t_i``); ``"affine"``
   (``L_i b + t_i``, 12 numbers). Parameters are quantised first (translations at
   ``motion_step``, rotation vectors / matrix entries at ``motion_step / radius``)
   and the *dequantised* transform is inverted, so encoder and decoder agree:
   ``y_i = T_i^-1(x_i)``.
2. PCA of the ``M x 3N`` matrix ``Y`` of aligned frames: mean shape ``mu`` and
   ``Y - mu = U S V^T``; ``k`` components kept.
3. Quantisation with one step ``step`` for the mean, for ``W = S V`` (basis rows
   scaled by their singular value) and for the coefficients ``C = U S``. With this
   scaling every quantised number has unit weight in the squared reconstruction
   error, so one uniform step is the high-rate optimum. The coefficients are
   then recomputed by least squares against the *dequantised* basis (closed loop)
   before their own quantisation.
4. Coding: integer streams (:mod:`._pack`: zigzag, minimal byte width, byte
   planes, zstd); coefficients and motion parameters are predicted along time
   (order 0, 1 or 2, the smallest stream wins). Given the faces, the mean and
   every basis vector are predicted over the mesh (each vertex from its parent
   in a breadth-first spanning tree, :class:`._pack.SpanningTree`); the decoder
   then needs the same faces (connectivity is not stored, as for every peer
   but Draco). Mean and basis are stored as x, y, z planes.

Decoder: ``x_i = T_i(mu + C_i V)`` with ``V = W / S``.

Layout (all little-endian), sections as in :class:`._pack.SectionWriter`::

    magic  b"RPCA"
    header <IIIBB2xddd>: frame_count M, vertex_count N, components k,
           motion mode index, mesh prediction (0 none, 1 spanning tree),
           step, motion_step, angular_step
    motion      u8 prediction order + integer stream (M x p)
    singular    k float32 singular values
    mean        integer stream (3N)
    basis       integer stream (k x 3N)
    coefficients u8 prediction order + integer stream (M x k)
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from rtcodec.errors import (
    CorruptDataError,
    InvalidArgumentError,
    LimitExceededError,
    describe,
)
from rtcodec.rt.basis import rotation_matrices, rotation_vectors

from ._pack import (
    SectionReader,
    SectionWriter,
    SpanningTree,
    pack_ints,
    predict_residuals,
    quantise,
    unpack_ints,
    unpredict_residuals,
)

__all__ = ["MOTION_MODES", "PcaFit", "decode", "encode", "encode_fit", "fit", "step_for_ratio"]

MAGIC = b"RPCA"
MOTION_MODES = ("none", "centroid", "rigid", "affine")
_PARAMETER_COUNTS = {"none": 0, "centroid": 3, "rigid": 6, "affine": 12}
_HEADER = struct.Struct("<IIIBB2xddd")
MAX_VALUES = 1 << 28


def _fit_motion(frames: np.ndarray, base: np.ndarray, mode: str) -> np.ndarray:
    """Least-squares per-frame parameters ``(M, p)`` mapping centred ``base`` onto each frame."""
    frame_count = len(frames)
    centroids = frames.mean(axis=1)
    if mode == "none":
        return np.zeros((frame_count, 0))
    if mode == "centroid":
        return centroids
    if mode == "rigid":
        centred = frames - centroids[:, None]
        covariance = np.einsum("vi,fvj->fij", base, centred)  # sum b x^T
        u, _, vt = np.linalg.svd(covariance)
        sign = np.sign(np.linalg.det(np.transpose(vt, (0, 2, 1)) @ np.transpose(u, (0, 2, 1))))
        fix = np.ones((frame_count, 3))
        fix[:, 2] = sign
        rotations = np.transpose(vt, (0, 2, 1)) @ (fix[:, :, None] * np.transpose(u, (0, 2, 1)))
        return np.concatenate([rotation_vectors(rotations), centroids], axis=1)
    # affine: x = L b + t; with centred b, t = centroid and L = X_c^T b (b^T b)^-1
    gram_inverse = np.linalg.pinv(base.T @ base)
    centred = frames - centroids[:, None]
    linear = np.einsum("fvi,vj->fij", centred, base) @ gram_inverse
    return np.concatenate([linear.reshape(frame_count, 9), centroids], axis=1)


def _motion_steps(mode: str, motion_step: float, angular: float) -> np.ndarray:
    if mode == "rigid":
        return np.array([angular] * 3 + [motion_step] * 3)
    if mode == "affine":
        return np.array([angular] * 9 + [motion_step] * 3)
    return np.full(_PARAMETER_COUNTS[mode], motion_step)


def _apply_motion(aligned: np.ndarray, parameters: np.ndarray, mode: str, *, inverse: bool) -> np.ndarray:
    """``T_i(y_i)`` or, with ``inverse``, ``T_i^-1(x_i)`` for every frame."""
    if mode == "none":
        return aligned.copy()
    translations = parameters[:, -3:]
    if mode == "centroid":
        return aligned - translations[:, None] if inverse else aligned + translations[:, None]
    if mode == "rigid":
        linear = rotation_matrices(parameters[:, :3])
        linear_inverse = np.transpose(linear, (0, 2, 1))
    else:
        linear = parameters[:, :9].reshape(-1, 3, 3)
        linear_inverse = np.linalg.pinv(linear)
    if inverse:
        return np.einsum("fij,fvj->fvi", linear_inverse, aligned - translations[:, None])
    return np.einsum("fij,fvj->fvi", linear, aligned) + translations[:, None]


@dataclass(frozen=True)
class PcaFit:
    """Motion removal and SVD of one animation, reusable across component counts and steps."""

    frame_count: int
    vertex_count: int
    motion: str
    motion_step: float
    angular_step: float
    motion_integers: np.ndarray  # (M, p) int64
    mean: np.ndarray  # (3N,)
    left: np.ndarray  # U (M, r)
    singular: np.ndarray  # S (r,)
    right: np.ndarray  # V^T (r, 3N)
    aligned: np.ndarray  # Y (M, 3N)
    tree: SpanningTree | None = None  # mesh prediction of mean and basis, when faces were given

    def truncation_mse(self, components: int) -> float:
        """Mean squared error per coordinate of keeping ``components`` unquantised."""
        return float(np.sum(self.singular[components:] ** 2) / self.aligned.size)


def fit(
    vertices: np.ndarray, *, motion: str = "affine", motion_step: float | None = None, faces: np.ndarray | None = None
) -> PcaFit:
    """Remove motion (quantised parameters) and take the SVD of the aligned frames.

    ``motion_step`` defaults to ``1e-5`` of the base frame's bounding-box diagonal.
    ``faces`` (optional) switch on mesh prediction of the mean and basis.
    """
    if motion not in MOTION_MODES:
        raise InvalidArgumentError(describe("PCA motion mode", expected=" or ".join(MOTION_MODES), found=motion))
    frames = np.asarray(getattr(vertices, "vertices", vertices), dtype=np.float64)
    if frames.ndim != 3 or frames.shape[2] != 3 or frames.shape[0] < 1:
        raise InvalidArgumentError(describe("PCA input shape", expected="(M, N, 3)", found=frames.shape))
    frame_count, vertex_count, _ = frames.shape
    base = frames[0] - frames[0].mean(axis=0)
    diagonal = float(np.linalg.norm(np.ptp(frames[0], axis=0))) or 1.0
    radius = float(np.sqrt(np.mean(np.sum(base**2, axis=1)))) or 1.0
    if motion_step is None:
        motion_step = 1e-5 * diagonal
    parameters = _fit_motion(frames, base, motion)
    angular_step = motion_step / radius
    steps = _motion_steps(motion, motion_step, angular_step)
    integers = quantise(parameters / steps if steps.size else parameters, 1.0)
    dequantised = integers * steps
    aligned = _apply_motion(frames, dequantised, motion, inverse=True).reshape(frame_count, 3 * vertex_count)
    mean = aligned.mean(axis=0)
    left, singular, right = np.linalg.svd(aligned - mean, full_matrices=False)
    tree = None if faces is None else SpanningTree(_checked_faces(faces, vertex_count), vertex_count)
    return PcaFit(
        frame_count,
        vertex_count,
        motion,
        float(motion_step),
        angular_step,
        integers,
        mean,
        left,
        singular,
        right,
        aligned,
        tree,
    )


def _checked_faces(faces, vertex_count: int) -> np.ndarray:
    faces = np.asarray(faces)
    if faces.size and (faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= vertex_count):
        raise InvalidArgumentError(
            describe("PCA faces", expected=f"(f, 3) indices below {vertex_count}", found=f"shape {faces.shape}")
        )
    return faces.reshape(-1, 3)


def _spatial_pack(integers: np.ndarray, tree: SpanningTree | None, *, level: int) -> bytes:
    """``(..., N, 3)`` integers as x, y, z planes, tree-predicted over the vertex axis when a tree is given."""
    if tree is not None:
        integers = tree.residuals(integers, axis=-2)
    return pack_ints(np.swapaxes(integers, -1, -2), level=level)


def _spatial_unpack(data: bytes, shape: tuple[int, ...], tree: SpanningTree | None, *, what: str) -> np.ndarray:
    planes_shape = (*shape[:-2], shape[-1], shape[-2])
    integers = np.swapaxes(
        unpack_ints(data, expected_count=int(np.prod(shape)), what=what).reshape(planes_shape), -1, -2
    )
    return integers if tree is None else tree.values(integers, axis=-2)


def step_for_ratio(pca: PcaFit, components: int, ratio: float = 0.5) -> float:
    """The step whose quantisation RMS is ``ratio`` times the truncation RMS.

    Quantisation MSE per coordinate ~ ``step^2/12 * (1 + k (M + 3N) / (M 3N))``
    (mean, basis and coefficients). Floors at ``1e-6`` of the data's RMS spread
    when ``components`` keeps (almost) everything.
    """
    m, n3 = pca.aligned.shape
    spread = float(np.sqrt(np.mean((pca.aligned - pca.mean) ** 2))) or 1.0
    target = max(ratio**2 * pca.truncation_mse(components), (1e-6 * spread) ** 2)
    weight = 1.0 + components * (m + n3) / (m * n3)
    return float(np.sqrt(12.0 * target / weight))


def _pack_predicted(values: np.ndarray, *, level: int) -> bytes:
    candidates = [bytes([order]) + pack_ints(predict_residuals(values, order), level=level) for order in (0, 1, 2)]
    return min(candidates, key=len)


def _unpack_predicted(data: bytes, shape: tuple[int, int], *, what: str) -> np.ndarray:
    if not data or data[0] > 2:
        raise CorruptDataError(describe(f"PCA {what} prediction order", expected="0, 1 or 2", found=data[:1]))
    residual = unpack_ints(data[1:], expected_count=shape[0] * shape[1], what=f"PCA {what}").reshape(shape)
    return unpredict_residuals(residual, data[0])


def encode_fit(pca: PcaFit, *, components: int, step: float | None = None, level: int = 19) -> bytes:
    """Quantise and code ``components`` of a :class:`PcaFit` at ``step`` (default: ratio 0.5)."""
    rank = len(pca.singular)
    if not 0 <= components <= rank:
        raise InvalidArgumentError(describe("PCA components", expected=f"0..{rank}", found=components))
    if step is None:
        step = step_for_ratio(pca, components)
    if not (np.isfinite(step) and step > 0):
        raise InvalidArgumentError(describe("PCA step", expected="a positive number", found=step))
    k = components
    singular = pca.singular[:k].astype(np.float32)
    singular_safe = np.where(singular > 0, singular, np.float32(1.0)).astype(np.float64)
    mean_integers = quantise(pca.mean, step)
    basis_integers = quantise(pca.right[:k] * singular_safe[:, None], step)
    basis = basis_integers * step / singular_safe[:, None]
    residual = pca.aligned - mean_integers * step
    if k:
        coefficients = np.linalg.lstsq(basis.T, residual.T, rcond=None)[0].T
    else:
        coefficients = np.zeros((pca.frame_count, 0))
    coefficient_integers = quantise(coefficients, step)
    writer = SectionWriter(MAGIC)
    header = _HEADER.pack(
        pca.frame_count,
        pca.vertex_count,
        k,
        MOTION_MODES.index(pca.motion),
        int(pca.tree is not None),
        step,
        pca.motion_step,
        pca.angular_step,
    )
    writer.add(header)
    writer.add(_pack_predicted(pca.motion_integers, level=level))
    writer.add(singular.tobytes())
    writer.add(_spatial_pack(mean_integers.reshape(pca.vertex_count, 3), pca.tree, level=level))
    writer.add(_spatial_pack(basis_integers.reshape(k, pca.vertex_count, 3), pca.tree, level=level))
    writer.add(_pack_predicted(coefficient_integers, level=level))
    return writer.getvalue()


def encode(
    animation,
    *,
    components: int,
    step: float | None = None,
    motion: str = "affine",
    motion_step: float | None = None,
    faces: np.ndarray | None = None,
    level: int = 19,
) -> bytes:
    """Encode an :class:`~rtcodec.model.Animation` (or ``(M, N, 3)`` array) with PCA.

    ``faces``: mesh prediction (decode then needs the same faces).
    """
    return encode_fit(
        fit(animation, motion=motion, motion_step=motion_step, faces=faces),
        components=components,
        step=step,
        level=level,
    )


def decode(data: bytes, *, faces: np.ndarray | None = None) -> np.ndarray:
    """Decode bytes from :func:`encode` to float32 ``(M, N, 3)``; ``faces`` as given to the encoder."""
    reader = SectionReader(data, MAGIC, what="PCA stream")
    header = reader.next("header")
    if len(header) != _HEADER.size:
        raise CorruptDataError(describe("PCA header size", expected=_HEADER.size, found=len(header)))
    frame_count, vertex_count, k, mode_index, mesh_prediction, step, motion_step, angular_step = _HEADER.unpack(header)
    if mode_index >= len(MOTION_MODES) or mesh_prediction > 1 or frame_count < 1 or vertex_count < 1:
        raise CorruptDataError(describe("PCA header", found=f"M={frame_count} N={vertex_count} mode={mode_index}"))
    if frame_count * vertex_count * 3 > MAX_VALUES or k > min(frame_count, 3 * vertex_count):
        raise LimitExceededError(
            describe(
                "PCA sizes",
                expected=f"M*3N <= {MAX_VALUES}, k <= min(M, 3N)",
                found=f"M={frame_count} N={vertex_count} k={k}",
            )
        )
    if not (
        np.isfinite(step)
        and step > 0
        and np.isfinite(motion_step)
        and motion_step > 0
        and np.isfinite(angular_step)
        and angular_step > 0
    ):
        raise CorruptDataError(describe("PCA steps", expected="positive", found=(step, motion_step)))
    mode = MOTION_MODES[mode_index]
    n3 = 3 * vertex_count
    tree = None
    if mesh_prediction:
        if faces is None:
            raise InvalidArgumentError(
                "PCA stream uses mesh prediction: decode needs the faces given to the encoder (faces=...)"
            )
        tree = SpanningTree(_checked_faces(faces, vertex_count), vertex_count)
    motion_integers = _unpack_predicted(reader.next("motion"), (frame_count, _PARAMETER_COUNTS[mode]), what="motion")
    singular_bytes = reader.next("singular")
    if len(singular_bytes) != 4 * k:
        raise CorruptDataError(describe("PCA singular values", expected=f"{4 * k} bytes", found=len(singular_bytes)))
    singular = np.frombuffer(singular_bytes, dtype=np.float32).astype(np.float64)
    singular = np.where(singular > 0, singular, 1.0)
    mean = _spatial_unpack(reader.next("mean"), (vertex_count, 3), tree, what="PCA mean").reshape(n3) * step
    basis = (
        _spatial_unpack(reader.next("basis"), (k, vertex_count, 3), tree, what="PCA basis").reshape(k, n3)
        * step
        / singular[:, None]
    )
    coefficients = _unpack_predicted(reader.next("coefficients"), (frame_count, k), what="coefficients") * step
    reader.finish()
    aligned = (mean + coefficients @ basis).reshape(frame_count, vertex_count, 3)
    parameters = motion_integers * _motion_steps(mode, motion_step, angular_step)
    return _apply_motion(aligned, parameters, mode, inverse=False).astype(np.float32)
