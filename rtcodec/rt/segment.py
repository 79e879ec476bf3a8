"""Section 5: split a window's vertices into rigidly moving pieces and small vertices.

Entry point :func:`segment`. Two segmenters find the pieces; both then go through
the same section-6 stage (:mod:`rtcodec.rt.aggregate`): refit on the final piece
with repair, temporal aggregation, and a last check of the reconstruction that
demotes any vertex still over the bound (floating-point rounding only) to small.

``"paper"``: the paper's rule as ``ALGORITHM.md`` restates it. Each piece is seeded
with *all* free vertices (in ascending index order) and shrunk frame by frame by
the binary-weighted least squares of eq. 4-6 (every window frame is fitted,
frame 0 included, because the base need not be a window frame). Choices the
paper leaves open: if the candidate set falls below 3 vertices it stops, and
those 1 or 2 vertices become small; the weight iteration stops when ``e <= tol``
and the weights repeat, or after 100 rounds.

``"grow"`` (default): region growing on the mesh graph, all frames at once.

1. Seeds are tried in order of rigidity: each vertex's score is the worst error of
   a rigid fit of its 1-ring over a sample of frames (most rigid first).
2. A seed set is the seed plus its free neighbours (plus their free neighbours if
   fewer than 3); for max, neighbours whose distance to the seed changes by more
   than ``2 tol`` in some frame are dropped at once (no rigid fit can hold both);
   then the worst vertex is dropped and the set refitted until the fit
   meets the criterion in every frame; fewer than 3 left and the seed fails (its
   vertex stays free: a later piece may adopt it).
3. Growth: free graph neighbours of the piece join when they meet the criterion
   under the piece's current per-frame transforms, first those within
   ``tol / 2`` (greedy by error), then those within ``tol``. After each step the
   piece is refitted on its members; a frame whose refit breaks the criterion
   keeps its previous transform, which still meets it (the invariant: the
   current transforms always fit every member).
4. When no neighbour fits, any free vertex anywhere that fits is adopted, and
   growth resumes from it. The piece ends when nothing fits.
5. Merge: pieces whose union still fits (least-squares refit of the union, every
   frame checked) are merged, largest first, trying the pieces each one touches
   (mesh edges or 6 nearest base vertices), or every pair while there are at
   most 24 pieces; a merged piece adopts any free vertex that now fits.
6. Leftover rounds (up to 3): the vertices still free are seeded and grown again
   on the graph of their 12 nearest free neighbours in the base, which finds
   rigid groups whose vertices share no mesh edge.
7. Join with refit: each vertex still free joins a touching piece whose
   least-squares refit with it still fits every member in every frame.
8. Small groups (``small_groups``): among the vertices still free, pairs whose
   distance changes by at most ``2 tol`` (a necessary condition) form triangles;
   triples that fit (least squares, and Lawson's reweighting towards the minimax
   fit in frames where least squares misses ``tol``) are taken greedily, those
   that block the fewest others first, and grown like pieces.
9. Pruning (``prune_small_pieces``): pieces of fewer than ``PRUNE_BELOW_SIZE``
   vertices (when some vertex is small anyway) and step 8's groups are kept
   only if their keys (6 numbers each, weighted by ``GROUP_KEY_WEIGHT``) cost
   no more numbers than their vertices held as small vertices (3 numbers a
   change): :meth:`_GrowSegmenter._pieces_pay`.
10. Tidy (metric max, ``TIDY_PASSES`` rounds): a vertex whose neighbours (mesh
   edges and vertices at its base position) are mostly in another piece moves
   there when that piece's transforms already hold it within ``tol``; no piece
   drops below 3 vertices. Steps 4-7 adopt any vertex that fits, which leaves
   islands the labels pay for (LABM pays for every label boundary; docs/SEGMENTATION.md,
   step 10).

Rejections are cheap: candidates and seeds are first tested on 32 sampled
"probe" frames, and only the survivors on every frame. Vertices left free at the
end are small. Criteria per metric are in
:mod:`rtcodec.rt.aggregate`; for ``l2`` a candidate joins when the piece's sum of
squared errors stays within ``n tol^2`` in every frame (greedy, smallest excess
first).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import InvalidArgumentError, describe
from ..graph.labels import neighbour_csr
from ..progress import report_detail
from .aggregate import aggregate_keys, build_basis, frames_fit, refit_pieces
from .basis import RigidBasis
from .kabsch import fit_rigid, proper_rotations, rigid_squared_errors

__all__ = ["segment", "METRICS", "SEGMENTERS"]

METRICS = ("max", "l2")
SEGMENTERS = ("grow", "paper")

# Internal tolerance shrink so that rounding in the rotvec/pivot round trip of the
# stored basis does not push a vertex that fits exactly at tol over it.
_TOL_MARGIN = 1e-9
_PROBE_FRAME_COUNT = 32
_SCORE_RING_SIZE = 12
_PAPER_MAX_ROUNDS = 100


def segment(
    frames: np.ndarray,
    base: np.ndarray,
    faces: np.ndarray,
    *,
    tol: float,
    metric: str = "max",
    segmenter: str = "grow",
    small_groups: bool = True,
    prune_small_pieces: bool = False,
) -> RigidBasis:
    """Segment one window of frames into rigid pieces and aggregate their transforms.

    Args:
        frames: ``(F, N, 3)`` original positions, ``F >= 1``.
        base: ``(N, 3)`` the base mesh the transforms move.
        faces: ``(f, 3)`` int triangles, used only as a graph (may be empty).
        tol: fit tolerance ``>= 0`` in the animation's units.
        metric: ``"max"``: every vertex of every frame within ``tol`` (Euclidean);
            ``"l2"``: the mean over frames of the per-frame RMSE within ``tol``.
        segmenter: ``"grow"`` or ``"paper"`` (module docstring).
        small_groups: step 8 of the grow segmenter (module docstring): rigid groups
            of >= 3 among the vertices still free. Fewest small vertices, and a
            gain in the paper's size model (a small vertex costs 3 numbers in
            every frame). Ignored by ``"paper"``.
        prune_small_pieces: step 9 of the grow segmenter: pieces of fewer than 6
            vertices, and step 8's groups, are kept only if their keys cost fewer
            numbers than their vertices as small vertices held while within
            ``tol`` (the container's small table). The encoder uses
            ``small_groups=False, prune_small_pieces=True`` (fewest bytes).
            Ignored by ``"paper"``.

    Returns:
        A checked :class:`RigidBasis` whose ``reconstruct()`` meets the bound
        (verified on the built basis; a vertex that rounding pushed over it is
        made small). With ``tol = 0`` every vertex is small unless a piece fits
        exactly; small vertices store ``frames - base``, which reproduces the
        frames exactly whenever that difference rounds back (always for
        float32-valued data), else within one float64 rounding.

    Raises:
        InvalidArgumentError: bad shapes, non-finite values, faces out of range,
            ``tol`` negative or NaN, unknown ``metric`` or ``segmenter``, flags not bool.
    """
    frames, base, faces, tol = _validate(frames, base, faces, tol, metric, segmenter)
    for name, flag in (("small_groups", small_groups), ("prune_small_pieces", prune_small_pieces)):
        if not isinstance(flag, (bool, np.bool_)):
            raise InvalidArgumentError(describe(name, expected="True or False", found=repr(flag)))
    vertex_count = frames.shape[1]
    tol_squared = (tol * (1.0 - _TOL_MARGIN)) ** 2
    frames_by_vertex = np.ascontiguousarray(frames.transpose(1, 0, 2))
    if vertex_count < 3:
        members, fallbacks = [], []
    elif segmenter == "paper":
        members, fallbacks = _paper_pieces(base, frames_by_vertex, tol_squared, metric)
    else:
        adjacency = _adjacency(faces, base)
        members, fallbacks = _GrowSegmenter(
            base,
            frames_by_vertex,
            adjacency,
            tol_squared,
            metric,
            bool(small_groups),
            bool(prune_small_pieces),
            label_neighbours=neighbour_csr(base, faces),
        ).run()
    members, fits, _ = refit_pieces(base, frames_by_vertex, members, fallbacks, tol_squared=tol_squared, metric=metric)
    is_key = aggregate_keys(base, frames, members, fits, tol_squared=tol_squared, metric=metric)
    basis = _enforce_bound(base, frames, members, fits, is_key, tol, metric)
    basis.check()
    return basis


# --- validation ---------------------------------------------------------------


def _validate(frames, base, faces, tol, metric, segmenter):
    if metric not in METRICS:
        raise InvalidArgumentError(describe("metric", expected=" or ".join(METRICS), found=repr(metric)))
    if segmenter not in SEGMENTERS:
        raise InvalidArgumentError(describe("segmenter", expected=" or ".join(SEGMENTERS), found=repr(segmenter)))
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise InvalidArgumentError(describe("tol", expected="a number >= 0", found=repr(tol))) from None
    if not tol >= 0.0:  # also catches NaN
        raise InvalidArgumentError(describe("tol", expected="a number >= 0", found=repr(tol)))
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.shape[2] != 3 or frames.shape[0] < 1:
        raise InvalidArgumentError(describe("frames", expected="shape (F >= 1, N, 3)", found=frames.shape))
    if not np.issubdtype(frames.dtype, np.floating) and not np.issubdtype(frames.dtype, np.integer):
        raise InvalidArgumentError(describe("frames", expected="a float array", found=frames.dtype))
    frames = frames.astype(np.float64, copy=False)
    base = np.asarray(base)
    if base.shape != frames.shape[1:]:
        raise InvalidArgumentError(
            describe("base", expected=f"shape {frames.shape[1:]} (one row per vertex)", found=base.shape)
        )
    base = base.astype(np.float64, copy=False)
    if not (np.isfinite(frames).all() and np.isfinite(base).all()):
        raise InvalidArgumentError(describe("frames/base", expected="finite values", found="NaN or infinity"))
    faces = np.asarray(faces)
    if faces.size == 0:
        faces = np.zeros((0, 3), dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise InvalidArgumentError(describe("faces", expected="int array of shape (f, 3)", found=faces.shape))
    if faces.size and (faces.min() < 0 or faces.max() >= base.shape[0]):
        raise InvalidArgumentError(
            describe(
                "faces", expected=f"vertex indices in [0, {base.shape[0]})", found=f"[{faces.min()}, {faces.max()}]"
            )
        )
    return frames, base, faces.astype(np.int64), tol


# --- graph and seeds ----------------------------------------------------------


def _adjacency(faces: np.ndarray, base: np.ndarray) -> sp.csr_matrix:
    """Symmetric vertex graph: mesh edges, plus 6 nearest base neighbours for vertices in no face."""
    vertex_count = base.shape[0]
    edges = [faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]
    isolated = np.ones(vertex_count, dtype=bool)
    isolated[faces.ravel()] = False
    lonely = np.flatnonzero(isolated)
    if lonely.size and vertex_count > 1:
        neighbour_count = min(6, vertex_count - 1)
        _, nearest = cKDTree(base).query(base[lonely], k=neighbour_count + 1)
        nearest = np.asarray(nearest).reshape(lonely.size, -1)
        edges.append(np.column_stack([np.repeat(lonely, nearest.shape[1]), nearest.ravel()]))
    pairs = np.concatenate(edges).astype(np.int64)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    graph = sp.csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(vertex_count,) * 2)
    graph.sum_duplicates()
    graph.sort_indices()
    return graph


def _nearest_graph(base: np.ndarray, vertices: np.ndarray, neighbour_count: int = 6) -> sp.csr_matrix:
    """Symmetric graph joining each of ``vertices`` to its nearest others among them (in ``base``)."""
    k = min(neighbour_count + 1, vertices.size)
    _, nearest = cKDTree(base[vertices]).query(base[vertices], k=k)
    rows = np.repeat(vertices, k)
    cols = vertices[np.asarray(nearest).reshape(-1)]
    keep = rows != cols
    rows, cols = rows[keep], cols[keep]
    size = base.shape[0]
    graph = sp.csr_matrix(
        (np.ones(2 * rows.size, dtype=np.int8), (np.concatenate([rows, cols]), np.concatenate([cols, rows]))),
        shape=(size, size),
    )
    graph.sum_duplicates()
    graph.sort_indices()
    return graph


def _neighbours(graph: sp.csr_matrix, vertices: np.ndarray) -> np.ndarray:
    """All graph neighbours of ``vertices`` (with repeats), vectorised over the CSR rows."""
    starts = graph.indptr[vertices]
    lengths = graph.indptr[vertices + 1] - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return graph.indices[offsets + np.arange(total)].astype(np.int64)


def _triangles(pairs: np.ndarray) -> np.ndarray:
    """``(T, 3)`` sorted vertex triples all of whose pairs are in ``pairs`` ``(P, 2)`` (``i < j`` rows)."""
    later: dict[int, set[int]] = {}
    for a, b in pairs.tolist():
        later.setdefault(a, set()).add(b)
    triples = []
    for a, bs in later.items():
        for b in sorted(bs):
            for c in sorted(bs & later.get(b, set())):
                triples.append((a, b, c))
    return np.array(triples, dtype=np.int64).reshape(-1, 3)


def _minimax_fits(source, targets, squared_errors, tol_squared, rounds):
    """Lawson's reweighting of batched rigid fits towards the least worst error.

    ``source`` and ``targets`` ``(B, k, 3)``, ``squared_errors`` ``(B, k)`` of the
    least-squares fit. Each round sets ``w <- w d / sum(w d)`` (``d`` the errors of
    the last fit) and refits; the fit with the least worst error so far is kept
    (the least-squares fit if none beat it), and a problem stops once it is within
    ``tol_squared``. Returns ``(R, c_source, c_target, squared errors)``.
    """
    best = list(fit_rigid(source, targets))
    best_sq = squared_errors.copy()
    best_worst = squared_errors.max(axis=1)
    size = squared_errors.shape[1]
    weights = np.full(squared_errors.shape, 1.0 / size)
    distance = np.sqrt(squared_errors)
    active = np.arange(source.shape[0])
    for _ in range(rounds):
        scaled = weights[active] * distance
        total = scaled.sum(axis=1, keepdims=True)
        weights[active] = np.where(total > 0, scaled / np.where(total > 0, total, 1.0), 1.0 / size)
        fit = fit_rigid(source[active], targets[active], weights[active])
        sq = rigid_squared_errors(*fit, source[active], targets[active])
        worst = sq.max(axis=1)
        better = worst < best_worst[active]
        chosen = active[better]
        for part, new in zip(best, fit, strict=False):
            part[chosen] = new[better]
        best_sq[chosen], best_worst[chosen] = sq[better], worst[better]
        going = best_worst[active] > tol_squared
        active, distance = active[going], np.sqrt(sq[going])
        if active.size == 0:
            break
    return best[0], best[1], best[2], best_sq


def _probe_frames(frame_count: int) -> np.ndarray:
    if frame_count <= _PROBE_FRAME_COUNT:
        return np.arange(frame_count)
    return np.unique(np.linspace(0, frame_count - 1, _PROBE_FRAME_COUNT).round().astype(np.int64))


def _seed_scores(base: np.ndarray, probe_targets: np.ndarray, graph: sp.csr_matrix) -> np.ndarray:
    """Per vertex: worst squared error of a rigid fit of its 1-ring on the probe frames.

    Rings are capped at ``_SCORE_RING_SIZE`` neighbours (lowest indices); vertices
    with fewer than 2 neighbours score infinity (tried last).
    """
    vertex_count = base.shape[0]
    degree = np.diff(graph.indptr)
    width = int(min(max(degree.max(initial=0), 0), _SCORE_RING_SIZE)) + 1
    ring = np.repeat(np.arange(vertex_count)[:, None], width, axis=1)
    weight = np.zeros((vertex_count, width))
    weight[:, 0] = 1.0
    rows = np.repeat(np.arange(vertex_count), degree)
    position = np.arange(graph.indices.size) - np.repeat(graph.indptr[:-1], degree)
    keep = position < width - 1
    ring[rows[keep], position[keep] + 1] = graph.indices[keep]
    weight[rows[keep], position[keep] + 1] = 1.0
    scores = np.full(vertex_count, np.inf)
    chunk = max(1, 200_000 // max(1, probe_targets.shape[1] * width))
    for start in range(0, vertex_count, chunk):
        rings = ring[start : start + chunk]  # (c, w)
        source = base[rings][:, None]  # (c, 1, w, 3)
        targets = probe_targets[rings].transpose(0, 2, 1, 3)  # (c, Fp, w, 3)
        w = weight[start : start + chunk][:, None, :]
        fit = fit_rigid(source, targets, w)
        sq = rigid_squared_errors(*fit, source, targets) * w
        scores[start : start + chunk] = sq.max(axis=(1, 2))
    scores[degree < 2] = np.inf
    return scores


# --- the grow segmenter ---------------------------------------------------------


class _GrowSegmenter:
    """Region growing over the mesh graph (module docstring). One instance per call.

    Works in coordinates shifted by the base centroid (base and frames alike), so
    the fits stay accurate far from the origin; :meth:`run` shifts them back.
    Errors are evaluated as one matrix product per call: frames are kept as
    ``(N, 3F)`` rows, and ``R_f b + t_f`` for all frames is ``(3F, 3) @ (3, C)``.
    """

    # a piece is refitted when it has grown by this factor since its last refit
    REFIT_GROWTH = 1.25
    # seed sets tried: the 1-ring, then the 1-ring and 2-ring together
    SEED_ATTEMPTS = 2
    # growth accepts neighbours within these fractions of tol, tightest first (max metric)
    STAGE_FRACTIONS = (0.5, 1.0)
    # merge pieces whose union fits, after growth
    MERGE = True
    # with at most this many pieces every pair is tried, otherwise only pieces that touch
    MERGE_ALL_PAIRS_UP_TO = 24
    # further rounds of seeds among the leftover vertices, on their nearest-neighbour graph
    LEFTOVER_ROUNDS = 3
    LEFTOVER_NEIGHBOURS = 12
    # last, each leftover vertex tries to join a touching piece with a refit
    JOIN_WITH_REFIT = True
    # then the vertices still free form rigid groups of >= 3 (connected or not), seeded by triples
    # a triple's vertices are taken among each one's nearest free vertices in the base
    SMALL_GROUP_NEIGHBOURS = 256
    # Lawson reweighting rounds towards a minimax fit of a triple in frames where least squares misses tol
    LAWSON_ROUNDS = 10
    # a group is kept when this weight times its keys' numbers is at most its vertices' small-table numbers
    GROUP_KEY_WEIGHT = 1.25
    # with prune_small_pieces, pieces from the earlier steps smaller than this face the same test
    PRUNE_BELOW_SIZE = 6
    # passes of the label tidy (metric max): a vertex moves to the piece most of its neighbours are in
    TIDY_PASSES = 3

    def __init__(
        self,
        base,
        frames_by_vertex,
        graph,
        tol_squared,
        metric,
        small_groups=True,
        prune_small_pieces=False,
        label_neighbours=None,
    ):
        vertex_count, frame_count = frames_by_vertex.shape[:2]
        self.shift = base.mean(axis=0)
        self.base = base - self.shift
        self.targets = (frames_by_vertex - self.shift).reshape(vertex_count, frame_count * 3)
        self.frame_count = frame_count
        self.graph = graph
        self.tol_squared = tol_squared
        self.metric = metric
        self.probe = _probe_frames(frame_count)
        self.use_probe = self.probe.size < frame_count
        self.probe_targets = np.ascontiguousarray(
            self.targets.reshape(vertex_count, frame_count, 3)[:, self.probe].reshape(vertex_count, -1)
        )
        self.free = np.ones(vertex_count, dtype=bool)
        self.small_groups = small_groups
        self.prune_small_pieces = prune_small_pieces
        # the labels' graph (graph.labels.neighbour_csr: edges and twins), which step 10 tidies over
        self.label_neighbours = label_neighbours

    def _sq(self, fit, vertices, probe=False, fit_on_probe=False):
        """``(F, C)`` squared errors of ``vertices`` under the per-frame ``fit`` ``(R, t)``.

        ``probe``: on the probe frames only, from a fit of every frame (or, with
        ``fit_on_probe``, from a fit of the probe frames alone).
        """
        rotations, translations = fit
        targets = self.probe_targets[vertices] if probe else self.targets[vertices]
        if probe and not fit_on_probe:
            rotations, translations = rotations[self.probe], translations[self.probe]
        moved = rotations.reshape(-1, 3) @ self.base[vertices].T  # (3F, C)
        diff = moved + translations.reshape(-1, 1) - targets.T
        diff *= diff
        return diff.reshape(-1, 3, vertices.size).sum(axis=1)

    def _fit(self, vertices, probe=False):
        """Least-squares ``(R (F,3,3), t (F,3))`` on ``vertices`` with weights 1 (one GEMM for H).

        With ``probe`` only on the probe frames (``F`` = their count).
        """
        source = self.base[vertices]
        source_centre = source.mean(axis=0)
        targets = (self.probe_targets if probe else self.targets)[vertices]  # (n, 3F)
        target_centres = targets.mean(axis=0).reshape(-1, 3)  # (F, 3)
        cross = ((source - source_centre).T @ targets).reshape(3, -1, 3).transpose(1, 0, 2)
        rotations = proper_rotations(cross)
        return rotations, target_centres - rotations @ source_centre

    def run(self):
        graph = self.graph
        probe_by_vertex = self.probe_targets.reshape(self.base.shape[0], -1, 3)
        scores = _seed_scores(self.base, probe_by_vertex[:, ::2], graph)  # half the probes: order only
        order = np.argsort(scores, kind="stable")
        members, fits = self._grow_from_seeds(order)
        if self.MERGE:
            report_detail(f"merging {len(members)} pieces")
            members, fits = self._merge(members, fits)
        mesh_graph = self.graph
        for _ in range(self.LEFTOVER_ROUNDS):
            # vertices no piece took may still move together with nearby leftovers that share no edge
            leftover = np.flatnonzero(self.free)
            if leftover.size < 3:
                break
            self.graph = _nearest_graph(self.base, leftover, self.LEFTOVER_NEIGHBOURS)
            more_members, more_fits = self._grow_from_seeds(order[self.free[order]])
            members, fits = members + more_members, fits + more_fits
            if not more_members:
                break
        self.graph = mesh_graph
        if self.JOIN_WITH_REFIT:
            self._join_with_refit(members, fits)
        report_detail("small groups and pruning")
        groups, group_fits = self._small_groups() if self.small_groups else ([], [])
        self.graph = mesh_graph
        if self.prune_small_pieces:
            # the first small vertex of a window opens its small table (a chunk, one row a frame),
            # a cost the per-vertex count does not see: pieces are tested only if it exists anyway
            small = self.free.any()
            tested = [p for p, m in enumerate(members) if m.size < self.PRUNE_BELOW_SIZE] if small else []
            tested += list(range(len(members), len(members) + len(groups)))
            members, fits = members + groups, fits + group_fits
            references = sorted(set(range(len(members))) - set(tested))
            pays = self._pieces_pay(
                [members[p] for p in references],
                [fits[p] for p in references],
                [members[p] for p in tested],
                [fits[p] for p in tested],
            )
            dropped = {p for p, keep in zip(tested, pays, strict=False) if not keep}
            for p in dropped:
                self.free[members[p]] = True
            members = [m for p, m in enumerate(members) if p not in dropped]
            fits = [f for p, f in enumerate(fits) if p not in dropped]
        else:
            members, fits = members + groups, fits + group_fits
        if self.TIDY_PASSES and self.metric == "max" and self.label_neighbours is not None:
            members = self._tidy(members, fits)
        out_members, out_fits = [], []
        for piece, (rotations, translations) in zip(members, fits, strict=False):
            out_members.append(np.sort(piece))
            # back to original coordinates in centred form: u = R (b - shift) + (t + shift)
            source_centres = np.broadcast_to(self.shift, translations.shape).copy()
            out_fits.append((rotations, source_centres, translations + self.shift))
        return out_members, out_fits

    def _small_groups(self):
        """Rigid groups among the vertices still free, seeded by triples that fit.

        Candidate pairs: each free vertex and its ``SMALL_GROUP_NEIGHBOURS`` nearest
        free vertices in the base, kept when their distance changes by at most
        ``2 tol`` in every frame (``2 sqrt(3) tol`` for l2: a triple within ``3 tol^2``
        keeps each vertex within ``sqrt(3) tol``), a necessary condition. Triangles of
        that pair graph are fitted on subsets of frames (:meth:`_triple_fits`), and those
        that fit are taken greedily when all three are still free and they fit on every
        frame: first those whose vertices belong to the fewest other fitting triples
        (so one triple blocks few others), then by worst error. Each grows like a
        piece, on the pair graph and by adoption of any free vertex that fits.
        """
        free = np.flatnonzero(self.free)
        if free.size < 3:
            return [], []
        pairs = self._compatible_pairs(free)
        triples = _triangles(pairs)
        if triples.size == 0:
            return [], []
        # on subsets of frames (necessary tests), then each triple taken is checked on every frame
        for targets in self._screens()[:-1] if self.use_probe else self._screens():
            if self.metric == "l2":
                triples = triples[self._triangle_distances_fit(triples, targets)]
            scores = self._triple_fits(triples, targets)[0]
            keep = scores <= self.tol_squared
            triples, scores = triples[keep], scores[keep]
            if triples.size == 0:
                return [], []
        vertex_count = self.base.shape[0]
        both = np.concatenate([pairs, pairs[:, ::-1]])
        self.graph = sp.csr_matrix(
            (np.ones(both.shape[0], dtype=np.int8), (both[:, 0], both[:, 1])), shape=(vertex_count,) * 2
        )
        self.graph.sort_indices()
        blocking = np.bincount(triples.ravel(), minlength=vertex_count)[triples].sum(axis=1)
        members, fits = [], []
        for triple in triples[np.lexsort((scores, blocking))]:
            if not self.free[triple].all():
                continue
            _, fit = self._triple_fits(triple[None], keep_fits=True)
            sq = self._sq(fit, triple)
            if not frames_fit(sq, self.tol_squared, self.metric).all():
                continue
            self.free[triple] = False
            piece, fit = self._grow(triple, fit, sq.sum(axis=1))
            members.append(piece)
            fits.append(fit)
        return members, fits

    def _pieces_pay(self, members, fits, groups, group_fits):
        """Per piece of ``groups``: do its keys cost fewer numbers than its vertices as small vertices?

        Keys: the group's transform held while it fits (as :func:`aggregate_keys`),
        ``6`` numbers each. Small vertices: the residual to the best predicting
        touching piece (or none: the base position), held while within ``tol``,
        ``3`` numbers a change. A group is kept when ``GROUP_KEY_WEIGHT * 6 keys
        <= 3 changes``. ``members``/``fits``: the pieces that may predict (not ``groups``).
        """
        if not groups:
            return []
        vertex_count = self.base.shape[0]
        frame_count = self.frame_count
        frames = self.targets.reshape(vertex_count, frame_count, 3).transpose(1, 0, 2)
        zero = np.zeros((frame_count, 3))
        centred = [(rotations, zero, translations) for rotations, translations in group_fits]
        key_counts = aggregate_keys(
            self.base, frames, groups, centred, tol_squared=self.tol_squared, metric=self.metric
        ).sum(axis=0)
        labels = np.full(vertex_count, -1, dtype=np.int64)
        for piece, vertices in enumerate(members):
            labels[vertices] = piece
        grouped = np.concatenate(groups)
        vertex_of_pair, piece_of_pair = [], []
        for position, vertex in enumerate(grouped.tolist()):
            touching = np.unique(labels[_neighbours(self.graph, np.array([vertex]))])
            touching = np.concatenate([[-1], touching[touching >= 0]])
            vertex_of_pair.append(np.full(touching.size, position))
            piece_of_pair.append(touching)
        vertex_of_pair = np.concatenate(vertex_of_pair)
        piece_of_pair = np.concatenate(piece_of_pair)
        points = self.base[grouped[vertex_of_pair]]  # (Q, 3)
        prediction = np.repeat(points[None], frame_count, axis=0)  # (F, Q, 3)
        moved = piece_of_pair >= 0
        if moved.any():
            rotations = np.stack([fits[p][0] for p in piece_of_pair[moved]], axis=1)  # (F, m, 3, 3)
            translations = np.stack([fits[p][1] for p in piece_of_pair[moved]], axis=1)  # (F, m, 3)
            prediction[:, moved] = np.einsum("fmij,mj->fmi", rotations, points[moved]) + translations
        residual = frames[:, grouped[vertex_of_pair]] - prediction
        held = residual[0].copy()
        changes = np.ones(vertex_of_pair.size, dtype=np.int64)
        for frame in range(1, frame_count):
            diff = residual[frame] - held
            renew = np.einsum("qi,qi->q", diff, diff) > self.tol_squared
            held[renew] = residual[frame, renew]
            changes += renew
        best = np.full(grouped.size, np.iinfo(np.int64).max)
        np.minimum.at(best, vertex_of_pair, changes)
        sizes = np.array([g.size for g in groups])
        small_numbers = 3 * np.add.reduceat(best, np.concatenate([[0], np.cumsum(sizes)[:-1]]))
        return (self.GROUP_KEY_WEIGHT * 6 * key_counts <= small_numbers).tolist()

    def _compatible_pairs(self, vertices):
        """``(P, 2)`` pairs ``i < j`` of nearby ``vertices`` whose distance stays within the pair limit.

        Tested on every 4th probe frame, then the probe frames, then every frame.
        """
        k = min(self.SMALL_GROUP_NEIGHBOURS + 1, vertices.size)
        _, nearest = cKDTree(self.base[vertices]).query(self.base[vertices], k=k)
        a = np.repeat(vertices, k)
        b = vertices[np.asarray(nearest).reshape(-1)]
        vertex_count = self.base.shape[0]
        codes = np.unique(np.minimum(a, b) * vertex_count + np.maximum(a, b))
        pairs = np.stack([codes // vertex_count, codes % vertex_count], axis=1)
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        scale = 2.0 if self.metric == "max" else 2.0 * np.sqrt(3.0)
        limit = scale * np.sqrt(self.tol_squared)
        rest = np.linalg.norm(self.base[pairs[:, 0]] - self.base[pairs[:, 1]], axis=1)
        for targets in self._screens():
            keep = np.zeros(pairs.shape[0], dtype=bool)
            step = max(1, 2_000_000 // targets.shape[1])
            for start in range(0, pairs.shape[0], step):
                block = slice(start, start + step)
                diff = (targets[pairs[block, 0]] - targets[pairs[block, 1]]).reshape(-1, targets.shape[1] // 3, 3)
                moved = np.sqrt(np.einsum("pfi,pfi->pf", diff, diff))
                keep[block] = np.abs(moved - rest[block, None]).max(axis=1) <= limit
            pairs, rest = pairs[keep], rest[keep]
        return pairs

    def _triangle_distances_fit(self, triples, targets):
        """l2: per triple, can the sum of its distance changes stay within ``6 tol`` in every frame?

        A necessary condition for a fit within ``3 tol^2`` (cheaper than the fit): a rigid
        motion keeps distances, so each pair's change is at most ``e_i + e_j``, the three
        changes sum to at most ``2 (e_a + e_b + e_c) <= 2 sqrt(3) sqrt(sum e^2) <= 6 tol``.
        """
        frame_count = targets.shape[1] // 3
        keep = np.zeros(triples.shape[0], dtype=bool)
        step = max(1, 1_000_000 // targets.shape[1])
        for start in range(0, triples.shape[0], step):
            block = triples[start : start + step]
            moved = targets[block].reshape(block.shape[0], 3, frame_count, 3)
            rest = self.base[block]
            total = np.zeros((block.shape[0], frame_count))
            for i, j in ((0, 1), (1, 2), (2, 0)):
                now = np.linalg.norm(moved[:, i] - moved[:, j], axis=2)
                total += np.abs(now - np.linalg.norm(rest[:, i] - rest[:, j], axis=1)[:, None])
            keep[start : start + step] = total.max(axis=1) <= 6.0 * np.sqrt(self.tol_squared)
        return keep

    def _screens(self):
        """``(N, 3F')`` frame subsets for necessary tests, coarsest first, ending with every frame."""
        if not self.use_probe:
            return [self.targets]
        vertex_count = self.base.shape[0]
        coarse = self.probe_targets.reshape(vertex_count, -1, 3)[:, ::4].reshape(vertex_count, -1)
        return [coarse, self.probe_targets, self.targets]

    def _triple_fits(self, groups, targets=None, keep_fits=False):
        """Per group ``(G, k)``: the worst squared error (max) or worst per-frame mean (l2) of its fit.

        The fit is least squares per frame; for max, frames where it misses ``tol``
        are refitted towards the minimax fit by Lawson's reweighting
        (``w <- w d / sum w d``, ``LAWSON_ROUNDS`` rounds, best kept), which rescues
        most triples whose least-squares error is only a little over ``tol``.
        ``targets``: ``(N, 3F')`` positions of the frames to test (default every frame).
        With ``keep_fits`` (one group) also returns its fit ``(R (F,3,3), t (F,3))``.
        """
        targets_all = self.targets if targets is None else targets
        frame_count = targets_all.shape[1] // 3
        size = groups.shape[1]
        scores = np.empty(groups.shape[0])
        fit = None
        step = max(1, 300_000 // frame_count)
        for start in range(0, groups.shape[0], step):
            block = groups[start : start + step]
            source = self.base[block]  # (G, k, 3)
            targets = targets_all[block].reshape(block.shape[0], size, frame_count, 3).transpose(0, 2, 1, 3)
            rotations, source_centres, target_centres = fit_rigid(source[:, None], targets)  # (G, F, ...)
            sq = rigid_squared_errors(rotations, source_centres, target_centres, source[:, None], targets)
            if self.metric == "max":
                worst = sq.max(axis=2)  # (G, F)
                # frames beyond sqrt(3) tol cannot be rescued (see _small_groups); only the others are reweighted
                repair = (worst > self.tol_squared) & (worst <= 3.0 * self.tol_squared)
                repair &= (worst <= 3.0 * self.tol_squared).all(axis=1)[:, None]
                g, f = np.nonzero(repair)
                if g.size:
                    fitted = _minimax_fits(source[g], targets[g, f], sq[g, f], self.tol_squared, self.LAWSON_ROUNDS)
                    rotations[g, f], source_centres[g, f], target_centres[g, f], sq[g, f] = fitted
                scores[start : start + step] = sq.max(axis=(1, 2))
            else:
                scores[start : start + step] = sq.mean(axis=2).max(axis=1)
            if keep_fits:
                translations = target_centres[0] - np.einsum("fij,fj->fi", rotations[0], source_centres[0])
                fit = (rotations[0], translations)
        return scores, fit

    def _tidy(self, members, fits):
        """Step 10 (metric max): a vertex whose neighbours in the labels' graph (mesh edges and
        vertices at its bit-identical base position) are mostly in another piece moves there when
        that piece's current transforms hold it within tol in every frame; no piece drops below 3
        vertices. The transforms are unchanged, so every
        piece still fits its members; what changes is how the labels read (fewer, longer runs: the
        grow steps adopt any vertex that fits, which leaves islands at coarse tolerances)."""
        if not members:
            return members
        vertex_count = self.base.shape[0]
        labels = np.full(vertex_count, -1, dtype=np.int64)
        for piece, vertices in enumerate(members):
            labels[vertices] = piece
        offsets, cols = self.label_neighbours
        rows = np.repeat(np.arange(vertex_count), np.diff(offsets))
        piece_count = len(members)
        for _ in range(self.TIDY_PASSES):
            neighbour_labels = labels[cols]
            keep = (neighbour_labels >= 0) & (labels[rows] >= 0)
            pairs, counts = np.unique(rows[keep] * piece_count + neighbour_labels[keep], return_counts=True)
            vertex, label = pairs // piece_count, pairs % piece_count
            own = np.zeros(vertex_count, dtype=np.int64)
            is_own = label == labels[vertex]
            own[vertex[is_own]] = counts[is_own]
            # the most common other label of each vertex, ties to the smaller label
            other = ~is_own
            order = np.lexsort((label[other], -counts[other], vertex[other]))
            v_other, l_other, c_other = vertex[other][order], label[other][order], counts[other][order]
            first = np.ones(v_other.size, dtype=bool)
            first[1:] = v_other[1:] != v_other[:-1]
            v_other, l_other, c_other = v_other[first], l_other[first], c_other[first]
            movers = c_other > own[v_other]
            v_other, l_other = v_other[movers], l_other[movers]
            moved = 0
            sizes = np.bincount(labels[labels >= 0], minlength=piece_count)
            for target in np.unique(l_other).tolist():
                candidates = v_other[l_other == target]
                fit_ok = (self._sq(fits[target], candidates) <= self.tol_squared).all(axis=0)
                for vertex_index in candidates[fit_ok].tolist():
                    source = labels[vertex_index]
                    if sizes[source] <= 3:
                        continue
                    labels[vertex_index] = target
                    sizes[source] -= 1
                    sizes[target] += 1
                    moved += 1
            if not moved:
                break
        return [np.flatnonzero(labels == piece) for piece in range(piece_count)]

    def _join_with_refit(self, members, fits):
        """Each vertex still free joins a touching piece if the piece refitted with it still fits.

        Touching: a mesh edge or one of its 6 nearest base vertices. Larger pieces
        are tried first; the refit is screened on the probe frames. Edits in place.
        """
        free = np.flatnonzero(self.free)
        if free.size == 0 or not members:
            return
        labels = np.full(self.base.shape[0], -1, dtype=np.int64)
        for piece, vertices in enumerate(members):
            labels[vertices] = piece
        _, nearest = cKDTree(self.base).query(self.base[free], k=min(7, self.base.shape[0]))
        nearest = np.asarray(nearest).reshape(free.size, -1)
        for position, vertex in enumerate(free.tolist()):
            touching = np.concatenate([_neighbours(self.graph, np.array([vertex])), nearest[position]])
            pieces = np.unique(labels[touching])
            pieces = sorted(pieces[pieces >= 0].tolist(), key=lambda p: (-members[p].size, p))
            for piece in pieces:
                union = np.append(members[piece], vertex)
                if self.use_probe:
                    sq = self._sq(self._fit(union, probe=True), union, probe=True, fit_on_probe=True)
                    if not frames_fit(sq, self.tol_squared, self.metric).all():
                        continue
                fit = self._fit(union)
                if frames_fit(self._sq(fit, union), self.tol_squared, self.metric).all():
                    members[piece], fits[piece] = union, fit
                    labels[vertex] = piece
                    self.free[vertex] = False
                    break

    def _grow_from_seeds(self, order):
        members, fits = [], []
        vertex_count = self.free.size
        for seed in order:
            if not self.free[seed]:
                continue
            seeded = self._seed(int(seed))
            if seeded is None:
                continue
            piece, fit = self._grow(*seeded)
            members.append(piece)
            fits.append(fit)
            placed = vertex_count - int(self.free.sum())
            report_detail(f"{placed}/{vertex_count} vertices in pieces", placed / vertex_count)
        return members, fits

    def _probe_stats(self, vertices):
        """Sufficient statistics of a piece on the probe frames: ``(n, c_b, c_v (Fp,3), H (Fp,3,3))``."""
        source = self.base[vertices]
        centre = source.mean(axis=0)
        targets = self.probe_targets[vertices]  # (n, 3Fp)
        target_centres = targets.mean(axis=0).reshape(-1, 3)
        cross = ((source - centre).T @ targets).reshape(3, -1, 3).transpose(1, 0, 2)
        return vertices.size, centre, target_centres, cross

    def _sample(self, vertices, size=24):
        """``size`` vertices (repeats allowed) that test a fit of the piece hardest.

        The 16 farthest from its centroid, then ones spread over the piece.
        """
        distance = np.linalg.norm(self.base[vertices] - self.base[vertices].mean(axis=0), axis=1)
        far = vertices[np.argsort(-distance, kind="stable")[:16]]
        spread = vertices[np.linspace(0, vertices.size - 1, size - far.size).astype(np.int64)]
        return np.concatenate([far, spread])

    def _merge(self, members, fits):
        """Merge pieces whose union still fits (least-squares refit of the union, every frame checked).

        Largest pieces first; each piece is tested against the pieces it touches
        (mesh edges or 6 nearest base vertices; every piece while there are at most
        ``MERGE_ALL_PAIRS_UP_TO``) at once on
        the probe frames (union fit from sufficient statistics, errors on samples of
        both pieces), then candidates are checked in full. Merged pieces adopt any
        free vertex that now fits.
        """
        alive = sorted(range(len(members)), key=lambda p: (-members[p].size, p))
        near = self._piece_neighbours(members)
        stats = {p: self._probe_stats(members[p]) for p in alive}
        samples = {p: self._sample(members[p]) for p in alive}
        index = 0
        while index < len(alive):
            a = alive[index]
            merged = False
            if len(alive) <= self.MERGE_ALL_PAIRS_UP_TO:
                others = [b for b in alive if b != a]
            else:
                others = sorted(b for b in near[a] if b in stats)
            for b in self._merge_candidates(a, others, stats, samples):
                union = np.concatenate([members[a], members[b]])
                fit = self._fit(union)
                sq = self._sq(fit, union)
                if frames_fit(sq, self.tol_squared, self.metric).all():
                    members[a], fits[a] = union, fit
                    alive.remove(b)
                    del stats[b]
                    for other in near.pop(b):
                        if other not in near:  # merged already: "near" is not symmetric (nearest vertices)
                            continue
                        near[other].discard(b)
                        if other != a:
                            near[other].add(a)
                            near[a].add(other)
                    merged = True
            if merged:
                member_ss = self._sq(fits[a], members[a]).sum(axis=1)
                adopted, _ = self._accept(
                    fits[a], np.flatnonzero(self.free), member_ss, members[a].size, self.tol_squared
                )
                self.free[adopted] = False
                members[a] = np.concatenate([members[a], adopted])
                stats[a], samples[a] = self._probe_stats(members[a]), self._sample(members[a])
                alive.sort(key=lambda p: (-members[p].size, p))
                index = alive.index(a)  # test the grown piece again
                continue
            index += 1
        return [members[p] for p in sorted(alive)], [fits[p] for p in sorted(alive)]

    def _piece_neighbours(self, members):
        """Per piece, the set of pieces it touches: along mesh edges or among 6 nearest base vertices."""
        vertex_count = self.base.shape[0]
        labels = np.full(vertex_count, -1, dtype=np.int64)
        for piece, vertices in enumerate(members):
            labels[vertices] = piece
        graph = self.graph.tocoo()
        rows, cols = [graph.row], [graph.col]
        if vertex_count > 1:
            _, nearest = cKDTree(self.base).query(self.base, k=min(7, vertex_count))
            rows.append(np.repeat(np.arange(vertex_count), nearest.shape[1]))
            cols.append(nearest.ravel())
        a, b = labels[np.concatenate(rows)], labels[np.concatenate(cols)]
        keep = (a >= 0) & (b >= 0) & (a != b)
        near = {piece: set() for piece in range(len(members))}
        for x, y in np.unique(np.stack([a[keep], b[keep]], axis=1), axis=0).tolist():
            near[x].add(y)
        return near

    def _merge_candidates(self, a, others, stats, samples):
        """Pieces among ``others`` whose union with ``a`` fits the samples on the probe frames."""
        if not others:
            return []
        n_a, c_a, e_a, h_a = stats[a]
        n_b = np.array([stats[b][0] for b in others], dtype=np.float64)[:, None]
        c_b = np.stack([stats[b][1] for b in others])  # (B, 3)
        e_b = np.stack([stats[b][2] for b in others])  # (B, Fp, 3)
        h_b = np.stack([stats[b][3] for b in others])  # (B, Fp, 3, 3)
        n = n_a + n_b
        c = (n_a * c_a + n_b * c_b) / n  # (B, 3)
        e = (n_a * e_a[None] + n_b[:, :, None] * e_b) / n[:, :, None]  # (B, Fp, 3)
        d_a, d_b = c_a - c, c_b - c
        cross = (
            h_a[None]
            + h_b
            + n_a * d_a[:, None, :, None] * (e_a[None] - e)[:, :, None, :]
            + n_b[:, :, None, None] * d_b[:, None, :, None] * (e_b - e)[:, :, None, :]
        )
        rotations = proper_rotations(cross)  # (B, Fp, 3, 3)
        translations = e - np.einsum("bfij,bj->bfi", rotations, c)
        sample_b = np.stack([samples[b] for b in others])  # (B, k)
        sample_a = np.broadcast_to(samples[a], (len(others), samples[a].size))
        both = np.concatenate([sample_a, sample_b], axis=1)  # (B, s)
        moved = self.base[both][:, None] @ np.swapaxes(rotations, -1, -2) + translations[:, :, None, :]
        targets = self.probe_targets[both].reshape(both.shape + (-1, 3)).transpose(0, 2, 1, 3)  # (B, Fp, s, 3)
        diff = moved - targets
        sq = np.einsum("bfsi,bfsi->bfs", diff, diff)
        worst = sq.max(axis=(1, 2)) if self.metric == "max" else sq.mean(axis=2).max(axis=1)
        passing = np.flatnonzero(worst <= self.tol_squared)
        return [others[p] for p in passing[np.argsort(worst[passing], kind="stable")]]

    def _seed(self, seed):
        """A fitting seed set around ``seed``: ``(vertices, fit, (F,) summed sq errors)`` or None.

        Tries the seed's free 1-ring (with its 2-ring when the 1-ring has fewer than
        2 free vertices); if that fails, under max, the 1-ring and 2-ring together.
        """
        ring = np.unique(_neighbours(self.graph, np.array([seed])))
        ring = ring[self.free[ring] & (ring != seed)]
        second = np.unique(_neighbours(self.graph, ring)) if ring.size else ring
        second = np.setdiff1d(second[self.free[second] & (second != seed)], ring)
        attempts = [ring, np.union1d(ring, second)] if ring.size >= 2 else [np.union1d(ring, second)]
        # l2 has no cheap distance prune, so its failing seeds would cost twice: one attempt
        for attempt in attempts[: self.SEED_ATTEMPTS if self.metric == "max" else 1]:
            seeded = self._shrink_seed(seed, attempt)
            if seeded is not None:
                return seeded
            if second.size == 0:
                break
        return None

    def _shrink_seed(self, seed, ring):
        if self.metric == "max" and ring.size:
            # a rigid motion keeps distances, so a member within tol of it changes its distance to
            # the seed by at most 2 tol in every frame: drop those that cannot fit, without a fit
            ring = ring[self._distance_change(seed, ring) <= 2.0 * np.sqrt(self.tol_squared)]
        if ring.size < 2:
            return None
        vertices = np.concatenate([[seed], ring]).astype(np.int64)
        # shrink on the probe frames first (cheap), then on every frame
        for probe in (True, False) if self.use_probe else (False,):
            while vertices.size >= 3:
                fit = self._fit(vertices, probe=probe)
                sq = self._sq(fit, vertices, probe=probe, fit_on_probe=True)
                if frames_fit(sq, self.tol_squared, self.metric).all():
                    break
                worst_per_vertex = sq.max(axis=0)
                worst_per_vertex[0] = -1.0  # keep the seed
                vertices = np.delete(vertices, int(np.argmax(worst_per_vertex)))
            if vertices.size < 3:
                return None
        self.free[vertices] = False
        return vertices, fit, sq.sum(axis=1)

    def _distance_change(self, seed, others):
        """Per vertex of ``others``: the largest change, over all frames, of its distance to ``seed``."""
        frames = self.targets[others].reshape(others.size, -1, 3) - self.targets[seed].reshape(1, -1, 3)
        moved = np.sqrt(np.einsum("nfi,nfi->nf", frames, frames))
        rest = np.linalg.norm(self.base[others] - self.base[seed], axis=1)
        return np.abs(moved - rest[:, None]).max(axis=1)

    def _accept(self, fit, candidates, member_ss, member_count, limit_squared):
        """``(joining candidates, their (F,) summed squared errors)`` under ``fit``.

        max: error <= limit in every frame. l2: greedily by smallest worst excess
        ``d^2 - tol^2`` while the piece's slack ``n tol^2 - SS`` stays >= 0 in every frame.
        """
        none = (candidates[:0], np.zeros(self.frame_count))
        if candidates.size == 0:
            return none
        if self.metric == "max":
            if self.use_probe and candidates.size > 8:
                candidates = candidates[self._sq(fit, candidates, probe=True).max(axis=0) <= limit_squared]
                if candidates.size == 0:
                    return none
            sq = self._sq(fit, candidates)
            ok = sq.max(axis=0) <= limit_squared
            return candidates[ok], sq[:, ok].sum(axis=1)
        slack = member_count * self.tol_squared - member_ss  # (F,)
        if self.use_probe and candidates.size > 8:
            excess = self._sq(fit, candidates, probe=True) - self.tol_squared
            candidates = candidates[(excess <= slack[self.probe, None]).all(axis=0)]
            if candidates.size == 0:
                return none
        sq = self._sq(fit, candidates)
        excess = sq - self.tol_squared  # (F, C)
        alone = (excess <= slack[:, None]).all(axis=0)
        candidates, sq, excess = candidates[alone], sq[:, alone], excess[:, alone]
        order = np.argsort(excess.max(axis=0), kind="stable")
        within = (np.cumsum(excess[:, order], axis=1) <= slack[:, None]).all(axis=0)
        prefix = int(np.argmin(within)) if not within.all() else within.size
        chosen = order[:prefix]
        return candidates[chosen], sq[:, chosen].sum(axis=1)

    def _refit(self, vertices, fit, member_ss):
        """Refit on ``vertices``; frames whose refit breaks the criterion keep ``fit``."""
        new_fit = self._fit(vertices)
        new_sq = self._sq(new_fit, vertices)
        better = frames_fit(new_sq, self.tol_squared, self.metric)
        new_ss = new_sq.sum(axis=1)
        if self.metric == "l2":
            better &= new_ss <= member_ss
        rotations = np.where(better[:, None, None], new_fit[0], fit[0])
        translations = np.where(better[:, None], new_fit[1], fit[1])
        return (rotations, translations), np.where(better, new_ss, member_ss)

    def _grow(self, vertices, fit, member_ss):
        if self.metric == "max":
            stages = tuple(fraction**2 * self.tol_squared for fraction in self.STAGE_FRACTIONS)
        else:
            stages = (self.tol_squared,)
        frontier = np.zeros(self.free.shape[0], dtype=bool)
        frontier[_neighbours(self.graph, vertices)] = True
        count_at_refit = vertices.size
        while True:
            frontier &= self.free
            candidates = np.flatnonzero(frontier)
            accepted, accepted_ss = candidates[:0], None
            for limit in stages:
                accepted, accepted_ss = self._accept(fit, candidates, member_ss, vertices.size, limit)
                if accepted.size:
                    break
            if accepted.size == 0:
                if vertices.size > count_at_refit:  # stalled: refit before giving up
                    fit, member_ss = self._refit(vertices, fit, member_ss)
                    count_at_refit = vertices.size
                    continue
                accepted, accepted_ss = self._accept(
                    fit, np.flatnonzero(self.free), member_ss, vertices.size, self.tol_squared
                )
                if accepted.size == 0:
                    return vertices, fit
            self.free[accepted] = False
            frontier[_neighbours(self.graph, accepted)] = True
            vertices = np.concatenate([vertices, accepted])
            member_ss = member_ss + accepted_ss
            if vertices.size >= self.REFIT_GROWTH * count_at_refit:
                fit, member_ss = self._refit(vertices, fit, member_ss)
                count_at_refit = vertices.size


# --- the paper's segmenter -----------------------------------------------------


def _paper_pieces(base, frames_by_vertex, tol_squared, metric):
    """The paper's rule (module docstring). Returns members and per-frame fallback fits.

    For ``max`` the frame-``f`` fit keeps every vertex of the final piece within
    tol (the final piece is a subset of the set it kept), so it is the fallback
    of the refit. For ``l2`` no such fit exists, so the piece is refitted and
    repaired here, and vertices dropped by the repair return to the free set.
    """
    vertex_count, frame_count = frames_by_vertex.shape[:2]
    free = np.ones(vertex_count, dtype=bool)
    members, fallbacks = [], []
    while free.any():
        candidates = np.flatnonzero(free)
        rotations = np.zeros((frame_count, 3, 3))
        source_centres = np.zeros((frame_count, 3))
        target_centres = np.zeros((frame_count, 3))
        for frame in range(frame_count):
            if candidates.size < 3:
                break
            source = base[candidates]
            target = frames_by_vertex[candidates, frame]
            weights = np.ones(candidates.size)
            for _ in range(_PAPER_MAX_ROUNDS):
                fit = fit_rigid(source, target, weights)
                sq = rigid_squared_errors(*fit, source, target)
                error_squared = float(weights @ sq) / max(float(weights.sum()), 1.0)
                new_weights = ((sq <= error_squared) | (sq <= tol_squared)).astype(np.float64)
                converged = error_squared <= tol_squared and np.array_equal(new_weights, weights)
                weights = new_weights
                if converged:
                    break
            rotations[frame], source_centres[frame], target_centres[frame] = fit
            keep = weights > 0 if metric == "l2" else sq <= tol_squared
            candidates = candidates[keep]
        if candidates.size < 3:
            free[candidates] = False  # small vertices
            if candidates.size == 0:  # cannot happen (the best-fitting vertex is kept); guards progress
                free[np.flatnonzero(free)[:1]] = False
            continue
        fallback = (rotations, source_centres, target_centres)
        if metric == "l2":
            kept, fits, dropped = refit_pieces(
                base, frames_by_vertex, [candidates], [None], tol_squared=tol_squared, metric=metric
            )
            free[candidates] = False
            if not kept:
                continue  # fewer than 3 survived the repair: all small
            free[dropped] = True
            candidates, fallback = kept[0], fits[0]
        free[candidates] = False
        members.append(candidates)
        fallbacks.append(fallback)
    return members, fallbacks


# --- final check -------------------------------------------------------------------


def _enforce_bound(base, frames, members, fits, is_key, tol, metric):
    """Build the basis and demote vertices until ``reconstruct()`` meets the bound exactly."""
    while True:
        basis = build_basis(base, frames, members, fits, is_key)
        big = basis.labels >= 0
        if metric == "max":
            worst = np.zeros(base.shape[0])
            for sq in _squared_errors_in_blocks(basis, frames):
                np.maximum(worst, sq.max(axis=0, initial=0.0), out=worst)
            over = big & (np.sqrt(worst) > tol)
        else:
            over = np.zeros_like(big)
            frame_ss = np.concatenate([sq.sum(axis=1) for sq in _squared_errors_in_blocks(basis, frames)])
            e2 = float(np.sqrt(frame_ss / max(base.shape[0], 1)).mean()) if base.shape[0] else 0.0
            if e2 > tol:  # rounding only; demote the worst big vertices (largest summed error) until it holds
                sq = np.concatenate(list(_squared_errors_in_blocks(basis, frames)))
                worst = np.argsort(-np.where(big, sq.sum(axis=0), -1.0), kind="stable")[: int(big.sum())]
                remaining = frame_ss[:, None] - np.cumsum(sq[:, worst], axis=1)  # (F, k)
                e2_after = np.sqrt(np.maximum(remaining, 0.0) / sq.shape[1]).mean(axis=0)
                count = int(np.argmax(e2_after <= tol)) + 1 if (e2_after <= tol).any() else worst.size
                over[worst[:count]] = True
        if not over.any():
            return basis
        kept_members, kept_fits, kept_keys = [], [], []
        for piece, (vertices, fit) in enumerate(zip(members, fits, strict=False)):
            vertices = vertices[~over[vertices]]
            if vertices.size >= 3:
                kept_members.append(vertices)
                kept_fits.append(fit)
                kept_keys.append(is_key[:, piece])
        members, fits = kept_members, kept_fits
        is_key = np.stack(kept_keys, axis=1) if kept_keys else np.zeros((frames.shape[0], 0), dtype=bool)


def _squared_errors_in_blocks(basis, frames, element_budget=500_000):
    """Yield ``(frames_in_block, N)`` squared reconstruction errors, a block of frames at a time."""
    vertex_count = max(basis.vertex_count, 1)
    step = max(1, element_budget // vertex_count)
    for start in range(0, frames.shape[0], step):
        block = slice(start, min(start + step, frames.shape[0]))
        diff = basis.reconstruct(block) - frames[block]
        yield np.einsum("fni,fni->fn", diff, diff)
