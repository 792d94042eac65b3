"""Points that slide along the reference mesh's open boundary.

The optimisation over the animation keeps quad vertices on the input's boundary
there, but a boundary quad is only as square as its boundary vertices let it be:
they may move along the boundary (never off it, so the quads still reach it). A
point on the boundary is held as a boundary edge ``k`` (in loop order) and a
parameter ``t`` along it; it moves by an arc length measured on the reference,
across the loop's vertices into the next or previous edge, but not past a corner:
a boundary vertex where the loop turns by more than ``CORNER_TURN`` over a window
of about a quad edge (a plate's corner, not a scan's zig-zag outline, whose
triangle edges turn by 60-120 degrees at every other vertex); a point on a corner
stays there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..geometry import boundary_loops

#: barycentric coordinate below which a point counts as on the edge opposite
ON_EDGE = 1e-9
#: turn of the boundary (degrees, over the window) that makes a vertex a corner
CORNER_TURN = 45.0


@dataclass(frozen=True)
class Rim:
    """The boundary loops' edges of a reference mesh, in loop order.

    Attributes
    ----------
    a, b : (r,) int64
        The vertices each boundary edge goes from and to, following its loop.
    face : (r,) int64
        The triangle of each edge.
    ca, cb : (r,) int64
        The corners of ``a`` and ``b`` in that triangle.
    length : (r,) float64
        Edge lengths on the reference.
    next, prev : (r,) int64
        The following and preceding edge in the loop (-1 at the end of an open chain).
    slot : (e,) int64
        For each edge of the mesh, its boundary edge (-1 for interior edges).
    corner : (r,) bool
        Whether each edge's start vertex ``a`` is a corner.
    """

    a: np.ndarray
    b: np.ndarray
    face: np.ndarray
    ca: np.ndarray
    cb: np.ndarray
    length: np.ndarray
    next: np.ndarray
    prev: np.ndarray
    slot: np.ndarray
    corner: np.ndarray


def mesh_rim(V: np.ndarray, F: np.ndarray, topo, window: float = 0.0) -> Rim | None:
    """The open boundary of the mesh (V (n, 3), F (m, 3), its ``EdgeTopology``), or None
    when it has none; corners are measured over ``window`` (model units) on either
    side of a vertex (0: its two edges)."""
    loops = boundary_loops(F, topo)
    if not loops:
        return None
    a_l, b_l, nxt, prv = [], [], [], []
    start = 0
    for loop in loops:
        k = loop.size
        a = loop
        b = np.roll(loop, -1)
        last = int(_edge_ids(topo, V.shape[0], a[-1:], b[-1:])[0])
        closed = k > 2 and last >= 0 and topo.edge_count[last] == 1
        idx = np.arange(start, start + k)
        nx = np.roll(idx, -1)
        pv = np.roll(idx, 1)
        if not closed:  # an open chain: its last vertex does not join its first
            a, b, idx = a[:-1], b[:-1], idx[:-1]
            nx, pv = nx[:-1].copy(), pv[:-1].copy()
            if idx.size:
                nx[-1] = -1
                pv[0] = -1
            k -= 1
        a_l.append(a)
        b_l.append(b)
        nxt.append(nx)
        prv.append(pv)
        start += k
    a = np.concatenate(a_l).astype(np.int64)
    b = np.concatenate(b_l).astype(np.int64)
    if a.size == 0:
        return None
    e = _edge_ids(topo, V.shape[0], a, b)
    face = topo.edge_faces[e].max(axis=1)
    ca = np.argmax(F[face] == a[:, None], axis=1)
    cb = np.argmax(F[face] == b[:, None], axis=1)
    slot = -np.ones(topo.edges.shape[0], np.int64)
    slot[e] = np.arange(a.size)
    rim = Rim(
        a=a,
        b=b,
        face=face.astype(np.int64),
        ca=ca.astype(np.int64),
        cb=cb.astype(np.int64),
        length=np.linalg.norm(V[b] - V[a], axis=1),
        next=np.concatenate(nxt).astype(np.int64),
        prev=np.concatenate(prv).astype(np.int64),
        slot=slot,
        corner=np.zeros(a.size, bool),
    )
    # the turn at each start vertex, between the chords to the points a window behind
    # and ahead along the loop (at least its two edges)
    r = np.arange(a.size)
    w_back = np.maximum(window, np.where(rim.prev >= 0, rim.length[np.maximum(rim.prev, 0)], 0.0))
    w_ahead = np.maximum(window, rim.length)
    kb, tb = slide(rim, r, np.zeros(r.size), -w_back)
    ka, ta = slide(rim, r, np.zeros(r.size), w_ahead)
    behind = (1.0 - tb)[:, None] * V[rim.a[kb]] + tb[:, None] * V[rim.b[kb]]
    ahead = (1.0 - ta)[:, None] * V[rim.a[ka]] + ta[:, None] * V[rim.b[ka]]
    d0, d1 = V[a] - behind, ahead - V[a]
    n0, n1 = np.linalg.norm(d0, axis=1), np.linalg.norm(d1, axis=1)
    cos = (d0 * d1).sum(1) / np.maximum(n0 * n1, 1e-300)
    turn = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    corner = (turn > CORNER_TURN) & (n0 > 0) & (n1 > 0) & (rim.prev >= 0)
    return replace(rim, corner=corner)


def _edge_ids(topo, n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Edge indices (r,) of the vertex pairs (a, b); -1 where there is no such edge."""
    key = topo.edges[:, 0] * n + topo.edges[:, 1]
    order = np.argsort(key)
    want = np.minimum(a, b) * n + np.maximum(a, b)
    pos = np.clip(np.searchsorted(key[order], want), 0, key.size - 1)
    found = key[order][pos] == want
    return np.where(found, order[pos], -1)


def on_rim(rim: Rim, topo, face: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which points (face (p,), bary (p, 3)) lie on the boundary, and where.

    Returns
    -------
    on : (p,) bool
    k : (p,) int64
        Boundary edge of each point (-1 off the boundary).
    t : (p,) float64
        Parameter along it, from ``rim.a`` to ``rim.b``.
    """
    p = face.size
    k = -np.ones(p, np.int64)
    t = np.zeros(p)
    for j in range(3):
        # local edge j: corner j -> corner j + 1, on it when the third coordinate vanishes
        slot = rim.slot[topo.face_edges[face, j]]
        hit = (k < 0) & (slot >= 0) & (bary[:, (j + 2) % 3] < ON_EDGE)
        if not hit.any():
            continue
        s = slot[hit]
        bj, bn = bary[hit, j], bary[hit, (j + 1) % 3]
        t_j = bn / np.maximum(bj + bn, 1e-300)  # from corner j towards corner j + 1
        same = rim.ca[s] == j
        k[hit] = s
        t[hit] = np.where(same, t_j, 1.0 - t_j)
    return k >= 0, k, np.clip(t, 0.0, 1.0)


def rim_points(rim: Rim, k: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The triangles (p,) and barycentric coordinates (p, 3) of boundary points (k, t)."""
    face = rim.face[k]
    bary = np.zeros((k.size, 3))
    rows = np.arange(k.size)
    bary[rows, rim.ca[k]] = 1.0 - t
    bary[rows, rim.cb[k]] = t
    return face, bary


def slide(rim: Rim, k: np.ndarray, t: np.ndarray, ds: np.ndarray, max_edges: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points (k, t) moved by the arc lengths ``ds`` (p,) along their loops
    (positive: towards ``rim.b``), crossing into the next edges; an open chain's end
    stops them. Inputs unchanged."""
    k = np.asarray(k, np.int64).copy()
    L = rim.length
    s = np.asarray(t, np.float64) * L[k] + np.asarray(ds, np.float64)
    for _ in range(max_edges):
        back = s < 0.0
        ahead = s > L[k]
        if not (back.any() or ahead.any()):
            break
        # backwards: into the previous edge, measured from its end (not past a corner)
        kb = rim.prev[k[back]]
        stop = (kb < 0) | rim.corner[k[back]]
        idx = np.nonzero(back)[0]
        s[idx[stop]] = 0.0
        go = idx[~stop]
        k[go] = kb[~stop]
        s[go] += L[k[go]]
        # forwards: into the next edge, from its start
        idx = np.nonzero(ahead & ~back)[0]
        kn = rim.next[k[idx]]
        stop = kn < 0
        stop[~stop] = rim.corner[kn[~stop]]
        s[idx[stop]] = L[k[idx[stop]]]
        go = idx[~stop]
        s[go] -= L[k[go]]
        k[go] = kn[~stop]
    s = np.clip(s, 0.0, L[k])
    return k, np.where(L[k] > 0, s / np.maximum(L[k], 1e-300), 0.0)


def at_corner(rim: Rim, k: np.ndarray, t: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """(p,) bool: boundary points (k, t) that sit on a corner."""
    start = (t <= tol) & rim.corner[k]
    nk = rim.next[k]
    end = (t >= 1.0 - tol) & (nk >= 0) & rim.corner[np.maximum(nk, 0)]
    return start | end
