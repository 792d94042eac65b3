"""Making a cross field ready for an integer grid of a given spacing.

Singularities that the grid cannot place apart are dealt with before the map: high
indices split into quarter turns, +-1/4 pairs closer than a few quad edges
cancelled, same-sign clusters spread (:func:`simplify_for_grid`). Each change moves
index along edge paths (:mod:`core.field.pairs`) and re-solves the angles around
the paths only.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

from ..field.connection import FaceConnection, vertex_indices
from ..field.pairs import cancel_pairs, path_graph, ring_faces, shift_index, vertex_faces
from ..field.smoothing import FieldConstraints, resolve_angles


def _distance_to(V: np.ndarray, vertices: np.ndarray, w: int) -> float:
    """Distance (3D) from vertex ``w`` to the nearest of ``vertices``."""
    return float(np.linalg.norm(V[vertices] - V[w], axis=1).min())


def _search_away(
    start: int,
    graph: tuple[np.ndarray, np.ndarray, np.ndarray],
    max_hops: int,
    skip: Callable[[int], bool],
    distance: Callable[[int], float],
    enough: float,
) -> tuple[dict, int | None, int | None]:
    """Breadth-first search from ``start`` over the path graph (indptr, neighbour,
    edge id) for the first vertex at least ``enough`` away by ``distance``.

    Returns the search tree (vertex -> (previous vertex, edge)), that vertex (None
    when none is reached within ``max_hops``) and the farthest vertex seen."""
    indptr, nbr, eid = graph
    prev = {start: (-1, -1)}
    frontier: list[int] = [start]
    best: tuple[float, int] | None = None
    for _ in range(max_hops):
        nxt = []
        for v in frontier:
            for j in range(indptr[v], indptr[v + 1]):
                w = int(nbr[j])
                if w in prev or skip(w):
                    continue
                prev[w] = (v, int(eid[j]))
                nxt.append(w)
                d = distance(w)
                if best is None or d > best[0]:
                    best = (d, w)
                if d >= enough:
                    return prev, w, w
        frontier = nxt
        if not frontier:
            break
    return prev, None, best[1] if best is not None else None


def spread_clusters(
    conn: FaceConnection,
    theta: np.ndarray,
    p: np.ndarray,
    min_distance: float,
    max_hops: int,
    hard_faces: np.ndarray | None = None,
):
    """Move singularities of the same sign that are closer than ``min_distance`` apart.

    Two +1/4 (or two -1/4) singularities cannot be cancelled, and on a grid coarser
    than their distance they must still land on distinct grid points: the map then
    inflates the little region between them and folds there (seen on a horse's hoof:
    three +1/4 cones within half a quad edge). Moving one of them, by the same shift
    of period jumps along an edge path as :func:`cancel_pairs`, to the nearest vertex
    at least ``min_distance`` from every other singularity lets the field, re-solved
    around the path, make room instead. Interior vertices only; paths avoid boundary
    vertices and edges between two hard-constrained faces.

    Returns
    -------
    p : (ei,) int64
    paths : list of (k,) int64 arrays
        Vertices of each move's path (from the new position back to the old one).
    """
    idx = vertex_indices(conn, theta, p)
    idx = np.where(conn.boundary_vertex, 0, idx)
    sing = np.nonzero(idx != 0)[0]
    if sing.size < 2 or max_hops <= 0:
        return p, []
    V = conn.V
    edges, indptr, nbr, eid = path_graph(conn, hard_faces)
    p = p.copy()
    where = {int(v): int(idx[v]) for v in sing.tolist()}  # current singular vertices and indices
    paths = []
    for a in sorted(where):
        if a not in where:
            continue
        others = np.array([v for v in where if v != a], np.int64)
        same = [v for v in others.tolist() if where[v] * where[a] > 0]
        if not same or np.linalg.norm(V[same] - V[a], axis=1).min() >= min_distance:
            continue
        prev, target, _ = _search_away(
            a,
            (indptr, nbr, eid),
            max_hops,
            lambda w: w in where,
            partial(_distance_to, V, others),
            min_distance,
        )
        if target is None:
            continue
        paths.append(shift_index(p, edges, prev, a, target, 1 if where[a] > 0 else -1)[0])
        where[target] = where.pop(a)
    return p, paths


def split_high_index(
    conn: FaceConnection, theta: np.ndarray, p: np.ndarray, spacing: float, hard_faces: np.ndarray | None = None
) -> tuple[np.ndarray, list]:
    """Split every interior singularity of index beyond +1/4 into quarter-turn ones.

    An integer-grid map has a cone of 90 degrees (+1/4) or 450 degrees (-1/4) at a
    singular vertex; a vertex of index +1 (a field that turns once around it, as
    around the poles of a capsule) would need a cone of zero angle and collapses
    the map there (no quads at all, seen on a bent capsule). All but one of its
    quarter turns are moved, by the same shift of period jumps along an edge path as
    :func:`cancel_pairs`, to vertices about ``spacing`` away from it and from every
    other singularity. A vertex with an opposite singularity within four ``spacing``
    (noise on slivers), or whose neighbourhood nets at most a quarter turn, is left alone.

    Returns
    -------
    p : (ei,) int64
    paths : list of (k,) int64 arrays
        Vertices of each move's path.
    """
    idx = vertex_indices(conn, theta, p)
    idx = np.where(conn.boundary_vertex, 0, idx)
    # a negative index is a cone of more than 360 degrees, which a map can have (a
    # vertex of valence 6 for -1/2); a positive one beyond +1/4 would be a vertex of
    # valence 2 or less
    high = np.nonzero(idx > 1)[0]
    if high.size == 0:
        return p, []
    V = conn.V
    # a cluster of mixed signs (+2 next to -3 on a scan's slivers) is noise the map
    # absorbs: only a vertex with no opposite singularity within four quad edges, whose
    # neighbourhood turns more than a quarter in all, is split
    sing = np.nonzero(idx != 0)[0]
    keep = []
    for a in high.tolist():
        near = idx[sing[np.linalg.norm(V[sing] - V[a], axis=1) < 4.0 * spacing]]
        keep.append(abs(int(near.sum())) > 1 and not (near * idx[a] < 0).any())
    high = high[np.array(keep, bool)]
    if high.size == 0:
        return p, []
    edges, indptr, nbr, eid = path_graph(conn, hard_faces)
    p = p.copy()
    taken = [int(v) for v in np.nonzero(idx != 0)[0]]
    paths = []
    for a in high.tolist():
        sign = 1 if idx[a] > 0 else -1
        for _ in range(abs(int(idx[a])) - 1):
            prev, target, farthest = _search_away(
                a,
                (indptr, nbr, eid),
                10000,
                lambda w: bool(conn.boundary_vertex[w]),
                partial(_distance_to, V, np.array(taken, np.int64)),
                spacing,
            )
            target = target if target is not None else farthest
            if target is None:
                break
            paths.append(shift_index(p, edges, prev, a, target, sign)[0])
            taken.append(target)
    return p, paths


def simplify_for_grid(
    conn: FaceConnection,
    theta: np.ndarray,
    p: np.ndarray,
    min_distance: float,
    hard_faces: np.ndarray | None = None,
    hard_angle: np.ndarray | None = None,
    max_rounds: int = 4,
    spread_distance: float = 0.0,
    split_distance: float | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Cancel +-1/4 pairs closer than ``min_distance`` (model units) for a grid of that spacing.

    First, singularities of index beyond +1/4 are split (:func:`split_high_index`),
    ``split_distance`` apart (default ``min_distance``).

    Two singularities closer than one quad edge cannot sit on distinct grid points:
    rounding collapses or folds the triangles between them. Each such pair is
    cancelled through the period jumps along a path (:func:`cancel_pairs`) and the
    angles are re-solved with the current field as soft target, released over two
    rings around the path, so the field changes only there. Hard constraints stay.

    Returns
    -------
    theta : (m,) float64
    p : (ei,) int64
    cancelled : int
    """
    hard_faces = np.zeros(0, np.int64) if hard_faces is None else np.asarray(hard_faces, np.int64)
    hard_angle = np.zeros(0) if hard_angle is None else np.asarray(hard_angle, float)
    edge_len = float(np.linalg.norm(conn.V[conn.topo.edges[:, 1]] - conn.V[conn.topo.edges[:, 0]], axis=1).mean())
    hops = int(max(2, np.ceil(2.0 * min_distance / max(edge_len, 1e-300))))
    vf_ptr, vf_idx = vertex_faces(conn)
    total = 0
    w = 1000.0 * conn.area / max(conn.total_area, 1e-300)
    reuse: dict = {}  # the re-solves differ in their released faces only: one pattern

    def resolve_around(paths, p_new):
        """The angles re-solved with the new jumps, the current field as soft target
        except within two rings of the paths."""
        cons = FieldConstraints(
            [(w.copy(), theta.copy())],
            hard_faces,
            hard_angle,
            np.ones(hard_faces.size, np.int8),
            np.zeros(conn.n_faces),
            np.zeros(conn.n_faces),
            np.ones(conn.n_faces, bool),
            theta.copy(),
        )
        released = np.concatenate([ring_faces(vf_ptr, vf_idx, conn.F, pa) for pa in paths])
        return resolve_angles(conn, cons.with_released(released), 0.5, theta, p_new, reuse)

    split = min_distance if split_distance is None else split_distance
    p_new, paths = split_high_index(conn, theta, p, max(split, edge_len), hard_faces)
    if paths:
        theta, p = resolve_around(paths, p_new), p_new
    for _ in range(max_rounds):
        p_new, paths, _ = cancel_pairs(conn, theta, p, hops, hard_faces, max_distance=min_distance)
        if not paths:
            break
        theta, p = resolve_around(paths, p_new), p_new
        total += len(paths)
    if spread_distance:
        p_new, paths = spread_clusters(
            conn,
            theta,
            p,
            spread_distance,
            int(max(2, np.ceil(2.0 * spread_distance / max(edge_len, 1e-300)))),
            hard_faces,
        )
        if paths:
            theta, p = resolve_around(paths, p_new), p_new
    return theta, p, total
