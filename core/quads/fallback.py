"""Quads for a component no integer-grid map serves: made of its decimated triangles.

Some components defeat every map: a ball of a few quads whose eight singularities
cannot all sit on distinct grid points, a piece whose seams contradict the rounding.
Rather than drop them or fail the run, such a component gets quads that are valid by
construction: the component is decimated towards a third of its quad count (edge
collapses keep its topology; the result is checked and the decimation backed off when
it changed), and its triangles become quads: each three around its centre, through
the midpoints of its edges, or, where covering the component took many more
triangles than a third of the count, pairs of adjacent triangles one quad each
(:mod:`core.quads.pairing`; a closed component's triangles always pair up), whichever
comes nearer the count (and each of those quads a grid of them, where many more are asked).
Same Euler characteristic, same boundary loops, pure quads, consistently oriented.
They follow no field, so the run reports them as degraded (``fallback_components``),
and the optimisation over the animation then squares them as it does every quad.
"""

from __future__ import annotations

import numpy as np

from ..geometry import boundary_loops, edge_topology, face_areas
from .animation import embed_points
from .check import KEPT_LOOP_QUAD_EDGES
from .pairing import paired_quads, split_faces


def _topology(F: np.ndarray) -> tuple[int, int, bool]:
    """(Euler characteristic, boundary loops, edge-manifold) of a triangle mesh."""
    topo = edge_topology(F)
    chi = np.unique(F).size - topo.edges.shape[0] + F.shape[0]
    manifold = bool((topo.edge_count <= 2).all())
    return int(chi), len(boundary_loops(F, topo)) if manifold else -1, manifold


def decimated(
    V: np.ndarray, F: np.ndarray, faces: int, tolerance: float = np.inf, area: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A coarser triangle mesh of one component with the same topology.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
        One connected, edge-manifold component.
    faces : int
        Triangles wanted (at least 4).
    tolerance : float
        Largest distance of an input vertex from the result (a ball decimated to
        two triangles is a flat pillow of the same topology).
    area : float, optional
        Instead, the largest area of the input farther than ``tolerance`` from the
        result (as the validity check measures coverage: a needle's tip cut short
        by a few triangles has next to none).

    Returns
    -------
    U : (n', 3) float64
    G : (m', 3) int64
        ``(V, F)`` itself when no decimation keeps the Euler characteristic and the
        number of boundary loops.
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    chi, loops, _ = _topology(F)
    goal = max(4, int(faces))
    while goal < F.shape[0]:
        for method in DECIMATIONS:
            out = _collapsed(V, F, goal, method)
            if out is None:
                continue
            U, G = out
            if _topology(G) != (chi, loops, True):
                continue
            if (_farthest(V, U, G) <= tolerance) if area is None else (_beyond(V, F, U, G, tolerance) <= area):
                return U, G
        goal = int(np.ceil(goal * GOAL_GROWTH))  # too coarse to keep the topology or the shape
    return V, F


#: farthest an input vertex may be from the decimated triangles, in quad edges: the
#: validity check wants the input within one quad edge of the quads
FALLBACK_TOLERANCE = 0.8
#: first tried: at most this many quads' area of the input farther than
#: FALLBACK_TOLERANCE from them (the check allows less than one farther than a quad
#: edge); the farthest vertex only when that leaves the quads invalid
FALLBACK_UNCOVERED_QUADS = 0.5

#: edge-collapse decimations tried in turn at each goal: quadric error (closer to the
#: surface at a given count), then shortest edge
DECIMATIONS = ("qslim", "decimate")
#: factor on the goal each time no decimation is accepted
GOAL_GROWTH = 1.5


def _collapsed(V: np.ndarray, F: np.ndarray, goal: int, method: str) -> tuple[np.ndarray, np.ndarray] | None:
    """libigl's decimation ``method`` of (V, F) to ``goal`` triangles, unused vertices
    dropped; None when it fails or leaves a degenerate triangle."""
    import igl

    # libigl's collapses test against absolute tolerances: decimated at unit size (a
    # power of two, so that scaling back is exact), a mesh gives the same in any units
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if V.size else 0.0
    unit = 2.0 ** np.round(np.log2(diag)) if diag > 0 and np.isfinite(diag) else 1.0
    try:
        out = getattr(igl, method)(np.asfortranarray(V / unit), np.asfortranarray(F.astype(np.int32)), goal)
    except (RuntimeError, ValueError, TypeError):
        return None
    U, G = np.asarray(out[-4], np.float64) * unit, np.asarray(out[-3], np.int64)
    if G.shape[0] < 1:
        return None
    used = np.unique(G)
    remap = np.full(U.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    U, G = U[used], remap[G]
    area = face_areas(U, G)
    if not (area > 1e-12 * max(float(area.sum()), 1e-300)).all():
        return None
    return U, G


def _beyond(V: np.ndarray, F: np.ndarray, U: np.ndarray, G: np.ndarray, distance: float) -> float:
    """Area of the mesh (V, F) farther than ``distance`` from the triangles (U, G)."""
    from .check import uncovered_area

    return uncovered_area(V, F, np.concatenate([G, G[:, 2:]], axis=1), U, distance)


def _farthest(V: np.ndarray, U: np.ndarray, G: np.ndarray) -> float:
    import igl

    d2, _, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(V), np.ascontiguousarray(U), np.ascontiguousarray(G)
    )
    return float(np.sqrt(np.max(d2, initial=0.0)))


def split_quads(U: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle as three quads around its centre.

    Parameters
    ----------
    U : (n, 3) float
    G : (m, 3) int

    Returns
    -------
    P : (n + e + m, 3) float64
        The vertices, the edge midpoints, the triangle centres.
    Q : (3m, 4) int64
        Oriented like the triangles.
    """
    return split_faces(U, [G])


def subdivided_quads(
    P: np.ndarray, Q: np.ndarray, on_diagonal: bool = False, n: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Each quad as an ``n`` x ``n`` grid of quads (shared edges split alike).

    Parameters
    ----------
    P : (p, 3) float
    Q : (f, 4) int
    on_diagonal : bool
        The grid points linear over the triangles (0, 1, 2) and (0, 2, 3), on their
        0-2 diagonal where they meet, rather than bilinear over the corners (paired
        triangles: :func:`~core.quads.pairing.split_faces`): every point then lies on
        those two triangles.
    n : int
        Quads along each side (2: through the edge midpoints and the centre).

    Returns
    -------
    R : (p + (n - 1) e + (n - 1)^2 f, 3) float64
        The vertices, the points on the edges, the points inside the quads.
    S : (n^2 f, 4) int64
        Oriented like the quads.
    """
    P = np.asarray(P, np.float64)
    Q = np.asarray(Q, np.int64).reshape(-1, 4)
    n = max(1, int(n))
    if n == 1 or Q.size == 0:
        return P.copy(), Q.copy()
    f, m = Q.shape[0], n - 1
    # the quads' edges, each once as (low, high), and the points along them
    a, b = Q.reshape(-1), np.roll(Q, -1, axis=1).reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    edges, inv = np.unique(np.stack([lo, hi], 1), axis=0, return_inverse=True)
    inv = inv.reshape(f, 4)
    k = np.arange(1, n) / n
    on_edges = P[edges[:, 0], None] + k[None, :, None] * (P[edges[:, 1]] - P[edges[:, 0]])[:, None]
    base_e = P.shape[0]
    base_i = base_e + m * edges.shape[0]
    # G[q, i, j]: the grid point at i/n along corner 0 -> 1 and j/n along 0 -> 3
    G = np.empty((f, n + 1, n + 1), np.int64)
    G[:, 0, 0], G[:, n, 0], G[:, n, n], G[:, 0, n] = Q[:, 0], Q[:, 1], Q[:, 2], Q[:, 3]

    def side(e, start):
        """Points of quad edge ``e`` from corner ``start`` on, (f, n - 1)."""
        forward = Q[:, start] == edges[inv[:, e], 0]
        idx = np.arange(m)
        pos = np.where(forward[:, None], idx[None], m - 1 - idx[None])
        return base_e + m * inv[:, e, None] + pos

    G[:, 1:n, 0] = side(0, 0)  # corner 0 -> 1
    G[:, n, 1:n] = side(1, 1)  # corner 1 -> 2
    G[:, 1:n, n] = side(2, 3)  # corner 3 -> 2 (the edge runs 2 -> 3)
    G[:, 0, 1:n] = side(3, 0)  # corner 0 -> 3 (the edge runs 3 -> 0)
    G[:, 1:n, 1:n] = base_i + np.arange(f * m * m).reshape(f, m, m)
    s, t = np.meshgrid(k, k, indexing="ij")  # (m, m): along 0 -> 1, along 0 -> 3
    c0, c1, c2, c3 = (P[Q[:, i]][:, None, None] for i in range(4))
    S, T = s[None, :, :, None], t[None, :, :, None]
    if on_diagonal:
        lower = (s >= t)[None, :, :, None]
        inner = np.where(lower, c0 + S * (c1 - c0) + T * (c2 - c1), c0 + T * (c3 - c0) + S * (c2 - c3))
    else:
        inner = (1 - S) * (1 - T) * c0 + S * (1 - T) * c1 + S * T * c2 + (1 - S) * T * c3
    R = np.concatenate([P, on_edges.reshape(-1, 3), inner.reshape(-1, 3)])
    S4 = np.stack([G[:, :-1, :-1], G[:, 1:, :-1], G[:, 1:, 1:], G[:, :-1, 1:]], axis=-1)
    return R, S4.reshape(-1, 4)


def _grid_sides(count: int, quads: float) -> int:
    """Quads along each side of the grid each of ``count`` quads is split into so that
    the count comes nearest ``quads`` (1: not split)."""
    if count <= 0:
        return 1
    return max(1, int(np.rint(np.sqrt(quads / count))))


def _small_holes_closed(V: np.ndarray, F: np.ndarray, perimeter: float) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` with every boundary loop shorter than ``perimeter`` closed by a fan
    of triangles around a new vertex at its centroid."""
    loops = boundary_loops(F, edge_topology(F))
    he = set(map(tuple, np.stack([F, np.roll(F, -1, axis=1)], 2).reshape(-1, 2).tolist()))
    extra_v: list[np.ndarray] = []
    extra_f: list[list[int]] = []
    for lp in loops:
        lp = np.asarray(lp, np.int64)
        if lp.size < 3 or np.linalg.norm(V[lp] - V[np.roll(lp, -1)], axis=1).sum() >= perimeter:
            continue
        c = V.shape[0] + len(extra_v)
        extra_v.append(V[lp].mean(axis=0))
        for a, b in zip(lp.tolist(), np.roll(lp, -1).tolist()):
            # the fan's triangle runs along the boundary edge opposite to its triangle
            extra_f.append([b, a, c] if (a, b) in he else [a, b, c])
    if not extra_v:
        return V, F
    return np.concatenate([V, np.array(extra_v)]), np.concatenate([F, np.array(extra_f, np.int64)])


def _grown(count: int, quads: float) -> int:
    """The quad count after each quad is split into a grid (:func:`_grid_sides`)."""
    return count * _grid_sides(count, quads) ** 2


def _off(count: int, quads: float) -> float:
    """How far a count is from ``quads``, as |log(count / quads)| (inf for none)."""
    return abs(float(np.log(count / max(quads, 1.0)))) if count > 0 else np.inf


def component_quads(
    V_ref: np.ndarray, F_ref: np.ndarray, faces: np.ndarray, quads: float, by_area: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid quads of about ``quads`` count for the component made of ``faces``.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
        The reference mesh.
    faces : (k,) int
        The component's triangles.
    quads : float
        Quads wanted.
    by_area : bool
        Decimate until at most FALLBACK_UNCOVERED_QUADS quads' area of the component
        lies farther than FALLBACK_TOLERANCE quad edges from the triangles; else until
        every vertex lies within it (more triangles where a needle's tip is cut short).

    Returns
    -------
    Q : (f, 4) int64
        Indices into the returned vertices.
    face : (q,) int64
        Reference triangle of each vertex (one of ``faces``).
    bary : (q, 3) float64
    """
    faces = np.asarray(faces, np.int64)
    Fc = np.asarray(F_ref, np.int64)[faces]
    used, Fl = np.unique(Fc, return_inverse=True)
    Fl = Fl.reshape(-1, 3)
    spacing = np.sqrt(float(face_areas(np.asarray(V_ref, np.float64), Fc).sum()) / max(quads, 1.0))
    Vl = np.asarray(V_ref, np.float64)[used]
    # holes smaller than the quads may be closed (the check expects either): closed
    # here before the decimation, which would otherwise draw them to the outline
    Uc, Gc = _small_holes_closed(Vl, Fl, KEPT_LOOP_QUAD_EDGES * spacing)
    # the split quads must cover the component (the check wants every point within
    # a quad edge of them): the coarse triangles within most of one
    area = FALLBACK_UNCOVERED_QUADS * spacing**2 if by_area else None
    U, G = decimated(Uc, Gc, int(np.ceil(quads / 3.0)), FALLBACK_TOLERANCE * spacing, area)
    # each triangle split in three, or where covering the part took many more
    # triangles than a third of the count, pairs of them (the unpaired ones and
    # the pairs then split): the one nearer the count
    options = [(split_quads(U, G), False)]
    if _off(_grown(G.shape[0] // 2, quads), quads) < _off(_grown(3 * G.shape[0], quads), quads):
        # only where perfectly paired triangles would come nearer the count
        pairs, single = paired_quads(U, G)
        options.append(((U, pairs) if single.size == 0 else split_faces(U, [pairs, G[single]], [True, False]), True))
    best = None
    for (P, Q), paired in options:
        # more quads than asked (a small part at a large target): each split into
        # the grid that comes nearest the count (in four, repeatedly, left it up to
        # 1.6x off: a tetrahedron at 5,493 quads got 8,192)
        P, Q = subdivided_quads(P, Q, on_diagonal=paired, n=_grid_sides(Q.shape[0], quads))
        off = _off(Q.shape[0], quads)
        if best is None or off < best[0] - 1e-9:
            best = (off, P, Q)
    assert best is not None
    _, P, Q = best
    local, bary, _ = embed_points(Vl, Fl, P)
    return Q, faces[local], bary
