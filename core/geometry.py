"""The engine's geometry, written once: areas, normals, tangent bases, adjacency,
2D rotations, UV areas and points given by barycentric coordinates.

All functions take arrays and return new arrays; inputs are never modified.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

#: A face is geometrically degenerate when twice its area is below this fraction
#: of its longest edge squared (a needle or cap flatter than about 1e-10 rad).
DEGENERATE_RATIO = 1e-12


@dataclass(frozen=True)
class EdgeTopology:
    """Undirected edges of a triangle mesh and their faces.

    Attributes
    ----------
    edges : (e, 2) int64
        Vertex pairs, ``edges[:, 0] < edges[:, 1]``.
    face_edges : (m, 3) int64
        Edge index of the half-edge from ``F[:, k]`` to ``F[:, (k + 1) % 3]``.
    edge_faces : (e, 2) int64
        The faces on each side (-1 where there is none); column 0 holds the face
        that traverses the edge from ``edges[:, 0]`` to ``edges[:, 1]`` when one does.
    edge_count : (e,) int64
        Number of faces on each edge (> 2: non-manifold).
    """

    edges: np.ndarray
    face_edges: np.ndarray
    edge_faces: np.ndarray
    edge_count: np.ndarray


def edge_topology(F: np.ndarray) -> EdgeTopology:
    """Build :class:`EdgeTopology` for triangles ``F`` (m, 3) int."""
    F = np.asarray(F, dtype=np.int64)
    m = F.shape[0]
    he_from = F.reshape(-1)
    he_to = F[:, [1, 2, 0]].reshape(-1)
    lo = np.minimum(he_from, he_to)
    hi = np.maximum(he_from, he_to)
    key = np.stack([lo, hi], axis=1)
    edges, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    face_edges = inverse.reshape(m, 3)
    e = edges.shape[0]
    edge_faces = np.full((e, 2), -1, dtype=np.int64)
    faces_of_he = np.repeat(np.arange(m, dtype=np.int64), 3)
    forward = he_from < he_to
    # forward half-edges go to column 0, backward ones to column 1 (for manifold,
    # consistently oriented meshes each column gets at most one face)
    edge_faces[inverse[forward], 0] = faces_of_he[forward]
    edge_faces[inverse[~forward], 1] = faces_of_he[~forward]
    return EdgeTopology(edges=edges, face_edges=face_edges, edge_faces=edge_faces, edge_count=counts.astype(np.int64))


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Triangle areas, (m,) float64."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def degenerate_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Mask (m,) bool of faces with (near) zero area relative to their size."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    double_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest2 = np.maximum.reduce([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)])
    return ~(double_area > DEGENERATE_RATIO * longest2)  # also catches NaN and all-zero faces


#: edges shorter than this times the mean edge length are taken as zero length
COINCIDENT_RATIO = 1e-12
#: how far a coincident vertex is moved towards the mean of its other neighbours
#: (times its rank among the vertices at that point, plus one)
SEPARATION = 1e-3


def separate_coincident_vertices(
    V: np.ndarray, F: np.ndarray, topo: EdgeTopology | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``V`` with the ends of zero-length edges moved apart a little.

    Two vertices joined by an edge at one point (a duplicate vertex of a scan, an edge
    collapsed in one pose) leave the edge without a direction and its two faces without
    area: the field's parallel transport across it and the corner angles at its ends
    are undefined, and the map's seams cannot be made consistent around it. Each such
    vertex moves towards the mean of its neighbours elsewhere by ``SEPARATION`` times
    (its rank among the vertices at its point + 1), so that vertices at one point
    part even where their neighbours agree.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    topo : EdgeTopology, optional

    Returns
    -------
    V2 : (n, 3) float64
        A copy, the moved vertices changed.
    moved : (k,) int64
        The vertices moved.
    """
    V2 = np.array(V, dtype=np.float64)
    F = np.asarray(F, np.int64)
    if F.size == 0:
        return V2, np.zeros(0, np.int64)
    # first on the faces' edges (each interior edge twice): most meshes have none, and
    # the edge topology is not needed then
    sides = np.linalg.norm(V2[np.roll(F, -1, axis=1)] - V2[F], axis=2)
    if (sides > COINCIDENT_RATIO * float(sides.mean())).all():
        return V2, np.zeros(0, np.int64)
    topo = topo or edge_topology(F)
    E = topo.edges
    length = np.linalg.norm(V2[E[:, 1]] - V2[E[:, 0]], axis=1)
    zero = ~(length > COINCIDENT_RATIO * float(length.mean()))
    if not zero.any():
        return V2, np.zeros(0, np.int64)
    n = V2.shape[0]
    # clusters of vertices joined by zero-length edges; rank within each by index
    A = sp.coo_matrix((np.ones(int(zero.sum())), (E[zero, 0], E[zero, 1])), shape=(n, n))
    _, label = connected_components(A, directed=False)
    moved = np.unique(E[zero].reshape(-1))
    order = moved[np.lexsort((moved, label[moved]))]
    first = np.r_[True, label[order][1:] != label[order][:-1]]
    start = np.maximum.accumulate(np.where(first, np.arange(order.size), 0))
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(order.size) - start
    # the mean of each moved vertex's neighbours outside its cluster
    a = np.concatenate([E[:, 0], E[:, 1]])
    b = np.concatenate([E[:, 1], E[:, 0]])
    other = label[a] != label[b]
    total = np.zeros((n, 3))
    np.add.at(total, a[other], V2[b[other]])
    count = np.bincount(a[other], minlength=n)
    has = count[moved] > 0
    m = moved[has]
    target = total[m] / count[m, None]
    V2[m] += SEPARATION * (rank[m, None] + 1.0) * (target - V2[m])
    return V2, m


def lift_flat_faces(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``V`` with the vertex of each flat face that lies on its opposite edge lifted
    off it a little.

    A face with three distinct vertices on a line (a cap: one corner of 180°) has no
    area, so the map's energy does not see it and its image may fold. Its vertex
    opposite the longest edge (one per vertex: the first such face) moves by
    ``SEPARATION`` times that edge's length, perpendicular to it in the plane of the
    vertex's other faces, to the side that orients the face as those faces are.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int

    Returns
    -------
    V2 : (n, 3) float64
        A copy, the lifted vertices changed.
    lifted : (k,) int64
        The vertices moved.
    """
    V2 = np.array(V, dtype=np.float64)
    F = np.asarray(F, np.int64)
    degenerate = degenerate_faces(V2, F)
    flat = np.nonzero(degenerate)[0]
    if flat.size == 0:
        return V2, np.zeros(0, np.int64)
    P = V2[F[flat]]  # (f, 3, 3)
    opposite = np.stack([((P[:, (k + 2) % 3] - P[:, (k + 1) % 3]) ** 2).sum(1) for k in range(3)], 1)
    k = np.argmax(opposite, axis=1)
    apex = F[flat, k]
    apex, first = np.unique(apex, return_index=True)
    flat, k = flat[first], k[first]
    # the apex's normal from its faces with area
    solid = ~degenerate
    cross = np.cross(V2[F[:, 1]] - V2[F[:, 0]], V2[F[:, 2]] - V2[F[:, 0]])
    normal = np.zeros_like(V2)
    for c in range(3):
        np.add.at(normal, F[solid, c], cross[solid])
    n = normal[apex]
    p1, p2 = V2[F[flat, (k + 1) % 3]], V2[F[flat, (k + 2) % 3]]
    edge = p2 - p1
    length = np.linalg.norm(edge, axis=1)
    w = np.cross(n, edge)
    wn = np.linalg.norm(w, axis=1)
    ok = (wn > 0) & (length > 0)
    w = w[ok] / wn[ok, None]
    # the face (apex, p1, p2) in its order: its normal along n when the apex moves by +w
    sign = np.where((np.cross(p1[ok] - (V2[apex[ok]] + w), p2[ok] - (V2[apex[ok]] + w)) * n[ok]).sum(1) >= 0, 1.0, -1.0)
    V2[apex[ok]] += (SEPARATION * length[ok] * sign)[:, None] * w
    return V2, apex[ok]


def separate_degenerate(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`separate_coincident_vertices`, then :func:`lift_flat_faces` on the result:
    ``(V2, separated, lifted)``."""
    V1, separated = separate_coincident_vertices(V, F)
    V2, lifted = lift_flat_faces(V1, F)
    return V2, separated, lifted


def boundary_loops(F: np.ndarray, topo: EdgeTopology | None = None) -> list[np.ndarray]:
    """Ordered boundary loops of an edge-manifold mesh.

    Returns
    -------
    list of (k,) int64 arrays
        Vertex indices of each loop, in the order of the faces' orientation.
    """
    F = np.asarray(F, dtype=np.int64)
    topo = topo or edge_topology(F)
    bnd = np.nonzero(topo.edge_count == 1)[0]
    if bnd.size == 0:
        return []
    # directed boundary half-edges, oriented as in their face
    ef = topo.edge_faces[bnd]
    fwd = ef[:, 0] >= 0
    src = np.where(fwd, topo.edges[bnd, 0], topo.edges[bnd, 1])
    dst = np.where(fwd, topo.edges[bnd, 1], topo.edges[bnd, 0])
    nxt: dict[int, list[int]] = {}
    for s, d in zip(src.tolist(), dst.tolist()):
        nxt.setdefault(s, []).append(d)
    loops = []
    seen_edges = set()
    for s0, d0 in zip(src.tolist(), dst.tolist()):
        if (s0, d0) in seen_edges:
            continue
        loop = [s0]
        s, d = s0, d0
        while (s, d) not in seen_edges:
            seen_edges.add((s, d))
            if d == s0:
                break
            loop.append(d)
            cands = [x for x in nxt.get(d, []) if (d, x) not in seen_edges]
            if not cands:
                break
            s, d = d, cands[0]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def face_components(F: np.ndarray, topo: EdgeTopology | None = None) -> tuple[int, np.ndarray]:
    """Connected components of faces through shared edges.

    Returns
    -------
    count : int
    labels : (m,) int64
    """
    F = np.asarray(F, dtype=np.int64)
    topo = topo or edge_topology(F)
    inner = np.nonzero((topo.edge_faces[:, 0] >= 0) & (topo.edge_faces[:, 1] >= 0))[0]
    a, b = topo.edge_faces[inner, 0], topo.edge_faces[inner, 1]
    m = F.shape[0]
    adj = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(m, m))
    n, labels = connected_components(adj, directed=False)
    return int(n), labels.astype(np.int64)


def vertex_face_incidence(F: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Vertex-face incidence matrix (n, m), 1 where vertex v is a corner of face t.

    Row v lists the faces around v in increasing order (``indptr`` / ``indices``).
    """
    F = np.asarray(F)
    m = F.shape[0]
    return sp.csr_matrix((np.ones(3 * m), (F.reshape(-1), np.repeat(np.arange(m), 3))), shape=(n_vertices, m))


# ----------------------------------------------------------------------------- normals and bases


def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Face normals (m, 3) float64 of length twice the face area (not normalised)."""
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) float64 of V (n, 3), F (m, 3); zero for unused vertices."""
    fn = face_normals(V, F)
    n = V.shape[0]
    # corner-major order (all first corners, then second, third): the sums come out
    # in the same order as np.add.at over the corners, and bincount is ~10x faster
    idx = np.asarray(F).T.reshape(-1)
    w = np.tile(fn, (3, 1))
    N = np.stack([np.bincount(idx, w[:, k], minlength=n) for k in range(3)], 1)
    ln = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, ln, out=np.zeros_like(N), where=ln > 0)


@dataclass(frozen=True)
class TangentBasis:
    """Per-face orthonormal frames of a triangle mesh.

    An angle theta in face t means the direction cos(theta) x_t + sin(theta) y_t.

    Attributes
    ----------
    x, y, n : (m, 3) float64
        x along the first edge, n the unit normal, y = n x x.
    """

    x: np.ndarray
    y: np.ndarray
    n: np.ndarray

    def to_3d(self, theta: np.ndarray) -> np.ndarray:
        """Unit vectors (m, 3) at angles ``theta`` (m,) in each face's basis."""
        c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
        return c * self.x + s * self.y

    def angle_of(self, d: np.ndarray) -> np.ndarray:
        """Angles (m,) of tangent vectors ``d`` (m, 3) in each face's basis."""
        return np.arctan2((d * self.y).sum(1), (d * self.x).sum(1))


def tangent_basis(V: np.ndarray, F: np.ndarray) -> TangentBasis:
    """The engine's per-face basis: x_t = (b - a) / |b - a|, n_t the unit normal, y_t = n_t x x_t.

    Degenerate faces get a valid orthonormal basis all the same.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    n = np.cross(e1, e2)
    x = _safe_normalize(e1, fallback=np.array([1.0, 0.0, 0.0]))
    nn = np.linalg.norm(n, axis=1)
    bad = ~(nn > 1e-300)
    n = n / np.where(bad, 1.0, nn)[:, None]
    if bad.any():  # any unit vector orthogonal to x
        alt = np.where(np.abs(x[bad, 0:1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
        n[bad] = _safe_normalize(np.cross(x[bad], alt), fallback=np.array([0, 0, 1.0]))
    y = np.cross(n, x)
    return TangentBasis(x=x, y=y, n=n)


def _safe_normalize(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    ln = np.linalg.norm(v, axis=1)
    ok = ln > 1e-300
    out = np.empty_like(v)
    out[ok] = v[ok] / ln[ok, None]
    out[~ok] = fallback
    return out


# ----------------------------------------------------------------------------- the plane (UV)

#: The rotations by k quarter turns, k = 0..3, as (2, 2) integer matrices.
ROT = [
    np.array([[1, 0], [0, 1]]),
    np.array([[0, -1], [1, 0]]),
    np.array([[-1, 0], [0, -1]]),
    np.array([[0, 1], [-1, 0]]),
]


def uv_signed_area(uv: np.ndarray) -> np.ndarray:
    """Signed area (m,) of per-corner UV triangles (m, 3, 2) (positive: counter-clockwise)."""
    a = uv[:, 1] - uv[:, 0]
    b = uv[:, 2] - uv[:, 0]
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


# ----------------------------------------------------------------------------- barycentric points


def carry(frame_V: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Positions (q, 3) of points embedded in a triangle mesh, on one frame.

    Parameters
    ----------
    frame_V : (n, 3) float
        The frame's vertex positions.
    F : (m, 3) int
        Triangles (shared by all frames).
    face : (q,) int
        Triangle of each point.
    bary : (q, 3) float
        Barycentric coordinates in that triangle.
    """
    Vt = np.asarray(frame_V, dtype=np.float64)[np.asarray(F)[face]]  # (q, 3, 3)
    return np.einsum("qi,qij->qj", np.asarray(bary, dtype=np.float64), Vt)


def quads_to_triangles(Q: np.ndarray) -> np.ndarray:
    """Split quads (f, 4) into triangles (2 f, 3) along the 0-2 diagonal."""
    Q = np.asarray(Q, dtype=np.int64)
    return np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])


def point_mesh_distances(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Distance (p,) float64 of each point P (p, 3) to the triangle mesh (V (n, 3), F (m, 3))."""
    import igl

    d2, _, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(P, dtype=np.float64),
        np.ascontiguousarray(V, dtype=np.float64),
        np.ascontiguousarray(F, dtype=np.int64),
    )
    return np.sqrt(np.maximum(np.asarray(d2, dtype=np.float64), 0.0))


def carry_all(frames: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Positions (k, q, 3) of embedded points on all frames (k, n, 3) at once (see :func:`carry`)."""
    frames = np.asarray(frames, dtype=np.float64)
    idx = np.asarray(F)[face]  # (q, 3)
    return np.einsum("qi,kqij->kqj", np.asarray(bary, dtype=np.float64), frames[:, idx])
