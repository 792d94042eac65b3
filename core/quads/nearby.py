"""How far input vertices lie from the quads around them, over many frames.

The tips step needs, for every input vertex, its largest distance from the quad
surface over a sample of frames. A closest-point query against the whole quad mesh
builds a search tree per frame; but the quads are embedded in the input, so the
quads that matter for a vertex are those around its closest quad on the reference.
On every frame the distance is taken to those quads (the closest quad and the quads
sharing a vertex with it): exact on the reference, and on the other frames the
distance to the same part of the surface (what the tips step means: a part that
touches this one on one pose does not cover its tip). Where the reference's closest
quad is on another part of the surface (a leg against the belly on the reference),
the distance grows on the frames where they part; for those vertices
(``SUSPECT_RATIO``) the distance to the whole quad mesh is taken instead.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from ..geometry import point_mesh_distances, quads_to_triangles

#: a vertex farther than this times its reference distance (plus ``SUSPECT_SLACK``
#: of the reference mesh's mean quad edge) from the quads around it on some frame
#: is measured against all quads
SUSPECT_RATIO = 2.0
SUSPECT_SLACK = 0.5


def farthest_over_frames(frames: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Largest distance over the frames of each input vertex from the quads around it.

    Parameters
    ----------
    frames : (k, n, 3) float
        Input vertex positions; ``frames[0]`` is the frame the quads around each
        vertex are found on (the reference).
    P : (k, q, 3) float
        Quad vertex positions on the same frames.
    Q : (f, 4) int
        Quads (f >= 1).

    Returns
    -------
    (n,) float64
        On each frame, the distance to the quad closest on the first frame and the
        quads sharing a vertex with it (to all quads for the vertices that moved
        away from those); the largest over the frames.
    """
    import igl

    frames = np.ascontiguousarray(frames, np.float64)
    P = np.ascontiguousarray(P, np.float64)
    Q = np.ascontiguousarray(Q, np.int64)
    f = Q.shape[0]
    T = quads_to_triangles(Q)
    d2_ref, tri, _ = igl.point_mesh_squared_distance(frames[0], P[0], T)
    d_ref = np.sqrt(np.maximum(np.asarray(d2_ref, np.float64), 0.0))
    closest = np.asarray(tri, np.int64) % f  # triangles 0..f-1 and f..2f-1 split quads 0..f-1
    vq = sp.csr_matrix((np.ones(Q.size), (Q.reshape(-1), np.repeat(np.arange(f), 4))), shape=(P.shape[1], f))
    around = (vq.T @ vq).tocsr()  # quads sharing a vertex (each with itself)
    d = _farthest(frames, P, Q, closest, around.indptr.astype(np.int64), around.indices.astype(np.int64))
    edge = np.linalg.norm(P[0, Q] - P[0, np.roll(Q, -1, axis=1)], axis=2).mean()
    suspect = np.nonzero(d > SUSPECT_RATIO * d_ref + SUSPECT_SLACK * edge)[0]
    if suspect.size:
        exact = d_ref[suspect].copy()
        for V, Pk in zip(frames[1:], P[1:]):
            exact = np.maximum(exact, point_mesh_distances(V[suspect], Pk, T))
        d[suspect] = exact
    return d


@numba.njit(cache=True, parallel=True)
def _farthest(frames, P, Q, closest, ptr, idx):  # pragma: no cover - compiled
    """Per input vertex, the largest over the frames of its distance to the quads
    ``idx[ptr[c]:ptr[c + 1]]`` around its closest quad ``c``."""
    k, n = frames.shape[0], frames.shape[1]
    out = np.zeros(n)
    for v in numba.prange(n):
        c = closest[v]
        worst = 0.0
        for fr in range(k):
            px, py, pz = frames[fr, v, 0], frames[fr, v, 1], frames[fr, v, 2]
            best = np.inf
            for j in range(ptr[c], ptr[c + 1]):
                best = min(best, _quad_sq(px, py, pz, P, fr, Q, idx[j]))
            worst = max(worst, best)
        out[v] = np.sqrt(worst)
    return out


def distances_to_quads(X: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Largest distance over the frames of each point from a few quads.

    Parameters
    ----------
    X : (k, p, 3) float
        The points on each frame.
    P : (k, q, 3) float
        Quad vertex positions on the same frames.
    Q : (f, 4) int
        The quads (split along their 0-2 diagonal, as
        :func:`~core.geometry.quads_to_triangles` does); few, since every point is
        measured against every quad.

    Returns
    -------
    (p,) float64
        ``inf`` where there are no quads.
    """
    X = np.ascontiguousarray(X, np.float64)
    if Q.shape[0] == 0:
        return np.full(X.shape[1], np.inf)
    return _worst_over_frames(X, np.ascontiguousarray(P, np.float64), np.ascontiguousarray(Q, np.int64))


@numba.njit(cache=True)
def _worst_over_frames(X, P, Q):  # pragma: no cover - compiled
    k, p = X.shape[0], X.shape[1]
    out = np.zeros(p)
    for i in range(p):
        worst = 0.0
        for fr in range(k):
            px, py, pz = X[fr, i, 0], X[fr, i, 1], X[fr, i, 2]
            best = np.inf
            for t in range(Q.shape[0]):
                best = min(best, _quad_sq(px, py, pz, P, fr, Q, t))
            worst = max(worst, best)
        out[i] = np.sqrt(worst)
    return out


@numba.njit(cache=True, inline="always")
def _quad_sq(px, py, pz, P, fr, Q, t):  # pragma: no cover - compiled
    """Squared distance from a point to quad ``t`` on frame ``fr``, split along its 0-2 diagonal."""
    a, b, c, d = Q[t, 0], Q[t, 1], Q[t, 2], Q[t, 3]
    return min(
        _point_triangle_sq(px, py, pz, P[fr, a], P[fr, b], P[fr, c]),
        _point_triangle_sq(px, py, pz, P[fr, a], P[fr, c], P[fr, d]),
    )


@numba.njit(cache=True, inline="always")
def _sq(x, y, z):  # pragma: no cover - compiled
    return x * x + y * y + z * z


@numba.njit(cache=True, inline="always")
def _point_triangle_sq(px, py, pz, A, B, C):  # pragma: no cover - compiled
    """Squared distance from a point to triangle ABC."""
    x, y, z = closest_on_triangle(px, py, pz, A, B, C)
    return _sq(px - x, py - y, pz - z)


@numba.njit(cache=True, inline="always")
def closest_on_triangle(px, py, pz, A, B, C):  # pragma: no cover - compiled
    """The point (x, y, z) of triangle ABC closest to (px, py, pz) (Ericson's: by the
    Voronoi region of a vertex, an edge or the face; a degenerate triangle's nearest
    vertex)."""
    abx, aby, abz = B[0] - A[0], B[1] - A[1], B[2] - A[2]
    acx, acy, acz = C[0] - A[0], C[1] - A[1], C[2] - A[2]
    apx, apy, apz = px - A[0], py - A[1], pz - A[2]
    bpx, bpy, bpz = px - B[0], py - B[1], pz - B[2]
    cpx, cpy, cpz = px - C[0], py - C[1], pz - C[2]
    d1, d2 = abx * apx + aby * apy + abz * apz, acx * apx + acy * apy + acz * apz
    d3, d4 = abx * bpx + aby * bpy + abz * bpz, acx * bpx + acy * bpy + acz * bpz
    d5, d6 = abx * cpx + aby * cpy + abz * cpz, acx * cpx + acy * cpy + acz * cpz
    if d1 <= 0.0 and d2 <= 0.0:  # vertex A
        return A[0], A[1], A[2]
    if d3 >= 0.0 and d4 <= d3:  # vertex B
        return B[0], B[1], B[2]
    if d6 >= 0.0 and d5 <= d6:  # vertex C
        return C[0], C[1], C[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:  # edge AB
        s = d1 / (d1 - d3) if d1 != d3 else 0.0
        return A[0] + s * abx, A[1] + s * aby, A[2] + s * abz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:  # edge AC
        s = d2 / (d2 - d6) if d2 != d6 else 0.0
        return A[0] + s * acx, A[1] + s * acy, A[2] + s * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:  # edge BC
        den = (d4 - d3) + (d5 - d6)
        s = (d4 - d3) / den if den != 0.0 else 0.0
        return B[0] + s * (C[0] - B[0]), B[1] + s * (C[1] - B[1]), B[2] + s * (C[2] - B[2])
    den = va + vb + vc
    if den == 0.0:  # a degenerate triangle: its nearest vertex
        da, db, dc = _sq(apx, apy, apz), _sq(bpx, bpy, bpz), _sq(cpx, cpy, cpz)
        if da <= db and da <= dc:
            return A[0], A[1], A[2]
        if db <= dc:
            return B[0], B[1], B[2]
        return C[0], C[1], C[2]
    v = vb / den
    w = vc / den
    return A[0] + abx * v + acx * w, A[1] + aby * v + acy * w, A[2] + abz * v + acz * w
