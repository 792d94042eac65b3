"""Moving a cross field's singularities by quarter turns of index along edge paths.

A quarter turn of index moves from a vertex to its neighbour across an interior edge
when that edge's period jump changes by one; along a path the index moves from one
end to the other and nothing else changes. The field stage cancels close +-1/4
pairs this way (:func:`cancel_pairs`), and the layout stage uses the same paths to
simplify the field for a grid (:mod:`core.layout`).
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from ..geometry import vertex_face_incidence
from .connection import FaceConnection, vertex_indices


def path_graph(conn: FaceConnection, hard_faces: np.ndarray | None):
    """The interior edges an index shift may cross (no boundary vertex, not between two
    hard-constrained faces) as CSR adjacency: ``(edges, indptr, neighbour, edge id)``."""
    edges = conn.topo.edges[conn.inner]
    n = conn.V.shape[0]
    usable = ~(conn.boundary_vertex[edges[:, 0]] | conn.boundary_vertex[edges[:, 1]])
    if hard_faces is not None and len(hard_faces):
        hard = np.zeros(conn.n_faces, bool)
        hard[np.asarray(hard_faces, np.int64)] = True
        usable &= ~(hard[conn.e_faces[:, 0]] & hard[conn.e_faces[:, 1]])
    k = np.nonzero(usable)[0]
    eu = edges[k]
    adj = sp.csr_matrix(
        (np.concatenate([k, k]) + 1, (np.concatenate([eu[:, 0], eu[:, 1]]), np.concatenate([eu[:, 1], eu[:, 0]]))),
        shape=(n, n),
    )
    return edges, adj.indptr, adj.indices, adj.data - 1


def cancel_pairs(
    conn: FaceConnection,
    theta: np.ndarray,
    p: np.ndarray,
    max_hops: int,
    hard_faces: np.ndarray | None = None,
    max_distance: float | None = None,
):
    """Cancel +1/4 / -1/4 singularity pairs joined by a path of at most ``max_hops`` edges.

    Shifting one quarter turn of index from a vertex to its neighbour across an
    interior edge is a change of that edge's period jump by one. Along a path from a
    +1/4 vertex to a -1/4 vertex the shifts telescope: both singularities vanish and
    the vertices in between keep their index. Pairs are matched greedily, closest
    first, each vertex used once. Only interior vertices take part (a boundary
    vertex's index belongs to the boundary's shape), and paths avoid edges between two
    hard-constrained faces, where no re-solve could absorb the extra turn.

    Returns
    -------
    p : (ei,) int64
        The new period jumps (the angles must then be re-solved with them fixed).
    paths : list of (k,) int64 arrays
        Vertices of each cancelled pair's path (endpoints included).
    edges : list of (k - 1,) int64 arrays
        The interior-edge positions whose jump changed, per pair.
    """
    idx = vertex_indices(conn, theta, p)
    idx = np.where(conn.boundary_vertex, 0, idx)
    pos = np.nonzero(idx > 0)[0]
    if not pos.size or not np.any(idx < 0) or max_hops <= 0:
        return p, [], []
    edges, indptr, nbr, eid = path_graph(conn, hard_faces)
    indptr, nbr, eid = indptr.astype(np.int64), nbr.astype(np.int64), eid.astype(np.int64)
    # breadth-first search from every +1/4 vertex up to max_hops (compiled: at a coarse
    # grid on a fine mesh the searches reach thousands of vertices each)
    hops_found, a_found, w_found = _pair_candidates(
        indptr,
        nbr,
        np.asarray(idx, np.int64),
        pos.astype(np.int64),
        int(max_hops),
        np.ascontiguousarray(conn.V, np.float64),
        -1.0 if max_distance is None else float(max_distance),
    )
    cands = list(zip(hops_found.tolist(), a_found.tolist(), w_found.tolist()))
    cands.sort(key=lambda c: (c[0], c[1], c[2]))
    p = p.copy()
    used = set()
    paths, path_edges = [], []
    for _hops, a, b in cands:
        if a in used or b in used:
            continue
        used.add(a)
        used.add(b)
        prev_v, prev_e = _search_tree(indptr, nbr, eid, a, b)
        prev = {}
        v = b
        while v != a:  # only the path's entries: shift_index walks from b back to a
            prev[v] = (int(prev_v[v]), int(prev_e[v]))
            v = int(prev_v[v])
        verts, es = shift_index(p, edges, prev, a, b, 1)
        paths.append(verts)
        path_edges.append(es)
    return p, paths, path_edges


@numba.njit(cache=True)
def _pair_candidates(indptr, nbr, idx, sources, max_hops, V, max_distance):  # pragma: no cover - compiled
    """(hop, source, vertex) of every vertex of negative index that a breadth-first
    search from each source reaches within ``max_hops`` edges (and within
    ``max_distance`` of the source in space, unless it is negative)."""
    n = indptr.size - 1
    stamp = np.full(n, -1, np.int64)
    frontier = np.empty(n, np.int64)
    nxt = np.empty(n, np.int64)
    cap = 64
    out = np.empty((cap, 3), np.int64)
    count = 0
    for s in range(sources.size):
        a = sources[s]
        stamp[a] = s
        frontier[0] = a
        fn = 1
        for hop in range(1, max_hops + 1):
            nn = 0
            for f in range(fn):
                v = frontier[f]
                for j in range(indptr[v], indptr[v + 1]):
                    w = nbr[j]
                    if stamp[w] == s:
                        continue
                    stamp[w] = s
                    nxt[nn] = w
                    nn += 1
                    if idx[w] < 0:
                        if max_distance >= 0:
                            d2 = 0.0
                            for c in range(3):
                                d2 += (V[w, c] - V[a, c]) ** 2
                            if np.sqrt(d2) > max_distance:
                                continue
                        if count == cap:
                            grown = np.empty((2 * cap, 3), np.int64)
                            grown[:cap] = out
                            out = grown
                            cap *= 2
                        out[count, 0] = hop
                        out[count, 1] = a
                        out[count, 2] = w
                        count += 1
            if nn == 0:
                break
            frontier, nxt = nxt, frontier
            fn = nn
    return out[:count, 0].copy(), out[:count, 1].copy(), out[:count, 2].copy()


@numba.njit(cache=True)
def _search_tree(indptr, nbr, eid, a, target):  # pragma: no cover - compiled
    """The breadth-first search tree from ``a`` (first visit wins, neighbours in CSR
    order, as :func:`_pair_candidates` searches), grown until ``target`` is reached:
    previous vertex and edge id of every vertex reached (-1 elsewhere)."""
    n = indptr.size - 1
    prev_v = np.full(n, -1, np.int64)
    prev_e = np.full(n, -1, np.int64)
    seen = np.zeros(n, np.bool_)
    seen[a] = True
    frontier = np.empty(n, np.int64)
    nxt = np.empty(n, np.int64)
    frontier[0] = a
    fn = 1
    while fn > 0:
        nn = 0
        for f in range(fn):
            v = frontier[f]
            for j in range(indptr[v], indptr[v + 1]):
                w = nbr[j]
                if seen[w]:
                    continue
                seen[w] = True
                prev_v[w] = v
                prev_e[w] = eid[j]
                if w == target:
                    return prev_v, prev_e
                nxt[nn] = w
                nn += 1
        frontier, nxt = nxt, frontier
        fn = nn
    return prev_v, prev_e


def shift_index(p: np.ndarray, edges: np.ndarray, prev: dict, a: int, b: int, sign: int):
    """Move ``sign`` quarter turns of index from vertex ``a`` to ``b`` along the search
    tree ``prev`` (vertex -> (previous vertex, edge)), changing ``p`` in place.

    Returns the path's vertices (from ``b`` back to ``a``) and edges, (k,) and (k - 1,)."""
    v, verts, es = b, [b], []
    while v != a:  # walk back from b; the unit of index moves from u to v along edge e
        u, e = prev[v]
        p[e] += sign if edges[e, 1] == u else -sign
        verts.append(u)
        es.append(e)
        v = u
    return np.array(verts, np.int64), np.array(es, np.int64)


def apply_path(conn: FaceConnection, p: np.ndarray, verts: np.ndarray, es: np.ndarray) -> None:
    """Shift one quarter turn of index along a path found by :func:`cancel_pairs`
    (``verts`` from its end back to its start, ``es`` its edges), changing ``p`` in place."""
    edges = conn.topo.edges[conn.inner]
    # verts runs from b back to a, es[i] joins verts[i + 1] (u) to verts[i] (v)
    for i, e in enumerate(es.tolist()):
        u = verts[i + 1]
        p[e] += 1 if edges[e, 1] == u else -1


def vertex_faces(conn: FaceConnection) -> tuple[np.ndarray, np.ndarray]:
    """The faces around every vertex, as CSR (indptr (n + 1,), face indices)."""
    inc = vertex_face_incidence(conn.F, conn.V.shape[0])
    return inc.indptr, inc.indices.astype(np.int64)


def ring_faces(ptr: np.ndarray, idx: np.ndarray, F: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Faces around ``verts`` and around their faces' vertices (two rings)."""
    f1 = np.unique(np.concatenate([idx[ptr[v] : ptr[v + 1]] for v in verts.tolist()]))
    v2 = np.unique(F[f1].reshape(-1))
    return np.unique(np.concatenate([idx[ptr[v] : ptr[v + 1]] for v in v2.tolist()]))
