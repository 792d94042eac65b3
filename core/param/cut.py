"""Combing a cross field and cutting the mesh into a disk along a seam graph.

The parametrization needs (1) per-face frames that agree across every edge except
seams, and (2) a cut through all singularities (and through handles and to every
boundary loop) that turns each component into a topological disk.

* Combing: a breadth-first tree of the dual graph; each face's cross is turned by a
  multiple of pi/2 so that the period jump vanishes on every tree edge.
* Cut graph: the primal edges the dual tree does not cross, pruned of dangling
  branches that end at a regular interior vertex. What remains joins the
  singularities, the boundary loops and the handles' cycles. Across every other
  edge the combed jump is a multiple of 4 (a full turn: the same frame), because
  the indices of the pruned vertices are 0.
* Seam arcs: maximal paths of cut edges between nodes (singular vertices, boundary
  vertices and branch vertices of the cut). Along an arc the transition between its
  two sides is one rotation by a multiple of 90 degrees and one translation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

from ..errors import StageError
from ..field.connection import FaceConnection, dual_graph


@dataclass(frozen=True)
class CutMesh:
    """A mesh cut into disks, with the combed field on it.

    Attributes
    ----------
    theta : (m,) float64
        Combed field angles (tangent basis of each face).
    jump : (ei,) int64
        Combed period jumps of the interior edges (``conn.inner`` order); 0 mod 4
        on every non-seam edge.
    cut_edge : (ei,) bool
        Interior edges on the cut (seams).
    Fc : (m, 3) int64
        Cut-mesh vertex of each corner.
    vertex_of : (nc,) int64
        Original vertex of each cut-mesh vertex.
    arcs : list of SeamArc
    singular : (s,) int64
        Singular vertices (original indices).
    node : (n,) bool
        Vertices where seam arcs end.
    """

    theta: np.ndarray
    jump: np.ndarray
    cut_edge: np.ndarray
    Fc: np.ndarray
    vertex_of: np.ndarray
    arcs: list
    singular: np.ndarray
    node: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertex_of.size)


@dataclass(frozen=True)
class SeamArc:
    """One seam arc: a path of cut edges with one transition function.

    Walking the arc from ``vertices[0]`` to ``vertices[-1]``, ``left`` copies are
    the cut-mesh vertices on the left side, ``right`` those on the right, and
    uv(right) = R^rotation uv(left) + translation, R the rotation by +90 degrees.

    Attributes
    ----------
    vertices : (k + 1,) int64
        Original vertices along the arc.
    edges : (k,) int64
        Positions (``conn.inner`` order) of its interior edges.
    left, right : (k + 1,) int64
        Cut-mesh vertices on either side.
    rotation : int
        In 0..3.
    """

    vertices: np.ndarray
    edges: np.ndarray
    left: np.ndarray
    right: np.ndarray
    rotation: int


def comb(conn: FaceConnection, theta: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Comb a field along a dual BFS tree.

    Returns
    -------
    theta : (m,) float64
        theta + c pi/2 with integer c per face.
    jump : (ei,) int64
        Combed period jumps: 0 on tree edges.
    tree_edge : (ei,) bool
    """
    m = conn.n_faces
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    g, ncomp, labels = dual_graph(conn)
    c = np.zeros(m, np.int64)
    tree_edge = np.zeros(t0.size, bool)
    seen = np.zeros(m, bool)
    for comp in range(ncomp):
        root = int(np.nonzero(labels == comp)[0][0])
        order, pred = breadth_first_order(g, root, directed=False, return_predecessors=True)
        child = order[1:]
        seen[order] = True
        if child.size == 0:  # a component of one triangle has no tree edge
            continue
        par = pred[child]
        e = np.asarray(g[par, child]).ravel().astype(np.int64) - 1
        tree_edge[e] = True
        # p' = p + c[t1] - c[t0] must vanish on tree edges: resolve in BFS order
        sign_par_is_t0 = t0[e] == par
        for ch, pa, ee, s0 in zip(child.tolist(), par.tolist(), e.tolist(), sign_par_is_t0.tolist()):
            c[ch] = c[pa] - p[ee] if s0 else c[pa] + p[ee]
        seen[order] = True
    jump = p + c[t1] - c[t0]
    return theta + c * (0.5 * np.pi), jump.astype(np.int64), tree_edge


def cut_graph(conn: FaceConnection, tree_edge: np.ndarray, singular: np.ndarray) -> np.ndarray:
    """Interior edges of the cut: complement of the dual tree, pruned of dangling branches.

    Returns
    -------
    cut : (ei,) bool
    """
    n = conn.V.shape[0]
    edges = conn.topo.edges[conn.inner]
    cut = ~tree_edge
    keep = np.zeros(n, bool)
    keep[singular] = True
    keep |= conn.boundary_vertex
    deg = np.bincount(edges[cut].reshape(-1), minlength=n)
    # incidence lists of candidate edges
    cand = np.nonzero(cut)[0]
    inc: dict[int, list[int]] = {}
    for e in cand.tolist():
        a, b = int(edges[e, 0]), int(edges[e, 1])
        inc.setdefault(a, []).append(e)
        inc.setdefault(b, []).append(e)
    stack = [v for v in inc if deg[v] == 1 and not keep[v]]
    while stack:
        v = stack.pop()
        if deg[v] != 1 or keep[v]:
            continue
        for e in inc[v]:
            if cut[e]:
                cut[e] = False
                a, b = int(edges[e, 0]), int(edges[e, 1])
                w = b if a == v else a
                deg[v] -= 1
                deg[w] -= 1
                if deg[w] == 1 and not keep[w]:
                    stack.append(w)
                break
    return cut


def cut_mesh(conn: FaceConnection, theta: np.ndarray, p: np.ndarray, singular: np.ndarray) -> CutMesh:
    """Comb the field, cut the mesh into disks and split the seam vertices.

    Parameters
    ----------
    conn : FaceConnection
    theta : (m,) float
        Field angles.
    p : (ei,) int
        Period jumps of the interior edges, consistent with ``theta``.
    singular : (s,) int
        Singular vertices of the field (interior and boundary).
    """
    F = conn.F
    m = F.shape[0]
    theta_c, jump, tree = comb(conn, theta, p)
    cut = cut_graph(conn, tree, singular)
    bad = (~cut) & (np.mod(jump, 4) != 0)
    if bad.any():
        raise StageError(
            "cut",
            f"{int(bad.sum())} edge(s) off the cut still have a mismatch; the field's period "
            "jumps are inconsistent with its singularities",
        )
    # corners of one vertex are the same cut vertex when their faces share a non-cut edge at it
    edges = conn.topo.edges[conn.inner]
    keep = np.nonzero(~cut)[0]
    t0, t1 = conn.e_faces[keep, 0], conn.e_faces[keep, 1]

    def corner(faces, verts):
        return 3 * faces + np.argmax(F[faces] == verts[:, None], axis=1)

    a = np.concatenate([corner(t0, edges[keep, 0]), corner(t0, edges[keep, 1])])
    b = np.concatenate([corner(t1, edges[keep, 0]), corner(t1, edges[keep, 1])])
    g = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(3 * m, 3 * m))
    _, lab = connected_components(g, directed=False)
    uniq, Fc_flat = np.unique(lab, return_inverse=True)
    Fc = Fc_flat.reshape(m, 3).astype(np.int64)
    vertex_of = np.zeros(uniq.size, np.int64)
    vertex_of[Fc_flat] = F.reshape(-1)
    arcs, node = _seam_arcs(conn, cut, jump, Fc, singular)
    return CutMesh(
        theta=theta_c,
        jump=jump,
        cut_edge=cut,
        Fc=Fc,
        vertex_of=vertex_of,
        arcs=arcs,
        singular=np.asarray(singular, np.int64),
        node=node,
    )


def _seam_arcs(conn, cut, jump, Fc, singular):
    F = conn.F
    n = conn.V.shape[0]
    edges = conn.topo.edges[conn.inner]
    ce = np.nonzero(cut)[0]
    deg = np.bincount(edges[ce].reshape(-1), minlength=n)
    node = np.zeros(n, bool)
    node[singular] = True
    node |= conn.boundary_vertex & (deg > 0)
    node |= (deg > 0) & (deg != 2)
    inc: dict[int, list[int]] = {}
    for e in ce.tolist():
        inc.setdefault(int(edges[e, 0]), []).append(e)
        inc.setdefault(int(edges[e, 1]), []).append(e)
    used = np.zeros(edges.shape[0], bool)

    def copy_at(face, v):
        return int(Fc[face, int(np.argmax(F[face] == v))])

    def walk(start, e0):
        verts, es = [start], []
        v, e = start, e0
        while True:
            used[e] = True
            a, b = int(edges[e, 0]), int(edges[e, 1])
            w = b if a == v else a
            es.append(e)
            verts.append(w)
            if node[w] or w == start:
                break
            nxt = [x for x in inc[w] if not used[x]]
            if not nxt:
                break
            v, e = w, nxt[0]
        return verts, es

    paths = []
    for v in np.nonzero(node)[0].tolist():
        for e in inc.get(v, []):
            if not used[e]:
                paths.append(walk(v, e))
    # closed loops without any node (a handle's cycle with no singularity on it)
    for e in ce.tolist():
        if not used[e]:
            v = int(edges[e, 0])
            node[v] = True
            paths.append(walk(v, e))
    arcs = []
    t0s, t1s = conn.e_faces[:, 0], conn.e_faces[:, 1]
    for verts, es in paths:
        left, right = [], []
        rot = None
        for i, e in enumerate(es):
            a, b = verts[i], verts[i + 1]
            # the face that traverses a -> b has the arc on its left... i.e. it is the left face
            fwd = int(edges[e, 0]) == a
            tl, tr = (t0s[e], t1s[e]) if fwd else (t1s[e], t0s[e])
            pj = jump[e] if fwd else -jump[e]
            r = int(np.mod(-pj, 4))
            if rot is None:
                rot = r
            elif r != rot:
                raise StageError("cut", "the rotation of a seam changes along one arc")
            if i == 0:
                left.append(copy_at(tl, a))
                right.append(copy_at(tr, a))
            left.append(copy_at(tl, b))
            right.append(copy_at(tr, b))
        arcs.append(
            SeamArc(
                vertices=np.array(verts, np.int64),
                edges=np.array(es, np.int64),
                left=np.array(left, np.int64),
                right=np.array(right, np.int64),
                rotation=int(rot),
            )
        )
    return arcs, node


def seam_adjacency(cut: CutMesh) -> dict[int, list]:
    """Seam neighbours of each cut-mesh vertex: copy -> [(other copy, rotation, arc,
    forward)], with uv[right] = R^rotation uv[left] + T[arc] when ``forward`` (the
    copy is the arc's left side). Dead ends (left == right) are left out."""
    adj: dict[int, list] = {}
    for ai, arc in enumerate(cut.arcs):
        for L, Rc in zip(arc.left.tolist(), arc.right.tolist()):
            if L != Rc:
                adj.setdefault(L, []).append((Rc, arc.rotation, ai, True))
                adj.setdefault(Rc, []).append((L, arc.rotation, ai, False))
    return adj
