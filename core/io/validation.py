"""Validity checks of input meshes: NaN, repeated vertices, non-manifold edges and
vertices, orientation; a description of their topology (components, genus, boundaries).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputWarning, MeshValidationError
from ..geometry import boundary_loops, degenerate_faces, edge_topology, face_components
from .repair import corner_fans, is_orientable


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


def check_mesh(
    V: np.ndarray,
    F: np.ndarray,
    path: str | Path | None = None,
    frame: int | None = None,
    *,
    emit_warnings: bool = True,
) -> MeshInfo:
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
            f"{idx.size} face(s) repeat a vertex (first: {_first(idx)}); such faces are not triangles", path, frame
        )
    topo = edge_topology(F)
    nm = np.nonzero(topo.edge_count > 2)[0]
    if nm.size:
        pairs = ", ".join(f"({a}, {b})" for a, b in topo.edges[nm[:5]].tolist())
        raise MeshValidationError(
            f"{nm.size} non-manifold edge(s) shared by more than two faces (first: {pairs})", path, frame
        )
    # two faces on one edge must traverse it in opposite directions
    bad_orient = np.nonzero((topo.edge_count == 2) & ((topo.edge_faces[:, 0] < 0) | (topo.edge_faces[:, 1] < 0)))[0]
    if bad_orient.size:
        pairs = ", ".join(f"({a}, {b})" for a, b in topo.edges[bad_orient[:5]].tolist())
        if not is_orientable(F, V.shape[0]):
            raise MeshValidationError(
                "the surface is not orientable (a Moebius band's twist): no orientation of its "
                f"faces agrees along every edge ({bad_orient.size} edge(s) disagree, first: {pairs}), "
                "and the quads' cross field needs one; cut the surface open across the twist before loading",
                path,
                frame,
            )
        raise MeshValidationError(
            f"{bad_orient.size} edge(s) where the two faces are oriented inconsistently (first: {pairs}); "
            "orient the mesh consistently before loading",
            path,
            frame,
        )
    used = np.zeros(V.shape[0], dtype=bool)
    used[F.reshape(-1)] = True
    vm = _nonmanifold_vertices(F, used)
    if vm.size:
        raise MeshValidationError(
            f"{vm.size} non-manifold vertex(ices) where separate fans of faces meet (first: {_first(vm)})", path, frame
        )
    warns = []
    deg = degenerate_faces(V, F)
    if deg.any():
        idx = np.nonzero(deg)[0]
        warns.append(f"{idx.size} degenerate (zero-area) face(s) (first: {_first(idx)}); they get zero weight")
    unref = np.nonzero(~used)[0]
    if unref.size:
        warns.append(f"{unref.size} unreferenced vertex(ices) (first: {_first(unref)}); they are ignored")
    where = ", ".join(
        x for x in (None if path is None else str(path), None if frame is None else f"frame {frame}") if x
    )
    if emit_warnings:
        for w in warns:
            warnings.warn(f"{where}: {w}" if where else w, InputWarning, stacklevel=2)
    ncomp, labels = face_components(F, topo)
    loops = boundary_loops(F, topo)
    chi = int(used.sum()) - topo.edges.shape[0] + F.shape[0]
    genus = _genus_per_component(F, topo, labels, ncomp, loops)
    ref = V[used]
    return MeshInfo(
        n_vertices=int(V.shape[0]),
        n_faces=int(F.shape[0]),
        n_edges=int(topo.edges.shape[0]),
        n_components=ncomp,
        boundary_loop_lengths=tuple(int(len(l)) for l in loops),
        euler_characteristic=chi,
        genus=genus,
        bbox_min=_point(ref.min(0)),
        bbox_max=_point(ref.max(0)),
        n_degenerate_faces=int(deg.sum()),
        n_unreferenced_vertices=int(unref.size),
        warnings=tuple(warns),
    )


def check_finite(V: np.ndarray, path: str | Path | None = None, frame: int | None = None) -> None:
    """Raise :class:`MeshValidationError` if ``V`` has NaN or infinite entries."""
    bad = ~np.isfinite(V)
    if bad.any():
        rows = np.nonzero(bad.any(axis=1))[0]
        raise MeshValidationError(
            f"{rows.size} vertex(ices) with NaN or infinite coordinates (first: {_first(rows)})", path, frame
        )


def _point(p: np.ndarray) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2])


def _first(idx: np.ndarray, k: int = 5) -> str:
    s = ", ".join(str(int(i)) for i in idx[:k])
    return s + (", ..." if idx.size > k else "")


def _nonmanifold_vertices(F: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Vertices whose incident faces form more than one fan (edge-connected around it)."""
    n = used.shape[0]
    fan = corner_fans(F, n)
    # number of fans per vertex = distinct fans among its corners
    pairs = np.unique(np.stack([F.reshape(-1), fan], axis=1), axis=0)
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
