"""Push encoder: frames in, .rtb bytes out, one window of frames at a time.

::

    encoder = Encoder(faces, vertex_count, tol=0.01)
    with open("out.rtb", "wb") as f:
        for frame in frames:
            f.write(encoder.push(frame))
        f.write(encoder.finish())

Chunk order written: file header, HEAD, MESH, META, then per window LABL or
LABM (whichever is smaller), RTTC (RTTB when a rotation step has no 2-byte code), SMAL (only when
the window has small vertices), then FIDX (with two windows or more) and END.
Windows are segmented independently against the fixed base mesh.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InvalidAnimationError, InvalidArgumentError, describe
from ..format.chunks import (
    EndRecord,
    block_frame_count_for,
    FrameIndex,
    LabelRecord,
    MeshRecord,
    MetadataRecord,
    SmallTable,
    StreamHeader,
    TimeRecord,
    TransformTable,
    steps_have_codes,
)
from ..format.constants import (
    KEYS_HELD,
    KEYS_LINEAR,
    MESH_CODEC_RAW,
    MESH_CODEC_VALENCE,
    SMALL_CODING_QUANTISED,
    TAG_END,
    TAG_FIDX,
    TAG_HEAD,
    TAG_MESH,
    TAG_META,
    TAG_SMAL,
    TAG_TIME,
    VERTEX_ORDER_CANONICAL,
    VERTEX_ORDER_USER,
)
from ..format.framing import build_chunk, build_file_header, parse_chunk
from ..format.limits import DEFAULT_LIMITS
from ..mesh.codec import NEAREST_VERSION, ORDERS
from ..mesh.labels import LabelGraph
from ..mesh.predictors import encode_predictors
from ..model import validate_faces, validate_frame
from ..rt.basis import RigidBasis
from ..rt.interpolate import LINEAR_FIT_SHARE, linear_keys
from ..rt.quantize import ErrorBudget, QuantisedBasis, coarser_transforms, quantise_basis, split_budget
from ..rt.skinning import bone_bases, fit_bones
from .labels import label_chunk, read_label_chunk
from ..progress import report, report_finished
from .smoothing_check import SmoothingCheck
from .window import WindowDecoder

__all__ = ["Encoder", "EncodeStats", "WindowStats", "EncodedWindow", "encode_window", "encode_block", "DEFAULT_MEMORY_BUDGET_SIZE"]

DEFAULT_MEMORY_BUDGET_SIZE = 96 << 20
"""Bytes the encoder plans for one window's working set (about 8 float64 copies of its frames)."""
_WORKING_COPIES = 8

SETTINGS_METADATA_KEYS = ("encoder", "segmenter", "window")
"""META keys the encoder writes itself, beside the caller's keys (spec/rtb-v1.md 4.3)."""
SMALL_MESH_SIZE = 4096
"""A base-mesh payload with nearest jumps below this size is also coded without them, and the
smaller MESH chunk is kept (a few bytes either way, which zstd can reverse)."""


@dataclass
class WindowStats:
    first_frame: int
    frame_count: int
    piece_count: int
    small_vertex_count: int
    key_count: int
    label_size: int
    table_size: int
    small_size: int
    max_error: float
    e2: float
    label_tag: str = "LABL"  # the label chunk written: "LABL" or "LABM"

    @property
    def rts_kept_percent(self) -> float:
        total = self.piece_count * self.frame_count
        return 100.0 * self.key_count / total if total else 0.0


@dataclass
class EncodeStats:
    """What the encoder did; sizes are stored chunk bytes with framing."""

    budget: ErrorBudget | None = None  # the stream's split of tol (its base step); each window splits its own (max) tolerance
    header_size: int = 0
    mesh_size: int = 0
    windows: list[WindowStats] = field(default_factory=list)
    index_size: int = 0
    total_size: int = 0
    smoothing: tuple[int, int] = (0, 0)  # HEAD's recommended (sigma, tau)

    @property
    def max_error(self) -> float:
        return max((w.max_error for w in self.windows), default=0.0)


def _segment(frames: np.ndarray, base: np.ndarray, faces: np.ndarray, budget: ErrorBudget, segmenter: str) -> RigidBasis:
    n = base.shape[0]
    if budget.exact:
        return RigidBasis(
            base=base,
            frame_count=frames.shape[0],
            labels=np.full(n, -1, dtype=np.int32),
            pivots=np.zeros((0, 3)),
            key_offsets=np.zeros(1, dtype=np.int64),
            key_frames=np.zeros(0, dtype=np.int32),
            rotvecs=np.zeros((0, 3)),
            translations=np.zeros((0, 3)),
            small_vertices=np.arange(n, dtype=np.int32),
            small_displacements=frames - base[None],
        )
    from ..rt.segment import segment

    # small vertices are held while within tol, so small pieces often cost more than their vertices as small
    # ones (docs/SEGMENTATION.md, "In the container"): keep only those that pay; step 8's groups do not
    return segment(frames, base, faces, tol=budget.fit, metric=budget.metric, segmenter=segmenter,
                   small_groups=False, prune_small_pieces=True)


def _canonical_pieces(basis: RigidBasis) -> RigidBasis:
    """Renumber pieces in order of their first vertex (labels then read as runs)."""
    if basis.piece_count == 0:
        return basis
    big = np.flatnonzero(basis.labels >= 0)
    _, first = np.unique(basis.labels[big], return_index=True)
    return _keep_pieces(basis, np.argsort(big[first], kind="stable"), basis.labels)  # old ids by first vertex


def _demote_to_small(basis: RigidBasis, frames: np.ndarray, vertices: np.ndarray) -> RigidBasis:
    """Make ``vertices`` small (exact displacements); drop pieces left with fewer than 1 vertex."""
    labels = basis.labels.copy()
    labels[vertices] = -1
    small = np.flatnonzero(labels < 0).astype(np.int32)
    return _keep_pieces(basis, np.unique(labels[labels >= 0]), labels,
                        small_vertices=small, small_displacements=frames[:, small] - basis.base[small][None])


def _keep_pieces(basis: RigidBasis, old: np.ndarray, labels: np.ndarray, **changes) -> RigidBasis:
    """``basis`` with the pieces ``old`` only, renumbered (new piece ``i`` is old piece ``old[i]``),
    their pivots and keys carried along; ``labels`` in the old numbering (-1: small) become the
    new labels; ``changes``: other fields replaced."""
    new_of_old = np.full(basis.piece_count, -1, dtype=np.int32)
    new_of_old[old] = np.arange(len(old), dtype=np.int32)
    labels = np.where(labels >= 0, new_of_old[np.maximum(labels, 0)], -1).astype(np.int32)
    counts = np.diff(basis.key_offsets)[old]
    take = np.concatenate([np.arange(basis.key_offsets[o], basis.key_offsets[o + 1]) for o in old]) if len(old) else np.zeros(0, np.int64)
    return replace(basis, labels=labels, pivots=basis.pivots[old], key_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                   key_frames=basis.key_frames[take], rotvecs=basis.rotvecs[take], translations=basis.translations[take], **changes)


@dataclass(frozen=True)
class EncodedWindow:
    """One window's chunks (SMAL empty when it has no small vertex) and what they decode to."""

    label_chunk: bytes
    table_chunk: bytes
    small_chunk: bytes
    piece_count: int
    small_vertex_count: int
    key_count: int
    max_error: float
    e2: float
    first_frame: int = 0
    frame_count: int = 0
    decoded: np.ndarray | None = None  # float32 (F, N, 3): the verified decode, for the smoothing check

    @property
    def size(self) -> int:
        """Bytes of the window's chunks."""
        return len(self.label_chunk) + len(self.table_chunk) + len(self.small_chunk)


def piece_pairs(labels: np.ndarray, faces: np.ndarray | None) -> np.ndarray:
    """int64 ``(E, 2)``: the distinct pairs of pieces (a < b) that share a face edge."""
    if faces is None or len(faces) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    corner_labels = np.asarray(labels, dtype=np.int64)[np.asarray(faces, dtype=np.int64)]
    pairs = np.concatenate([corner_labels[:, [0, 1]], corner_labels[:, [1, 2]], corner_labels[:, [2, 0]]])
    pairs = np.sort(pairs[(pairs >= 0).all(axis=1) & (pairs[:, 0] != pairs[:, 1])], axis=1)
    return np.unique(pairs, axis=0)


SMALL_GRAPH_CODING_SHARE = 0.98
"""SMAL coding 3 is kept when its chunk is at most this share of the smaller of codings 0 and 2:
its predictors decode in about 4 µs a small vertex, where zstd's take microseconds a window. At
tol 0.01 the chicken's second window (2,413 small vertices) would save 1.7% for 11 ms of
decoding, which took sequential decoding below 5,000 frames/s; its other windows save 11-20%, the
cow's at tol 0.0579 12%."""


def window_chunks(q: QuantisedBasis, first_frame: int, zstd_level: int, faces: np.ndarray | None = None, label_graph: LabelGraph | None = None
                  ) -> tuple[bytes, bytes, bytes]:
    """The label (LABL or LABM), RTTB and SMAL chunks of one quantised window (SMAL empty when no
    small vertex).

    ``faces`` give the pieces' neighbours, candidates for translation references (spec 4.5);
    ``label_graph`` (the base mesh's) allows LABM where it is smaller than LABL."""
    label = LabelRecord(first_frame, q.frame_count, q.labels, int(q.rotation_steps.shape[0]))
    table = TransformTable(q.translation_step, q.rotation_steps, q.change_mask, q.rotation_ints, q.translation_ints, piece_pairs=piece_pairs(q.labels, faces),
                           key_interpolation=KEYS_LINEAR if q.linear else KEYS_HELD,
                           compact_steps=steps_have_codes(q.rotation_steps, q.translation_step))
    labels_chunk = label_chunk(label, label_graph, zstd_level)
    table_chunk = build_chunk(table.tag, table.to_payload(), critical=True, zstd_level=zstd_level)
    small_chunk = b""
    if label.small_count:
        small = SmallTable(q.small_coding, q.small_step, q.small_references, q.small_ints, q.small_second_references, q.small_blend_weights)
        if small.coding == SMALL_CODING_QUANTISED and zstd_level is not None:
            # also coding 2, the three kinds of bytes in zstd frames of their own: 7-10% smaller
            # on the chicken and the cow at fine tolerances, larger for small tables; and, given
            # the graph, coding 3, the predictors coded over it (about half their bytes)
            if label_graph is not None:
                small = replace(small, coded_predictors=encode_predictors(*small.predictor_arrays(), q.labels, label.piece_count, label_graph))
            plain, sections, *graph = small.grid_payloads(zstd_level)
            small_chunk = min(build_chunk(TAG_SMAL, plain, critical=True, zstd_level=zstd_level),
                              build_chunk(TAG_SMAL, sections, critical=True, zstd_level=None), key=len)
            if graph:
                graph_chunk = build_chunk(TAG_SMAL, graph[0], critical=True, zstd_level=None)
                if len(graph_chunk) <= SMALL_GRAPH_CODING_SHARE * len(small_chunk):
                    small_chunk = graph_chunk
        else:
            small_chunk = build_chunk(TAG_SMAL, small.to_payload(), critical=True, zstd_level=zstd_level)
    return labels_chunk, table_chunk, small_chunk


def decode_window_chunks(chunks: tuple[bytes, bytes, bytes], base: np.ndarray, vertex_count: int, label_graph: LabelGraph | None = None) -> np.ndarray:
    """float32 ``(F, N, 3)``: what the decoder makes of one window's chunk bytes, unsmoothed."""
    labels_chunk, table_chunk, small_chunk = chunks
    label = read_label_chunk(parse_chunk(labels_chunk), vertex_count, DEFAULT_LIMITS, lambda: label_graph)
    window = WindowDecoder(label, parse_chunk(table_chunk), parse_chunk(small_chunk) if small_chunk else None, base,
                           None if label_graph is None else lambda: label_graph)
    return np.stack(list(window.iter_frames()))


FINE_FIT_SCALE = 0.5
"""With a fit search (:func:`encode_window`'s ``fixed_size``), the pieces are also segmented within
this share of the fit tolerance: more pieces, a lower error, for few bytes on short clips, whose
base mesh is most of the file (a third candidate: docs/RESULTS.md, "Things that did not pay")."""
FIT_SEARCH_MAX_WORK = 1 << 20
"""The encoder searches the fit (:data:`FINE_FIT_SCALE`) only in streams of at most this many
vertex-frames with a known frame count: it segments each window twice. The cow (2904 vertices x
204 frames) is searched; the chicken (3030 x 400) keeps one segmentation, and its encode time."""


def _pieces_window(frames: np.ndarray, base: np.ndarray, faces: np.ndarray, budget: ErrorBudget, segmenter: str, first_frame: int, zstd_level: int,
                   label_graph: LabelGraph | None, fit_scale: float = 1.0) -> tuple[EncodedWindow, int]:
    """Pieces segmented within ``fit_scale`` of the fit tolerance, keys held or linear, verified:
    ``(window, the pieces' held key count)``. Vertices past tol after decoding (the bound leaves
    room, so this is a safety net) become small vertices, up to three times."""
    fit_budget = budget if fit_scale == 1.0 else replace(budget, fit=budget.fit * fit_scale)
    report(f"frames {first_frame}-{first_frame + len(frames) - 1}: segmenting pieces" + ("" if fit_scale == 1.0 else " (finer fit)"))
    basis = _canonical_pieces(_segment(frames, base, faces, fit_budget, segmenter))
    for _attempt in range(3):
        best, errors = _held_or_linear(basis, frames, base, budget, faces, first_frame, zstd_level, label_graph)
        if _within_tol(best, budget):
            return best, basis.key_count
        over = np.flatnonzero((errors.max(axis=0) > budget.tol) & (basis.labels >= 0))
        basis = _canonical_pieces(_demote_to_small(basis, frames, over))
    raise InvalidArgumentError(describe("could not meet the tolerance in this window", expected=f"error <= {budget.tol}", found=best.max_error))


L2_FIRST_SCALE = 4.0
"""Metric l2 (:func:`encode_window`): the first max-metric tolerance tried is this many times tol,
since a max window's e2 lands several times below its tolerance."""
L2_SEARCH_STEPS = 3
"""Metric l2: how many max-metric tolerances a window tries."""
L2_AIM = 0.92
"""Metric l2: each try aims e2 at this share of tol (e2 grows about as the tolerance, with a
scatter of a few percent); a window whose e2 lies between this and tol ends the search."""
L2_MAX_GROWTH = 4.0
"""Metric l2: a try's tolerance is at most this many times the one before (a window that decodes
almost exactly would otherwise aim at an unbounded tolerance)."""


def encode_window(
    frames: np.ndarray, base: np.ndarray, faces: np.ndarray, tol: float, metric: str, segmenter: str, first_frame: int = 0, zstd_level: int = 19,
    skinning: bool = True, label_graph: LabelGraph | None = None, fixed_size: float | None = None,
) -> EncodedWindow:
    """Segment, quantise, write and verify one window, within ``tol`` as ``metric`` measures.

    Metric max: :func:`_max_window`. Metric l2 promises e2 <= tol in each window, and a max window
    within a tolerance ``T`` keeps it whenever its measured e2 does, as it always does at
    ``T = tol`` (every error within tol, so every frame's RMSE). So the window is encoded as max
    windows at ``T = L2_FIRST_SCALE x tol``, then at ``T x L2_AIM x tol / e2`` (at most
    :data:`L2_MAX_GROWTH` times the ``T`` before), bisected (geometrically) between the largest
    ``T`` that kept e2 within tol and the smallest that did not when the aim falls outside them,
    :data:`L2_SEARCH_STEPS` tries in all; ``T`` stays below twice the frames' largest coordinate
    norm, past which no window changes. The smallest window that keeps e2 within tol is kept, the
    max window at tol if none did. The paper's own l2 criterion (per piece and frame,
    :func:`rtcodec.rt.segment.segment`) leaves e2 well below tol and tries no bones, so its files
    are larger at the same e2.
    """
    if metric != "l2" or tol == 0:
        return _max_window(frames, base, faces, tol, segmenter, first_frame, zstd_level, skinning, label_graph, fixed_size)

    def within(scale: float) -> EncodedWindow:
        report(f"frames {first_frame}-{first_frame + len(frames) - 1}: l2 search, max windows at {scale:.3g} x tol")
        return _max_window(frames, base, faces, scale * tol, segmenter, first_frame, zstd_level, skinning, label_graph, fixed_size)

    extent = 2.0 * max(float(np.linalg.norm(frames, axis=-1).max()), float(np.linalg.norm(base, axis=-1).max()))
    largest = max(1.0, extent / tol)
    limit = tol * (1.0 - 1e-9)  # room for a user's e2 summed in another order
    kept = []
    passed, failed = 1.0, math.inf
    scale = min(L2_FIRST_SCALE, largest)
    for _try in range(L2_SEARCH_STEPS):
        window = within(scale)
        if window.e2 <= limit:
            kept.append(window)
            passed = scale
            if window.e2 >= L2_AIM * tol or window.e2 == 0:
                break
        else:
            failed = scale
        aimed = scale * min(L2_AIM * tol / max(window.e2, 1e-300), L2_MAX_GROWTH)
        if passed < aimed < failed:
            scale = min(aimed, largest)
        elif failed < math.inf:
            scale = math.sqrt(passed * failed)
        else:
            break
        if scale <= passed:  # at the ceiling
            break
    return min(kept, key=lambda w: w.size) if kept else within(1.0)


def _max_window(
    frames: np.ndarray, base: np.ndarray, faces: np.ndarray, tol: float, segmenter: str, first_frame: int = 0, zstd_level: int = 19,
    skinning: bool = True, label_graph: LabelGraph | None = None, fixed_size: float | None = None,
) -> EncodedWindow:
    """One window with every error within ``tol``.

    The check decodes the chunk bytes with the real decoder (:func:`_pieces_window`).
    With ``skinning``, bone bases (:func:`_bone_window`) compete with the pieces.
    ``fixed_size`` (bytes: the window's share of the stream's base mesh), when given, searches the
    fit: the pieces are also segmented within :data:`FINE_FIT_SCALE` of the fit tolerance (bones
    competing with them too: finer pieces key more often, which lets bones be tried), and of the
    two windows the one with the smaller ``(fixed_size + size) x sqrt(e2)`` is kept: the file's
    rate, so that a stream whose base mesh is most of the file buys error cheaply, against the
    error weighed as these curves trade it where the search runs (log-log slope about -0.5, not
    the -1 of :func:`rate_distortion`: with size x e2 the fox's rate at KG 1 rose by 15%); bones
    are then tried as :data:`BONE_SEARCH_THOROUGH` says, else as :data:`BONE_SEARCH`.
    ``label_graph``: the base mesh's (:class:`~rtcodec.mesh.labels.LabelGraph`), for LABM chunks.
    """
    frames = np.asarray(frames, dtype=np.float64)
    max_abs = max(float(np.abs(frames).max()), float(np.abs(base).max()))
    budget = split_budget(tol, "max", max_abs)

    bone_windows: dict[int, EncodedWindow | None] = {}
    bone_search = BONE_SEARCH if fixed_size is None else BONE_SEARCH_THOROUGH

    def candidate(fit_scale: float) -> EncodedWindow:
        window, piece_key_count = _pieces_window(frames, base, faces, budget, segmenter, first_frame, zstd_level, label_graph, fit_scale)
        if skinning and not budget.exact:
            window = _bone_window(frames, base, faces, budget, first_frame, zstd_level, window, piece_key_count, label_graph,
                                  bone_search, bone_windows)
        return window

    best = candidate(1.0)
    if fixed_size is not None and not budget.exact:
        fine = candidate(FINE_FIT_SCALE)
        if (fixed_size + fine.size) * math.sqrt(fine.e2) < (fixed_size + best.size) * math.sqrt(best.e2):
            best = fine
    return best


def _written(basis: RigidBasis, frames: np.ndarray, base: np.ndarray, budget: ErrorBudget, faces, first_frame: int, zstd_level: int,
             label_graph: LabelGraph | None, references: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[EncodedWindow, np.ndarray]:
    """``basis`` quantised (:func:`~rtcodec.rt.quantize.quantise_basis`, with ``references`` for its
    small vertices if given), written as chunks and checked by :func:`_verified`."""
    chunks = window_chunks(quantise_basis(basis, frames, budget, faces, references=references), first_frame, zstd_level, faces, label_graph)
    return _verified(chunks, basis, frames, base, first_frame, label_graph)


def _verified(chunks: tuple[bytes, bytes, bytes], basis: RigidBasis, frames: np.ndarray, base: np.ndarray, first_frame: int,
              label_graph: LabelGraph | None) -> tuple[EncodedWindow, np.ndarray]:
    """The window of ``chunks`` (written from ``basis``) as the real decoder rebuilds it, with its
    errors against ``frames`` ``(F, N)``."""
    decoded = decode_window_chunks(chunks, base, base.shape[0], label_graph)
    difference = decoded.astype(np.float64) - frames
    squared = np.einsum("fni,fni->fn", difference, difference)
    errors = np.sqrt(squared)
    e2 = float(np.mean(np.sqrt(np.mean(squared, axis=1))))
    window = EncodedWindow(*chunks, basis.piece_count, basis.small_vertex_count, basis.key_count, float(errors.max()), e2,
                           first_frame, len(frames), decoded)
    return window, errors


@dataclass(frozen=True)
class BoneSearch:
    """Which bone bases a window tries (:func:`_bone_window`): the bone counts, largest first, those
    below ``1 / pieces_per_bone`` of the pieces; each count's fit quantised at ``scales`` times the
    transform quantisation in turn (:func:`~rtcodec.rt.quantize.coarser_transforms`), while each
    scale improves on the one before."""

    counts: tuple[int, ...]
    pieces_per_bone: int
    scales: tuple[float, ...]


BONE_SEARCH = BoneSearch(counts=(8, 16, 32, 64), pieces_per_bone=4, scales=(1.0,))
"""The bones of every stream: fewer than a quarter as many bones as pieces (with
:data:`BONE_MIN_KEY_SHARE`, this rule halves the encode time for a few percent of size)."""
BONE_SEARCH_THOROUGH = BoneSearch(counts=(8, 12, 16, 20, 24, 28, 32, 40, 48, 64, 96, 128), pieces_per_bone=3, scales=(1.0, 2.0, 3.0))
"""The bones of a window whose fit is searched (short streams, :func:`encode_window`'s
``fixed_size``): more counts and coarser quantisation scales. Bone transforms, keyed every frame,
are most of a bone window, and the small vertices they predict correct what coarser steps add.
Long streams use :data:`BONE_SEARCH`: the thorough search would cost them more encode time than
its few percent of size are worth."""
BONE_MIN_FRAMES = 64
"""Bones are tried only in windows of this many frames or more: a bone window pays every small
vertex's prediction once per window, and over short windows that did not pay. The chicken's last
54 frames at tol 0.01 kept their pieces after 32 bones were tried; the cow's first 54 frames at
tol 0.0463 took 16 bones, 21.9 KB at KG 2.00, where its pieces at tol 0.0695 give 21.2 KB at KG 2.05."""
BONE_MIN_KEY_SHARE = 0.7
"""Bones are tried only when the pieces change key at this share of their frames or more (soft
motion). Without this rule the chicken at tol 0.1 was 4% smaller at twice the encode time (one
window of 51 pieces, 50% keyed, went to 16 bones), and its last window (32 pieces, 81% keyed)
tried 8 and 16 bones for nothing; the cow at 4% of its diagonal (90 pieces, 86% keyed) is half the
size with 16 bones."""


def _bone_window(frames: np.ndarray, base: np.ndarray, faces, budget: ErrorBudget, first_frame: int, zstd_level: int,
                 best: EncodedWindow, piece_key_count: int, label_graph: LabelGraph | None,
                 search: BoneSearch = BONE_SEARCH, tried: dict[int, EncodedWindow | None] | None = None) -> EncodedWindow:
    """``best`` or a bone basis of the window (:mod:`rtcodec.rt.skinning`: a few pieces with a key
    every frame, most vertices small and blended between two of them) that decodes within tol and
    has a smaller :func:`rate_distortion` product.

    Tried in windows of :data:`BONE_MIN_FRAMES` or more whose pieces key at least
    :data:`BONE_MIN_KEY_SHARE` of their frames, with the counts of ``search`` (:class:`BoneSearch`)
    whose keys (one per bone and frame) are no more than the pieces': the largest first (it won
    wherever bones won on the chicken and the cow), then smaller ones while each beats the window
    kept so far. Same chunks, same decoder: only the encoder chooses differently.
    ``piece_key_count``: the pieces' keys when held (``best`` may hold linear keys, fewer).
    ``tried``: bone windows by count, filled and reused (they do not depend on the pieces, so a fit
    search's two candidates share them)."""
    frame_count, vertex_count = frames.shape[:2]
    piece_count = best.piece_count
    if frame_count < BONE_MIN_FRAMES or piece_key_count < BONE_MIN_KEY_SHARE * piece_count * frame_count:
        return best
    tried = {} if tried is None else tried
    counts = [b for b in search.counts
              if b * frame_count <= piece_key_count and search.pieces_per_bone * b < piece_count and b <= vertex_count // 4]
    for bone_count in reversed(counts):
        if bone_count not in tried:
            report(f"frames {first_frame}-{first_frame + frame_count - 1}: fitting {bone_count} bones")
            tried[bone_count] = _bones(frames, base, faces, budget, first_frame, zstd_level, label_graph, bone_count, search.scales)
        window = tried[bone_count]
        if window is None or rate_distortion(window) >= rate_distortion(best):
            break
        best = window
    return best


def _bones(frames: np.ndarray, base: np.ndarray, faces, budget: ErrorBudget, first_frame: int, zstd_level: int,
           label_graph: LabelGraph | None, bone_count: int, scales: tuple[float, ...]) -> EncodedWindow | None:
    """The window of ``bone_count`` bones quantised at ``scales`` in turn, while each is within tol
    and has a smaller :func:`rate_distortion` than the one before: the last of those, or None if
    the first is not within tol."""
    bone_budgets = [coarser_transforms(budget, scale) for scale in scales]
    bases = bone_bases(fit_bones(frames, base, bone_count), frames, base, [b.fit for b in bone_budgets])
    best = None
    for bone_budget, (basis, references) in zip(bone_budgets, bases):
        window, _ = _written(basis, frames, base, bone_budget, faces, first_frame, zstd_level, label_graph, references)
        if not _within_tol(window, budget) or (best is not None and rate_distortion(window) >= rate_distortion(best)):
            break
        best = window
    return best


def rate_distortion(window: EncodedWindow) -> float:
    """``size * e2``: what the encoder minimises between windows that all keep tol (pieces or bones).

    Bytes alone would prefer bone windows a few percent smaller whose small vertices drift up to tol
    before each correction (the chicken at tol 0.02: 3% smaller, KG error 0.79 -> 1.15). Rate
    times distortion weighs both as the codecs' curves do near these points, where rate falls about
    as fast as the error rises (log-log slope about -1: the cow's pieces from tol 0.0927 to 0.0463,
    the chicken's from 0.05 to 0.02)."""
    return window.size * max(window.e2, 1e-300)


def _held_or_linear(basis: RigidBasis, frames: np.ndarray, base: np.ndarray, budget: ErrorBudget, faces, first_frame: int, zstd_level: int,
                    label_graph: LabelGraph | None) -> tuple[EncodedWindow, np.ndarray]:
    """The window with held keys or with linear keys (:mod:`rtcodec.rt.interpolate`, fitted within
    :data:`~rtcodec.rt.interpolate.LINEAR_FIT_SHARE` of the fit tolerance), each decoded, and its
    errors: of those within tol, the one with the smaller :func:`rate_distortion` (of both when
    neither is). Choosing by bytes alone took the chicken at tol 0.2 to a point 10% larger than the
    pieces' curve at its KG error (at tol 0.1: 5%), where size x e2 lies on it."""
    held = _written(basis, frames, base, budget, faces, first_frame, zstd_level, label_graph)
    if basis.key_count <= basis.piece_count:  # every piece holds one key: nothing to interpolate
        return held
    linear_basis = linear_keys(basis, frames, tol_squared=(LINEAR_FIT_SHARE * budget.fit) ** 2, metric=budget.metric, block_frame_count=block_frame_count_for(basis.piece_count))
    linear = _written(linear_basis, frames, base, budget, faces, first_frame, zstd_level, label_graph)
    candidates = [c for c in (held, linear) if _within_tol(c[0], budget)] or [held, linear]
    return min(candidates, key=lambda candidate: rate_distortion(candidate[0]))


def _within_tol(window: EncodedWindow, budget: ErrorBudget) -> bool:
    """Is every error of ``window`` within the tolerance of ``budget`` (metric max)?"""
    return window.max_error <= budget.tol


MIN_AUTO_WINDOW = 16
"""Shortest window the automatic split makes (frames)."""


def encode_block(
    frames: np.ndarray, base: np.ndarray, faces: np.ndarray, tol: float, metric: str, segmenter: str, first_frame: int = 0, zstd_level: int = 19,
    adaptive: bool = False, skinning: bool = True, label_graph: LabelGraph | None = None, fixed_size_per_frame: float | None = None,
) -> list[EncodedWindow]:
    """A block of frames as one window or, with ``adaptive``, as the windows that make it smallest.

    Adaptive: the block is halved while the two halves' chunks take fewer bytes than the whole
    (each half then considered again), down to :data:`MIN_AUTO_WINDOW` frames. Short windows let
    pieces be rigid over less time (fewer small vertices, fewer keys) but pay labels per window;
    the sizes decide, so boundaries follow where the motion changes enough to matter.
    ``fixed_size_per_frame``: the stream's fixed bytes per frame, for a fit search in each window
    (:func:`encode_window`'s ``fixed_size``); None: no search.
    """
    arguments = (base, faces, tol, metric, segmenter)

    def window(block: np.ndarray, first: int) -> EncodedWindow:
        fixed = None if fixed_size_per_frame is None else fixed_size_per_frame * len(block)
        return encode_window(block, *arguments, first, zstd_level, skinning, label_graph, fixed)

    whole = window(frames, first_frame)
    if not adaptive:
        return [whole]

    def split(block: np.ndarray, encoded: EncodedWindow, first: int) -> list[EncodedWindow]:
        if len(block) < 2 * MIN_AUTO_WINDOW:
            return [encoded]
        half = len(block) // 2
        left = window(block[:half], first)
        right = window(block[half:], first + half)
        if left.size + right.size >= encoded.size:
            return [encoded]
        return split(block[:half], left, first) + split(block[half:], right, first + half)

    return split(np.asarray(frames, dtype=np.float64), whole, first_frame)


def _encode_block_job(args) -> list[EncodedWindow]:
    return encode_block(*args)


class Encoder:
    """Push encoder (see the module docstring).

    Args:
        faces: int ``(f, 3)``, constant over the animation.
        vertex_count: vertices per frame.
        tol: the tolerance, in the animation's units; 0 is lossless.
        metric: ``"max"`` (every vertex of every frame within tol, unsmoothed)
            or ``"l2"`` (the paper's e2 within tol, per window; each window searched over max
            windows at several times tol, about 2.5 times the encode time: :func:`encode_window`).
        fps: frames per second, stored in HEAD.
        start_time: the time of the first frame in seconds, stored in a TIME chunk when not 0
            (frame ``i`` is at ``start_time + i / fps``).
        frame_count: total frames if known (written to HEAD; checked at finish).
        window: frames per window; default from ``memory_budget_size`` (with ``frame_count``
            known, a last window shorter than a quarter of that joins the one before it).
            ``"auto"``: blocks of that size, each split where that makes the file smaller
            (:func:`encode_block`).
        base: the base mesh ``(n, 3)``; default the frame ``base_frame_index``,
            which must lie in the first window.
        segmenter: ``"grow"`` (default) or ``"paper"``.
        skinning: also try bone bases for each window (a few pieces, most
            vertices blended between two; :mod:`rtcodec.rt.skinning`) and keep them where smaller.
        fit_search: also segment each window within :data:`FINE_FIT_SCALE` of the fit tolerance
            and keep the better (:func:`encode_window`); twice the segmentation time. ``None``
            (default): only in streams of a known frame count and at most
            :data:`FIT_SEARCH_MAX_WORK` vertex-frames.
        order: what the decoded base mesh keeps of the input's order
            (:data:`rtcodec.mesh.ORDERS`): ``"input"`` (default) vertices and faces;
            ``"vertices"`` the vertex order, faces in the coder's order (smaller);
            ``"canonical"`` neither (smallest; HEAD's ``vertex_order`` says so).
        mesh_codec: ``"valence"`` (Touma-Gotsman, default) or ``"raw"`` (float32 positions, int32 faces).
        nearest_jumps: let the valence coder's order walks name a jump's target by distance
            (spec/base-mesh.md 9.4) where that is shorter (default); ``False`` keeps rank jumps,
            a few percent more bytes for the order and a faster open (the horse with its face
            order: 0.4 s instead of 1.0).
        executor: a ``concurrent.futures`` executor to segment windows in
            parallel (``jobs`` windows in flight); ``None`` encodes in this process.
        metadata: JSON-serialisable values for the META chunk, which also names the encoder and
            its segmenter and window (keys :data:`SETTINGS_METADATA_KEYS`, always this encoder's:
            given ones are replaced); without other keys no META is written (70-90 bytes saved).
        smoothing: HEAD's recommended ``(sigma, tau)``; default: measured. Then
            every candidate is checked on the decoded stream (see
            :mod:`.smoothing_check`): HEAD, written with the first window, holds
            the candidate nearest the input among those not failed by then;
            ``final_smoothing`` after :meth:`finish` is the nearest of those that
            held over the whole stream, and
            :func:`rtcodec.encode_to` rewrites HEAD with it when the sink can seek.
    """

    def __init__(
        self,
        faces,
        vertex_count: int,
        *,
        tol: float,
        metric: str = "max",
        fps: float = 30.0,
        start_time: float = 0.0,
        frame_count: int | None = None,
        window: int | str | None = None,
        base=None,
        base_frame_index: int = 0,
        segmenter: str = "grow",
        skinning: bool = True,
        fit_search: bool | None = None,
        order: str = "input",
        mesh_codec: str | None = None,
        nearest_jumps: bool = True,
        metadata: dict | None = None,
        memory_budget_size: int = DEFAULT_MEMORY_BUDGET_SIZE,
        zstd_level: int = 19,
        executor: Executor | None = None,
        jobs: int = 1,
        smoothing: tuple[int, int] | None = None,
    ):
        if not isinstance(vertex_count, (int, np.integer)) or vertex_count < 1:
            raise InvalidArgumentError(describe("vertex_count must be >= 1", found=vertex_count))
        self.vertex_count = int(vertex_count)
        self.faces = validate_faces(faces, self.vertex_count)
        split_budget(tol, metric, 1.0)  # validates tol and metric early
        if order not in ORDERS:
            raise InvalidArgumentError(describe("unknown order", expected=" or ".join(map(repr, ORDERS)), found=order))
        if segmenter not in ("grow", "paper"):
            raise InvalidArgumentError(describe("unknown segmenter", expected="'grow' or 'paper'", found=segmenter))
        if not math.isfinite(fps) or fps <= 0:
            raise InvalidArgumentError(describe("fps must be positive", found=fps))
        if not math.isfinite(start_time):
            raise InvalidArgumentError(describe("start_time must be finite", found=start_time))
        if frame_count is not None and frame_count < 1:
            raise InvalidArgumentError(describe("frame_count must be >= 1", found=frame_count))
        self.adaptive_windows = window == "auto"
        self._absorbs_short_tail = window is None or window == "auto"
        if window is None or window == "auto":
            per_frame = self.vertex_count * 3 * 8 * _WORKING_COPIES
            window = max(1, memory_budget_size // per_frame)
            if frame_count is not None and frame_count <= window:
                window = frame_count
        if isinstance(window, str) or isinstance(window, bool) or window < 1:
            raise InvalidArgumentError(describe("window must be a frame count >= 1 or 'auto'", found=window))
        if base is None and base_frame_index >= window:
            raise InvalidArgumentError(describe("base frame must lie in the first window", expected=f"< {window}", found=base_frame_index))
        self.tol = float(tol)
        self.metric = metric
        self.fps = float(fps)
        self.start_time = float(start_time)
        self.frame_count = frame_count
        self.window = int(window)
        self.segmenter = segmenter
        self.skinning = bool(skinning)
        self.fit_search = None if fit_search is None else bool(fit_search)
        self.order = order
        self.mesh_codec = mesh_codec
        self.nearest_jumps = bool(nearest_jumps)
        self.metadata = dict(metadata or {})
        self.zstd_level = zstd_level
        self.executor = executor
        self.jobs = max(1, int(jobs))
        self.base_frame_index = int(base_frame_index)
        if smoothing is not None and (len(smoothing) != 2 or min(smoothing) < 0 or max(smoothing) > 255):
            raise InvalidArgumentError(describe("smoothing must be (sigma, tau) in [0, 255]", found=smoothing))
        self._smoothing = None if smoothing is None else (int(smoothing[0]), int(smoothing[1]))
        self.header_smoothing: tuple[int, int] | None = None  # what the HEAD written so far says
        self.final_smoothing: tuple[int, int] | None = None  # measured on the whole stream, after finish()
        self._user_base = None if base is None else validate_frame(base, self.vertex_count, frame_index=-1)
        self._base: np.ndarray | None = None  # decoded (quantised) base, in stream order
        self._stream_order: np.ndarray | None = None  # stream vertex i is input vertex _stream_order[i]
        self._pending: list[np.ndarray] = []
        self._frames_seen = 0
        self._first_frame_of_pending = 0
        self._written_size = 0
        self._index: list[tuple[int, int, int]] = []
        self._in_flight: list = []
        self._finished = False
        self.stats = EncodeStats()

    # -- output bookkeeping -----------------------------------------------------

    def _emit(self, parts: list[bytes]) -> bytes:
        out = b"".join(parts)
        self._written_size += len(out)
        return out

    def _start(self) -> None:
        """Quantise the base mesh and prepare the chunks before the first window.

        They are written with the first window, once HEAD's recommended smoothing
        has been measured on it.
        """
        base = self._user_base if self._user_base is not None else self._pending[self.base_frame_index]
        budget = split_budget(self.tol, self.metric, float(np.abs(base).max()))
        self.stats.budget = budget
        codec = self.mesh_codec or "valence"
        if codec == "valence":
            from ..mesh import encode_base_mesh

            encoded = encode_base_mesh(base, self.faces, step=budget.base_step or None, order=self.order,
                                       nearest_jumps=self.nearest_jumps)
            if encoded.payload[0] == NEAREST_VERSION and len(encoded.payload) < SMALL_MESH_SIZE:
                # A walk's nearest jumps save a few bytes of a small payload, which the chunk's zstd
                # frame can lose again (the morph cube's MESH: 131 -> 139 stored bytes for one fewer)
                encoded = min(encoded, encode_base_mesh(base, self.faces, step=budget.base_step or None, order=self.order,
                                                        nearest_jumps=False),
                              key=lambda e: len(build_chunk(TAG_MESH, MeshRecord(MESH_CODEC_VALENCE, e.payload).to_payload(),
                                                            critical=True, zstd_level=self.zstd_level)))
            mesh = MeshRecord(MESH_CODEC_VALENCE, encoded.payload)
            self._base = np.asarray(encoded.positions, dtype=np.float64)
            self._stream_order = np.asarray(encoded.vertex_order) if self.order == "canonical" else None
            stream_faces = encoded.faces
        elif codec == "raw":
            if self.order == "canonical":
                raise InvalidArgumentError("order='canonical' needs the valence mesh codec")
            mesh = MeshRecord(MESH_CODEC_RAW, MeshRecord.raw_body(base, self.faces))
            self._base = base.astype(np.float32).astype(np.float64)
            stream_faces = self.faces
        else:
            raise InvalidArgumentError(describe("unknown mesh_codec", expected="'raw' or 'valence'", found=codec))
        self._stream_faces = stream_faces
        self._label_graph = LabelGraph(self._base, stream_faces)
        self._smoothing_check = SmoothingCheck(self._base, stream_faces, self.tol, self.metric)
        self._mesh_chunk = build_chunk(TAG_MESH, mesh.to_payload(), critical=True, zstd_level=self.zstd_level)

    def header_chunk(self, smoothing: tuple[int, int]) -> bytes:
        """The HEAD chunk with this recommended ``(sigma, tau)`` (always 64 bytes, at stream offset 12)."""
        sigma, tau = smoothing
        header = StreamHeader(
            vertex_count=self.vertex_count,
            face_count=int(self.faces.shape[0]),
            frame_count=self.frame_count,
            fps=self.fps,
            tol=self.tol,
            metric=self.metric,
            vertex_order=VERTEX_ORDER_USER if self._stream_order is None else VERTEX_ORDER_CANONICAL,
            sigma=sigma,
            tau=tau,
            base_frame_index=self.base_frame_index,
        )
        return build_chunk(TAG_HEAD, header.to_payload(), critical=True, zstd_level=None)

    def _header_chunks(self, smoothing: tuple[int, int]) -> bytes:
        self.header_smoothing = smoothing
        parts = [build_file_header(), self.header_chunk(smoothing)]
        if self.start_time != 0:
            parts.append(build_chunk(TAG_TIME, TimeRecord(self.start_time).to_payload(), critical=False, zstd_level=None))
        self.stats.header_size = sum(map(len, parts))
        self.stats.mesh_size = len(self._mesh_chunk)
        parts.append(self._mesh_chunk)
        # The settings keys are always this encoder's (a decoded file's metadata carries its
        # encoder's); without other keys META would hold only them, so it is left out.
        metadata = {key: value for key, value in self.metadata.items() if key not in SETTINGS_METADATA_KEYS}
        if metadata:
            metadata["encoder"] = "rtcodec"
            metadata["segmenter"] = self.segmenter
            metadata["window"] = f"auto, blocks of {self.window}" if self.adaptive_windows else self.window
            parts.append(build_chunk(TAG_META, MetadataRecord(metadata).to_payload(), critical=False, zstd_level=self.zstd_level))
        return b"".join(parts)

    # -- windows ------------------------------------------------------------------

    def _window_arguments(self, frames: list[np.ndarray]) -> tuple:
        stacked = np.stack(frames).astype(np.float64)
        if self._stream_order is not None:
            stacked = stacked[:, self._stream_order]
        return (stacked, self._base, self._stream_faces, self.tol, self.metric, self.segmenter, self._first_frame_of_pending, self.zstd_level, self.adaptive_windows, self.skinning,
                self._label_graph, self._fixed_size_per_frame())

    def _fixed_size_per_frame(self) -> float | None:
        """The base mesh chunk's bytes per frame of the stream (of a window when the frame count is
        unknown) if the windows search the fit (``fit_search``), else None."""
        if self.fit_search is False:
            return None
        if self.fit_search is None and (self.frame_count is None or self.frame_count * self.vertex_count > FIT_SEARCH_MAX_WORK):
            return None
        return len(self._mesh_chunk) / (self.frame_count or self.window)

    def _write_block(self, block_first: int, frames: np.ndarray, windows: list[EncodedWindow]) -> bytes:
        """Write a block's windows; ``frames`` are the block's originals (for the smoothing check)."""
        parts = []
        for window in windows:
            start = window.first_frame - block_first
            parts.append(self._write_window(window.first_frame, frames[start : start + window.frame_count], window))
        return b"".join(parts)

    def _write_window(self, first_frame: int, frames: np.ndarray, window: EncodedWindow) -> bytes:
        frame_count = len(frames)
        if self._smoothing is None:
            for decoded_frame, original in zip(window.decoded, frames):
                self._smoothing_check.push(decoded_frame, original, len(self._index))
        header = self._header_chunks(self._smoothing or self._smoothing_check.provisional()) if first_frame == 0 else b""
        self._index.append((first_frame, frame_count, self._written_size + len(header)))
        self.stats.windows.append(
            WindowStats(
                first_frame=first_frame,
                frame_count=frame_count,
                piece_count=window.piece_count,
                small_vertex_count=window.small_vertex_count,
                key_count=window.key_count,
                label_size=len(window.label_chunk),
                table_size=len(window.table_chunk),
                small_size=len(window.small_chunk),
                max_error=window.max_error,
                e2=window.e2,
                label_tag=window.label_chunk[:4].decode("ascii"),
            )
        )
        report_finished(first_frame + frame_count)
        return self._emit([header, window.label_chunk, window.table_chunk, window.small_chunk])

    def _flush_window(self, *, drain: bool) -> bytes:
        out = []
        if self._pending:
            first, frames = self._first_frame_of_pending, self._pending
            arguments = self._window_arguments(frames)
            self._first_frame_of_pending += len(frames)
            self._pending = []
            if self.executor is None:
                out.append(self._write_block(first, arguments[0], encode_block(*arguments)))
            else:
                self._in_flight.append((first, arguments[0], self.executor.submit(_encode_block_job, arguments)))
        while self._in_flight and (drain or len(self._in_flight) >= self.jobs):
            first, frames, future = self._in_flight.pop(0)
            out.append(self._write_block(first, frames, future.result()))
        return b"".join(out)

    def push(self, frame) -> bytes:
        """Add the next frame; return bytes that are ready to write (often empty)."""
        if self._finished:
            raise InvalidArgumentError("push() after finish()")
        frame = validate_frame(frame, self.vertex_count, frame_index=self._frames_seen)
        if self.frame_count is not None and self._frames_seen >= self.frame_count:
            raise InvalidAnimationError(describe("more frames than declared", expected=self.frame_count, found=self._frames_seen + 1))
        self._pending.append(frame)
        self._frames_seen += 1
        out = b""
        if self._base is None:
            if self._user_base is None and len(self._pending) <= self.base_frame_index:
                return b""
            self._start()
        if len(self._pending) >= self.window and not self._short_tail_follows():
            out += self._flush_window(drain=False)
        return out

    def _short_tail_follows(self) -> bool:
        """With the default (memory-budget) window and a known frame count: are fewer than a
        quarter window's frames left after these? They then join this window (up to 1.25 times the
        budget) instead of making a short last one, which pays a label chunk and every piece's
        first keys: the cow's 204 frames as one window instead of 173 + 31 were smaller at lower
        KG error at tol 0.324 and 0.232 (8,172 against 8,220 bytes, KG 8.66 against 9.07)."""
        if not self._absorbs_short_tail or self.frame_count is None:
            return False
        left = self.frame_count - self._frames_seen
        return 0 < left < self.window / 4

    def finish(self) -> bytes:
        """Encode what is left and write FIDX (with two windows or more: one window needs no index,
        a reader finds it after MESH) and END. The encoder is closed after."""
        if self._finished:
            raise InvalidArgumentError("finish() called twice")
        if self._frames_seen == 0:
            raise InvalidAnimationError(describe("no frames to encode", expected="at least 1 frame", found=0))
        if self._base is None:
            raise InvalidArgumentError(describe("base frame never arrived", expected=f"frame {self.base_frame_index}", found=f"{self._frames_seen} frames"))
        if self.frame_count is not None and self._frames_seen != self.frame_count:
            raise InvalidAnimationError(describe("fewer frames than declared", expected=self.frame_count, found=self._frames_seen))
        out = self._flush_window(drain=True)
        self.final_smoothing = self._smoothing or self._smoothing_check.finish()
        self.stats.smoothing = self.final_smoothing
        index_chunk, index_offset = b"", 0
        if len(self._index) > 1:
            firsts, counts, offsets = zip(*self._index)
            index_offset = self._written_size  # _flush_window already counted its bytes
            index_chunk = build_chunk(TAG_FIDX, FrameIndex.build(firsts, counts, offsets).to_payload(), critical=False, zstd_level=self.zstd_level)
        end = EndRecord(self._frames_seen, len(self._index), index_offset)
        end_chunk = build_chunk(TAG_END, end.to_payload(), critical=True, zstd_level=None)
        self.stats.index_size = len(index_chunk) + len(end_chunk)
        tail = self._emit([index_chunk, end_chunk])
        self._finished = True
        self.stats.total_size = self._written_size
        return out + tail

