"""Carrying a quad mesh onto every frame of the animation (:func:`core.geometry.carry`).

Each quad vertex keeps a triangle of the reference mesh and barycentric coordinates
in it; on frame i its position is the same combination of that triangle's corners
on frame i. For a quad mesh that comes without them (made by another tool), they are
found by the closest point on the reference frame (libigl's AABB tree).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..geometry import carry
from ..io import MeshSequence
from ..progress import Progress, as_progress


def carry_sequence(
    seq: MeshSequence, face: np.ndarray, bary: np.ndarray, progress: Progress | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(i, positions (q, 3))`` for every frame of a sequence, streaming."""
    prog = as_progress(progress)
    F = seq.faces
    for i, V in seq.iter_frames(progress=prog):
        yield i, carry(V, F, face, bary)


def embed_points(V_ref: np.ndarray, F: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest-point embedding of points on the reference mesh.

    Parameters
    ----------
    V_ref : (n, 3) float
    F : (m, 3) int
    points : (q, 3) float

    Returns
    -------
    face : (q,) int64
    bary : (q, 3) float64
    distance : (q,) float64
        Distance from each point to the surface.
    """
    import igl

    V_ref = np.ascontiguousarray(V_ref, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    P = np.ascontiguousarray(points, dtype=np.float64)
    d2, face, C = igl.point_mesh_squared_distance(P, V_ref, F)
    face = np.asarray(face, dtype=np.int64)
    A, B, Cc = V_ref[F[face, 0]], V_ref[F[face, 1]], V_ref[F[face, 2]]
    return face, barycentric(C, A, B, Cc), np.sqrt(np.maximum(d2, 0.0))


def barycentric(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (p, 3) of points P (p, 3) in triangles (A, B, C), each
    (p, 3); finite on triangles of zero area too (see :func:`_degenerate_bary`)."""
    import igl

    bary = np.asarray(
        igl.barycentric_coordinates(
            np.ascontiguousarray(P, np.float64),
            np.ascontiguousarray(A, np.float64),
            np.ascontiguousarray(B, np.float64),
            np.ascontiguousarray(C, np.float64),
        ),
        dtype=np.float64,
    ).reshape(-1, 3)
    bad = ~np.isfinite(bary).all(axis=1)
    if bad.any():
        # a point on a triangle of zero area (a segment or a point): its coordinates
        # along the triangle's longest edge
        bary[bad] = _degenerate_bary(np.asarray(P)[bad], np.asarray(A)[bad], np.asarray(B)[bad], np.asarray(C)[bad])
    return bary


def _degenerate_bary(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (p, 3) of points P on zero-area triangles (A, B, C):
    on the longest edge, by projection (a triangle collapsed to a point: its first
    corner)."""
    corners = np.stack([A, B, C], axis=1)  # (p, 3, 3)
    edges = [(0, 1), (1, 2), (2, 0)]
    lengths = np.stack([((corners[:, j] - corners[:, i]) ** 2).sum(1) for i, j in edges], axis=1)
    which = np.argmax(lengths, axis=1)
    out = np.zeros((P.shape[0], 3))
    for k, (i, j) in enumerate(edges):
        sel = which == k
        if not sel.any():
            continue
        a, b = corners[sel, i], corners[sel, j]
        ll = lengths[sel, k]
        t = np.where(ll > 0, ((P[sel] - a) * (b - a)).sum(1) / np.where(ll > 0, ll, 1.0), 0.0)
        t = np.clip(t, 0.0, 1.0)
        out[sel, i] = 1.0 - t
        out[sel, j] = t
    return out
