"""Discrete connection on a triangle mesh's faces: what cross fields are built on.

For an interior edge e with faces t0 (which traverses e from ``edges[e, 0]`` to
``edges[e, 1]``) and t1, ``kappa[e]`` is the angle that carries t0's tangent basis
onto t1's across e (unfolding the two faces into a plane): a direction at angle
theta in t0 continues as theta + kappa in t1. It is the angle of the shared edge
vector in t1's basis minus its angle in t0's basis.

Vertex indices of a cross field (multiples of 1/4) follow from the angle defects and
the residual rotations across edges; see :func:`vertex_indices`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..geometry import EdgeTopology, TangentBasis, boundary_loops, edge_topology, face_areas, tangent_basis

TWO_PI = 2.0 * np.pi
HALF_PI = 0.5 * np.pi


def wrap_angle(a: np.ndarray, period: float = TWO_PI) -> np.ndarray:
    """Map angles into [-period/2, period/2)."""
    return np.mod(np.asarray(a) + 0.5 * period, period) - 0.5 * period


@dataclass(frozen=True)
class FaceConnection:
    """Everything about (V, F) that cross-field stages share.

    Attributes
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    topo : EdgeTopology
    basis : TangentBasis
    inner : (ei,) int64
        Indices (into ``topo.edges``) of interior edges.
    e_faces : (ei, 2) int64
        (t0, t1) of each interior edge, t0 traversing it forwards.
    kappa : (ei,) float64
        Transport angle from t0 to t1, in [-pi, pi).
    omega : (ei,) float64
        Edge weights of the smoothness energy: 1.5 |e|^2 / (A_t0 + A_t1), a
        resolution-independent discretisation of the Dirichlet energy (sqrt 3 on an
        equilateral mesh), clamped to 20x the median against slivers.
    area : (m,) float64
    angle_defect : (n,) float64
        2 pi minus the corner angles at interior vertices; pi minus them at boundary
        vertices (the discrete geodesic curvature).
    boundary_vertex : (n,) bool
    boundary_faces : (b,) int64
        Faces with at least one boundary edge.
    metric : (m, 2, 2) float64 or None
        ``A = M^(1/2)`` when the connection is of an averaged metric ``M`` (see
        :mod:`core.field.metric`): ``basis`` is then the reference basis mapped by
        ``A`` (metric coordinates by dot products), ``reference_basis`` the original.
    reference_basis : TangentBasis or None
    """

    V: np.ndarray
    F: np.ndarray
    topo: EdgeTopology
    basis: TangentBasis
    inner: np.ndarray
    e_faces: np.ndarray
    kappa: np.ndarray
    omega: np.ndarray
    area: np.ndarray
    angle_defect: np.ndarray
    boundary_vertex: np.ndarray
    boundary_edges: np.ndarray
    metric: np.ndarray | None = None
    reference_basis: TangentBasis | None = None

    @property
    def n_faces(self) -> int:
        return int(self.F.shape[0])

    @property
    def total_area(self) -> float:
        return float(self.area.sum())

    def from_reference_angles(self, theta: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """Angles (k,) given in the reference bases of ``faces`` (default: every face)
        as angles in this connection's bases (the same angles without a metric)."""
        theta = np.asarray(theta, np.float64)
        if self.metric is None:
            return theta.copy()
        A = self.metric if faces is None else self.metric[np.asarray(faces, np.int64)]
        c, s = np.cos(theta), np.sin(theta)
        return np.arctan2(A[:, 1, 0] * c + A[:, 1, 1] * s, A[:, 0, 0] * c + A[:, 0, 1] * s)

    def to_3d(self, theta: np.ndarray) -> np.ndarray:
        """Unit 3D directions (m, 3) of per-face angles (m,) in this connection's bases."""
        theta = np.asarray(theta, np.float64)
        if self.metric is None or self.reference_basis is None:
            return self.basis.to_3d(theta)
        A, b = self.metric, self.reference_basis
        c, s = np.cos(theta), np.sin(theta)
        det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
        # reference coordinates A^-1 (c, s)
        u = (A[:, 1, 1] * c - A[:, 0, 1] * s) / det
        v = (-A[:, 1, 0] * c + A[:, 0, 0] * s) / det
        d = u[:, None] * b.x + v[:, None] * b.y
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)

    def edge_angle(self, edge_ids: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Angle of edge vectors (``edges[e, 1] - edges[e, 0]``) in the bases of ``faces``."""
        ev = self.V[self.topo.edges[edge_ids, 1]] - self.V[self.topo.edges[edge_ids, 0]]
        return np.arctan2((ev * self.basis.y[faces]).sum(1), (ev * self.basis.x[faces]).sum(1))


def edge_weights(len2: np.ndarray, area: np.ndarray, e_faces: np.ndarray) -> np.ndarray:
    """Dirichlet edge weights (ei,) 1.5 |e|^2 / (A_t0 + A_t1) of interior edges (squared
    lengths (ei,), face areas (m,), their faces (ei, 2)), clamped to 20x the median
    against slivers."""
    omega = 1.5 * len2 / np.maximum(area[e_faces[:, 0]] + area[e_faces[:, 1]], 1e-300)
    if omega.size:
        med = np.median(omega)
        omega = np.clip(omega, 1e-3 * med, 20.0 * med)
    return omega


def angle_defects(F: np.ndarray, corners: np.ndarray, boundary_vertex: np.ndarray) -> np.ndarray:
    """2 pi (pi on the boundary) minus the sum of the corner angles (m, 3) at each vertex
    (n,); 0 at vertices no face uses."""
    n = boundary_vertex.shape[0]
    ang = np.zeros(n)
    np.add.at(ang, F.reshape(-1), corners.reshape(-1))
    used = np.zeros(n, dtype=bool)
    used[F.reshape(-1)] = True
    defect = np.where(boundary_vertex, np.pi, TWO_PI) - ang
    defect[~used] = 0.0
    return defect


def face_connection(V: np.ndarray, F: np.ndarray, basis: TangentBasis | None = None) -> FaceConnection:
    """Build the :class:`FaceConnection` of a mesh (arrays are copied, never modified)."""
    V = np.array(V, dtype=np.float64)
    F = np.array(F, dtype=np.int64)
    topo = edge_topology(F)
    basis = basis or tangent_basis(V, F)
    inner = np.nonzero((topo.edge_faces[:, 0] >= 0) & (topo.edge_faces[:, 1] >= 0))[0]
    ef = topo.edge_faces[inner]
    ev = V[topo.edges[inner, 1]] - V[topo.edges[inner, 0]]
    a0 = np.arctan2((ev * basis.y[ef[:, 0]]).sum(1), (ev * basis.x[ef[:, 0]]).sum(1))
    a1 = np.arctan2((ev * basis.y[ef[:, 1]]).sum(1), (ev * basis.x[ef[:, 1]]).sum(1))
    kappa = wrap_angle(a1 - a0)
    area = face_areas(V, F)
    omega = edge_weights((ev * ev).sum(1), area, ef)
    corners = np.zeros((F.shape[0], 3))
    for k in range(3):
        a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        b = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        corners[:, k] = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), (a * b).sum(1))
    n = V.shape[0]
    bnd_e = np.nonzero(topo.edge_count == 1)[0]
    bv = np.zeros(n, dtype=bool)
    bv[topo.edges[bnd_e].reshape(-1)] = True
    defect = angle_defects(F, corners, bv)
    return FaceConnection(
        V=V,
        F=F,
        topo=topo,
        basis=basis,
        inner=inner,
        e_faces=ef,
        kappa=kappa,
        omega=omega,
        area=area,
        angle_defect=defect,
        boundary_vertex=bv,
        boundary_edges=bnd_e,
    )


def dual_graph(conn: FaceConnection) -> tuple[sp.csr_matrix, int, np.ndarray]:
    """The faces' adjacency through interior edges.

    Returns
    -------
    g : (m, m) csr_matrix
        Symmetric; entry (t0, t1) holds the interior edge's position (``conn.inner``
        order) plus one.
    n_components : int
    labels : (m,) int
        Component of each face.
    """

    m = conn.n_faces
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    eid = np.arange(t0.size)
    g = sp.csr_matrix(
        (np.concatenate([eid, eid]) + 1, (np.concatenate([t0, t1]), np.concatenate([t1, t0]))), shape=(m, m)
    )
    n, labels = connected_components(g, directed=False)
    return g, int(n), labels


def period_jumps(conn: FaceConnection, theta: np.ndarray) -> np.ndarray:
    """Principal matching: p[e] = round((theta_t1 - theta_t0 - kappa) / (pi/2)), (ei,) int64."""
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    return np.rint((theta[t1] - theta[t0] - conn.kappa) / HALF_PI).astype(np.int64)


def edge_residual(conn: FaceConnection, theta: np.ndarray, p: np.ndarray) -> np.ndarray:
    """r[e] = theta_t1 - theta_t0 - kappa - p pi/2 (the field's turn across e)."""
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    return theta[t1] - theta[t0] - conn.kappa - p * HALF_PI


def boundary_edge_angles(conn: FaceConnection) -> tuple[np.ndarray, np.ndarray]:
    """Faces and angles (in their basis) of boundary edges, oriented as their face.

    Returns
    -------
    faces : (b,) int64
    angle : (b,) float64
    """
    be = conn.boundary_edges
    ef = conn.topo.edge_faces[be]
    fwd = ef[:, 0] >= 0
    faces = np.where(fwd, ef[:, 0], ef[:, 1])
    ang = conn.edge_angle(be, faces)
    ang = np.where(fwd, ang, wrap_angle(ang + np.pi))
    return faces, ang


def boundary_tangent_angles(
    conn: FaceConnection, reach: int = 2, return_jagged: bool = False
) -> tuple[np.ndarray, ...]:
    """Faces of boundary edges and the direction the field should align with there.

    On jagged (zig-zag) stretches, as scans and cut-outs have, an edge's direction
    is replaced by the chord over ``reach`` edges on each side along its loop
    (projected on the face's plane), so the field follows the boundary's course
    rather than each zig or zag. An edge is in a zig-zag when the boundary turns by
    more than 20 degrees at both its ends, in opposite senses; corners (turns of
    one sense) and smooth stretches keep the edge's own direction.

    Returns
    -------
    faces : (b,) int64
    angle : (b,) float64
    jagged : (b,) bool
        Only with ``return_jagged``: edges in a zig-zag stretch.
    """
    faces, edge_ang = boundary_edge_angles(conn)
    if reach <= 0:
        return (faces, edge_ang, np.zeros(faces.size, bool)) if return_jagged else (faces, edge_ang)
    be = conn.topo.edges[conn.boundary_edges]
    ef = conn.topo.edge_faces[conn.boundary_edges]
    fwd = ef[:, 0] >= 0
    src = np.where(fwd, be[:, 0], be[:, 1])
    pos_of = {}
    for loop in boundary_loops(conn.F, conn.topo):
        k = len(loop)
        for j, v in enumerate(loop.tolist()):
            pos_of[v] = (loop, j, k)
    turn = conn.angle_defect  # boundary vertices: signed turning of the boundary
    limit = np.radians(20.0)
    tangent = np.empty((faces.size, 3))
    jag = np.zeros(faces.size, bool)
    for i, v in enumerate(src.tolist()):
        loop, j, k = pos_of[v]
        w = loop[(j + 1) % k]
        ta, tb = turn[v], turn[w]
        jag[i] = abs(ta) > limit and abs(tb) > limit and ta * tb < 0
        if jag[i]:
            r = min(reach, max((k - 1) // 2, 0))
            tangent[i] = conn.V[loop[(j + 1 + r) % k]] - conn.V[loop[(j - r) % k]]
    ang = edge_ang.copy()
    if jag.any():
        x, y = conn.basis.x[faces[jag]], conn.basis.y[faces[jag]]
        t = tangent[jag]
        a2 = np.arctan2((t * y).sum(1), (t * x).sum(1))
        ok = np.isfinite(a2) & (np.linalg.norm(t, axis=1) > 0)
        sub = ang[jag]
        sub[ok] = a2[ok]
        ang[jag] = sub
    return (faces, ang, jag) if return_jagged else (faces, ang)


def vertex_indices(
    conn: FaceConnection, theta: np.ndarray, p: np.ndarray | None = None, boundary_tangent: np.ndarray | None = None
) -> np.ndarray:
    """Index of a cross field at every vertex, in quarter turns (int64, (n,)).

    ``+1`` is a valence-3 singularity (index +1/4), ``-1`` a valence-5 one.

    For an interior vertex, the index is (angle defect + sum of the residual turns r
    of the field across the edges around it, counter-clockwise) / (2 pi). At a
    boundary vertex the defect is the geodesic curvature and the field's angle to the
    two boundary edges closes the sum (so that boundary-aligned corners of a square
    get +1/4). The indices sum to the Euler characteristic (Poincare-Hopf).

    Parameters
    ----------
    conn : FaceConnection
    theta : (m,) float
        Field angles.
    p : (ei,) int, optional
        Period jumps of interior edges; default: the principal matching.
    boundary_tangent : (b,) float, optional
        Boundary direction per boundary edge (as from :func:`boundary_tangent_angles`)
        to measure boundary vertices against instead of the edges themselves: on a
        jagged boundary every zig-zag is otherwise a "corner". The indices stay
        multiples of 1/4 and their sum is unchanged.
    """
    if p is None:
        p = period_jumps(conn, theta)
    n = conn.V.shape[0]
    total = conn.angle_defect + _vertex_turn(conn, theta, p)
    if conn.boundary_edges.size:
        faces, ang = boundary_edge_angles(conn)
        # field angle relative to each boundary edge, mod pi/2, in [-pi/4, pi/4)
        gamma = wrap_angle(theta[faces] - ang, HALF_PI)
        if boundary_tangent is not None:
            # measured against the tangent, plus the tangent's angle to the edge
            delta = wrap_angle(np.asarray(boundary_tangent) - ang)
            gamma = wrap_angle(theta[faces] - boundary_tangent, HALF_PI) + delta
        be = conn.topo.edges[conn.boundary_edges]
        ef = conn.topo.edge_faces[conn.boundary_edges]
        fwd = ef[:, 0] >= 0
        src = np.where(fwd, be[:, 0], be[:, 1])
        dst = np.where(fwd, be[:, 1], be[:, 0])
        # walking the boundary (interior on the left): the edge leaving v and the one entering v
        total += np.bincount(src, weights=gamma, minlength=n) - np.bincount(dst, weights=gamma, minlength=n)
    q = total / HALF_PI
    return np.rint(q).astype(np.int64)


def _vertex_turn(conn: FaceConnection, theta: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Sum (n,) of the field's residual turns across the interior edges around each vertex,
    counter-clockwise. t0 traverses e from edges[:,0] to edges[:,1], so around edges[:,1]
    the crossing goes t0 -> t1 and around edges[:,0] it goes t1 -> t0."""
    r = edge_residual(conn, theta, p)
    edges = conn.topo.edges[conn.inner]
    n = conn.V.shape[0]
    return np.bincount(edges[:, 1], weights=r, minlength=n) - np.bincount(edges[:, 0], weights=r, minlength=n)
