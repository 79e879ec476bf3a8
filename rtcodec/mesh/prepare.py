"""Cut an arbitrary triangle list into what the valence coder takes, and the remainder.

The valence coder needs an oriented 2-manifold: every directed edge in at most one face, every
undirected edge in at most two faces (then with opposite directions), and one fan per vertex.
:func:`split_manifold` gets there without losing a face:

1. *Accept* faces in input order: a face is accepted when it is not degenerate (three distinct
   indices) and none of its directed edges is already used and none of its undirected edges already
   has two faces. Rejected faces form the *remainder*, coded by a simple fallback.
2. *Split* every vertex into its fans: corners of accepted faces around one vertex that share an
   edge (as a twin pair) belong to one fan; each fan becomes its own manifold vertex.
3. *Close* every boundary loop with a dummy vertex (a fan of dummy faces), so the coder sees closed
   surfaces only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["ManifoldSplit", "split_manifold"]


@dataclass(frozen=True)
class ManifoldSplit:
    """The accepted faces on split vertices, closed by dummy vertices.

    ``closed_faces`` (T, 3) int64 over ids ``0 .. manifold_vertex_count + dummy_count - 1``: the
    accepted faces first (in input order, ``accepted_face_index`` names them), then the dummy faces.
    Ids ``>= manifold_vertex_count`` are dummies. ``source_vertex[m]`` is the input vertex of
    manifold vertex ``m``.
    """

    closed_faces: np.ndarray
    accepted_face_index: np.ndarray
    remainder_face_index: np.ndarray
    source_vertex: np.ndarray
    manifold_vertex_count: int
    dummy_count: int


def _accept_faces(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Boolean mask of the faces accepted by the greedy rule (step 1)."""
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    degenerate = (a == b) | (b == c) | (a == c)
    n = np.int64(vertex_count)
    directed = np.stack([a * n + b, b * n + c, c * n + a], axis=1)
    lo = np.minimum(faces, np.roll(faces, -1, axis=1))
    hi = np.maximum(faces, np.roll(faces, -1, axis=1))
    undirected = lo * n + hi
    clean = ~degenerate
    dir_flat = directed[clean].ravel()
    und_flat = undirected[clean].ravel()
    if len(np.unique(dir_flat)) == len(dir_flat):
        _, counts = np.unique(und_flat, return_counts=True)
        if counts.size == 0 or counts.max() <= 2:
            return clean
    # Slow path: the greedy rule in input order.
    accepted = np.zeros(len(faces), dtype=bool)
    used_directed: set[int] = set()
    undirected_count: dict[int, int] = {}
    for i, (is_degenerate, d_edges, u_edges) in enumerate(
        zip(degenerate.tolist(), directed.tolist(), undirected.tolist(), strict=False)
    ):
        if is_degenerate:
            continue
        if any(e in used_directed for e in d_edges):
            continue
        if any(undirected_count.get(e, 0) >= 2 for e in u_edges):
            continue
        accepted[i] = True
        used_directed.update(d_edges)
        for e in u_edges:
            undirected_count[e] = undirected_count.get(e, 0) + 1
    return accepted


def split_manifold(faces: np.ndarray, vertex_count: int) -> ManifoldSplit:
    """Steps 1-3 of the module docstring. ``faces`` (F, 3) integer indices in ``[0, vertex_count)``."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    accepted = _accept_faces(faces, vertex_count)
    accepted_index = np.flatnonzero(accepted)
    remainder_index = np.flatnonzero(~accepted)
    acc = faces[accepted_index]
    face_count = len(acc)
    if face_count == 0:
        return ManifoldSplit(np.zeros((0, 3), np.int64), accepted_index, remainder_index, np.zeros(0, np.int64), 0, 0)
    # Corner k of face j is node 3j+k. Half-edge j,k runs from corner k to corner (k+1)%3.
    n = np.int64(vertex_count)
    tail = acc.ravel()
    head = np.roll(acc, -1, axis=1).ravel()
    corner = np.arange(3 * face_count, dtype=np.int64)
    corner_next = (corner // 3) * 3 + (corner % 3 + 1) % 3
    key = tail * n + head
    twin_key = head * n + tail
    order = np.argsort(key, kind="stable")
    pos = np.searchsorted(key[order], twin_key)
    pos_clipped = np.minimum(pos, len(key) - 1)
    has_twin = key[order][pos_clipped] == twin_key
    twin = np.where(has_twin, order[pos_clipped], -1)
    # Twin half-edge t (tail b, head a) of half-edge h (tail a, head b): tail corner of h ~ head
    # corner of t (both at a), head corner of h ~ tail corner of t (both at b).
    h = corner[has_twin]
    t = twin[has_twin]
    rows = np.concatenate([h, corner_next[h]])
    cols = np.concatenate([corner_next[t], t])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(3 * face_count,) * 2)
    _, labels = connected_components(graph, directed=False)
    # Number fans by first corner, so manifold ids follow the input order.
    uniq, first = np.unique(labels, return_index=True)
    rank = np.empty(len(uniq), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
    fan_of_corner = rank[np.searchsorted(uniq, labels)]
    manifold_vertex_count = len(uniq)
    source_vertex = np.empty(manifold_vertex_count, np.int64)
    source_vertex[fan_of_corner] = tail
    split_faces = fan_of_corner.reshape(-1, 3)
    # Boundary half-edges (no twin) in manifold ids; each manifold vertex starts at most one.
    boundary = ~has_twin
    b_tail = fan_of_corner[boundary]
    b_head = fan_of_corner[corner_next[boundary]]
    boundary_next = np.full(manifold_vertex_count, -1, np.int64)
    boundary_next[b_tail] = b_head
    loop_of = np.full(manifold_vertex_count, -1, np.int64)
    dummy_faces = []
    dummy_count = 0
    next_list = boundary_next.tolist()
    loop_list = loop_of.tolist()
    for start in b_tail.tolist():
        if loop_list[start] >= 0:
            continue
        dummy = manifold_vertex_count + dummy_count
        v = start
        while loop_list[v] < 0:
            loop_list[v] = dummy_count
            w = next_list[v]
            dummy_faces.append((w, v, dummy))
            v = w
        dummy_count += 1
    closed = split_faces
    if dummy_faces:
        closed = np.concatenate([split_faces, np.asarray(dummy_faces, np.int64)])
    return ManifoldSplit(closed, accepted_index, remainder_index, source_vertex, manifold_vertex_count, dummy_count)
