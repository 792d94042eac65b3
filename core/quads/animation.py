"""Carrying a quad mesh onto every frame of the animation.

Each quad vertex keeps a triangle of the reference mesh and barycentric coordinates
in it; on frame i its position is the same combination of that triangle's corners
on frame i. For a quad mesh that comes without them (made by another tool), they are
found by the closest point on the reference frame (libigl's AABB tree).
"""
from __future__ import annotations

from typing import Iterator

import numpy as np

from ..progress import Progress, as_progress


def carry(frame_V: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Positions (q, 3) of embedded points on one frame.

    Parameters
    ----------
    frame_V : (n, 3) float
        The frame's vertex positions.
    F : (m, 3) int
        Triangles (shared by all frames).
    face : (q,) int
        Triangle of each point.
    bary : (q, 3) float
        Barycentric coordinates in that triangle.
    """
    Vt = np.asarray(frame_V, dtype=np.float64)[np.asarray(F)[face]]  # (q, 3, 3)
    return np.einsum("qi,qij->qj", np.asarray(bary, dtype=np.float64), Vt)


def carry_sequence(seq, face: np.ndarray, bary: np.ndarray, progress: Progress | None = None
                   ) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(i, positions (q, 3))`` for every frame of a sequence, streaming."""
    prog = as_progress(progress)
    F = seq.faces
    for i, V in seq.iter_frames(progress=prog):
        yield i, carry(V, F, face, bary)


def carry_all(frames: np.ndarray, F: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Positions (k, q, 3) on all frames (k, n, 3) at once, vectorised."""
    frames = np.asarray(frames, dtype=np.float64)
    idx = np.asarray(F)[face]  # (q, 3)
    return np.einsum("qi,kqij->kqj", np.asarray(bary, dtype=np.float64), frames[:, idx])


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
    bary = igl.barycentric_coordinates(np.ascontiguousarray(C), np.ascontiguousarray(A), np.ascontiguousarray(B),
                                       np.ascontiguousarray(Cc))
    return face, np.asarray(bary, dtype=np.float64), np.sqrt(np.maximum(d2, 0.0))
