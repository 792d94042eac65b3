"""Repairs of an input's connectivity that keep every frame's geometry.

Scans and exports often carry two defects that the method cannot work with but that
have one obvious fix, the same on every frame:

- faces oriented inconsistently with their neighbours (a face whose vertex order
  was reversed): re-oriented to agree with the others of their component (the
  orientation most of its faces have);
- non-manifold vertices, where two or more fans of faces meet at one vertex (two
  parts touching at a point, a bow tie): split into one vertex per fan, each copy
  following the original vertex on every frame;
- faces that repeat a vertex (a line or a point on every frame) and faces that repeat
  another face's three vertices (a face written twice, which makes its edges seem to
  have three or four faces): removed;
- edges shared by more than two faces (a fin on a surface, two parts sharing an edge):
  on such an edge, two faces of one surface stay joined, the surface found with those
  edges cut; the other faces get vertices of their own there (the fans split as above),
  so the edge becomes a boundary of their part.

Non-orientable components, and edges whose faces the split cannot part, have no such
fix; they are left to :func:`~core.io.validation.check_mesh`, which names them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components


@dataclass(frozen=True)
class TopologyRepair:
    """A repaired connectivity.

    Attributes
    ----------
    faces : (m2, 3) int64
        The faces kept, re-oriented and on the split vertices.
    vertex_map : (n2,) int64
        The input vertex each vertex of ``faces`` stands for (n2 >= n).
    reoriented : int
        Faces whose vertex order was reversed.
    split : int
        Input vertices split (each into one vertex per fan of faces around it).
    kept : (m2,) int64
        The input face each face of ``faces`` is (m2 <= m).
    degenerate : int
        Faces removed for repeating a vertex.
    duplicates : int
        Faces removed for repeating an earlier face's vertices.
    crowded : int
        Edges of more than two faces parted (on each, the faces beyond two of one surface
        given vertices of their own).
    """

    faces: np.ndarray
    vertex_map: np.ndarray
    reoriented: int
    split: int
    kept: np.ndarray
    degenerate: int = 0
    duplicates: int = 0
    crowded: int = 0

    def describe(self) -> str:
        """The repair in words (empty when nothing was changed)."""
        parts = []
        if self.degenerate:
            parts.append(f"{self.degenerate} face(s) repeating a vertex removed")
        if self.duplicates:
            parts.append(f"{self.duplicates} face(s) repeating another face's vertices removed")
        if self.reoriented:
            parts.append(f"{self.reoriented} face(s) re-oriented to agree with their neighbours")
        if self.crowded:
            parts.append(
                f"{self.crowded} edge(s) shared by more than two faces parted (two faces of one surface stay "
                "joined there, the others get vertices of their own)"
            )
        if self.split:
            added = self.vertex_map.size - int(self.vertex_map.max(initial=-1)) - 1
            parts.append(
                f"{self.split} non-manifold vertex(ices) where separate fans of faces meet split into one "
                f"vertex per fan ({added} added)"
            )
        return "; ".join(parts)


def repair_topology(F: np.ndarray, n_vertices: int) -> TopologyRepair | None:
    """Remove degenerate and repeated faces, re-orient inconsistent faces, part edges
    of more than two faces and split non-manifold vertices.

    Parameters
    ----------
    F : (m, 3) int
        Triangles on vertices ``0 .. n_vertices - 1``.
    n_vertices : int

    Returns
    -------
    TopologyRepair or None
        None when there is nothing to repair, or nothing this module can repair
        (non-orientable components, an edge of more than two faces that the split
        leaves so, no face left): :func:`~core.io.validation.check_mesh` reports those
        (with the degenerate and repeated faces removed, when there were any).
    """
    F0 = np.asarray(F, np.int64)
    if F0.shape[0] == 0 or F0.min() < 0 or F0.max() >= n_vertices:
        return None
    kept, degenerate, duplicates = _distinct_faces(F0)
    F = F0[kept]
    m = F.shape[0]
    if m == 0:
        return None
    # where the rest cannot be repaired, the faces removed stay removed, so that the
    # validation names what is left (not a face that repeats a vertex)
    removed_only = (
        TopologyRepair(F, np.arange(n_vertices, dtype=np.int64), 0, 0, kept, degenerate, duplicates)
        if degenerate or duplicates
        else None
    )
    h1, h2, crowded = _two_face_edges(F, n_vertices)
    # edges of two faces: the faces disagree when both traverse it the same way
    f1, f2 = h1 // 3, h2 // 3
    same_way = F.reshape(-1)[h1] == F.reshape(-1)[h2]
    flip: np.ndarray | None = np.zeros(m, bool)
    if same_way.any():
        flip = _orientation_flips(m, f1, f2, same_way)
        if flip is None:
            return removed_only
    assert flip is not None
    reoriented = int(flip.sum())
    F2 = F.copy()
    F2[flip] = F2[flip][:, [0, 2, 1]]
    if reoriented:
        # reversed faces have their half-edges renumbered: pair them again
        h1, h2, crowded = _two_face_edges(F2, n_vertices)
    g1, g2 = _joined_on_crowded(F2, h1, h2, crowded)
    vertex_map, F2, split = _split_fans(F2, n_vertices, (np.concatenate([h1, g1]), np.concatenate([h2, g2])))
    if not (reoriented or split or degenerate or duplicates):
        return None
    if crowded and _edge_pairs(F2, vertex_map.size) is None:
        return removed_only
    return TopologyRepair(F2, vertex_map, reoriented, split, kept, degenerate, duplicates, len(crowded))


def _distinct_faces(F: np.ndarray) -> tuple[np.ndarray, int, int]:
    """(kept, degenerate, duplicates): the faces of F (m, 3) with three distinct
    vertices, each vertex set once (its first face, whatever the order), and how many
    faces each rule removed."""
    ok = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
    idx = np.nonzero(ok)[0]
    _, first = np.unique(np.sort(F[idx], axis=1), axis=0, return_index=True)
    kept = idx[np.sort(first)]
    return kept, int(F.shape[0] - idx.size), int(idx.size - kept.size)


def is_orientable(F: np.ndarray, n_vertices: int) -> bool:
    """Whether the faces ``F`` (m, 3) int can all be oriented alike along their
    two-face edges (False for a Moebius band)."""
    F = np.asarray(F, np.int64)
    h1, h2, _ = _two_face_edges(F, n_vertices)
    same_way = F.reshape(-1)[h1] == F.reshape(-1)[h2]
    return not same_way.any() or _orientation_flips(F.shape[0], h1 // 3, h2 // 3, same_way) is not None


def _orientation_flips(m: int, f1: np.ndarray, f2: np.ndarray, same_way: np.ndarray) -> np.ndarray | None:
    """(m,) bool: faces to reverse so that every edge's two faces agree, the fewer of
    the two choices per component; None when some component is not orientable."""
    G = sp.coo_matrix((np.ones(2 * f1.size), (np.concatenate([f1, f2]), np.concatenate([f2, f1]))), shape=(m, m))
    G = G.tocsr()
    ncomp, labels = connected_components(G, directed=False)
    # each edge's parity (1: its faces disagree), looked up by its (smaller, larger) face pair
    lo, hi = np.minimum(f1, f2).astype(np.int64), np.maximum(f1, f2).astype(np.int64)
    key = lo * m + hi
    order = np.argsort(key)
    key, par = key[order], same_way[order].astype(np.int8)
    parity = np.zeros(m, np.int8)
    # only components with a disagreement need a walk; the others keep their faces
    _, roots = np.unique(labels, return_index=True)
    todo = np.unique(labels[f1[same_way]])
    for c in todo.tolist():
        nodes, pred = breadth_first_order(G, int(roots[c]), directed=False, return_predecessors=True)
        child = nodes[1:].astype(np.int64)  # scipy's indices are int32: keys overflow
        parent = pred[child].astype(np.int64)
        k = np.minimum(parent, child) * m + np.maximum(parent, child)
        step = par[np.searchsorted(key, k)]
        # in breadth-first order each face's parent is set before it
        for f, p_, s_ in zip(child.tolist(), parent.tolist(), step.tolist()):
            parity[f] = parity[p_] ^ s_
    # every edge must now agree: a disagreement left means a Moebius-like component
    if (((parity[f1] ^ parity[f2]) == 1) != same_way).any():
        return None
    flip = parity == 1
    # per component, reverse the smaller side
    ones = np.bincount(labels, weights=flip, minlength=ncomp)
    size = np.bincount(labels, minlength=ncomp)
    swap = ones > size - ones
    return flip ^ swap[labels]


def _edge_pairs(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The two half-edges (h1, h2) of every edge with two faces; None when an edge has more."""
    h1, h2, crowded = _two_face_edges(F, n)
    return None if crowded else (h1, h2)


def _two_face_edges(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(h1, h2, crowded): the two half-edges of every edge with two faces (half-edge
    3 f + j runs from corner j to corner j + 1 of face f), and the half-edges of each
    edge with more."""
    he_from, he_to = F.reshape(-1), F[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(he_from, he_to) * n + np.maximum(he_from, he_to)
    order = np.argsort(key, kind="stable")
    _, start, count = np.unique(key[order], return_index=True, return_counts=True)
    two = start[count == 2]
    crowded = [order[s : s + c] for s, c in zip(start[count > 2].tolist(), count[count > 2].tolist())]
    return order[two], order[two + 1], crowded


def _joined_on_crowded(
    F: np.ndarray, h1: np.ndarray, h2: np.ndarray, crowded: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Half-edge pairs (g1, g2) that stay joined on the edges of more than two faces:
    per such edge and surface (faces connected with those edges cut), its two faces
    when that surface has exactly two there, traversing the edge opposite ways.

    A fin on a surface keeps the surface whole and is parted from it; two closed parts
    sharing an edge keep each its own two faces there."""
    if not crowded:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    m = F.shape[0]
    G = sp.coo_matrix((np.ones(h1.size), (h1 // 3, h2 // 3)), shape=(m, m))
    _, sheet = connected_components(G, directed=False)
    flat = F.reshape(-1)
    g1, g2 = [], []
    for hs in crowded:
        by_sheet: dict[int, list[int]] = {}
        for h in hs.tolist():
            by_sheet.setdefault(int(sheet[h // 3]), []).append(h)
        for pair in by_sheet.values():
            if len(pair) == 2 and flat[pair[0]] != flat[pair[1]]:
                g1.append(pair[0])
                g2.append(pair[1])
    return np.asarray(g1, np.int64), np.asarray(g2, np.int64)


def corner_fans(F: np.ndarray, n: int, pairs: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(3 m,) int: the fan of faces each corner of F (m, 3) lies in, for a mesh with
    at most two faces per edge, consistently oriented: corners of one vertex are in
    one fan when their faces share an edge at it. ``pairs``: :func:`_edge_pairs` of F,
    when already had."""
    m = F.shape[0]
    pairs = _edge_pairs(F, n) if pairs is None else pairs
    assert pairs is not None, "an edge of more than two faces"
    h1, h2 = pairs
    links = []
    for ha, hb in ((h1, h2), (h2, h1)):
        # the corner of ha's start vertex in hb's face: hb runs the other way, so it
        # ends there (corner j + 1 of hb's face)
        fb, jb = hb // 3, hb % 3
        links.append((ha, 3 * fb + (jb + 1) % 3))
    a = np.concatenate([l[0] for l in links])
    b = np.concatenate([l[1] for l in links])
    g = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(3 * m, 3 * m))
    return connected_components(g, directed=False)[1]


def _split_fans(F: np.ndarray, n: int, pairs=None) -> tuple[np.ndarray, np.ndarray, int]:
    """(vertex_map, faces, vertices split): one vertex per fan of faces around each
    vertex (:func:`corner_fans`); the first fan keeps the vertex's index."""
    m = F.shape[0]
    fan = corner_fans(F, n, pairs)
    corner_v = F.reshape(-1)
    pairs_vf, first, inv = np.unique(np.stack([corner_v, fan], 1), axis=0, return_index=True, return_inverse=True)
    v = pairs_vf[:, 0]
    # per vertex, the fan of its first corner keeps the index; each other fan gets a new one
    lowest = np.full(n, 3 * m, np.int64)
    np.minimum.at(lowest, v, first)
    extra = np.nonzero(first != lowest[v])[0]
    if not extra.size:
        return np.arange(n, dtype=np.int64), F, 0
    new_id = v.copy()
    new_id[extra] = n + np.arange(extra.size)
    vertex_map = np.concatenate([np.arange(n, dtype=np.int64), v[extra]])
    return vertex_map, new_id[inv.reshape(-1)].reshape(m, 3), int(np.unique(v[extra]).size)
