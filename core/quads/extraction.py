"""Quad extraction from an integer-grid map.

Every unit square of the grid becomes one quad. A square is found from its centre,
a half-integer point, which lies in exactly one triangle of the map; its four
corners are reached from the centre by walking through the triangles towards
centre +- (1/2, 1/2), crossing seams with the transition functions (a rotation by
a multiple of 90 degrees plus an integer translation, read off the corner
coordinates of the two faces at their shared edge). The walk is a bounded
"visibility walk" on exact orientation tests, so it never loops; a corner it cannot
reach (outside an open boundary, inside a fold-over) makes its square a reported
defect instead of a hole or a non-quad.

Corners reached from several squares are merged by where they lie on the
reference mesh: a vertex, a point on an edge (by its position along the edge), or a
point inside a face. Every quad vertex keeps that face and its barycentric
coordinates, which is all the animation stage needs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from ..field.connection import FaceConnection
from ..geometry import ROT, uv_signed_area

_ROT = np.array([r for r in ROT], dtype=np.float64)


@dataclass(frozen=True)
class QuadMesh:
    """A quad mesh on the reference surface.

    Attributes
    ----------
    V : (q, 3) float64
        Vertex positions on the reference frame.
    Q : (f, 4) int64
        Quads, counter-clockwise seen from outside.
    face : (q,) int64
        Reference triangle holding each vertex.
    bary : (q, 3) float64
        Barycentric coordinates of each vertex in that triangle.
    report : dict
        Extraction facts: quads, vertices, squares_missing (and where),
        non_manifold_edges, euler_characteristic, valence histogram, timings.
    pinned : (q,) bool or None
        Vertices put on the input's tips to cover it (see
        :func:`~core.quads.fill.map_and_quads`); the optimisation keeps them there.
    """

    V: np.ndarray
    Q: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    report: dict
    pinned: np.ndarray | None = None


# ----------------------------------------------------------------------------- transitions


def face_transitions(conn: FaceConnection, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Neighbour and chart transition across each local edge of each face.

    Local edge j of face t joins corners j and j+1. Returns ``nbr`` (m, 3) neighbour
    face (-1 on a boundary), ``rot`` (m, 3) the k of R^k and ``trans`` (m, 3, 2) with
    uv_nbr(x) = R^k uv_t(x) + T for points x on the shared edge.
    """
    F = conn.F
    m = F.shape[0]
    topo = conn.topo
    nbr = np.full((m, 3), -1, np.int64)
    rot = np.zeros((m, 3), np.int64)
    trans = np.zeros((m, 3, 2))
    for j in range(3):
        e = topo.face_edges[:, j]
        ef = topo.edge_faces[e]
        other = np.where(ef[:, 0] == np.arange(m), ef[:, 1], ef[:, 0])
        nbr[:, j] = other
        ok = other >= 0
        a, b = F[:, j], F[:, (j + 1) % 3]
        t = np.nonzero(ok)[0]
        o = other[t]
        ka = np.argmax(F[o] == a[t][:, None], axis=1)
        kb = np.argmax(F[o] == b[t][:, None], axis=1)
        ua, ub = uv[t, j], uv[t, (j + 1) % 3]
        va, vb = uv[o, ka], uv[o, kb]
        d0, d1 = ub - ua, vb - va
        errs = np.stack([np.linalg.norm(d0 @ R.T - d1, axis=1) for R in ROT], 1)
        k = np.argmin(errs, axis=1)
        Rk = _ROT[k]
        T = va - np.einsum("eij,ej->ei", Rk, ua)
        rot[t, j] = k
        trans[t, j] = np.rint(T)
    return nbr, rot, trans


# ----------------------------------------------------------------------------- compiled walk

#: how a walk ended: at the point, through an open boundary, out of steps, in a fold
FOUND, LEFT_SURFACE, TOO_MANY_STEPS, IN_FOLD = 0, 1, 2, 3


@numba.njit(cache=True)
def _orient(ax, ay, bx, by, px, py):
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@numba.njit(cache=True)
def _walk(uv, nbr, rot, trans, R, valid, start, px, py, max_steps):
    """Walk from face ``start`` to the face holding point (px, py) (in start's chart).

    Returns (face, px, py, status, k): status FOUND, LEFT_SURFACE (through a
    boundary), TOO_MANY_STEPS, or IN_FOLD (crossed a folded or left-out triangle,
    where the map is not one-to-one and the location cannot be trusted); k: the chart of
    ``face`` is start's turned by R^k.
    """
    t = start
    ksum = 0
    for _ in range(max_steps):
        if not valid[t]:
            return t, px, py, IN_FOLD, ksum
        worst = 0.0
        jw = -1
        for j in range(3):
            a = j
            b = (j + 1) % 3
            ax = uv[t, a, 0]
            ay = uv[t, a, 1]
            bx = uv[t, b, 0]
            by = uv[t, b, 1]
            ln = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            if ln <= 0.0:
                continue
            o = _orient(ax, ay, bx, by, px, py) / ln  # signed distance, > 0 inside
            if o < worst:
                worst = o
                jw = j
        if jw < 0 or worst > -1e-9:
            return t, px, py, FOUND, ksum
        nb = nbr[t, jw]
        if nb < 0:
            return t, px, py, LEFT_SURFACE, ksum
        k = rot[t, jw]
        ksum = (ksum + k) % 4
        qx = R[k, 0, 0] * px + R[k, 0, 1] * py + trans[t, jw, 0]
        qy = R[k, 1, 0] * px + R[k, 1, 1] * py + trans[t, jw, 1]
        px = qx
        py = qy
        t = nb
    return t, px, py, TOO_MANY_STEPS, ksum


@numba.njit(cache=True)
def _ray_exit(uv, nbr, rot, trans, R, valid, start, px, py, dx, dy, max_steps):
    """Follow the segment p + s d, s in [0, 1], from face ``start`` (p inside it).

    Returns (face, x, y, s, status): status FOUND (the segment ends inside the
    surface), LEFT_SURFACE (through a boundary edge of ``face`` at (x, y), in that
    face's chart, and parameter s), TOO_MANY_STEPS, or IN_FOLD (reached a folded
    triangle).
    """
    t = start
    s_cur = 0.0
    entry = -1
    for _ in range(max_steps):
        if not valid[t]:
            return t, px, py, s_cur, IN_FOLD
        best = 2.0
        jb = -1
        for j in range(3):
            if j == entry:
                continue
            ax = uv[t, j, 0]
            ay = uv[t, j, 1]
            bx = uv[t, (j + 1) % 3, 0]
            by = uv[t, (j + 1) % 3, 1]
            od = (bx - ax) * dy - (by - ay) * dx  # d/ds of the orientation: < 0 moving out
            if od >= 0.0:
                continue
            sj = -_orient(ax, ay, bx, by, px, py) / od
            if sj < best:
                best = sj
                jb = j
        if jb < 0 or best >= 1.0:
            return t, px + dx, py + dy, 1.0, FOUND
        s_exit = max(best, s_cur)
        nb = nbr[t, jb]
        if nb < 0:
            return t, px + s_exit * dx, py + s_exit * dy, s_exit, LEFT_SURFACE
        k = rot[t, jb]
        qx = R[k, 0, 0] * px + R[k, 0, 1] * py + trans[t, jb, 0]
        qy = R[k, 1, 0] * px + R[k, 1, 1] * py + trans[t, jb, 1]
        ex = R[k, 0, 0] * dx + R[k, 0, 1] * dy
        ey = R[k, 1, 0] * dx + R[k, 1, 1] * dy
        entry = -1
        for j in range(3):
            if nbr[nb, j] == t:
                entry = j
        px, py, dx, dy = qx, qy, ex, ey
        s_cur = s_exit
        t = nb
    return t, px, py, s_cur, TOO_MANY_STEPS


@numba.njit(cache=True)
def _centres(uv, valid):
    """Half-integer points inside each valid triangle (closed test with a tolerance)."""
    m = uv.shape[0]
    cap = 16
    out_f = np.empty(cap, np.int64)
    out_p = np.empty((cap, 2))
    n = 0
    for t in range(m):
        if not valid[t]:
            continue
        lo_u = min(uv[t, 0, 0], uv[t, 1, 0], uv[t, 2, 0])
        hi_u = max(uv[t, 0, 0], uv[t, 1, 0], uv[t, 2, 0])
        lo_v = min(uv[t, 0, 1], uv[t, 1, 1], uv[t, 2, 1])
        hi_v = max(uv[t, 0, 1], uv[t, 1, 1], uv[t, 2, 1])
        for a in range(int(np.floor(lo_u - 0.5)), int(np.ceil(hi_u - 0.5)) + 1):
            cu = a + 0.5
            if cu < lo_u - 1e-9 or cu > hi_u + 1e-9:
                continue
            for b in range(int(np.floor(lo_v - 0.5)), int(np.ceil(hi_v - 0.5)) + 1):
                cv = b + 0.5
                if cv < lo_v - 1e-9 or cv > hi_v + 1e-9:
                    continue
                inside = True
                for j in range(3):
                    ax = uv[t, j, 0]
                    ay = uv[t, j, 1]
                    bx = uv[t, (j + 1) % 3, 0]
                    by = uv[t, (j + 1) % 3, 1]
                    ln = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
                    if ln <= 0.0 or _orient(ax, ay, bx, by, cu, cv) / ln < -1e-9:
                        inside = False
                        break
                if inside:
                    if n == cap:
                        cap *= 2
                        f2 = np.empty(cap, np.int64)
                        p2 = np.empty((cap, 2))
                        f2[:n] = out_f[:n]
                        p2[:n] = out_p[:n]
                        out_f = f2
                        out_p = p2
                    out_f[n] = t
                    out_p[n, 0] = cu
                    out_p[n, 1] = cv
                    n += 1
    return out_f[:n], out_p[:n]


@numba.njit(cache=True)
def _walk_all(uv, nbr, rot, trans, R, valid, faces, pts, offsets, max_steps):
    n = faces.shape[0]
    k = offsets.shape[0]
    of = np.empty((n, k), np.int64)
    op = np.empty((n, k, 2))
    st = np.empty((n, k), np.int64)
    kr = np.empty((n, k), np.int64)
    for i in range(n):
        for c in range(k):
            f, x, y, s, kk = _walk(
                uv, nbr, rot, trans, R, valid, faces[i], pts[i, 0] + offsets[c, 0], pts[i, 1] + offsets[c, 1], max_steps
            )
            of[i, c] = f
            op[i, c, 0] = x
            op[i, c, 1] = y
            st[i, c] = s
            kr[i, c] = kk
    return of, op, st, kr


# ----------------------------------------------------------------------------- location keys


def _barycentric(uv_t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (n, 3) of points p (n, 2) in triangles uv_t (n, 3, 2)."""
    a, b, c = uv_t[:, 0], uv_t[:, 1], uv_t[:, 2]
    d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    d = np.where(np.abs(d) > 1e-300, d, 1e-300)
    l1 = ((p[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (p[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) / d
    l2 = ((b[:, 0] - a[:, 0]) * (p[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[:, 0] - a[:, 0])) / d
    bary = np.stack([1.0 - l1 - l2, l1, l2], 1)
    return bary


def _location_keys(
    conn: FaceConnection, faces: np.ndarray, bary: np.ndarray, tol: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Canonical keys of surface points, so that a point found in several triangles
    (on an edge or a vertex) gets one key.

    Returns
    -------
    keys : (p, 4) int64
        (0, vertex, 0, 0) on a vertex, (1, edge, s, 0) on an edge (s its parameter along
        the edge from its first vertex, in units of ``tol``), (2, face, b1, b2) inside.
    snapped : (p, 3) float64
        The barycentric coordinates put exactly on the vertex or edge.
    """
    F = conn.F
    faces = np.asarray(faces, np.int64)
    b = np.clip(bary, 0.0, 1.0)
    b = b / b.sum(1, keepdims=True)
    n = faces.size
    keys = np.zeros((n, 4), np.int64)
    snapped = b.copy()
    rows = np.arange(n)
    j = np.argmax(b, axis=1)
    z = np.argmin(b, axis=1)
    on_v = b[rows, j] > 1.0 - tol
    on_e = ~on_v & (b[rows, z] < tol)
    inside = ~on_v & ~on_e
    keys[on_v, 1] = F[faces[on_v], j[on_v]]
    snapped[on_v] = 0.0
    snapped[rows[on_v], j[on_v]] = 1.0
    # on the edge opposite corner z, i.e. local edge (z + 1) -> (z + 2)
    r, ze = rows[on_e], z[on_e]
    ja, jb = (ze + 1) % 3, (ze + 2) % 3
    fe = faces[on_e]
    e = conn.topo.face_edges[fe, ja]
    w = b[r, jb] / (b[r, ja] + b[r, jb])  # parameter from corner ja to corner jb
    s_par = np.where(conn.topo.edges[e, 0] == F[fe, ja], w, 1.0 - w)
    keys[on_e, 0] = 1
    keys[on_e, 1] = e
    keys[on_e, 2] = np.rint(s_par / tol).astype(np.int64)
    snapped[r, ze] = 0.0
    snapped[on_e] /= snapped[on_e].sum(axis=1, keepdims=True)
    keys[inside, 0] = 2
    keys[inside, 1] = faces[inside]
    keys[inside, 2] = np.rint(b[inside, 1] / tol).astype(np.int64)
    keys[inside, 3] = np.rint(b[inside, 2] / tol).astype(np.int64)
    return keys, snapped


def _first_occurrences(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For rows of ``keys`` (p, 4): the index of each distinct key's first row, in order
    of first appearance (d,), and each row's distinct key's number in that order (p,)."""
    if keys.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return first[order], rank[inv.reshape(-1)]


# ----------------------------------------------------------------------------- driver

CLIP_MIN = 0.2  # a clipped quad keeps at least this share of its sides (else it is left out)


def _clip_at_boundary(uv, nbr, rot, trans, valid, of, op, st, kr, offsets, max_steps):
    """Squares that an open, unaligned boundary cuts across.

    Two neighbouring corners outside: each is replaced by the point where the grid
    line from its inside neighbour leaves the surface, so the quad ends on the
    boundary; a square and its neighbour across that grid line follow the same line
    from the same point and share the new vertex. One corner outside: it is replaced
    by the point where the diagonal from the opposite corner leaves the surface (a
    vertex of that quad only). Squares with three corners outside, or whose cut
    would leave a sliver, stay out (reported). Returns (clipped (n,) bool, faces,
    points) with the clipped squares' corners replaced."""
    of, op = of.copy(), op.copy()
    clipped = np.zeros(st.shape[0], bool)
    out = st == LEFT_SURFACE
    n_out = out.sum(axis=1)
    cand = np.nonzero(((n_out == 1) | (n_out == 2)) & ((st == FOUND) | out).all(axis=1))[0]
    for i in cand.tolist():
        if n_out[i] == 1:
            # one corner cut off: it moves to where the diagonal from the opposite
            # corner leaves the surface, past the centre (so the quad stays convex)
            c = int(np.nonzero(out[i])[0][0])
            rays = ((c, (c + 2) % 4),)
            lo = 0.5 + 0.5 * CLIP_MIN
        else:
            c = next((c for c in range(4) if out[i, c] and out[i, (c + 1) % 4]), None)
            if c is None:
                continue  # the two outside corners are opposite: not a straight cut
            rays = ((c, (c + 3) % 4), ((c + 1) % 4, (c + 2) % 4))
            lo = CLIP_MIN
        new = []
        for o, a in rays:
            d = _ROT[kr[i, a]] @ (offsets[o] - offsets[a])  # in the chart of the inside corner's face
            f, x, y, s_exit, status = _ray_exit(
                uv, nbr, rot, trans, _ROT, valid, of[i, a], op[i, a, 0], op[i, a, 1], d[0], d[1], max_steps
            )
            if status != LEFT_SURFACE or not (lo <= s_exit < 1.0):
                break
            new.append((o, f, x, y))
        if len(new) == len(rays):
            for o, f, x, y in new:
                of[i, o] = f
                op[i, o] = (x, y)
            clipped[i] = True
    return clipped, of, op


def extract_quads(
    conn: FaceConnection,
    uv: np.ndarray,
    max_steps: int = 200,
    clip_boundary: bool = True,
    exclude: np.ndarray | None = None,
) -> QuadMesh:
    """Extract the quad mesh of an integer-grid map.

    Parameters
    ----------
    conn : FaceConnection
        Of the reference mesh.
    uv : (m, 3, 2) float
        Per-corner coordinates of an integer-grid map.
    max_steps : int
        Bound on the triangles one corner walk may cross.
    clip_boundary : bool
        Squares that an unaligned open boundary cuts (one corner, or two neighbouring
        corners outside) become quads ending on the boundary, instead of being left
        out (see :func:`_clip_at_boundary`).
    exclude : (m,) bool, optional
        Triangles to treat as folded (see :func:`fold_region`): no square is taken
        from them and no corner walk crosses them.

    Returns
    -------
    QuadMesh
    """
    t_start = time.perf_counter()
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    area = uv_signed_area(uv)
    scale = max(float(np.median(np.abs(area))), 1e-300)
    valid = area > 1e-12 * scale
    if exclude is not None:
        valid &= ~np.asarray(exclude, bool)
    nbr, rot, trans = face_transitions(conn, uv)
    cf, cp = _centres(uv, valid)
    # a centre on an edge or vertex is found in several triangles: keep one
    cb = _barycentric(uv[cf], cp)
    ckeys, _ = _location_keys(conn, cf, cb)
    first, _ = _first_occurrences(ckeys)
    cf, cp = cf[first], cp[first]
    offsets = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    of, op, st, kr = _walk_all(uv, nbr, rot, trans, _ROT, valid, cf, cp, offsets, max_steps)
    ok = (st == FOUND).all(axis=1)
    n_sq = cf.size
    clipped = np.zeros(n_sq, bool)
    if clip_boundary:
        clipped, of, op = _clip_at_boundary(uv, nbr, rot, trans, valid, of, op, st, kr, offsets, max_steps)
    take = ok | clipped
    flat_f = of[take].reshape(-1)
    flat_p = op[take].reshape(-1, 2)
    bary = _barycentric(uv[flat_f], flat_p)
    keys, snapped = _location_keys(conn, flat_f, bary)
    first_v, vid = _first_occurrences(keys)
    Q = vid.reshape(-1, 4)
    # squares whose corners collapse (degenerate regions) are defects too
    distinct = np.array([len(set(q)) == 4 for q in Q.tolist()], bool) if Q.size else np.zeros(0, bool)
    Q = Q[distinct]
    # overlapping squares (where the map folds) would make edges non-manifold: drop
    # the quads on any edge used more than twice or twice the same way, until none is
    Q, overlapping = _drop_overlaps(Q)
    vf = flat_f[first_v].astype(np.int64)
    vb = snapped[first_v].reshape(-1, 3)
    used = np.zeros(len(vf), bool)
    used[Q.reshape(-1)] = True
    remap = -np.ones(len(vf), np.int64)
    remap[used] = np.arange(int(used.sum()))
    Q = remap[Q]
    vf, vb = vf[used], vb[used]
    Vq = np.einsum("qi,qij->qj", vb, conn.V[conn.F[vf]])
    missing = np.nonzero(~take)[0]
    centres_missing = [(int(cf[i]), int(st[i].max())) for i in missing]
    report = quad_mesh_report(Q, len(vf))
    report.update(
        squares=int(n_sq),
        squares_missing=int(missing.size + (~distinct).sum() + overlapping),
        missing_at_boundary=int(sum(1 for _, s in centres_missing if s == LEFT_SURFACE)),
        clipped_at_boundary=int(clipped.sum()),
        missing_walk_failed=int(sum(1 for _, s in centres_missing if s == TOO_MANY_STEPS)),
        missing_in_folds=int(sum(1 for _, s in centres_missing if s == IN_FOLD)),
        overlapping=int(overlapping),
        collapsed=int((~distinct).sum()),
        missing_faces=[f for f, _ in centres_missing][:50],
        flipped_triangles=int((area <= 1e-12 * scale).sum()),
        excluded_triangles=int(np.asarray(exclude, bool).sum()) if exclude is not None else 0,
        seconds=time.perf_counter() - t_start,
    )
    return QuadMesh(V=Vq, Q=Q, face=vf, bary=vb, report=report)


def _drop_overlaps(Q: np.ndarray) -> tuple[np.ndarray, int]:
    dropped = 0
    for _ in range(100):
        if Q.size == 0:
            break
        n = int(Q.max()) + 1
        he = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
        lo, hi = np.minimum(he[:, 0], he[:, 1]), np.maximum(he[:, 0], he[:, 1])
        key = lo * (n + 1) + hi
        uniq, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        fwd = np.bincount(inv, weights=(he[:, 0] < he[:, 1]).astype(float), minlength=uniq.size)
        bad_e = (cnt > 2) | ((cnt == 2) & (fwd != 1))
        if not bad_e.any():
            break
        bad_q = np.unique(np.nonzero(bad_e[inv])[0] // 4)
        keep = np.ones(Q.shape[0], bool)
        keep[bad_q] = False
        dropped += int(bad_q.size)
        Q = Q[keep]
    return Q, dropped


def quad_mesh_report(Q: np.ndarray, n_vertices: int) -> dict:
    """Topological facts of a quad mesh: edges, non-manifold and boundary edges,
    edges whose two quads run them the same way (inconsistent), Euler characteristic,
    valence (edges per vertex) histogram, irregular interior vertices (valence != 4)."""
    if Q.size == 0:
        return dict(
            quads=0,
            vertices=int(n_vertices),
            edges=0,
            non_manifold_edges=0,
            boundary_edges=0,
            inconsistent_edges=0,
            euler_characteristic=int(n_vertices),
            valence={},
            irregular_vertices=0,
        )
    he = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
    lo, hi = np.minimum(he[:, 0], he[:, 1]), np.maximum(he[:, 0], he[:, 1])
    key = lo * (n_vertices + 1) + hi
    uniq, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    fwd = he[:, 0] < he[:, 1]
    fwd_cnt = np.bincount(inv, weights=fwd.astype(float), minlength=uniq.size)
    inconsistent = int(((cnt == 2) & (fwd_cnt != 1)).sum())
    E = uniq.size
    used = np.unique(Q)
    chi = int(used.size - E + Q.shape[0])
    # valence = number of edges at a vertex
    ends = np.concatenate([uniq // (n_vertices + 1), uniq % (n_vertices + 1)])
    val = np.bincount(ends, minlength=n_vertices)[used]
    boundary_v = np.zeros(n_vertices, bool)
    bk = uniq[cnt == 1]
    boundary_v[bk // (n_vertices + 1)] = True
    boundary_v[bk % (n_vertices + 1)] = True
    interior = ~boundary_v[used]
    hist = {int(k): int(v) for k, v in zip(*np.unique(val, return_counts=True))}
    return dict(
        quads=int(Q.shape[0]),
        vertices=int(used.size),
        edges=int(E),
        non_manifold_edges=int((cnt > 2).sum()),
        boundary_edges=int((cnt == 1).sum()),
        inconsistent_edges=inconsistent,
        euler_characteristic=chi,
        valence=hist,
        irregular_vertices=int(((val != 4) & interior).sum()),
    )
