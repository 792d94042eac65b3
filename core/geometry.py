"""Mesh topology and validity checks: edges, boundaries, components, genus.

All functions take arrays and return new arrays; inputs are never modified.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .errors import InputWarning, MeshValidationError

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
    nxt = {}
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


@dataclass(frozen=True)
class MeshInfo:
    """Description of a mesh's topology and geometry (see :func:`describe_mesh`)."""

    n_vertices: int
    n_faces: int
    n_edges: int
    n_components: int
    boundary_loop_lengths: tuple[int, ...]
    euler_characteristic: int
    genus: tuple[int, ...]
    bbox_min: tuple[float, float, float]
    bbox_max: tuple[float, float, float]
    n_degenerate_faces: int
    n_unreferenced_vertices: int
    warnings: tuple[str, ...] = field(default=())

    @property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(np.subtract(self.bbox_max, self.bbox_min)))


def check_mesh(V: np.ndarray, F: np.ndarray, path: str | Path | None = None, frame: int | None = None,
               *, emit_warnings: bool = True) -> MeshInfo:
    """Validate a reference mesh and describe it.

    Errors (raised as :class:`MeshValidationError` naming the file and frame): NaN or
    infinite coordinates, faces that repeat a vertex, non-manifold edges, faces with
    inconsistent orientation, non-manifold vertices. Warnings (returned and, when
    ``emit_warnings``, issued as :class:`InputWarning`): degenerate faces and
    unreferenced vertices.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    path, frame : optional
        Named in messages.

    Returns
    -------
    MeshInfo
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshValidationError(f"vertex array has shape {V.shape}, expected (n, 3)", path, frame)
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshValidationError(f"face array has shape {F.shape}, expected (m, 3)", path, frame)
    check_finite(V, path, frame)
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    if rep.any():
        idx = np.nonzero(rep)[0]
        raise MeshValidationError(
            f"{idx.size} face(s) repeat a vertex (first: {_first(idx)}); such faces are not triangles", path, frame)
    topo = edge_topology(F)
    nm = np.nonzero(topo.edge_count > 2)[0]
    if nm.size:
        pairs = ", ".join(f"({a}, {b})" for a, b in topo.edges[nm[:5]].tolist())
        raise MeshValidationError(
            f"{nm.size} non-manifold edge(s) shared by more than two faces (first: {pairs})", path, frame)
    # two faces on one edge must traverse it in opposite directions
    bad_orient = np.nonzero((topo.edge_count == 2) & ((topo.edge_faces[:, 0] < 0) | (topo.edge_faces[:, 1] < 0)))[0]
    if bad_orient.size:
        pairs = ", ".join(f"({a}, {b})" for a, b in topo.edges[bad_orient[:5]].tolist())
        raise MeshValidationError(
            f"{bad_orient.size} edge(s) where the two faces are oriented inconsistently (first: {pairs}); "
            "orient the mesh consistently before loading", path, frame)
    used = np.zeros(V.shape[0], dtype=bool)
    used[F.reshape(-1)] = True
    vm = _nonmanifold_vertices(F, topo, used)
    if vm.size:
        raise MeshValidationError(
            f"{vm.size} non-manifold vertex(ices) where separate fans of faces meet (first: {_first(vm)})",
            path, frame)
    warns = []
    deg = degenerate_faces(V, F)
    if deg.any():
        idx = np.nonzero(deg)[0]
        warns.append(f"{idx.size} degenerate (zero-area) face(s) (first: {_first(idx)}); they get zero weight")
    unref = np.nonzero(~used)[0]
    if unref.size:
        warns.append(f"{unref.size} unreferenced vertex(ices) (first: {_first(unref)}); they are ignored")
    where = ", ".join(x for x in (None if path is None else str(path), None if frame is None else f"frame {frame}") if x)
    if emit_warnings:
        for w in warns:
            warnings.warn(f"{where}: {w}" if where else w, InputWarning, stacklevel=2)
    ncomp, labels = face_components(F, topo)
    loops = boundary_loops(F, topo)
    chi = int(used.sum()) - topo.edges.shape[0] + F.shape[0]
    genus = _genus_per_component(F, topo, labels, ncomp, loops)
    ref = V[used]
    return MeshInfo(
        n_vertices=int(V.shape[0]), n_faces=int(F.shape[0]), n_edges=int(topo.edges.shape[0]),
        n_components=ncomp, boundary_loop_lengths=tuple(int(len(l)) for l in loops),
        euler_characteristic=chi, genus=genus,
        bbox_min=tuple(float(x) for x in ref.min(0)), bbox_max=tuple(float(x) for x in ref.max(0)),
        n_degenerate_faces=int(deg.sum()), n_unreferenced_vertices=int(unref.size), warnings=tuple(warns))


def check_finite(V: np.ndarray, path=None, frame=None) -> None:
    """Raise :class:`MeshValidationError` if ``V`` has NaN or infinite entries."""
    bad = ~np.isfinite(V)
    if bad.any():
        rows = np.nonzero(bad.any(axis=1))[0]
        raise MeshValidationError(
            f"{rows.size} vertex(ices) with NaN or infinite coordinates (first: {_first(rows)})", path, frame)


def _first(idx: np.ndarray, k: int = 5) -> str:
    s = ", ".join(str(int(i)) for i in idx[:k])
    return s + (", ..." if idx.size > k else "")


def _nonmanifold_vertices(F: np.ndarray, topo: EdgeTopology, used: np.ndarray) -> np.ndarray:
    """Vertices whose incident faces form more than one fan (edge-connected around it)."""
    m = F.shape[0]
    n = used.shape[0]
    # corners (face, vertex); two corners of one vertex are linked when their faces
    # share an edge incident to that vertex
    inner = np.nonzero((topo.edge_faces[:, 0] >= 0) & (topo.edge_faces[:, 1] >= 0))[0]
    fa, fb = topo.edge_faces[inner, 0], topo.edge_faces[inner, 1]
    corner_v = F.reshape(-1)

    def corner_of(faces, verts):
        cols = np.argmax(F[faces] == verts[:, None], axis=1)
        return 3 * faces + cols
    links = []
    for end in (0, 1):
        v = topo.edges[inner, end]
        links.append((corner_of(fa, v), corner_of(fb, v)))
    a = np.concatenate([l[0] for l in links])
    b = np.concatenate([l[1] for l in links])
    g = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(3 * m, 3 * m))
    _, lab = connected_components(g, directed=False)
    # number of fans per vertex = distinct corner components among its corners
    pairs = np.unique(np.stack([corner_v, lab], axis=1), axis=0)
    fans = np.bincount(pairs[:, 0], minlength=n)
    return np.nonzero(fans > 1)[0]


def _genus_per_component(F, topo, labels, ncomp, loops) -> tuple[int, ...]:
    out = []
    edge_comp = labels[np.maximum(topo.edge_faces[:, 0], topo.edge_faces[:, 1])]
    loop_comp = np.zeros(ncomp, dtype=np.int64)
    vert_face = np.full(int(F.max()) + 1, -1, dtype=np.int64)
    vert_face[F.reshape(-1)] = np.repeat(np.arange(F.shape[0]), 3)
    for l in loops:
        loop_comp[labels[vert_face[l[0]]]] += 1
    for c in range(ncomp):
        fc = labels == c
        nv = np.unique(F[fc]).size
        ne = int((edge_comp == c).sum())
        chi = nv - ne + int(fc.sum())
        out.append(int((2 - chi - loop_comp[c]) // 2))
    return tuple(out)
