"""Optimising a quad mesh's vertex positions over the whole animation.

The connectivity stays as extracted; every quad vertex slides on the reference
surface (its triangle and barycentric coordinates change), and with them its
position on every frame. The energy, averaged over a sample of frames,

    E = mean_corners cos^2(corner angle)                                  (square corners)
      + chord * mean_edges_and_diagonals ((n_a - n_b) . (p_b - p_a) / 8)^2 / spacing^2
      + anchor * mean_vertices |p - p_extracted|^2 / spacing^2           (on the reference)
      + regularity * mean_quads ((|e0|^2 + |e2|^2 - |e1|^2 - |e3|^2) / sum |e|^2)^2

is decreased by gradient steps taken on the reference surface. The chord term is the
sagitta of a quad edge over the curved surface, estimated from the normals at its
ends: it keeps vertices on ridges and tips, so that squaring the quads does not move
the quad surface away from the frames. A vertex's gradient on each frame is pulled
back through its triangle's deformation (positions are linear in the barycentric
coordinates), turned into a step in the triangle's own metric and limited to a
twentieth of a quad edge. A step that leaves the triangle is put back on the surface
by closest point; it is refused (the vertex stops on the triangle's edge) when that
point is not next to where the step led, faces the other way, or lies on a part of
the surface that only touches this one on the reference (it then moves far on another
frame: closed lips, fingers side by side). Vertices on the input's open boundary
slide along it (:mod:`core.quads.rim`), the quad mesh's other boundary vertices stay
where they are.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from ..geometry import carry, face_components, vertex_face_incidence
from ..progress import Progress, as_progress
from .animation import barycentric
from .check import quad_boundary_vertices
from .nearby import closest_on_triangle

#: largest step of one vertex in one iteration, in quad edges
MAX_STEP = 0.05
#: a step may not bring a quad's scaled Jacobian below this on any frame
MIN_JACOBIAN = 0.2
#: a step that is this many times longer on some frame than on the reference went
#: to another part of the surface
JUMP_RATIO = 4.0
#: the optimisation stops when ``STALL_ITERATIONS`` steps lowered the energy by less
#: than this fraction: the steps left are then ever shorter ones that change nothing
#: but cost a full evaluation each
STALL_TOLERANCE = 1e-4
STALL_ITERATIONS = 5


def sample_frames(n_frames: int, most: int, reference: int = 0) -> np.ndarray:
    """Frame indices (k,) to optimise over: all, or ``most`` spread evenly with the reference."""
    if n_frames <= most:
        return np.arange(n_frames)
    idx = np.unique(np.rint(np.linspace(0, n_frames - 1, most)).astype(np.int64))
    return np.unique(np.append(idx, reference))


def _positions(frames: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Embedded points (k, q, 3) on every frame."""
    return _interpolate(frames, F, face, bary, False)


@numba.njit(cache=True, parallel=True)
def _interpolate(X, F, face, bary, normalize):  # pragma: no cover - compiled
    """Barycentric interpolation of per-vertex vectors X (k, n, 3) at the points, each
    result made unit length when ``normalize``."""
    k, q = X.shape[0], face.size
    out = np.empty((k, q, 3))
    for fr in numba.prange(k):
        for i in range(q):
            a, b, c = F[face[i], 0], F[face[i], 1], F[face[i], 2]
            w0, w1, w2 = bary[i, 0], bary[i, 1], bary[i, 2]
            s = 0.0
            for d in range(3):
                v = w0 * X[fr, a, d] + w1 * X[fr, b, d] + w2 * X[fr, c, d]
                out[fr, i, d] = v
                s += v * v
            if normalize:
                s = max(np.sqrt(s), 1e-300)
                for d in range(3):
                    out[fr, i, d] /= s
    return out


def _energy(
    P: np.ndarray,
    N: np.ndarray,
    Q: np.ndarray,
    P0: np.ndarray,
    regularity: float,
    chord: float,
    anchor: float,
    spacing: float,
):
    """Energy (averaged over frames, corners, quads and vertices) and its gradient
    (k, q, 3) on each frame's positions (the anchor term's on ``P[0]``, the reference)."""
    g = np.zeros_like(P)
    e = _shape_energy(P, N, Q, regularity, chord / (spacing * spacing), g)
    d = P[0] - P0
    q = P.shape[1]
    e += anchor * float((d * d).sum()) / (q * spacing * spacing)
    g[0] += 2.0 * anchor * d / (q * spacing * spacing)
    return e, g


def _min_jacobians(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Smallest corner scaled Jacobian (k, f) of every quad on every frame."""
    P = np.ascontiguousarray(P, np.float64)
    Q = np.ascontiguousarray(Q, np.int64)
    # a few quads (the tips step's tries): starting the threads costs more than the work
    kernel = _min_jacobians_parallel if P.shape[0] * Q.shape[0] >= PARALLEL_QUAD_FRAMES else _min_jacobians_serial
    return kernel(P, Q)


#: quads times frames from which :func:`_min_jacobians` runs on several threads
PARALLEL_QUAD_FRAMES = 2000


@numba.njit(cache=True, parallel=True)
def _min_jacobians_parallel(P, Q):  # pragma: no cover - compiled
    k, f = P.shape[0], Q.shape[0]
    out = np.empty((k, f))
    for fr in numba.prange(k):
        for t in range(f):
            out[fr, t] = _quad_min_jacobian(P, fr, Q, t)
    return out


@numba.njit(cache=True)
def _min_jacobians_serial(P, Q):  # pragma: no cover - compiled
    k, f = P.shape[0], Q.shape[0]
    out = np.empty((k, f))
    for fr in range(k):
        for t in range(f):
            out[fr, t] = _quad_min_jacobian(P, fr, Q, t)
    return out


@numba.njit(cache=True, inline="always")
def _quad_min_jacobian(P, fr, Q, t):  # pragma: no cover - compiled
    """Quad ``t``'s smallest corner value on frame ``fr``: the corner's (next - corner)
    x (previous - corner) against the quad's normal (the cross product of its
    diagonals), over the two edges' lengths."""
    d1x, d1y, d1z = (
        P[fr, Q[t, 2], 0] - P[fr, Q[t, 0], 0],
        P[fr, Q[t, 2], 1] - P[fr, Q[t, 0], 1],
        P[fr, Q[t, 2], 2] - P[fr, Q[t, 0], 2],
    )
    d2x, d2y, d2z = (
        P[fr, Q[t, 3], 0] - P[fr, Q[t, 1], 0],
        P[fr, Q[t, 3], 1] - P[fr, Q[t, 1], 1],
        P[fr, Q[t, 3], 2] - P[fr, Q[t, 1], 2],
    )
    nx, ny, nz = d1y * d2z - d1z * d2y, d1z * d2x - d1x * d2z, d1x * d2y - d1y * d2x
    nn = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    best = np.inf
    for i in range(4):
        a, b, c = Q[t, i], Q[t, (i + 1) % 4], Q[t, (i + 3) % 4]
        ax, ay, az = P[fr, b, 0] - P[fr, a, 0], P[fr, b, 1] - P[fr, a, 1], P[fr, b, 2] - P[fr, a, 2]
        bx, by, bz = P[fr, c, 0] - P[fr, a, 0], P[fr, c, 1] - P[fr, a, 1], P[fr, c, 2] - P[fr, a, 2]
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        den = max(np.sqrt(ax * ax + ay * ay + az * az) * np.sqrt(bx * bx + by * by + bz * bz), 1e-300)
        best = min(best, (cx * nx + cy * ny + cz * nz) / den)
    return best


@numba.njit(cache=True)
def _pull_back(frames, F, face, g):  # pragma: no cover - compiled
    """Gradient (q, 2) on the coordinates (beta1, beta2) of each point in its triangle,
    summed over the frames: positions are p = x0 + beta1 (x1 - x0) + beta2 (x2 - x0)."""
    k, q = frames.shape[0], face.size
    out = np.zeros((q, 2))
    for i in range(q):
        a, b, c = F[face[i], 0], F[face[i], 1], F[face[i], 2]
        s1 = 0.0
        s2 = 0.0
        for fr in range(k):
            for d in range(3):
                x0 = frames[fr, a, d]
                s1 += (frames[fr, b, d] - x0) * g[fr, i, d]
                s2 += (frames[fr, c, d] - x0) * g[fr, i, d]
        out[i, 0] = s1
        out[i, 1] = s2
    return out


@numba.njit(cache=True)
def _local_closest(X, start, V, F, vf_ptr, vf_idx):  # pragma: no cover - compiled
    """Closest points of X (p, 3) on the faces around each start face (those sharing a
    vertex with it): (squared distance (p,), face (p,), point (p, 3)).

    A step moves a vertex by a twentieth of a quad edge, so the closest point is
    nearly always there; the caller asks the whole mesh where it is not near."""
    p = X.shape[0]
    d2 = np.full(p, np.inf)
    fi = np.full(p, -1, np.int64)
    C = np.zeros((p, 3))
    for i in range(p):
        for corner in range(3):
            v = F[start[i], corner]
            for k in range(vf_ptr[v], vf_ptr[v + 1]):
                t = vf_idx[k]
                x, y, z = closest_on_triangle(X[i, 0], X[i, 1], X[i, 2], V[F[t, 0]], V[F[t, 1]], V[F[t, 2]])
                dd = (x - X[i, 0]) ** 2 + (y - X[i, 1]) ** 2 + (z - X[i, 2]) ** 2
                if dd < d2[i]:
                    d2[i], fi[i] = dd, t
                    C[i, 0], C[i, 1], C[i, 2] = x, y, z
    return d2, fi, C


def _normals(frame_normals: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Interpolated unit normals (k, q, 3) at embedded points on every frame."""
    return _interpolate(frame_normals, F, face, bary, True)


def _vertex_normals(frames: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (k, n, 3) of every frame."""
    out = np.zeros_like(frames)
    for i, V in enumerate(frames):
        fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        for c in range(3):
            out[i, :, c] = np.bincount(F.reshape(-1), weights=np.repeat(fn[:, c], 3), minlength=V.shape[0])
    return out / np.maximum(np.linalg.norm(out, axis=2, keepdims=True), 1e-300)


@numba.njit(cache=True, parallel=True)
def _shape_energy(P, N, Q, regularity, chord, g):  # pragma: no cover - compiled
    """Corner, regularity and chord terms; adds their gradient into ``g``.

    The chord term of a quad edge or diagonal (a, b) is its sagitta over the curved
    surface, estimated from the normals at its ends: ((n_a - n_b) . (p_b - p_a) / 8)^2.
    Sliding vertices off a ridge or a tip makes the quads cut across it, which is
    what moves the quad surface away from the frames; this term resists that."""
    k, f = P.shape[0], Q.shape[0]
    wc = 1.0 / (k * 4 * f)
    wr = regularity / (k * f)
    wk = chord / (k * 6 * f)
    total = 0.0
    # frames in parallel: each writes only its own g[fr]
    for fr in numba.prange(k):
        e = np.empty((4, 3))
        ln = np.empty(4)
        for t in range(f):
            for i in range(4):
                v, a_, b_ = Q[t, i], Q[t, (i + 3) % 4], Q[t, (i + 1) % 4]
                ax, ay, az = P[fr, a_, 0] - P[fr, v, 0], P[fr, a_, 1] - P[fr, v, 1], P[fr, a_, 2] - P[fr, v, 2]
                bx, by, bz = P[fr, b_, 0] - P[fr, v, 0], P[fr, b_, 1] - P[fr, v, 1], P[fr, b_, 2] - P[fr, v, 2]
                la = max(np.sqrt(ax * ax + ay * ay + az * az), 1e-300)
                lb = max(np.sqrt(bx * bx + by * by + bz * bz), 1e-300)
                c = (ax * bx + ay * by + az * bz) / (la * lb)
                total += wc * c * c
                w = 2.0 * wc * c
                ca, cb = c / (la * la), c / (lb * lb)
                inv = 1.0 / (la * lb)
                dax, day, daz = w * (bx * inv - ca * ax), w * (by * inv - ca * ay), w * (bz * inv - ca * az)
                dbx, dby, dbz = w * (ax * inv - cb * bx), w * (ay * inv - cb * by), w * (az * inv - cb * bz)
                g[fr, a_, 0] += dax
                g[fr, a_, 1] += day
                g[fr, a_, 2] += daz
                g[fr, b_, 0] += dbx
                g[fr, b_, 1] += dby
                g[fr, b_, 2] += dbz
                g[fr, v, 0] -= dax + dbx
                g[fr, v, 1] -= day + dby
                g[fr, v, 2] -= daz + dbz
            if chord > 0:
                for j in range(6):
                    a_ = Q[t, j] if j < 4 else Q[t, j - 4]
                    b_ = Q[t, (j + 1) % 4] if j < 4 else Q[t, j - 2]
                    r = 0.0
                    for c3 in range(3):
                        r += (N[fr, a_, c3] - N[fr, b_, c3]) * (P[fr, b_, c3] - P[fr, a_, c3])
                    r *= 0.125
                    total += wk * r * r
                    w2 = wk * 2.0 * r * 0.125
                    for c3 in range(3):
                        dn = w2 * (N[fr, a_, c3] - N[fr, b_, c3])
                        g[fr, b_, c3] += dn
                        g[fr, a_, c3] -= dn
            if regularity > 0:
                L = 0.0
                for j in range(4):
                    p0, p1 = Q[t, j], Q[t, (j + 1) % 4]
                    s2 = 0.0
                    for c3 in range(3):
                        e[j, c3] = P[fr, p1, c3] - P[fr, p0, c3]
                        s2 += e[j, c3] * e[j, c3]
                    ln[j] = s2
                    L += s2
                L = max(L, 1e-300)
                D = ln[0] + ln[2] - ln[1] - ln[3]
                r = D / L
                total += wr * r * r
                for j in range(4):
                    sj = 1.0 if j % 2 == 0 else -1.0
                    dl = wr * 2.0 * r * (sj / L - D / (L * L)) * 2.0
                    p0, p1 = Q[t, j], Q[t, (j + 1) % 4]
                    for c3 in range(3):
                        g[fr, p1, c3] += dl * e[j, c3]
                        g[fr, p0, c3] -= dl * e[j, c3]
    return total


def _fixed_vertices(conn, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(q,) bool: vertices on an open boundary edge of the reference mesh."""
    fixed = np.zeros(face.size, bool)
    if conn.boundary_edges.size == 0:
        return fixed
    topo = conn.topo
    on_bnd = topo.edge_count[topo.face_edges[face]] == 1  # (q, 3): local edge j (corner j -> j + 1)
    for j in range(3):
        # on edge j when the opposite corner's coordinate vanishes
        fixed |= on_bnd[:, j] & (bary[:, (j + 2) % 3] < 1e-9)
    return fixed


def optimize_quads(
    conn,
    frames: np.ndarray,
    Q: np.ndarray,
    face: np.ndarray,
    bary: np.ndarray,
    spacing: float,
    iterations: int = 30,
    regularity: float = 0.0,
    chord: float = 1.0,
    anchor: float = 0.1,
    progress: Progress | None = None,
    pinned: np.ndarray | None = None,
    slide_boundary: bool = True,
    components: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Move quad vertices on the reference surface to square the quads over the frames.

    Parameters
    ----------
    conn : FaceConnection
        Of the reference mesh (frame ``frames[0]``'s positions must be ``conn.V``).
    frames : (k, n, 3) float
        Vertex positions of the frames optimised over, the reference first.
    Q : (f, 4) int
        Quads (unchanged).
    face : (q,) int
    bary : (q, 3) float
        Each quad vertex's reference triangle and barycentric coordinates.
    spacing : float
        Quad edge length.
    iterations : int
    regularity, chord, anchor : float
        Weights of the edge-length term, of the chord term (the quads' sagitta over
        the curved surface) and of the stay-close term (the corner-angle term has
        weight 1).
    progress : Progress, optional
    pinned : (q,) bool, optional
        Vertices that stay where they are (besides the boundary ones).
    slide_boundary : bool
        Vertices on the input's open boundary move along it (:mod:`core.quads.rim`);
        else they stay where they are.
    components : (m,) int, optional
        The component of each reference face (computed when a step first needs it):
        no vertex steps onto another component.

    Returns
    -------
    face : (q,) int64
    bary : (q, 3) float64
        The new embedding.
    report : dict
        ``energy_before`` / ``energy_after``, ``iterations`` (fewer than asked when no
        step lowers the energy, or when the last ``STALL_ITERATIONS`` lowered it by less
        than ``STALL_TOLERANCE``: then ``stalled``), ``moved`` (vertices),
        ``refused`` (steps that would have jumped across the surface), ``sliding``
        (vertices moving along the boundary), ``seconds``.
    """
    import igl

    from .rim import at_corner, mesh_rim, on_rim, rim_points, slide

    t0 = time.perf_counter()
    prog = as_progress(progress)
    F = np.ascontiguousarray(conn.F, np.int64)
    V0 = np.ascontiguousarray(conn.V, np.float64)
    frames = np.asarray(frames, np.float64)
    Q = np.asarray(Q, np.int64)
    face = np.asarray(face, np.int64).copy()
    bary = np.asarray(bary, np.float64).copy()
    report = dict(iterations=0, moved=0, refused=0, sliding=0, energy_before=0.0, energy_after=0.0, seconds=0.0)
    if Q.size == 0 or iterations <= 0:
        return face, bary, report
    fixed = _fixed_vertices(conn, face, bary)
    # the boundary's own vertices slide along it (the generic step leaves them alone)
    rim = mesh_rim(V0, F, conn.topo, spacing) if slide_boundary and fixed.any() else None
    sliding = fixed.copy() if rim is not None else np.zeros(face.size, bool)
    if pinned is not None:
        fixed |= np.asarray(pinned, bool)
        sliding &= ~np.asarray(pinned, bool)
    used = np.zeros(face.size, bool)
    used[Q.reshape(-1)] = True
    sliding &= used
    if rim is not None and sliding.any():
        # off the boundary (within the tolerance) or on a corner: they stay
        ok_rim, rk, rt = on_rim(rim, conn.topo, face[sliding], bary[sliding])
        ok_rim &= ~at_corner(rim, rk, rt)
        sliding[np.nonzero(sliding)[0][~ok_rim]] = False
    report["sliding"] = int(sliding.sum())
    slide_idx = np.nonzero(sliding)[0]
    # so do the quad mesh's own boundary vertices: near an open boundary that the grid
    # does not follow, moving them inwards would uncover the surface
    fixed |= quad_boundary_vertices(Q, face.size)
    P0_orig = np.einsum("qi,qij->qj", bary, V0[F[face]])
    tree = None  # the whole mesh's, built when a step first needs it
    vf = vertex_face_incidence(F, V0.shape[0])
    vf_ptr, vf_idx = vf.indptr.astype(np.int64), vf.indices.astype(np.int64)
    face0 = face.copy()
    vn = _vertex_normals(frames, F)
    P = _positions(frames, F, face, bary)
    E, g = _energy(P, _normals(vn, F, face, bary), Q, P0_orig, regularity, chord, anchor, spacing)
    sj = _min_jacobians(P, Q)
    report["energy_before"] = E
    eta = 0.1
    step_cap = MAX_STEP * spacing
    history = [E]
    reverted = np.zeros(face.size, bool)
    for it in range(iterations):
        prog.check()
        prog.update("quad optimisation", it / iterations)
        # pull each frame's gradient back to barycentric coordinates (beta1, beta2)
        gb = _pull_back(frames, F, face, g)
        B0 = np.stack([V0[F[face, 1]] - V0[F[face, 0]], V0[F[face, 2]] - V0[F[face, 0]]], axis=2)  # (q, 3, 2)
        G = np.einsum("qci,qcj->qij", B0, B0)
        det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0]
        # relative to the triangle's size, so that a mesh in small units is not all slivers
        tr = G[:, 0, 0] + G[:, 1, 1]
        ok = (det > 1e-22 * tr * tr) & ~fixed
        Ginv = np.zeros_like(G)
        Ginv[ok, 0, 0] = G[ok, 1, 1] / det[ok]
        Ginv[ok, 1, 1] = G[ok, 0, 0] / det[ok]
        Ginv[ok, 0, 1] = Ginv[ok, 1, 0] = -G[ok, 0, 1] / det[ok]
        # per vertex: the energy is a mean over the mesh, a vertex sees a q-th of it
        db = -np.einsum("qij,qj->qi", Ginv, gb) * spacing * spacing * face.size
        step3 = np.einsum("qcj,qj->qc", B0, db)
        length = np.linalg.norm(step3, axis=1)
        if rim is not None and slide_idx.size:
            # along the boundary: the gradient's component along the edge, per unit of
            # reference arc length, scaled as the steps inside are
            _, rk, rt = on_rim(rim, conn.topo, face[slide_idx], bary[slide_idx])
            tang = frames[:, rim.b[rk]] - frames[:, rim.a[rk]]  # (k, s, 3)
            dedt = np.einsum("ksc,ksc->s", tang, g[:, slide_idx])
            ds = -dedt / np.maximum(rim.length[rk], 1e-300) * spacing * spacing * face.size
        accepted = False
        for _ in range(10):
            scale = np.minimum(eta, step_cap / np.maximum(length, 1e-300))
            nb = bary.copy()
            nb[:, 1:] += scale[:, None] * db
            nb[:, 0] = 1.0 - nb[:, 1] - nb[:, 2]
            nf = face.copy()
            out = (nb < 0).any(axis=1)
            if out.any():
                X = np.einsum("qi,qij->qj", bary[out], V0[F[face[out]]]) + scale[out, None] * step3[out]
                d2, fi, C = _local_closest(X, face[out], V0, F, vf_ptr, vf_idx)
                # the whole mesh where the faces around give no point near enough
                # (a step over a sliver's neighbours): an AABB query costs 20 times more
                far_local = np.sqrt(d2) > scale[out] * length[out] + 1e-9 * spacing
                if far_local.any():
                    if tree is None:
                        tree = igl.AABB()
                        tree.init(V0, F)
                        if components is None:
                            components = face_components(F, conn.topo)[1]
                    d2g, fig, Cg = tree.squared_distance(V0, F, X[far_local])
                    # never onto another component (a fin, an eye touching the head)
                    assert components is not None
                    d2g = np.where(components[fig] == components[face[out][far_local]], d2g, np.inf)
                    d2[far_local], fi[far_local], C[far_local] = d2g, np.asarray(fig, np.int64), Cg
                # a closest point far from where the step led is another part of the surface
                near = np.sqrt(np.maximum(d2, 0)) <= scale[out] * length[out] + 1e-9 * spacing
                n_old = conn.basis.n[face[out]]
                n_new = conn.basis.n[fi]
                near &= (n_old * n_new).sum(1) > 0.0
                bc = barycentric(C, V0[F[fi, 0]], V0[F[fi, 1]], V0[F[fi, 2]])
                idx = np.nonzero(out)[0]
                nf[idx[near]] = fi[near]
                nb[idx[near]] = np.clip(np.asarray(bc)[near], 0.0, 1.0)
                nb[idx[near]] /= nb[idx[near]].sum(axis=1, keepdims=True)
                # a refused step stops where it leaves the triangle, on its edge
                far = idx[~near]
                d = nb[far] - bary[far]
                with np.errstate(divide="ignore", invalid="ignore"):
                    tmax = np.where(d < 0, -bary[far] / d, np.inf).min(axis=1)
                nb[far] = np.clip(bary[far] + np.clip(tmax, 0.0, 1.0)[:, None] * d, 0.0, 1.0)
                nb[far] /= nb[far].sum(axis=1, keepdims=True)
                report["refused"] += int((~near).sum())
            if rim is not None and slide_idx.size:
                d_s = np.clip(eta * ds, -step_cap, step_cap)
                sk, st = slide(rim, rk, rt, d_s)
                nf[slide_idx], nb[slide_idx] = rim_points(rim, sk, st)
            Pn = _positions(frames, F, nf, nb)
            # a step onto a part of the surface that only touches this one on the
            # reference (closed lips, fingers side by side) moves far on other frames
            moved_face = np.nonzero(nf != face)[0]
            if moved_face.size:
                dk = np.linalg.norm(Pn[:, moved_face] - P[:, moved_face], axis=2)
                jump = dk.max(axis=0) > JUMP_RATIO * dk[0] + 1e-9 * spacing
                if jump.any():
                    back = moved_face[jump]
                    nf[back], nb[back] = face[back], bary[back]
                    Pn[:, back] = P[:, back]
                    report["refused"] += int(jump.sum())
            # no quad may turn inside out or close to it on any frame: a quad whose
            # scaled Jacobian would fall below MIN_JACOBIAN (or below its current value
            # when it is already lower) keeps its vertices where they were
            sj_new = _min_jacobians(Pn, Q)
            worse = (sj_new < np.minimum(sj, MIN_JACOBIAN)).any(axis=0)
            if worse.any():
                back = np.unique(Q[worse])
                nf[back], nb[back] = face[back], bary[back]
                Pn[:, back] = P[:, back]
                # only the quads around the vertices put back change
                reverted[back] = True
                around = reverted[Q].any(axis=1)
                reverted[back] = False
                sj_new[:, around] = _min_jacobians(Pn, Q[around])
            En, gn = _energy(Pn, _normals(vn, F, nf, nb), Q, P0_orig, regularity, chord, anchor, spacing)
            if En < E:
                face, bary, P, E, g, sj = nf, nb, Pn, En, gn, sj_new
                eta = min(eta * 1.5, 4.0)
                accepted = True
                break
            eta *= 0.5
        report["iterations"] = it + 1
        if not accepted:
            break
        history.append(E)
        if len(history) > STALL_ITERATIONS:
            start = history[-1 - STALL_ITERATIONS]
            if start - E <= STALL_TOLERANCE * abs(start):
                report["stalled"] = True
                break
    report["energy_after"] = E
    report["moved"] = int(
        (
            (face != face0) | (np.abs(np.einsum("qi,qij->qj", bary, V0[F[face]]) - P0_orig).sum(1) > 1e-12 * spacing)
        ).sum()
    )
    report["seconds"] = time.perf_counter() - t0
    return face, bary, report


def _near_uncovered(V_ref: np.ndarray, Q: np.ndarray, before: np.ndarray, after: np.ndarray, spacing: float):
    """(q,) bool: the quad vertices within two quad edges, at their positions ``before``
    or ``after`` (q, 3), of the input that the quads at ``after`` leave uncovered."""
    from scipy.spatial import cKDTree

    from .check import farther_than

    far = farther_than(V_ref, after, Q, spacing)
    near = np.zeros(before.shape[0], bool)
    if far.any():
        tree = cKDTree(V_ref[far])
        for X in (before, after):
            near |= np.isfinite(tree.query(X, distance_upper_bound=2.0 * spacing)[0])
    return near


def optimize_quad_mesh(seq, conn, qm, spacing: float, params, reference: int = 0, progress: Progress | None = None):
    """:func:`optimize_quads`, then the tips snapped (:func:`~core.quads.tips.snap_to_tips`),
    then, when asked, the quads bent over on some frame unfolded (:func:`~core.quads.unfold.unfold_quads`),
    on a :class:`~core.quads.extraction.QuadMesh` of ``seq``; each kept only when it
    leaves a valid mesh valid.

    Parameters
    ----------
    seq : MeshSequence
    conn : FaceConnection
        Of the reference frame ``reference``.
    qm : QuadMesh
    spacing : float
        Quad edge length.
    params : QuadParams
    reference : int

    Returns
    -------
    QuadMesh
        With the new embedding, ``report["optimization"]``, ``report["tips"]`` and
        ``report["unfold"]``.
    """
    from dataclasses import replace

    from .check import check_quad_mesh, reference_topology
    from .tips import snap_to_tips

    idx = [reference] + [int(i) for i in sample_frames(seq.n_frames, params.max_frames, reference) if i != reference]
    frames = np.stack([seq.frame(i) for i in idx])
    before = qm.report.get("validity") or {}
    ref = reference_topology(conn.V, conn.F, conn.topo)

    def check(face, bary):
        V = carry(conn.V, conn.F, face, bary)
        c = check_quad_mesh(conn.V, conn.F, qm.Q, V, face, spacing, before.get("flipped", 0), ref)
        c.update({k: before[k] for k in ("map_flipped", "fold_region_triangles") if k in before})
        return V, c

    report = dict(qm.report)
    face, bary, V, valid = qm.face, qm.bary, qm.V, before
    if params.optimize and params.iterations > 0:
        # sliding vertices can uncover a thin tip or a ridge: the optimisation may not turn
        # a valid quad mesh into an invalid one; it is tried with a third of the steps, then dropped
        schedule = [params.iterations] + ([params.iterations // 3] if params.iterations >= 3 else [])
        shortened = ""
        for iterations in schedule:
            f1, b1, rep = optimize_quads(
                conn,
                frames,
                qm.Q,
                qm.face,
                qm.bary,
                spacing,
                iterations,
                params.regularity,
                params.chord_weight,
                params.anchor_weight,
                progress,
                qm.pinned,
                params.slide_boundary,
                ref.labels,
            )
            rep["frames"] = len(idx)
            V1, c1 = check(f1, b1)
            if c1["valid"] or not before.get("valid"):
                break
            shortened = shortened or "; ".join(c1["problems"])
        if shortened:
            rep["shortened_because"] = shortened
        if not c1["valid"] and before.get("valid"):
            rep["reverted_because"] = "; ".join(c1["problems"])
        else:
            rep["iterations_allowed"] = iterations
            face, bary, V, valid = f1, b1, V1, c1
        report["optimization"] = rep
    held_tips = np.zeros(face.size, bool) if qm.pinned is None else np.asarray(qm.pinned, bool)
    if params.snap_tips:
        # after the optimisation, which would slide them off; then a few more of its
        # steps with the snapped vertices held, to square the quads around them again
        prog = as_progress(progress)
        prog.update("tips", 0.0)
        f1, b1, snapped, tips = snap_to_tips(
            conn.V, conn.F, frames, qm.Q, face, bary, spacing, qm.pinned, prog, conn.topo, ref.labels
        )
        if qm.pinned is not None:
            snapped = snapped | qm.pinned
        if tips["snapped"] and params.optimize and params.iterations >= 3:
            f1, b1, rep2 = optimize_quads(
                conn,
                frames,
                qm.Q,
                f1,
                b1,
                spacing,
                params.iterations // 3,
                params.regularity,
                params.chord_weight,
                params.anchor_weight,
                progress,
                snapped,
                params.slide_boundary,
                ref.labels,
            )
            tips["optimization_steps"] = rep2["iterations"]
        if tips["snapped"]:
            V1, c1 = check(f1, b1)
            # a snap that breaks a valid mesh is not kept
            if c1["valid"] or not valid.get("valid"):
                face, bary, V, valid = f1, b1, V1, c1
                held_tips = snapped
            else:
                tips["reverted_because"] = "; ".join(c1["problems"])
        report["tips"] = tips
    if params.unfold:
        from .unfold import unfold_frame_count, unfold_quads

        # on more frames than the optimisation's sample: a quad folds on a single frame
        n_unf = unfold_frame_count(seq.n_frames, frames.shape[1], params.max_frames)
        extra = [int(i) for i in sample_frames(seq.n_frames, n_unf, reference) if int(i) not in idx]
        if extra:
            frames = np.concatenate([frames, np.stack([seq.frame(i) for i in extra])])
        # the boundaries and the tips stay where they are
        held = _fixed_vertices(conn, face, bary) | quad_boundary_vertices(qm.Q, face.size) | held_tips
        f1, b1, unf = unfold_quads(conn.V, conn.F, frames, qm.Q, face, bary, held, ref.labels, spacing=spacing)
        if unf["moved"]:
            V1, c1 = check(f1, b1)
            if not c1["valid"] and valid.get("valid") and c1.get("uncovered_quads", 0.0) > 0.0:
                # the moves that uncovered the input (off a thin part's tube): the
                # vertices within two quad edges of it held, and unfolded once more
                near = _near_uncovered(conn.V, qm.Q, V, V1, spacing)
                f2, b2, unf2 = (face, bary, {"moved": 0})
                if near.any():
                    f2, b2, unf2 = unfold_quads(
                        conn.V, conn.F, frames, qm.Q, face, bary, held | near, ref.labels, spacing=spacing
                    )
                V2, c2 = check(f2, b2) if unf2["moved"] else (None, {"valid": False})
                if c2["valid"]:
                    seconds = unf["seconds"] + unf2["seconds"]
                    unf = dict(unf2, held_near_uncovered=int((near & ~held).sum()), seconds=seconds)
                    f1, b1, V1, c1 = f2, b2, V2, c2
            # moves that break a valid mesh (a tip uncovered) are not kept
            if c1["valid"] or not valid.get("valid"):
                face, bary, V, valid = f1, b1, V1, c1
            else:
                unf["reverted_because"] = "; ".join(c1["problems"])
        report["unfold"] = unf
    if face is qm.face:
        return replace(qm, report=report)
    return replace(qm, V=V, face=face, bary=bary, report=dict(report, validity=valid))
