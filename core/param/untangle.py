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

import numba
import numpy as np

from ..geometry import ROT, uv_signed_area
from ._chebyshev import MAX_ENUMERATED, chebyshev_centre, enumerated_centre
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
    # copies of each root, in order; corners: for each copy, the triangles around it
    copy_idx = np.argsort(root, kind="stable")
    copy_ptr = np.searchsorted(root[copy_idx], np.arange(nc + 1))
    flat = Fc.reshape(-1)
    corners = np.argsort(flat, kind="stable")
    corner_ptr = np.searchsorted(flat[corners], np.arange(nc + 1))
    # the constraints a vertex's copies put on its root chart: iso-lines a . x = b,
    # as (a0, a1, b) where has_line
    line = np.zeros((nc, 3))
    has_line = np.zeros(nc, bool)
    immovable = np.zeros(nc, bool)
    has_pin = np.zeros(nc, bool)
    np.logical_or.at(has_pin, root, pinned.any(axis=1))
    for r in np.nonzero(has_pin)[0].tolist():
        cs = copy_idx[copy_ptr[r] : copy_ptr[r + 1]]
        ls = []
        for c in cs.tolist():
            R = ROT[rot[c]]
            for k in range(2):
                if pinned[c, k]:  # (R x + s)_k = uv[c, k]
                    ls.append((R[k].astype(float), float(out[c, k] - shift[c][k])))
        if ls:
            dirs = {tuple(np.abs(a)) for a, _ in ls}
            if len(dirs) > 1:
                immovable[cs] = True
            else:
                line[r] = ls[0][0][0], ls[0][0][1], ls[0][1]
                has_line[r] = True
    rotm = np.array(ROT, np.float64)
    data = (copy_ptr, copy_idx, rot, shift, corner_ptr, corners, np.ascontiguousarray(Fc, np.int64), rotm)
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
        roots = np.unique(root[region & ~immovable])
        i = 0
        while i < roots.size:
            # Gauss-Seidel in compiled code, up to a root with more half-planes than the
            # enumeration takes: that one through the general solver
            i = _sweep(roots, i, *data, out, line, has_line, span, moved)
            if i < roots.size:
                r = int(roots[i])
                normals, offsets = _root_halfplanes(r, *data, out)
                iso = (line[r, :2], float(line[r, 2])) if has_line[r] else None
                x, rad = chebyshev_centre(normals, offsets, out[r].copy(), span, iso)
                if x is not None and rad > 0:
                    group = copy_idx[copy_ptr[r] : copy_ptr[r + 1]]
                    out[group] = np.einsum("cij,j->ci", rotm[rot[group]], x) + shift[group]
                    moved[group] = True
                i += 1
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


@numba.njit(cache=True)
def _root_halfplanes(r, copy_ptr, copy_idx, rot, shift, corner_ptr, corners, Fc, rotm, out):  # pragma: no cover
    """The half-planes n . x >= c (normals (k, 2), offsets (k,)) that keep every
    triangle around the copies of root ``r`` positive, in the root's chart."""
    m = 0
    for q in range(copy_ptr[r], copy_ptr[r + 1]):
        c = copy_idx[q]
        m += corner_ptr[c + 1] - corner_ptr[c]
    normals = np.empty((m, 2))
    offsets = np.empty(m)
    k = 0
    for q in range(copy_ptr[r], copy_ptr[r + 1]):
        c = copy_idx[q]
        R = rotm[rot[c]]
        for s_ in range(corner_ptr[c], corner_ptr[c + 1]):
            t, j = corners[s_] // 3, corners[s_] % 3
            A, B = Fc[t, (j + 1) % 3], Fc[t, (j + 2) % 3]
            # into the root's chart: (uv - shift) R  (R^T applied on the left)
            u0, u1 = out[A, 0] - shift[c, 0], out[A, 1] - shift[c, 1]
            a0, a1 = u0 * R[0, 0] + u1 * R[1, 0], u0 * R[0, 1] + u1 * R[1, 1]
            w0, w1 = out[B, 0] - shift[c, 0], out[B, 1] - shift[c, 1]
            b0, b1 = w0 * R[0, 0] + w1 * R[1, 0], w0 * R[0, 1] + w1 * R[1, 1]
            # x left of a -> b:  n . x >= n . a, n = (-e_y, e_x)
            n0, n1 = -(b1 - a1), b0 - a0
            normals[k, 0], normals[k, 1] = n0, n1
            offsets[k] = n0 * a0 + n1 * a1
            k += 1
    return normals, offsets


@numba.njit(cache=True)
def _sweep(
    roots, first, copy_ptr, copy_idx, rot, shift, corner_ptr, corners, Fc, rotm, out, line, has_line, span, moved
):  # pragma: no cover - compiled
    """One Gauss-Seidel pass over ``roots[first:]``: each root not inside the kernel of
    its one-ring moves (with its copies, in ``out``) to the kernel's Chebyshev centre.
    Returns the index of the first root with more than ``MAX_ENUMERATED`` half-planes
    (left to the caller), else ``roots.size``."""
    for i in range(first, roots.size):
        r = roots[i]
        normals, offsets = _root_halfplanes(r, copy_ptr, copy_idx, rot, shift, corner_ptr, corners, Fc, rotm, out)
        p0, p1 = out[r, 0], out[r, 1]
        now = np.inf
        nonzero = 0
        for k in range(normals.shape[0]):
            nn = np.sqrt(normals[k, 0] * normals[k, 0] + normals[k, 1] * normals[k, 1])
            if nn > 0:
                nonzero += 1
            now = min(now, (normals[k, 0] * p0 + normals[k, 1] * p1 - offsets[k]) / max(nn, 1e-300))
        if now > 1e-9:
            continue  # already inside its kernel
        if nonzero > MAX_ENUMERATED:
            return i
        x, y, rad, found = enumerated_centre(
            normals, offsets, p0, p1, span, has_line[r], line[r, 0], line[r, 1], line[r, 2]
        )
        if not found or rad <= 0:
            continue  # empty kernel (taking the least violation instead was measured worse)
        for q in range(copy_ptr[r], copy_ptr[r + 1]):
            c = copy_idx[q]
            R = rotm[rot[c]]
            out[c, 0] = R[0, 0] * x + R[0, 1] * y + shift[c, 0]
            out[c, 1] = R[1, 0] * x + R[1, 1] * y + shift[c, 1]
            moved[c] = True
    return roots.size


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
