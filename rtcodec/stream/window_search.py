"""The window search: how the stream encoder turns one window of frames into chunks.

Each window (or, with adaptive windows, each block split where that is smaller) is segmented into
rigid pieces against the stream's base mesh, keyed held or linear, quantised, written and decoded
again by the real decoder; bone bases compete with the pieces, a fit search with a finer
segmentation, and metric l2 searches over max windows. Every window returned keeps tol as its
metric measures.

The seam: one frozen :class:`WindowSettings` per stream (it pickles, for process pools) and the
functions taking it: :func:`encode_block` and :func:`encode_window` (what
:class:`~rtcodec.stream.encoder.Encoder` calls), and the steps inside them,
:func:`segment_pieces`, :func:`held_or_linear`, :func:`written_window` and :func:`bone_window`.
:func:`window_chunks` and :func:`decode_window_chunks` write and read one window's chunks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InvalidArgumentError, describe
from ..format.chunks import LabelRecord, SmallTable, steps_have_codes
from ..format.constants import KEYS_HELD, KEYS_LINEAR, SMALL_CODING_EXACT, SMALL_CODING_QUANTISED, TAG_SMAL
from ..format.framing import build_chunk, parse_chunk
from ..format.limits import DEFAULT_LIMITS
from ..graph.labels import LabelGraph
from ..graph.predictors import encode_predictors
from ..progress import report
from ..rt.basis import RigidBasis
from ..rt.interpolate import LINEAR_FIT_SHARE, linear_keys
from ..rt.quantize import ErrorBudget, QuantisedBasis, coarser_transforms, quantise_basis, split_budget
from ..rt.skinning import bone_bases, fit_bones
from .labels import label_chunk, read_label_chunk
from .table_choice import block_frame_count_for, chosen_transform_table
from .window import WindowDecoder

__all__ = [
    "WindowSettings",
    "EncodedWindow",
    "BoneSearch",
    "encode_block",
    "encode_window",
    "segment_pieces",
    "held_or_linear",
    "written_window",
    "bone_window",
    "rate_distortion",
    "window_chunks",
    "decode_window_chunks",
    "piece_pairs",
]


@dataclass(frozen=True, eq=False)
class WindowSettings:
    """What every window of one stream is encoded with (frozen; pickles for process pools).

    ``base``: float64 ``(N, 3)``, the base mesh as the decoder rebuilds it, in stream order.
    ``faces``: int ``(F, 3)`` in stream order (segmentation, and pieces' neighbours).
    ``tol``, ``metric``: the stream's tolerance and metric (``"max"`` or ``"l2"``).
    ``segmenter``: ``"grow"`` or ``"paper"``. ``zstd_level``: for the chunks (None: no zstd).
    ``skinning``: bone bases compete with the pieces. ``label_graph``: the base mesh's
    (:class:`~rtcodec.graph.labels.LabelGraph`), for LABM chunks and SMAL coding 3; None: LABL only.
    ``adaptive``: :func:`encode_block` splits blocks where that is smaller.
    ``fixed_size_per_frame``: the stream's fixed bytes (its base mesh) per frame; given, each
    window searches the fit weighing its share (:func:`encode_window`); None: no fit search.
    """

    base: np.ndarray
    faces: np.ndarray
    tol: float
    metric: str = "max"
    segmenter: str = "grow"
    zstd_level: int | None = 19
    skinning: bool = True
    label_graph: LabelGraph | None = None
    adaptive: bool = False
    fixed_size_per_frame: float | None = None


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


def _segment(
    frames: np.ndarray, base: np.ndarray, faces: np.ndarray, budget: ErrorBudget, segmenter: str
) -> RigidBasis:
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
    return segment(
        frames,
        base,
        faces,
        tol=budget.fit,
        metric=budget.metric,
        segmenter=segmenter,
        small_groups=False,
        prune_small_pieces=True,
    )


def segment_pieces(frames: np.ndarray, budget: ErrorBudget, settings: WindowSettings) -> RigidBasis:
    """The window's rigid pieces within ``budget``'s fit tolerance (``settings``' segmenter, base
    and faces), numbered in order of their first vertex; every vertex small when ``budget`` is exact."""
    return _canonical_pieces(_segment(frames, settings.base, settings.faces, budget, settings.segmenter))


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
    return _keep_pieces(
        basis,
        np.unique(labels[labels >= 0]),
        labels,
        small_vertices=small,
        small_displacements=frames[:, small] - basis.base[small][None],
    )


def _keep_pieces(basis: RigidBasis, old: np.ndarray, labels: np.ndarray, **changes) -> RigidBasis:
    """``basis`` with the pieces ``old`` only, renumbered (new piece ``i`` is old piece ``old[i]``),
    their pivots and keys carried along; ``labels`` in the old numbering (-1: small) become the
    new labels; ``changes``: other fields replaced."""
    new_of_old = np.full(basis.piece_count, -1, dtype=np.int32)
    new_of_old[old] = np.arange(len(old), dtype=np.int32)
    labels = np.where(labels >= 0, new_of_old[np.maximum(labels, 0)], -1).astype(np.int32)
    counts = np.diff(basis.key_offsets)[old]
    take = (
        np.concatenate([np.arange(basis.key_offsets[o], basis.key_offsets[o + 1]) for o in old])
        if len(old)
        else np.zeros(0, np.int64)
    )
    return replace(
        basis,
        labels=labels,
        pivots=basis.pivots[old],
        key_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        key_frames=basis.key_frames[take],
        rotvecs=basis.rotvecs[take],
        translations=basis.translations[take],
        **changes,
    )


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
its predictors are range-decoded, a few microseconds a small vertex, where zstd's take
microseconds a window, so a saving of a percent or two is not worth the decoding time of a
window of many small vertices (docs/PERFORMANCE.md, "Decode speed")."""


def window_chunks(
    q: QuantisedBasis,
    first_frame: int,
    zstd_level: int,
    faces: np.ndarray | None = None,
    label_graph: LabelGraph | None = None,
) -> tuple[bytes, bytes, bytes]:
    """The label (LABL or LABM), RTTB and SMAL chunks of one quantised window (SMAL empty when no
    small vertex).

    ``faces`` give the pieces' neighbours, candidates for translation references (spec 4.5);
    ``label_graph`` (the base mesh's) allows LABM where it is smaller than LABL."""
    label = LabelRecord(first_frame, q.frame_count, q.labels, int(q.rotation_steps.shape[0]))
    table, table_payload = chosen_transform_table(
        q.translation_step,
        q.rotation_steps,
        q.change_mask,
        q.rotation_ints,
        q.translation_ints,
        piece_pairs=piece_pairs(q.labels, faces),
        key_interpolation=KEYS_LINEAR if q.linear else KEYS_HELD,
        compact_steps=steps_have_codes(q.rotation_steps, q.translation_step),
    )
    labels_chunk = label_chunk(label, label_graph, zstd_level)
    table_chunk = build_chunk(table.tag, table_payload, critical=True, zstd_level=zstd_level)
    small_chunk = b""
    if label.small_count:
        small = SmallTable(
            SMALL_CODING_EXACT if q.small_exact else SMALL_CODING_QUANTISED,
            q.small_step,
            q.small_references,
            q.small_ints,
            q.small_second_references,
            q.small_blend_weights,
        )
        if small.coding == SMALL_CODING_QUANTISED and zstd_level is not None:
            # also coding 2, the three kinds of bytes in zstd frames of their own: smaller for
            # large tables (fine tolerances), larger for small ones; and, given the graph,
            # coding 3, the predictors range-coded over it (fewer bytes, slower to decode)
            if label_graph is not None:
                small = replace(
                    small,
                    coded_predictors=encode_predictors(
                        *small.predictor_arrays(), q.labels, label.piece_count, label_graph
                    ),
                )
            plain, sections, *graph = small.grid_payloads(zstd_level)
            small_chunk = min(
                build_chunk(TAG_SMAL, plain, critical=True, zstd_level=zstd_level),
                build_chunk(TAG_SMAL, sections, critical=True, zstd_level=None),
                key=len,
            )
            if graph:
                graph_chunk = build_chunk(TAG_SMAL, graph[0], critical=True, zstd_level=None)
                if len(graph_chunk) <= SMALL_GRAPH_CODING_SHARE * len(small_chunk):
                    small_chunk = graph_chunk
        else:
            small_chunk = build_chunk(TAG_SMAL, small.to_payload(), critical=True, zstd_level=zstd_level)
    return labels_chunk, table_chunk, small_chunk


def decode_window_chunks(
    chunks: tuple[bytes, bytes, bytes], base: np.ndarray, vertex_count: int, label_graph: LabelGraph | None = None
) -> np.ndarray:
    """float32 ``(F, N, 3)``: what the decoder makes of one window's chunk bytes, unsmoothed."""
    labels_chunk, table_chunk, small_chunk = chunks
    label = read_label_chunk(parse_chunk(labels_chunk), vertex_count, DEFAULT_LIMITS, lambda: label_graph)
    window = WindowDecoder(
        label,
        parse_chunk(table_chunk),
        parse_chunk(small_chunk) if small_chunk else None,
        base,
        None if label_graph is None else lambda: label_graph,
    )
    return np.stack(list(window.iter_frames()))


FINE_FIT_SCALE = 0.5
"""With a fit search (:attr:`WindowSettings.fixed_size_per_frame`), the pieces are also segmented
within this share of the fit tolerance: more pieces, a lower error, for few bytes on short clips, whose
base mesh is most of the file (a third candidate: docs/RESULTS.md, "Things that did not pay")."""
FIT_SEARCH_MAX_WORK = 1 << 20
"""The encoder searches the fit (:data:`FINE_FIT_SCALE`) only in streams of at most this many
vertex-frames with a known frame count: it segments each window twice, which short clips repay
(their base mesh is most of the file) and long streams would pay in encode time
(docs/USAGE.md, "Fit search")."""


def _pieces_window(
    frames: np.ndarray, budget: ErrorBudget, settings: WindowSettings, first_frame: int, fit_scale: float = 1.0
) -> tuple[EncodedWindow, int]:
    """Pieces segmented within ``fit_scale`` of the fit tolerance, keys held or linear, verified:
    ``(window, the pieces' held key count)``. Vertices past tol after decoding (the bound leaves
    room, so this is a safety net) become small vertices, up to three times."""
    fit_budget = budget if fit_scale == 1.0 else replace(budget, fit=budget.fit * fit_scale)
    report(
        f"frames {first_frame}-{first_frame + len(frames) - 1}: segmenting pieces"
        + ("" if fit_scale == 1.0 else " (finer fit)")
    )
    basis = segment_pieces(frames, fit_budget, settings)
    for _attempt in range(3):
        best, errors = held_or_linear(basis, frames, budget, settings, first_frame)
        if _within_tol(best, budget):
            return best, basis.key_count
        over = np.flatnonzero((errors.max(axis=0) > budget.tol) & (basis.labels >= 0))
        basis = _canonical_pieces(_demote_to_small(basis, frames, over))
    raise InvalidArgumentError(
        describe("could not meet the tolerance in this window", expected=f"error <= {budget.tol}", found=best.max_error)
    )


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


def encode_window(frames: np.ndarray, settings: WindowSettings, first_frame: int = 0) -> EncodedWindow:
    """Segment, quantise, write and verify one window, whose first frame is the stream's
    ``first_frame``, within ``settings.tol`` as ``settings.metric`` measures; with
    ``settings.fixed_size_per_frame``, its fit is searched (:func:`_max_window`).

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
    tol, base = settings.tol, settings.base
    if settings.metric != "l2" or tol == 0:
        return _max_window(frames, tol, settings, first_frame)

    def within(scale: float) -> EncodedWindow:
        report(f"frames {first_frame}-{first_frame + len(frames) - 1}: l2 search, max windows at {scale:.3g} x tol")
        return _max_window(frames, scale * tol, settings, first_frame)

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


def _max_window(frames: np.ndarray, tol: float, settings: WindowSettings, first_frame: int = 0) -> EncodedWindow:
    """One window with every error within ``tol`` (metric max; ``settings.tol`` and ``metric`` unused).

    The check decodes the chunk bytes with the real decoder (:func:`_pieces_window`).
    With ``settings.skinning``, bone bases (:func:`bone_window`) compete with the pieces.
    ``fixed_size`` (``settings.fixed_size_per_frame`` times the frames: the window's share of the
    stream's base mesh), when given, searches the fit: the pieces are also segmented within :data:`FINE_FIT_SCALE` of
    the fit tolerance (bones competing with them too: finer pieces key more often, which lets bones be tried), and of
    the two windows the one with the smaller ``(fixed_size + size) x sqrt(e2)`` is kept: the file's
    rate, so that a stream whose base mesh is most of the file buys error cheaply, against the
    error weighed as these curves trade it where the search runs (log-log slope about -0.5, not
    the -1 of :func:`rate_distortion`, which gives short clips larger files at equal error); bones
    are then tried as :data:`BONE_SEARCH_THOROUGH` says, else as :data:`BONE_SEARCH`.
    """
    frames = np.asarray(frames, dtype=np.float64)
    fixed_size = None if settings.fixed_size_per_frame is None else settings.fixed_size_per_frame * len(frames)
    max_abs = max(float(np.abs(frames).max()), float(np.abs(settings.base).max()))
    budget = split_budget(tol, "max", max_abs)

    bone_windows: dict[int, EncodedWindow | None] = {}
    bone_search = BONE_SEARCH if fixed_size is None else BONE_SEARCH_THOROUGH

    def candidate(fit_scale: float) -> EncodedWindow:
        window, piece_key_count = _pieces_window(frames, budget, settings, first_frame, fit_scale)
        if settings.skinning and not budget.exact:
            window = bone_window(
                frames, budget, settings, window, piece_key_count, first_frame, bone_search, bone_windows
            )
        return window

    best = candidate(1.0)
    if fixed_size is not None and not budget.exact:
        fine = candidate(FINE_FIT_SCALE)
        if (fixed_size + fine.size) * math.sqrt(fine.e2) < (fixed_size + best.size) * math.sqrt(best.e2):
            best = fine
    return best


def written_window(
    basis: RigidBasis,
    frames: np.ndarray,
    budget: ErrorBudget,
    settings: WindowSettings,
    first_frame: int = 0,
    references: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[EncodedWindow, np.ndarray]:
    """``basis`` quantised within ``budget`` (:func:`~rtcodec.rt.quantize.quantise_basis`, with
    ``references`` for its small vertices if given), written as chunks (``settings``' faces, zstd
    level and label graph) and decoded by the real decoder: ``(window, errors (F, N) against frames)``."""
    faces = settings.faces
    chunks = window_chunks(
        quantise_basis(basis, frames, budget, faces, references=references),
        first_frame,
        settings.zstd_level,
        faces,
        settings.label_graph,
    )
    return _verified(chunks, basis, frames, settings, first_frame)


def _verified(
    chunks: tuple[bytes, bytes, bytes],
    basis: RigidBasis,
    frames: np.ndarray,
    settings: WindowSettings,
    first_frame: int,
) -> tuple[EncodedWindow, np.ndarray]:
    """The window of ``chunks`` (written from ``basis``) as the real decoder rebuilds it, with its
    errors against ``frames`` ``(F, N)``."""
    base = settings.base
    decoded = decode_window_chunks(chunks, base, base.shape[0], settings.label_graph)
    difference = decoded.astype(np.float64) - frames
    squared = np.einsum("fni,fni->fn", difference, difference)
    errors = np.sqrt(squared)
    e2 = float(np.mean(np.sqrt(np.mean(squared, axis=1))))
    window = EncodedWindow(
        *chunks,
        basis.piece_count,
        basis.small_vertex_count,
        basis.key_count,
        float(errors.max()),
        e2,
        first_frame,
        len(frames),
        decoded,
    )
    return window, errors


@dataclass(frozen=True)
class BoneSearch:
    """Which bone bases a window tries (:func:`bone_window`): the bone counts, largest first, those
    below ``1 / pieces_per_bone`` of the pieces; each count's fit quantised at ``scales`` times the
    transform quantisation in turn (:func:`~rtcodec.rt.quantize.coarser_transforms`), while each
    scale improves on the one before."""

    counts: tuple[int, ...]
    pieces_per_bone: int
    scales: tuple[float, ...]


BONE_SEARCH = BoneSearch(counts=(8, 16, 32, 64), pieces_per_bone=4, scales=(1.0,))
"""The bones of every stream: fewer than a quarter as many bones as pieces (with
:data:`BONE_MIN_KEY_SHARE`, this rule halves the encode time for a few percent of size)."""
BONE_SEARCH_THOROUGH = BoneSearch(
    counts=(8, 12, 16, 20, 24, 28, 32, 40, 48, 64, 96, 128), pieces_per_bone=3, scales=(1.0, 2.0, 3.0)
)
"""The bones of a window whose fit is searched (short streams,
:attr:`WindowSettings.fixed_size_per_frame`): more counts and coarser quantisation scales. Bone transforms, keyed every
frame, are most of a bone window, and the small vertices they predict correct what coarser steps add.
Long streams use :data:`BONE_SEARCH`: the thorough search would cost them more encode time than
its few percent of size are worth."""
BONE_MIN_FRAMES = 64
"""Bones are tried only in windows of this many frames or more: a bone window pays every small
vertex's prediction once per window, which short windows do not repay: in them bones lost to
the pieces, or won without being smaller at equal error, and cost their fitting time."""
BONE_MIN_KEY_SHARE = 0.7
"""Bones are tried only when the pieces change key at this share of their frames or more (soft
motion). Where most pieces hold their keys, bones cost twice the encode time for a few percent
of size, or for nothing; where nearly every piece keys every frame, bones can make a window much
smaller."""


def bone_window(
    frames: np.ndarray,
    budget: ErrorBudget,
    settings: WindowSettings,
    best: EncodedWindow,
    piece_key_count: int,
    first_frame: int = 0,
    search: BoneSearch = BONE_SEARCH,
    tried: dict[int, EncodedWindow | None] | None = None,
) -> EncodedWindow:
    """``best`` or a bone basis of the window (:mod:`rtcodec.rt.skinning`: a few pieces with a key
    every frame, most vertices small and blended between two of them) that decodes within tol and
    has a smaller :func:`rate_distortion` product.

    Tried in windows of :data:`BONE_MIN_FRAMES` or more whose pieces key at least
    :data:`BONE_MIN_KEY_SHARE` of their frames, with the counts of ``search`` (:class:`BoneSearch`)
    whose keys (one per bone and frame) are no more than the pieces': the largest first (where
    bones beat the pieces, the largest count has), then smaller ones while each beats the window
    kept so far. Same chunks, same decoder: only the encoder chooses differently.
    ``budget``: the window's split of its tolerance; ``settings``: the stream's.
    ``piece_key_count``: the pieces' keys when held (``best`` may hold linear keys, fewer).
    ``tried``: bone windows by count, filled and reused (they do not depend on the pieces, so a fit
    search's two candidates share them)."""
    frame_count, vertex_count = frames.shape[:2]
    piece_count = best.piece_count
    if frame_count < BONE_MIN_FRAMES or piece_key_count < BONE_MIN_KEY_SHARE * piece_count * frame_count:
        return best
    tried = {} if tried is None else tried
    counts = [
        b
        for b in search.counts
        if b * frame_count <= piece_key_count and search.pieces_per_bone * b < piece_count and b <= vertex_count // 4
    ]
    for bone_count in reversed(counts):
        if bone_count not in tried:
            report(f"frames {first_frame}-{first_frame + frame_count - 1}: fitting {bone_count} bones")
            tried[bone_count] = _bones(frames, budget, settings, first_frame, bone_count, search.scales)
        window = tried[bone_count]
        if window is None or rate_distortion(window) >= rate_distortion(best):
            break
        best = window
    return best


def _bones(
    frames: np.ndarray,
    budget: ErrorBudget,
    settings: WindowSettings,
    first_frame: int,
    bone_count: int,
    scales: tuple[float, ...],
) -> EncodedWindow | None:
    """The window of ``bone_count`` bones quantised at ``scales`` in turn, while each is within tol
    and has a smaller :func:`rate_distortion` than the one before: the last of those, or None if
    the first is not within tol."""
    bone_budgets = [coarser_transforms(budget, scale) for scale in scales]
    base = settings.base
    bases = bone_bases(fit_bones(frames, base, bone_count), frames, base, [b.fit for b in bone_budgets])
    best = None
    for bone_budget, (basis, references) in zip(bone_budgets, bases, strict=False):
        window, _ = written_window(basis, frames, bone_budget, settings, first_frame, references)
        if not _within_tol(window, budget) or (best is not None and rate_distortion(window) >= rate_distortion(best)):
            break
        best = window
    return best


def rate_distortion(window: EncodedWindow) -> float:
    """``size * e2``: what the encoder minimises between windows that all keep tol (pieces or bones).

    Bytes alone would prefer bone windows a few percent smaller whose small vertices drift up to tol
    before each correction, at a much larger error. Rate times distortion weighs both as the
    codecs' curves do near these points, where rate falls about as fast as the error rises
    (log-log slope about -1)."""
    return window.size * max(window.e2, 1e-300)


def held_or_linear(
    basis: RigidBasis, frames: np.ndarray, budget: ErrorBudget, settings: WindowSettings, first_frame: int = 0
) -> tuple[EncodedWindow, np.ndarray]:
    """``basis`` with held keys or with linear keys (:mod:`rtcodec.rt.interpolate`, fitted within
    :data:`~rtcodec.rt.interpolate.LINEAR_FIT_SHARE` of ``budget``'s fit tolerance), each written
    and decoded (:func:`written_window`): ``(window, errors)`` of the one with the smaller
    :func:`rate_distortion` among those within tol (among both when neither is). Choosing by
    bytes alone can take a window off the pieces' rate-distortion curve (larger at its error);
    size x e2 keeps it on the curve."""
    held = written_window(basis, frames, budget, settings, first_frame)
    if basis.key_count <= basis.piece_count:  # every piece holds one key: nothing to interpolate
        return held
    linear_basis = linear_keys(
        basis,
        frames,
        tol_squared=(LINEAR_FIT_SHARE * budget.fit) ** 2,
        metric=budget.metric,
        block_frame_count=block_frame_count_for(basis.piece_count),
    )
    linear = written_window(linear_basis, frames, budget, settings, first_frame)
    candidates = [c for c in (held, linear) if _within_tol(c[0], budget)] or [held, linear]
    return min(candidates, key=lambda candidate: rate_distortion(candidate[0]))


def _within_tol(window: EncodedWindow, budget: ErrorBudget) -> bool:
    """Is every error of ``window`` within the tolerance of ``budget`` (metric max)?"""
    return window.max_error <= budget.tol


MIN_AUTO_WINDOW = 16
"""Shortest window the automatic split makes (frames)."""


def encode_block(frames: np.ndarray, settings: WindowSettings, first_frame: int = 0) -> list[EncodedWindow]:
    """A block of frames (``first_frame`` on) as one window (:func:`encode_window`) or, with
    ``settings.adaptive``, as the windows that make it smallest, in frame order.

    Adaptive: the block is halved while the two halves' chunks take fewer bytes than the whole
    (each half then considered again), down to :data:`MIN_AUTO_WINDOW` frames. Short windows let
    pieces be rigid over less time (fewer small vertices, fewer keys) but pay labels per window;
    the sizes decide, so boundaries follow where the motion changes enough to matter.
    """

    def window(block: np.ndarray, first: int) -> EncodedWindow:
        return encode_window(block, settings, first)

    whole = window(frames, first_frame)
    if not settings.adaptive:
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
