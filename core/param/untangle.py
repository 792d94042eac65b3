"""Removing the fold-overs an integer-grid map keeps after rounding and untangling.

Each vertex next to a flipped UV triangle is moved, with its integer data left alone,
into the kernel of its one-ring: the region where every triangle around it has
positive area. That region is an intersection of half-planes (one per opposite
edge); the point chosen is its Chebyshev centre (largest inscribed circle, a 3-variable
linear program, :mod:`._chebyshev`), limited to a box around the current position. Vertices on seams
have a copy per chart: the copies' triangles are mapped into one chart through the
seam transitions, and all copies move together, so seams stay exact. A coordinate
that must stay constant (an aligned boundary's iso-value) restricts the move to its
iso-line; singular vertices and other fixed points do not move. Gauss-Seidel sweeps
over the fold region (grown by a ring when a sweep stalls) until no fold is left.

The integer-grid property is kept exactly: integer variables are never changed and
every seam copy is set from one chart through the integer transitions.
"""

from __future__ import annotations

import numpy as np

from ..geometry import ROT, uv_signed_area
from ._chebyshev import chebyshev_centre
from .cut import seam_adjacency


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def signed_areas(uv: np.ndarray, Fc: np.ndarray) -> np.ndarray:
    """Signed areas (m,) of the triangles ``Fc`` (m, 3) with vertex coordinates ``uv`` (nc, 2)."""
    p = uv[Fc]
    return 0.5 * _cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def copy_transforms(cut, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each cut vertex, a root copy of the same vertex and the transition to it.

    Returns ``root`` (nc,), ``rot`` (nc,) and ``shift`` (nc, 2) with
    uv[c] = R^rot[c] uv[root[c]] + shift[c]. Found by walking the seam arcs from the
    root (first visit wins; at a singular vertex the transitions around it do not
    compose to the identity, but such vertices do not move).
    """
    nc = cut.n_vertices
    root = np.arange(nc)
    rot = np.zeros(nc, np.int64)
    shift = np.zeros((nc, 2))
    adj = seam_adjacency(cut)
    seen = np.zeros(nc, bool)
    for start in sorted(adj):
        if seen[start]:
            continue
        seen[start] = True
        stack = [start]
        while stack:
            c = stack.pop()
            Tc = shift[c]
            for d, r, ai, forward in adj[c]:
                if seen[d]:
                    continue
                if forward:  # uv[d] = R uv[c] + T
                    rot[d] = (r + rot[c]) % 4
                    shift[d] = ROT[r] @ Tc + T[ai]
                else:  # uv[d] = R^T (uv[c] - T)
                    rot[d] = (rot[c] - r) % 4
                    shift[d] = ROT[r].T @ (Tc - T[ai])
                root[d] = start
                seen[d] = True
                stack.append(d)
    return root, rot, shift


def repair_folds(
    cut, uvv: np.ndarray, T: np.ndarray, pinned: np.ndarray, max_sweeps: int = 30, span: float = 1.5
) -> tuple[np.ndarray, int]:
    """Move free vertices out of fold-overs (see the module docstring).

    Parameters
    ----------
    cut : CutMesh
    uvv : (nc, 2) float
        Coordinates per cut vertex (not changed).
    T : (a, 2) float
        Integer translation of each seam arc.
    pinned : (nc, 2) bool
        Coordinates that must not change (integer-fixed or aligned boundary).
    max_sweeps : int
    span : float
        Largest move per step, in grid units.

    Returns
    -------
    uv : (nc, 2) float
        The repaired coordinates (a copy).
    moved : int
        Vertices moved.
    """
    Fc = cut.Fc
    out = np.array(uvv, float)
    area = signed_areas(out, Fc)
    if not (area <= 0).any():
        return out, 0
    nc = cut.n_vertices
    root, rot, shift = copy_transforms(cut, T)
    copies: dict[int, list[int]] = {}
    for c in range(nc):
        copies.setdefault(int(root[c]), []).append(c)
    # the constraints a vertex's copies put on its root chart: iso-lines a . x = b
    lines: dict[int, tuple[np.ndarray, float]] = {}
    immovable = np.zeros(nc, bool)
    has_pin = np.zeros(nc, bool)
    np.logical_or.at(has_pin, root, pinned.any(axis=1))
    for r in np.nonzero(has_pin)[0].tolist():
        cs = copies[r]
        ls = []
        for c in cs:
            R = ROT[rot[c]]
            for k in range(2):
                if pinned[c, k]:  # (R x + s)_k = uv[c, k]
                    ls.append((R[k].astype(float), float(out[c, k] - shift[c][k])))
        if ls:
            dirs = {tuple(np.abs(a)) for a, _ in ls}
            if len(dirs) > 1:
                immovable[cs] = True
            else:
                lines[r] = ls[0]
    # corners: for each copy, the triangles around it
    flat = Fc.reshape(-1)
    order = np.argsort(flat, kind="stable")
    start = np.searchsorted(flat[order], np.arange(nc + 1))
    bad = area <= 0
    region = np.zeros(nc, bool)
    moved = np.zeros(nc, bool)
    best = int(bad.sum())
    grow = 1
    for _ in range(max_sweeps):
        region[:] = False
        region[Fc[bad].reshape(-1)] = True
        for _ in range(grow - 1):
            nb = np.zeros(nc, bool)
            nb[Fc[region[Fc].any(axis=1)].reshape(-1)] = True
            region |= nb
        roots = sorted({int(root[c]) for c in np.nonzero(region & ~immovable)[0]})
        for r in roots:
            cs = copies[r]
            normals_l: list[np.ndarray] = []
            offsets_l: list[np.ndarray] = []
            for c in cs:
                Rt = ROT[rot[c]].T
                corners = order[start[c] : start[c + 1]]
                t, j = corners // 3, corners % 3
                a = (out[Fc[t, (j + 1) % 3]] - shift[c]) @ Rt.T
                b = (out[Fc[t, (j + 2) % 3]] - shift[c]) @ Rt.T
                e = b - a  # x left of a -> b:  n . x >= n . a, n = (-e_y, e_x)
                n = np.column_stack([-e[:, 1], e[:, 0]])
                normals_l.append(n)
                offsets_l.append(np.einsum("ij,ij->i", n, a))
            p = out[r].copy()
            normals = np.concatenate(normals_l)
            offsets = np.concatenate(offsets_l)
            nn = np.maximum(np.linalg.norm(normals, axis=1), 1e-300)
            now = float(np.min((normals @ p - offsets) / nn))
            if now > 1e-9:
                continue  # already inside its kernel
            x, rad = chebyshev_centre(normals, offsets, p, span, lines.get(r))
            if x is None or rad <= 0:
                continue  # empty kernel (taking the least violation instead was measured worse)
            for c in cs:
                out[c] = ROT[rot[c]] @ x + shift[c]
            moved[cs] = True
        area = signed_areas(out, Fc)
        bad = area <= 0
        count = int(bad.sum())
        if count == 0:
            break
        if count >= best:
            grow += 1  # stalled: give the neighbours room as well
            if grow > 4:
                break
        best = min(best, count)
    if (signed_areas(out, Fc) <= 0).sum() > (signed_areas(uvv, Fc) <= 0).sum():
        return np.array(uvv, float), 0
    return out, int(moved.sum())


#: around a fold of the map, triangles within this many quad edges are left out of
#: the extraction too (see :func:`fold_region`)
FOLD_MARGIN = 0.25
#: ... except triangles longer than this many quad edges, which hold squares of their
#: own away from the fold (a face scan's large back triangles would take whole regions)
FOLD_KEEP_LONGER = 2.0


def fold_region(conn, uv: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The folded triangles of a map and the region left out of extraction around them.

    Where a map folds, the triangles around the fold cover the same grid squares a
    second time; squares found there belong to two overlapping layers. Leaving the
    neighbourhood out lets extraction stop at a clean border that hole filling then
    closes.

    Parameters
    ----------
    conn : FaceConnection
    uv : (m, 3, 2) float
        Per-corner map coordinates.
    spacing : float
        Quad edge length in model units.

    Returns
    -------
    flipped : (m,) bool
        Triangles of negative signed area.
    region : (m,) bool
        The flipped ones and every triangle with a vertex within ``FOLD_MARGIN`` quad
        edges (along the mesh's edges) of one of theirs, unless longer than
        ``FOLD_KEEP_LONGER`` quad edges.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    flipped = uv_signed_area(np.asarray(uv, dtype=np.float64)) < 0
    if not flipped.any():
        return flipped, flipped.copy()
    F, V, e = conn.F, conn.V, conn.topo.edges
    n = V.shape[0]
    w = np.maximum(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1), 1e-300)
    G = csr_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n))
    radius = FOLD_MARGIN * spacing
    d = dijkstra(G, directed=False, indices=np.unique(F[flipped]), min_only=True, limit=radius)
    L = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2).max(axis=1)
    return flipped, flipped | ((d[F] <= radius).any(axis=1) & (L <= FOLD_KEEP_LONGER * spacing))
