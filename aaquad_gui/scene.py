"""Geometry for the 3D view, built from the pipeline's arrays (no Qt here).

Each function returns plain numpy arrays: positions, line segments, colours; the view
turns them into Open3D geometries.
"""

from __future__ import annotations

import numpy as np

#: The stretch colour scale, (position in [0, 1], RGB) stops: white = none, through orange to dark red
STRETCH_STOPS = [(0.0, (0.92, 0.92, 0.9)), (0.5, (0.98, 0.6, 0.2)), (1.0, (0.6, 0.05, 0.05))]


def stretch_colors(stretch: np.ndarray, vmax: float | None = None) -> tuple[np.ndarray, float]:
    """Per-face colours (m, 3) of a stretch map (:data:`STRETCH_STOPS`) and the value of the top colour."""
    s = np.asarray(stretch, float)
    vmax = float(np.percentile(s[s > 0], 95)) if vmax is None and (s > 0).any() else (vmax or 1.0)
    t = np.clip(s / max(vmax, 1e-12), 0.0, 1.0)[:, None]
    lo, mid, hi = (np.array(c) for _, c in STRETCH_STOPS)
    return np.where(t < 0.5, lo + (mid - lo) * (2 * t), mid + (hi - mid) * (2 * t - 1)), vmax


def cross_segments(
    V: np.ndarray, F: np.ndarray, d1: np.ndarray, d2: np.ndarray, faces: np.ndarray, scale: float
) -> np.ndarray:
    """Line segments (4 s, 2, 3) drawing a cross at the centroid of each listed face."""
    c = V[F[faces]].mean(1)
    a, b = d1[faces] * scale, d2[faces] * scale
    return np.concatenate([np.stack([c - a, c + a], 1), np.stack([c - b, c + b], 1)])


def transport_directions(V_ref: np.ndarray, V: np.ndarray, F: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Carry tangent directions (m, 3) of the reference faces by each face's deformation to frame V."""
    e1r, e2r = V_ref[F[:, 1]] - V_ref[F[:, 0]], V_ref[F[:, 2]] - V_ref[F[:, 0]]
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    # coordinates of d in the reference edge basis, applied to the deformed edges
    G = np.stack([np.einsum("ij,ij->i", e1r, e1r), np.einsum("ij,ij->i", e1r, e2r), np.einsum("ij,ij->i", e2r, e2r)], 1)
    r1, r2 = np.einsum("ij,ij->i", d, e1r), np.einsum("ij,ij->i", d, e2r)
    det = G[:, 0] * G[:, 2] - G[:, 1] ** 2
    det = np.where(np.abs(det) > 1e-30, det, 1e-30)
    a = (G[:, 2] * r1 - G[:, 1] * r2) / det
    b = (G[:, 0] * r2 - G[:, 1] * r1) / det
    out = a[:, None] * e1 + b[:, None] * e2
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-30)


def surface_normals(Vn: np.ndarray, F: np.ndarray, faces: np.ndarray, bary: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (k, 3) at points given by faces (k,) and barycentric coordinates
    (k, 3) (face centroids when None), interpolated from vertex normals Vn (n, 3)."""
    N = Vn[F[faces]]
    N = N.sum(1) if bary is None else np.einsum("kj,kjd->kd", bary, N)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-30)


def lift(P: np.ndarray, normals: np.ndarray, offset: float) -> np.ndarray:
    """Points (k, ..., 3) moved by ``offset`` along their unit normals (k, 3).

    Lines drawn on the surface (quad edges, crosses) cut through it where it bulges
    between their end points and flicker in and out of the depth test; lifted a
    fraction of an edge length off it they stay in front."""
    P = np.asarray(P, float)
    return P + offset * normals.reshape(normals.shape[:1] + (1,) * (P.ndim - 2) + (3,))


def subsample_faces(V: np.ndarray, F: np.ndarray, max_count: int, seed: int = 0) -> np.ndarray:
    """At most ``max_count`` faces, evenly spread over the surface (for drawing crosses).

    Farthest-point sampling of the face centroids: each next face is the one farthest
    from those already taken, so the crosses keep an even spacing instead of the
    clumps and gaps of a random choice."""
    m = F.shape[0]
    if m <= max_count:
        return np.arange(m)
    c = np.asarray(V, float)[F].mean(1)
    k = max(int(max_count), 1)
    taken = np.empty(k, np.int64)
    taken[0] = int(np.argmin(np.linalg.norm(c - c.mean(0), axis=1)))  # deterministic start
    d = np.linalg.norm(c - c[taken[0]], axis=1)
    for j in range(1, k):
        taken[j] = int(np.argmax(d))
        np.minimum(d, np.linalg.norm(c - c[taken[j]], axis=1), out=d)
    return np.sort(taken)


def surface_area(V: np.ndarray, F: np.ndarray) -> float:
    return float(0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum())


def facing_direction(V: np.ndarray, F: np.ndarray, threshold: float = 0.3) -> np.ndarray | None:
    """The side an open surface faces (unit vector), or None for a closed or folded one:
    the sum of the area-weighted face normals, when it is more than ``threshold`` of
    the total area (0 for a closed surface, 1 for a flat sheet)."""
    n = 0.5 * np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    total = float(np.linalg.norm(n, axis=1).sum())
    a = n.sum(0)
    if total <= 0 or np.linalg.norm(a) < threshold * total:
        return None
    return a / np.linalg.norm(a)


def quad_edges(Q: np.ndarray) -> np.ndarray:
    """Unique edges (e, 2) of a quad mesh."""
    e = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
    return np.unique(np.sort(e, axis=1), axis=0)


def camera_ray(
    eye: np.ndarray, target: np.ndarray, up: np.ndarray, fov_deg: float, aspect: float, x: float, y: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ray (origin, unit direction) through image point (x, y) in [0, 1]^2 (y down)
    of a perspective camera with vertical field of view ``fov_deg``."""
    f = np.asarray(target, float) - np.asarray(eye, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = np.tan(np.radians(fov_deg) / 2)
    d = f + (2 * x - 1) * t * aspect * r + (1 - 2 * y) * t * u
    return np.asarray(eye, float), d / np.linalg.norm(d)


def pick_face(V: np.ndarray, F: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> tuple[int, np.ndarray]:
    """Nearest triangle hit by a ray (Moller-Trumbore on all faces at once).

    Returns
    -------
    face : int
        -1 when nothing is hit.
    point : (3,) float
    """
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-20
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not hit.any():
        return -1, np.zeros(3)
    i = int(np.nonzero(hit)[0][np.argmin(t[hit])])
    return i, origin + t[i] * direction


def constraint_segments(
    V: np.ndarray, F: np.ndarray, faces: np.ndarray, directions: np.ndarray, scale: float
) -> np.ndarray:
    """Segments (h, 2, 3) along each constrained face's fixed direction (h, 3)."""
    c = V[F[faces]].mean(1)
    d = directions * scale
    return np.stack([c - d, c + d], 1)


def quad_triangles(Q: np.ndarray) -> np.ndarray:
    """Two triangles per quad (2 f, 3), for drawing a quad mesh shaded."""
    return np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])


def face_to_vertex(F: np.ndarray, n_vertices: int, values: np.ndarray) -> np.ndarray:
    """Per-face values (m, k) averaged onto the vertices (n, k).

    The view draws the mesh with shared vertices (a third of the vertices that flat
    per-face colours would need to upload every frame)."""
    values = np.asarray(values, float)
    idx = np.asarray(F).ravel()
    cnt = np.maximum(np.bincount(idx, minlength=n_vertices), 1).astype(float)
    flat = values.reshape(values.shape[0], -1)
    w = np.repeat(flat, F.shape[1], axis=0)
    out = np.stack([np.bincount(idx, w[:, k], minlength=n_vertices) for k in range(flat.shape[1])], 1) / cnt[:, None]
    return out.reshape((n_vertices,) + values.shape[1:])


# ----------------------------------------------------------------------------- quad quality
#: colour stops from good (0, the light surface colour) to bad (1)
QUALITY_STOPS = [
    (0.0, (0.86, 0.87, 0.86)),
    (0.25, (0.99, 0.88, 0.42)),
    (0.5, (0.99, 0.58, 0.2)),
    (0.75, (0.84, 0.19, 0.12)),
    (1.0, (0.45, 0.0, 0.28)),
]
#: a fold or a non-convex quad (scaled Jacobian <= 0)
FOLDED_COLOUR = (0.15, 0.0, 0.35)
#: values mapped to the ends of the colour scale: (good, bad) per measure
QUALITY_RANGE = {"angle": (0.0, 30.0), "jacobian": (1.0, 0.5)}


def colormap(t: np.ndarray, stops) -> np.ndarray:
    """Colours (k, 3) of values t (k,) in [0, 1] along piecewise-linear stops [(t, rgb), ...]."""
    t = np.clip(np.asarray(t, float), 0.0, 1.0)
    xs = np.array([s[0] for s in stops])
    cs = np.array([s[1] for s in stops], float)
    return np.stack([np.interp(t, xs, cs[:, k]) for k in range(3)], 1)


def quality_badness(values: np.ndarray, measure: str = "angle") -> np.ndarray:
    """Position (k,) of per-quad quality values on the colour scale (0 good, 1 bad)."""
    good, bad = QUALITY_RANGE[measure]
    return np.clip((np.asarray(values, float) - good) / (bad - good), 0.0, 1.0)


def quality_colors(values: np.ndarray, measure: str = "angle") -> np.ndarray:
    """Per-quad colours (f, 3) of quality values (:func:`core.evaluation.quality.quad_quality`)."""
    cols = colormap(quality_badness(values, measure), QUALITY_STOPS)
    if measure == "jacobian":
        cols[np.asarray(values) <= 0.0] = FOLDED_COLOUR
    return cols


def flat_quads(P: np.ndarray, Q: np.ndarray, colors: np.ndarray | None = None):
    """A quad mesh with one colour per quad: vertices (4 f, 3) unshared, triangles (2 f, 3),
    vertex colours (4 f, 3) (quad j's vertices are 4 j .. 4 j + 3)."""
    f = Q.shape[0]
    V4 = np.asarray(P, float)[Q].reshape(-1, 3)
    base = 4 * np.arange(f)[:, None]
    T = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    C = None if colors is None else np.repeat(np.asarray(colors, float), 4, axis=0)
    return V4, T, C


def quad_outline_segments(P: np.ndarray, Q: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Segments (4 k, 2, 3) around the listed quads."""
    R = np.asarray(P, float)[Q[np.asarray(quads, int)]]
    return np.stack([R, np.roll(R, -1, axis=1)], 2).reshape(-1, 2, 3)


def quad_normals(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Unit normals (f, 3) of quads (cross product of the diagonals)."""
    R = np.asarray(P, float)[Q]
    n = np.cross(R[:, 2] - R[:, 0], R[:, 3] - R[:, 1])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
