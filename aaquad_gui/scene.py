"""Geometry for the 3D view, built from the pipeline's arrays (no Qt here).

Each function returns plain numpy arrays: positions, line segments, colours; the view
turns them into Open3D geometries.
"""
from __future__ import annotations

import numpy as np


def stretch_colors(stretch: np.ndarray, vmax: float | None = None) -> tuple[np.ndarray, float]:
    """Per-face colours (m, 3) of a stretch map (white = none, through orange to dark red)."""
    s = np.asarray(stretch, float)
    vmax = float(np.percentile(s[s > 0], 95)) if vmax is None and (s > 0).any() else (vmax or 1.0)
    t = np.clip(s / max(vmax, 1e-12), 0.0, 1.0)[:, None]
    lo = np.array([0.92, 0.92, 0.9])
    mid = np.array([0.98, 0.6, 0.2])
    hi = np.array([0.6, 0.05, 0.05])
    return np.where(t < 0.5, lo + (mid - lo) * (2 * t), mid + (hi - mid) * (2 * t - 1)), vmax


def cross_segments(V: np.ndarray, F: np.ndarray, d1: np.ndarray, d2: np.ndarray, faces: np.ndarray,
                   scale: float) -> np.ndarray:
    """Line segments (4 s, 2, 3) drawing a cross at the centroid of each listed face."""
    c = V[F[faces]].mean(1)
    a, b = d1[faces] * scale, d2[faces] * scale
    return np.concatenate([np.stack([c - a, c + a], 1), np.stack([c - b, c + b], 1)])


def transport_directions(V_ref: np.ndarray, V: np.ndarray, F: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Carry tangent directions (m, 3) of the reference faces by each face's deformation to frame V."""
    e1r, e2r = V_ref[F[:, 1]] - V_ref[F[:, 0]], V_ref[F[:, 2]] - V_ref[F[:, 0]]
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    # coordinates of d in the reference edge basis, applied to the deformed edges
    G = np.stack([np.einsum("ij,ij->i", e1r, e1r), np.einsum("ij,ij->i", e1r, e2r),
                  np.einsum("ij,ij->i", e2r, e2r)], 1)
    r1, r2 = np.einsum("ij,ij->i", d, e1r), np.einsum("ij,ij->i", d, e2r)
    det = G[:, 0] * G[:, 2] - G[:, 1] ** 2
    det = np.where(np.abs(det) > 1e-30, det, 1e-30)
    a = (G[:, 2] * r1 - G[:, 1] * r2) / det
    b = (G[:, 0] * r2 - G[:, 1] * r1) / det
    out = a[:, None] * e1 + b[:, None] * e2
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-30)


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) of a triangle mesh V (n, 3), F (m, 3)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V, dtype=float)
    for j in range(3):
        np.add.at(vn, F[:, j], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)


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
    """At most ``max_count`` faces, spread over the surface (for drawing crosses)."""
    m = F.shape[0]
    if m <= max_count:
        return np.arange(m)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(m, size=max_count, replace=False))


def quad_edges(Q: np.ndarray) -> np.ndarray:
    """Unique edges (e, 2) of a quad mesh."""
    e = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
    return np.unique(np.sort(e, axis=1), axis=0)


def camera_ray(eye: np.ndarray, target: np.ndarray, up: np.ndarray, fov_deg: float, aspect: float,
               x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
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


def constraint_segments(V: np.ndarray, F: np.ndarray, faces: np.ndarray, directions: np.ndarray,
                        scale: float) -> np.ndarray:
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
    out = np.zeros((n_vertices,) + values.shape[1:])
    cnt = np.zeros(n_vertices)
    for j in range(F.shape[1]):
        np.add.at(out, F[:, j], values)
        np.add.at(cnt, F[:, j], 1.0)
    return out / np.maximum(cnt, 1.0).reshape((-1,) + (1,) * (values.ndim - 1))
