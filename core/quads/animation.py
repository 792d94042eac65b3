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
    bary = igl.barycentric_coordinates(
        np.ascontiguousarray(C), np.ascontiguousarray(A), np.ascontiguousarray(B), np.ascontiguousarray(Cc)
    )
    return face, np.asarray(bary, dtype=np.float64), np.sqrt(np.maximum(d2, 0.0))
