"""Quads from a triangle mesh by pairing adjacent triangles.

The fallback (:mod:`core.quads.fallback`) decimates a component until its triangles
cover it, then needs quads. Splitting every triangle in three gives three quads per
triangle; where covering the component takes many more triangles than a third of
the quads asked (a cow's horns and hooves at a few hundred quads), that is ten times
the count. Two triangles sharing an edge make one quad instead: a perfect matching of
the triangles' adjacency graph turns ``m`` triangles into ``m / 2`` quads.

The matching here is greedy by the merged quads' shape (flat, convex pairs first),
then made maximum by augmenting paths (Edmonds' search, odd cycles shrunk). Where
triangles are left unmatched (an open component's graph may have no perfect
matching), the caller splits the quads in four and the triangles in three through
their edge midpoints (:func:`split_faces`), which is a pure quad mesh again.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..geometry import edge_topology

#: adjacent triangles whose normals are further apart than this (degrees) are paired
#: only where the matching needs them: their quad folds over the edge between them
MAX_PAIR_DIHEDRAL = 60.0


def _dual_edges(G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interior edges shared by exactly two triangles, one on each side: the triangles
    (e, 2), and for each, the corner opposite the edge (e, 2) and the edge's local
    index (e, 2) (edge j runs from corner j to j + 1)."""
    topo = edge_topology(G)
    inner = np.nonzero((topo.edge_count == 2) & (topo.edge_faces >= 0).all(axis=1))[0]
    faces = topo.edge_faces[inner]
    keep = faces[:, 0] != faces[:, 1]
    inner, faces = inner[keep], faces[keep]
    loc = np.stack([np.argmax(topo.face_edges[faces[:, i]] == inner[:, None], axis=1) for i in (0, 1)], 1)
    return faces, (loc + 2) % 3, loc


def _merged(G: np.ndarray, faces: np.ndarray, opp: np.ndarray, loc: np.ndarray) -> np.ndarray:
    """The quads (e, 4) of the triangle pairs ``faces`` (e, 2), oriented like them and
    starting at the start of the first one's shared edge (its local edge ``loc[:,
    0]``; ``opp[:, 1]`` the second one's corner opposite it): their 0-2 diagonal is
    the shared edge, so that a quad split along it is the two triangles."""
    t, j = faces[:, 0], loc[:, 0]
    a, b, c = G[t, j], G[t, (j + 1) % 3], G[t, (j + 2) % 3]  # edge a -> b, c opposite
    d = G[faces[:, 1], opp[:, 1]]
    return np.stack([a, d, b, c], 1)


def _quality(U: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Smallest corner sine (e,) of each quad (e, 4) against its diagonals' normal
    (0 for a non-convex or degenerate one)."""
    P = U[Q]  # (e, 4, 3)
    n = np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
    nn = np.linalg.norm(n, axis=1)
    worst = np.where(nn > 0.0, 1.0, 0.0)
    n = n / np.maximum(nn, 1e-300)[:, None]
    for i in range(4):
        e1, e2 = P[:, (i + 1) % 4] - P[:, i], P[:, (i + 3) % 4] - P[:, i]
        den = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
        sine = np.where(den > 0.0, (np.cross(e1, e2) * n).sum(1) / np.maximum(den, 1e-300), 0.0)
        worst = np.minimum(worst, sine)
    return np.maximum(worst, 0.0)


def paired_quads(U: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pair adjacent triangles into quads.

    Parameters
    ----------
    U : (n, 3) float
    G : (m, 3) int
        A consistently oriented, edge-manifold triangle mesh.

    Returns
    -------
    Q : (p, 4) int64
        One quad per pair, oriented like its triangles, on the same vertices, its
        0-2 diagonal the edge the two triangles share.
    unmatched : (u,) int64
        The triangles left unpaired (m = 2 p + u): none on a closed mesh (the
        triangles' adjacency graph is cubic and bridgeless, so it has a perfect
        matching), unless two triangles share more than one edge.
    """
    U = np.asarray(U, np.float64)
    G = np.asarray(G, np.int64)
    m = G.shape[0]
    if m < 2:
        return np.zeros((0, 4), np.int64), np.arange(m, dtype=np.int64)
    faces, opp, loc = _dual_edges(G)
    fn = np.cross(U[G[:, 1]] - U[G[:, 0]], U[G[:, 2]] - U[G[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    dots = (fn[faces[:, 0]] * fn[faces[:, 1]]).sum(1)
    Qe = _merged(G, faces, opp, loc)
    # two triangles sharing two edges make no quad; well-shaped pairs first, folded
    # or non-convex ones only where the matching needs them
    sorted_q = np.sort(Qe, axis=1)
    distinct = (sorted_q[:, 1:] != sorted_q[:, :-1]).all(axis=1)
    flat = dots >= np.cos(np.radians(MAX_PAIR_DIHEDRAL))
    weight = np.where(distinct, _quality(U, Qe) + flat, -np.inf)
    row = {}
    for e in np.nonzero(distinct)[0].tolist():
        row[(int(faces[e, 0]), int(faces[e, 1]))] = row[(int(faces[e, 1]), int(faces[e, 0]))] = e
    usable = [e for e in np.argsort(-weight).tolist() if np.isfinite(weight[e])]
    adj: list[list[int]] = [[] for _ in range(m)]
    for e in usable:
        t, s = int(faces[e, 0]), int(faces[e, 1])
        adj[t].append(s)
        adj[s].append(t)
    mate = [-1] * m
    for e in usable:  # greedy, best shaped first
        t, s = int(faces[e, 0]), int(faces[e, 1])
        if mate[t] < 0 and mate[s] < 0:
            mate[t], mate[s] = s, t
    for f in range(m):
        if mate[f] < 0:
            _augment(f, adj, mate)
    Q = Qe[[row[(t, mate[t])] for t in range(m) if mate[t] > t]]
    return Q.astype(np.int64).reshape(-1, 4), np.array([f for f in range(m) if mate[f] < 0], np.int64)


def _augment(root: int, adj: list[list[int]], mate: list[int]) -> bool:
    """Edmonds' search for an augmenting path from the free vertex ``root`` (odd
    cycles shrunk to their base); flips it when found. Returns whether it was."""
    n = len(adj)
    parent = [-1] * n
    base = list(range(n))
    used = [False] * n
    used[root] = True
    queue = deque([root])

    def lca(a: int, b: int) -> int:
        seen = [False] * n
        while True:
            a = base[a]
            seen[a] = True
            if mate[a] < 0:
                break
            a = parent[mate[a]]
        while True:
            b = base[b]
            if seen[b]:
                return b
            b = parent[mate[b]]

    def mark(v: int, b: int, child: int, blossom: list[bool]) -> None:
        while base[v] != b:
            blossom[base[v]] = blossom[base[mate[v]]] = True
            parent[v] = child
            child = mate[v]
            v = parent[mate[v]]

    while queue:
        v = queue.popleft()
        for to in adj[v]:
            if base[v] == base[to] or mate[v] == to:
                continue
            if to == root or (mate[to] >= 0 and parent[mate[to]] >= 0):
                b = lca(v, to)
                blossom = [False] * n
                mark(v, b, to, blossom)
                mark(to, b, v, blossom)
                for i in range(n):
                    if blossom[base[i]]:
                        base[i] = b
                        if not used[i]:
                            used[i] = True
                            queue.append(i)
            elif parent[to] < 0:
                parent[to] = v
                if mate[to] < 0:  # free: flip the path back to the root
                    while to >= 0:
                        pv = parent[to]
                        nxt = mate[pv]
                        mate[to], mate[pv] = pv, to
                        to = nxt
                    return True
                used[mate[to]] = True
                queue.append(mate[to])
    return False


def split_faces(
    P: np.ndarray, faces: list[np.ndarray], on_diagonal: list[bool] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Each face of (P, faces) as k quads around its centre, through the midpoints of
    its edges (faces of different sizes share their edges' midpoints).

    Parameters
    ----------
    P : (n, 3) float
    faces : list of (m_i, k_i) int
        Faces of k_i corners each (triangles, quads), consistently oriented together.
    on_diagonal : list of bool, optional
        Per array of quads, whether their centre is the midpoint of their 0-2 diagonal
        rather than the mean of their corners: paired triangles' quads, whose
        diagonal lies on the surface where their corners' mean, over a fold, does not
        (the quads around it then also have their 0-2 diagonal on the surface).

    Returns
    -------
    R : (n + e + sum m_i, 3) float64
        The vertices, the edge midpoints, the face centres (in the order of
        ``faces``).
    Q : (sum m_i k_i, 4) int64
        Oriented like the faces: of each array, those of corner j after those of
        corner j - 1.
    """
    P = np.asarray(P, np.float64)
    flags = [False] * len(faces) if on_diagonal is None else list(on_diagonal)
    kept = [(np.asarray(G, np.int64), f) for G, f in zip(faces, flags) if np.asarray(G).size]
    faces = [G for G, _ in kept]
    n = P.shape[0]
    he = np.concatenate([np.stack([G, np.roll(G, -1, axis=1)], 2).reshape(-1, 2) for G in faces])
    e, inv = np.unique(np.sort(he, axis=1), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    centres = [G.shape[0] for G in faces]
    mids = [0.5 * (P[G[:, 0]] + P[G[:, 2]]) if f and G.shape[1] == 4 else P[G].mean(axis=1) for G, f in kept]
    R = np.concatenate([P, 0.5 * (P[e[:, 0]] + P[e[:, 1]])] + mids)
    out, h, c0 = [], 0, n + e.shape[0]
    for G, m in zip(faces, centres):
        k = G.shape[1]
        mid = n + inv[h : h + m * k].reshape(m, k)
        centre = c0 + np.arange(m)
        out += [np.stack([G[:, j], mid[:, j], centre, mid[:, (j - 1) % k]], 1) for j in range(k)]
        h += m * k
        c0 += m
    return R, np.concatenate(out)
