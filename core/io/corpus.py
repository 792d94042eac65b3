"""A robustness corpus: small, awkward but valid animated triangle meshes.

The corpus exercises the corners of the input space that well-behaved demo meshes
never reach: several components (some smaller than one output quad), high genus,
tiny boundary loops, high-valence vertices, slivers and near-zero-area triangles,
thin tubes, many small holes, very coarse and very fine tessellations, an edge of
five faces. A test and
a sweep benchmark run the quad-meshing pipeline on each entry and check that the
result is a valid quad mesh.

Every entry is a zero-argument builder in :data:`CORPUS` returning a
:class:`MeshSequence` of :data:`N_FRAMES` frames made by one shared deformation
(:func:`deform`): frame 0 is the rest pose, the later frames bend the mesh and
stretch it non-uniformly. Every mesh passes :func:`core.io.validation.check_mesh`
without warnings (edge- and vertex-manifold, consistently oriented, no
unreferenced vertices, no degenerate face) and closed pieces face outward, after
the reading's repair for ``shared_edge``, whose input has an edge of five faces. The
static shapes reuse the generators of :mod:`core.io.demo`; building the whole corpus
takes well under a second.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..geometry import boundary_loops, edge_topology
from ..io import demo
from .sequence import MeshSequence

#: Frames per corpus sequence (frame 0 is the rest pose).
N_FRAMES = 4
#: Bend of the longest bounding-box axis at the last frame (radians of arc).
BEND_ANGLE = np.pi / 3
#: Amplitude of the stretch along the longest axis (varies along it).
STRETCH_ALONG = 0.3
#: Widening of the middle axis from one end of the longest axis to the other.
WIDEN = 0.4


# ----------------------------------------------------------------------------- animation


def deform(V: np.ndarray, t: float, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> np.ndarray:
    """Apply the corpus deformation at strength ``t`` to points ``V``.

    In the frame of the bounding box ``[lo, hi]`` with axes sorted by extent
    (longest ``a``, middle ``b``, shortest ``w``): the coordinate along ``a`` is
    stretched by a factor varying between ``1 - t STRETCH_ALONG`` and
    ``1 + t STRETCH_ALONG`` along it, the coordinate along ``b`` is widened by a
    factor growing from 1 to ``1 + t WIDEN`` along ``a``, then the ``a`` axis is
    bent into a circular arc of angle ``t BEND_ANGLE`` towards ``+w``. Each step
    is a diffeomorphism with a positive Jacobian determinant, so triangles are
    not flipped; on a line parallel to ``b`` the map is affine, so a sliver whose
    long edge is parallel to ``b`` stays a valid sliver at any thinness.

    Parameters
    ----------
    V : (n, 3) float
        Points to deform.
    t : float
        Strength in [0, 1]; 0 returns a copy of ``V``.
    lo, hi : (3,) float, optional
        Bounding box defining the axes and scale (default: that of ``V``).

    Returns
    -------
    (n, 3) float64
    """
    V = np.asarray(V, dtype=np.float64)
    if t == 0:
        return V.copy()
    lo = V.min(axis=0) if lo is None else np.asarray(lo, dtype=np.float64)
    hi = V.max(axis=0) if hi is None else np.asarray(hi, dtype=np.float64)
    ext = hi - lo
    a, b, w = np.argsort(-ext, kind="stable")
    L = float(ext[a])
    P = V - (lo + hi) / 2.0
    u = P[:, a] / L  # in [-1/2, 1/2]
    # d(u2)/du = 1 + t STRETCH_ALONG cos(2 pi u) > 0: compressed at the ends, stretched in the middle
    u2 = u + t * STRETCH_ALONG / (2 * np.pi) * np.sin(2 * np.pi * u)
    pb = P[:, b] * (1.0 + t * WIDEN * (u + 0.5))
    pw = P[:, w]
    theta = t * BEND_ANGLE
    R = L / theta  # >= L > |pw|, so the bend's Jacobian (R - pw) / R stays positive
    ang = u2 * theta
    Q = np.empty_like(P)
    Q[:, a] = (R - pw) * np.sin(ang)
    Q[:, b] = pb
    Q[:, w] = R - (R - pw) * np.cos(ang)
    return Q + (lo + hi) / 2.0


def animate(V: np.ndarray, F: np.ndarray, name: str, n_frames: int = N_FRAMES) -> MeshSequence:
    """A sequence of ``n_frames`` frames of the static mesh under :func:`deform`.

    Parameters
    ----------
    V : (n, 3) float
        Rest pose (frame 0, kept exactly).
    F : (m, 3) int
    name : str
        Corpus name, used in the sequence's ``source``.
    n_frames : int

    Returns
    -------
    MeshSequence
        Validated on frame 0 (``check_mesh``).
    """
    V = np.asarray(V, dtype=np.float64)
    lo, hi = V.min(axis=0), V.max(axis=0)
    ts = np.linspace(0.0, 1.0, n_frames)
    frames = np.stack([deform(V, float(t), lo, hi) for t in ts])
    names = ["rest"] + [f"t={t:.2f}" for t in ts[1:]]
    return MeshSequence.from_arrays(frames, F, names, source=f"corpus:{name}")


# ----------------------------------------------------------------------------- mesh surgery


def _compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices and renumber: ``V`` (n, 3), ``F`` (m, 3) -> (n', 3), (m, 3)."""
    used = np.unique(F)
    remap = np.full(V.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return V[used].copy(), remap[F]


def _merge(*parts: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate meshes ``(V_i (n_i, 3), F_i (m_i, 3))`` into one, offsetting indices."""
    Vs, Fs, base = [], [], 0
    for V, F in parts:
        Vs.append(np.asarray(V, dtype=np.float64))
        Fs.append(np.asarray(F, dtype=np.int64) + base)
        base += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


def _fan(loop: np.ndarray, apex: int) -> np.ndarray:
    """Triangles (k, 3) closing a boundary ``loop`` (k,) (as from ``boundary_loops``) with a fan to ``apex``.

    The loop runs in its faces' orientation, so the fan traverses each loop edge
    the other way round and the result is consistently oriented.
    """
    nxt = np.roll(loop, -1)
    return np.stack([nxt, loop, np.full_like(loop, apex)], axis=1)


def _stitch(loop: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """Triangles (2k, 3) of a tube band from a boundary ``loop`` (k,) to a new ``ring`` (k,) of vertices.

    ``ring[i]`` lies over ``loop[i]``; the band's far side, ``ring``, is again a
    boundary loop in the orientation ``_fan`` and ``_stitch`` expect.
    """
    ln, rn = np.roll(loop, -1), np.roll(ring, -1)
    return np.concatenate([np.stack([ln, loop, ring], 1), np.stack([ln, ring, rn], 1)])


def _split_edges(V: np.ndarray, F: np.ndarray, edges: np.ndarray, eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split interior edges very near their first endpoint, making two needles per edge.

    Edge ``(p, q)`` with faces ``(p, q, c)`` and ``(q, p, d)`` gets a vertex
    ``m = p + eps (q - p)``; the faces become ``(p, m, c), (m, q, c), (q, m, d),
    (m, p, d)``. The needles ``(p, m, c)`` and ``(m, p, d)`` have a short edge of
    relative length ``eps``, which a smooth deformation keeps short but nonzero.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    edges : (s,) int
        Indices into ``edge_topology(F).edges`` of interior edges no two of which share a face.
    eps : (s,) float
        Split position of each edge, in (0, 1).

    Returns
    -------
    V : (n + s, 3) float64
    F : (m + 2 s, 3) int64
    """
    topo = edge_topology(F)
    f1, f2 = topo.edge_faces[edges, 0], topo.edge_faces[edges, 1]
    if (f1 < 0).any() or (f2 < 0).any() or np.unique(np.concatenate([f1, f2])).size != 2 * edges.size:
        raise ValueError("edges to split must be interior and share no face")

    def rotated(f):  # each face rolled so that the split edge comes first
        k = np.argmax(topo.face_edges[f] == edges[:, None], axis=1)
        return np.stack([F[f, k], F[f, (k + 1) % 3], F[f, (k + 2) % 3]], axis=1)

    (p, q, c), (_, _, d) = rotated(f1).T, rotated(f2).T
    m = V.shape[0] + np.arange(edges.size)
    Vn = np.concatenate([V, V[p] + eps[:, None] * (V[q] - V[p])])
    keep = np.ones(F.shape[0], dtype=bool)
    keep[f1] = keep[f2] = False
    Fn = np.concatenate(
        [F[keep], np.stack([p, m, c], 1), np.stack([m, q, c], 1), np.stack([q, m, d], 1), np.stack([m, p, d], 1)]
    )
    return Vn, Fn


def _vertex_distances(F: np.ndarray, n: int, sources: int | np.ndarray, limit: float = np.inf) -> np.ndarray:
    """Edge-hop distance (n,) to the nearest of vertices ``sources`` (inf beyond ``limit``)."""
    e = edge_topology(F).edges
    adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return dijkstra(adj, directed=False, indices=sources, unweighted=True, limit=limit, min_only=True)


def _spread_faces(V: np.ndarray, F: np.ndarray, k: int) -> np.ndarray:
    """``k`` face indices, far apart (farthest-point sampling of centroids) and sharing no vertex."""
    C = V[F].mean(axis=1)
    chosen = [0]
    d = np.linalg.norm(C - C[0], axis=1)
    used = set(F[0].tolist())
    while len(chosen) < k:
        for f in np.argsort(-d):
            if not used.intersection(F[f].tolist()):
                break
        else:
            raise ValueError(f"no {k} faces without a shared vertex")
        chosen.append(int(f))
        used.update(F[f].tolist())
        d = np.minimum(d, np.linalg.norm(C - C[f], axis=1))
    return np.array(chosen, dtype=np.int64)


# ----------------------------------------------------------------------------- static meshes


def _components() -> tuple[np.ndarray, np.ndarray]:
    """Seven pieces: a sphere, a torus, three lone triangles, a 2-triangle quad, a tiny sphere."""
    sphere = demo.icosphere(3, radius=1.0)
    Vt, Ft = demo.torus(32, 16, R=0.8, r=0.3)
    torus = (Vt + [3.0, 0.0, 0.0], Ft)
    # pieces of less area than one output quad (0.0073 at 3000 quads over this mesh's area of 22)
    Vs, Fs = demo.icosphere(1, radius=0.01)
    tiny = (Vs + [1.6, -1.2, 0.0], Fs)
    tri = np.array([[0, 1, 2]])
    lone = [
        (np.array([[0, 0, 0], [0.05, 0, 0], [0.025, 0.043, 0]]) + [1.5, 1.2, 0.0], tri),  # equilateral
        (np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.05, 0.03]]) + [1.8, 1.5, 0.3], tri),  # right-angled
        (np.array([[0, 0, 0], [0.15, 0, 0], [0.12, 0.02, 0]]) + [2.2, -1.5, -0.4], tri),
    ]  # obtuse
    quad = (
        np.array([[0, 0, 0], [0.06, 0, 0], [0.06, 0.06, 0], [0, 0.06, 0]]) + [1.7, 0.0, 0.8],
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    return _merge(sphere, torus, *lone, quad, tiny)


def _shared_edge() -> tuple[np.ndarray, np.ndarray]:
    """Two spheres sharing one edge, and a fin (one triangle) on it: an edge of five
    faces, which the reading parts (:mod:`core.io.repair`)."""
    V, F = demo.icosphere(3)
    n = V.shape[0]
    a, b = (int(i) for i in edge_topology(F).edges[0])
    m = 0.5 * (V[a] + V[b])
    normal = m / np.linalg.norm(m)
    # the second sphere is the first mirrored in the plane through the edge normal to m
    V2 = V - 2.0 * ((V - m) @ normal)[:, None] * normal
    F2 = F[:, ::-1] + n  # a mirror turns faces inside out
    F2[F2 == a + n] = a
    F2[F2 == b + n] = b
    side = np.cross(normal, V[b] - V[a])
    apex = m + 0.3 * side / np.linalg.norm(side)
    Vall = np.vstack([V, V2, apex[None]])
    Fall = np.vstack([F, F2, [[a, b, 2 * n]]])
    return _compact(Vall, Fall)


def _triangle_holes(n_holes: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A sphere with ``n_holes`` single triangles removed, far apart (3-edge boundary loops)."""
    V, F = demo.icosphere(3)
    drop = _spread_faces(V, F, n_holes)
    return V, np.delete(F, drop, axis=0)


def _high_valence() -> tuple[np.ndarray, np.ndarray]:
    """A sphere with four fans of valence 40, 36, 20 and 30 replacing k-ring disks.

    The faces within ``k - 1`` hops of a centre vertex are removed and the hole
    (the k-ring: 5k vertices around an icosahedron corner, 6k elsewhere) is closed
    by a fan to the centre itself, so the fan's long, thin triangles stay on the
    sphere's convex side.
    """
    V, F = demo.icosphere(4)
    n = V.shape[0]
    corners = np.arange(12)  # demo.icosphere keeps the icosahedron's valence-5 vertices first
    to_corner = _vertex_distances(F, n, corners)
    # corner 0 with k = 8 first, then each (k, at a corner) centre as far as possible from the disks
    # placed; a non-corner one has no corner in its disk, so its ring has exactly 6k vertices
    placed: list[tuple[int, int, np.ndarray]] = [(0, 8, _vertex_distances(F, n, 0))]
    for k, at_corner in ((6, False), (4, True), (5, False)):
        slack = np.min([d - kc - k for _, kc, d in placed], axis=0)
        allowed = np.isin(np.arange(n), corners) if at_corner else to_corner > k + 1
        slack[~allowed] = -np.inf
        centre = int(np.argmax(slack))
        if slack[centre] < 2:
            raise AssertionError("high_valence: no room for another fan")
        placed.append((centre, k, _vertex_distances(F, n, centre)))
    for centre, k, d in placed:
        F = F[~(d <= k - 1)[F].any(axis=1)]
        (loop,) = [l for l in boundary_loops(F) if d[l[0]] == k]
        F = np.concatenate([F, _fan(loop, centre)])
    return _compact(V, F)


def _slivers(nu: int = 36, nv: int = 24, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A planar grid with caps and needles of relative double area 1e-1 down to 1e-9.

    Left half: vertices moved to ``delta`` cell widths from the midpoint of a grid
    edge parallel to y, giving two caps each (:func:`deform` is affine along y, the
    middle axis, so they stay valid at any thinness). Right half: interior edges split at ``eps`` from an endpoint,
    giving two needles each.
    """
    rng = np.random.default_rng(seed)
    hx, hy = 1.5 / nu, 1.0 / nv
    V, F = demo.grid(nu, nv, size=(1.5, 1.0))
    # caps: even vertices (valence 8, convex square 1-ring) two apart, so no face holds two
    caps = [(i, j) for i in range(2, nu // 2, 2) for j in range(2, nv - 1, 2)]
    delta = 10.0 ** rng.permutation(np.linspace(-1, -9, len(caps)))
    for (i, j), dl in zip(caps, delta):
        # toward edge (i+1, j)-(i+1, j+1): inside the square 1-ring, so all its faces keep their orientation
        V[i * (nv + 1) + j] = [(i + 1 - dl) * hx, (j + 0.5) * hy, 0.0]
    # needles: face-disjoint interior edges right of the caps, in all three directions
    topo = edge_topology(F)
    interior = np.nonzero(topo.edge_count == 2)[0]
    mid = V[topo.edges[interior]].mean(axis=1)
    cand = interior[(mid[:, 0] > (nu // 2 + 1) * hx) & (mid[:, 0] < 1.5 - hx)]
    cand = cand[rng.permutation(cand.size)]
    used = np.zeros(F.shape[0], dtype=bool)
    chosen: list[int] = []
    for e in cand:
        fa, fb = topo.edge_faces[e]
        if not (used[fa] or used[fb]) and len(chosen) < 150:
            chosen.append(int(e))
            used[[fa, fb]] = True
    split = np.array(chosen, dtype=np.int64)
    eps = 10.0 ** rng.uniform(-9, -3, split.size)
    return _split_edges(V, F, split, eps)


def _palm_with_fingers() -> tuple[np.ndarray, np.ndarray]:
    """A box palm with four fingers and a thumb: thin capped tubes (radius 1/30 of length) welded on."""
    s, (nx, ny, nz) = 0.03, (16, 10, 4)
    size = (nx * s, ny * s, nz * s)
    V, F = demo.box(nx, ny, nz, size)
    # (face axis, cell window of the 2x2 hole on the +axis face, tube length); the box spans
    # x, y in [-size/2, size/2], z in [0, size_z]
    origin = np.array([-size[0] / 2, -size[1] / 2, 0.0])
    holes = [(1, {0: (x0, x0 + 2), 2: (1, 3)}, 0.9) for x0 in (1, 5, 9, 13)]
    holes.append((0, {1: (2, 4), 2: (1, 3)}, 0.6))
    C = V[F].mean(axis=1)
    drop = np.zeros(F.shape[0], dtype=bool)
    for axis, window, _ in holes:
        on_face = np.all(np.abs(V[F][:, :, axis] - size[axis] / 2) < 1e-9, axis=1)
        inside = np.ones_like(on_face)
        for ax, (c0, c1) in window.items():
            inside &= (C[:, ax] > origin[ax] + c0 * s) & (C[:, ax] < origin[ax] + c1 * s)
        drop |= on_face & inside
    F = F[~drop]
    loops = boundary_loops(F)
    Vs, Fs = [V], [F]
    n = V.shape[0]
    r, n_along = s, 20
    for axis, window, length in holes:
        centre = origin.copy()
        for ax, (c0, c1) in window.items():
            centre[ax] += (c0 + c1) / 2 * s
        centre[axis] = size[axis] / 2
        (loop,) = [l for l in loops if np.linalg.norm(V[l].mean(0) - centre) < 1e-9]
        normal = np.eye(3)[axis]
        e1, e2 = np.eye(3)[[ax for ax in range(3) if ax != axis]]
        rel = V[loop] - centre
        ang = np.arctan2(rel @ e2, rel @ e1)  # each ring vertex lies over its loop vertex
        circle = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
        prev = loop
        for k in range(1, n_along + 1):
            f = k / n_along
            radius = r * (1.0 - 0.3 * f)  # slight taper to the tip
            ring = n + np.arange(loop.size)
            Vs.append(centre + f * length * normal + radius * circle)
            Fs.append(_stitch(prev, ring))
            prev, n = ring, n + loop.size
        Vs.append((centre + (length + 0.5 * radius) * normal)[None])
        Fs.append(_fan(prev, n))
        n += 1
    return _compact(np.concatenate(Vs), np.concatenate(Fs))  # drops each hole's centre vertex


def _sphere_with_tusks(length: float = 0.8, radius: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """A unit sphere with two thin tapering tubes (tusks: radius 0.03 tapering to 0.012,
    length 0.8) welded on side by side, 0.7 apart: thinner than the quads at most
    targets, so that the quads pass by their bases."""
    V, F = demo.icosphere(4)
    V = V / np.linalg.norm(V, axis=1, keepdims=True)
    dirs = np.array([[0.35, 0.2, 0.92], [-0.35, 0.2, 0.92]])
    tips = [int(np.argmax(V @ (d / np.linalg.norm(d)))) for d in dirs]
    F = F[~np.isin(F, tips).any(axis=1)]
    loops = boundary_loops(F)
    Vs, Fs, n = [V], [F], V.shape[0]
    for t in tips:
        (loop,) = [lp for lp in loops if np.linalg.norm(V[lp].mean(0) - V[t]) < 0.2]
        normal, centre = V[t], V[loop].mean(0)
        e1 = np.cross(normal, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(normal, e1)
        rel = V[loop] - centre
        ang = np.arctan2(rel @ e2, rel @ e1)  # each ring vertex lies over its loop vertex
        circle = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
        r0 = float(np.linalg.norm(rel, axis=1).mean())
        prev, n_along = loop, 24
        for k in range(1, n_along + 1):
            f = k / n_along
            # from the hole's radius down to the tusk's within an eighth of its length
            rad = radius + (r0 - radius) * (1.0 - 8.0 * f) ** 2 if f < 0.125 else radius * (1.0 - 0.6 * f)
            ring = n + np.arange(loop.size)
            Vs.append(centre + f * length * normal + rad * circle)
            Fs.append(_stitch(prev, ring))
            prev, n = ring, n + loop.size
        Vs.append((centre + (length + 0.01) * normal)[None])
        Fs.append(_fan(prev, n))
        n += 1
    return _compact(np.concatenate(Vs), np.concatenate(Fs))


def _holey_plate(nu: int = 42, nv: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """A gently domed open plate with 24 small holes of 3, 4 and 8 edges, well apart."""
    V, F = demo.grid(nu, nv, size=(1.4, 1.0))
    V[:, 2] = 0.06 * np.sin(np.pi * V[:, 0] / 1.4) * np.sin(np.pi * V[:, 1])
    drop = np.zeros(F.shape[0], dtype=bool)
    face_cell = np.concatenate([np.arange(nu * nv)] * 2)  # _grid_faces: t1 of every cell, then t2
    for h, (i, j) in enumerate((i, j) for i in range(4, nu - 3, 6) for j in range(4, nv - 3, 6)):
        kind = h % 4
        if kind == 0:  # one triangle: a 3-edge hole
            drop[i * nv + j] = True
        elif kind == 1:  # one cell: a 4-edge square hole
            drop[face_cell == i * nv + j] = True
        else:  # star of a valence-4 (odd) or valence-8 (even) vertex: 4 or 8 edges
            jj = j + (i + j + (kind == 2)) % 2
            drop |= (F == i * (nv + 1) + jj).any(axis=1)  # demo.grid numbers vertex (i, j) i (nv + 1) + j
    return _compact(V, F[~drop])


def _disk(n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """A round planar disk: a grid with concentric squares pushed onto circles (one boundary loop)."""
    V, F = demo.grid(n, n, size=(2.0, 2.0))  # even n: every corner's two faces share the corner
    P = V[:, :2] - 1.0
    r2 = np.linalg.norm(P, axis=1)
    scale = np.where(r2 > 0, np.abs(P).max(axis=1) / np.where(r2 > 0, r2, 1.0), 1.0)
    V[:, :2] = P * scale[:, None]  # radial factor depends on the angle only: orientation kept
    return V, F


# ----------------------------------------------------------------------------- the corpus


def capsule(
    seg: int = 20, body: int = 8, cap: int = 4, r: float = 0.4, h: float = 1.2
) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """A closed capsule along z (0 .. h + 2r): quads, fans of ``seg`` triangles at the poles.

    Returns
    -------
    V : (n, 3) float64
    polygons : list of int tuples
        Quads and the poles' triangles, outward.
    """
    rings = [
        (r + r * np.sin(-np.pi / 2 + np.pi / 2 * i / cap), r * np.cos(-np.pi / 2 + np.pi / 2 * i / cap))
        for i in range(1, cap + 1)
    ]
    rings += [(r + h * i / body, r) for i in range(1, body)]
    rings += [(r + h + r * np.sin(np.pi / 2 * i / cap), r * np.cos(np.pi / 2 * i / cap)) for i in range(cap)]
    V = (
        [(0.0, 0.0, 0.0)]
        + [
            (rad * np.cos(2 * np.pi * j / seg), rad * np.sin(2 * np.pi * j / seg), z)
            for z, rad in rings
            for j in range(seg)
        ]
        + [(0.0, 0.0, h + 2 * r)]
    )
    top = len(V) - 1
    P: list[tuple[int, ...]] = [(0, 1 + (j + 1) % seg, 1 + j) for j in range(seg)]
    for i in range(len(rings) - 1):
        a, b = 1 + i * seg, 1 + (i + 1) * seg
        P += [(a + j, a + (j + 1) % seg, b + (j + 1) % seg, b + j) for j in range(seg)]
    a = 1 + (len(rings) - 1) * seg
    P += [(a + j, a + (j + 1) % seg, top) for j in range(seg)]
    return np.array(V, dtype=np.float64), P


CORPUS: dict[str, Callable[[], MeshSequence]] = {
    "sphere": lambda: animate(*demo.icosphere(3), "sphere"),
    "torus": lambda: animate(*demo.torus(40, 20), "torus"),
    "genus2": lambda: animate(*demo.holed_plate(2), "genus2"),
    "genus3": lambda: animate(*demo.holed_plate(3), "genus3"),
    "components": lambda: animate(*_components(), "components"),
    "shared_edge": lambda: animate(*_shared_edge(), "shared_edge"),
    "triangle_holes": lambda: animate(*_triangle_holes(), "triangle_holes"),
    "high_valence": lambda: animate(*_high_valence(), "high_valence"),
    "slivers": lambda: animate(*_slivers(), "slivers"),
    "fingers": lambda: animate(*_palm_with_fingers(), "fingers"),
    "tusks": lambda: animate(*_sphere_with_tusks(), "tusks"),
    "holey_plate": lambda: animate(*_holey_plate(), "holey_plate"),
    "coarse_sphere": lambda: animate(*demo.icosphere(2), "coarse_sphere"),
    "fine_sphere": lambda: animate(*demo.icosphere(4), "fine_sphere"),
    "open_cylinder": lambda: animate(*demo.cylinder(24, 32, radius=0.3, length=1.5), "open_cylinder"),
    "disk": lambda: animate(*_disk(), "disk"),
}
"""Corpus name -> zero-argument builder of its :class:`MeshSequence`."""


def corpus_names() -> list[str]:
    """Names of the corpus entries, in a fixed order."""
    return list(CORPUS)


def corpus_sequence(name: str) -> MeshSequence:
    """Build the corpus sequence ``name``.

    Raises
    ------
    KeyError
        For an unknown name; the message lists the known ones.
    """
    try:
        builder = CORPUS[name]
    except KeyError:
        raise KeyError(f"unknown corpus mesh {name!r} (choose from {', '.join(CORPUS)})") from None
    return builder()
