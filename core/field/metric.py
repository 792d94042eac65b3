"""The animation's averaged metric: cross field and map square on average over the frames.

The squared length of a tangent vector q (coordinates in a face's reference basis)
on frame i is ``q^T J_i^T J_i q`` (J_i the face's deformation gradient). Its mean over
the frames, ``q^T M q`` with ``M = mean_i J_i^T J_i``, is again a flat metric per face,
and the faces agree on their shared edges (an edge's mean squared length is the same
from either side), so it is a valid intrinsic metric on the reference mesh. A field
and an integer-grid map computed in it give quads that are square on average over the
animation rather than on the reference pose.

That mean weighs each frame by its squared lengths, so a face that stretches to four
times its length on one frame takes its shape mostly from that frame. The
logarithmic (log-Euclidean) mean ``exp(mean_i log J_i^T J_i)`` weighs stretching and
shrinking alike: its conformal part (what sets the corner angles) is the centre of the
frames' shapes, whatever their scale. It is a metric per face only (two faces may give
a shared edge different lengths); the field and the map read the metric face by face
(the map fits its gradients to each face's frame in least squares), so both still work
in it.

In a face, metric coordinates are ``q' = A q`` with ``A = M^(1/2)``. Everything the
field and the map read from the geometry goes through dot products with the face's
basis, so a basis ``x' = A11 x + A12 y``, ``y' = A21 x + A22 y`` (not orthonormal in 3D)
gives metric coordinates directly; :func:`metric_connection` also rescales the areas,
edge weights and angle defects, and keeps ``A`` and the reference basis to turn
angles between the two (:meth:`FaceConnection.from_reference_angles`,
:meth:`FaceConnection.to_3d`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from ..geometry import TangentBasis
from ..progress import Progress, as_progress
from .connection import FaceConnection, angle_defects, edge_weights, wrap_angle

#: smallest eigenvalue of the mean metric, relative to the face's largest: faces that
#: collapse on every frame keep a bounded aspect
MIN_EIGEN_RATIO = 1e-4


def mean_metric(
    frames: Iterable[np.ndarray],
    F: np.ndarray,
    basis: TangentBasis,
    V_ref: np.ndarray,
    s_range: tuple[float, float] = (0.25, 4.0),
    progress: Progress | None = None,
    mean: str = "arithmetic",
) -> np.ndarray:
    """Mean over the frames of each face's metric ``J^T J`` in its reference basis.

    Each frame's ``J^T J`` has its eigenvalues (the squared singular values of J)
    clamped to ``s_range`` squared, as the analysis clamps the singular values: a
    sliver's deformation gradient is not to be trusted.

    Parameters
    ----------
    frames : iterable of (n, 3) float
        Vertex positions of the frames averaged over.
    F : (m, 3) int
    basis : TangentBasis
        The reference faces' bases.
    V_ref : (n, 3) float
        The reference positions (the basis' mesh).
    s_range : (float, float)
        Bounds of the singular values of J.
    progress : Progress, optional
    mean : {"arithmetic", "logarithmic"}
        ``mean_i J_i^T J_i``, or ``exp(mean_i log J_i^T J_i)`` (see the module docstring).

    Returns
    -------
    (m, 2, 2) float64
        Symmetric positive definite; the identity on degenerate reference faces.
    """
    if mean not in ("arithmetic", "logarithmic"):
        raise ValueError(f"unknown mean {mean!r}: 'arithmetic' or 'logarithmic'")
    log = mean == "logarithmic"
    prog = as_progress(progress)
    F = np.asarray(F, np.int64)
    V_ref = np.asarray(V_ref, np.float64)
    e1, e2 = V_ref[F[:, 1]] - V_ref[F[:, 0]], V_ref[F[:, 2]] - V_ref[F[:, 0]]
    # reference edge coordinates: the columns are the two edges in (x, y)
    E = np.empty((F.shape[0], 2, 2))
    E[:, 0, 0], E[:, 0, 1] = (e1 * basis.x).sum(1), (e2 * basis.x).sum(1)
    E[:, 1, 0], E[:, 1, 1] = (e1 * basis.y).sum(1), (e2 * basis.y).sum(1)
    det = E[:, 0, 0] * E[:, 1, 1] - E[:, 0, 1] * E[:, 1, 0]
    ok = np.abs(det) > 1e-12 * np.maximum((e1 * e1).sum(1) + (e2 * e2).sum(1), 1e-300)
    Einv = np.empty_like(E)
    Einv[:, 0, 0], Einv[:, 1, 1] = E[:, 1, 1], E[:, 0, 0]
    Einv[:, 0, 1], Einv[:, 1, 0] = -E[:, 0, 1], -E[:, 1, 0]
    Einv /= np.where(ok, det, 1.0)[:, None, None]
    lo, hi = float(s_range[0]) ** 2, float(s_range[1]) ** 2
    i00, i01, i10, i11 = Einv[:, 0, 0], Einv[:, 0, 1], Einv[:, 1, 0], Einv[:, 1, 1]
    acc = np.zeros((F.shape[0], 3))  # the symmetric sum: (00, 01, 11)
    k = 0
    for V in frames:
        V = np.asarray(V, np.float64)
        a, b = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
        g00, g01, g11 = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
        # J^T J in reference coordinates: E^-T (the frame's edge Gram matrix) E^-1
        h00, h01 = g00 * i00 + g01 * i10, g00 * i01 + g01 * i11
        h10, h11 = g01 * i00 + g11 * i10, g01 * i01 + g11 * i11
        C = np.stack(
            [i00 * h00 + i10 * h10, 0.5 * (i00 * h01 + i10 * h11 + i01 * h00 + i11 * h10), i01 * h01 + i11 * h11], 1
        )
        C[~ok | ~np.isfinite(C).all(axis=1)] = (1.0, 0.0, 1.0)
        C = _clamped(C, lo, hi)
        acc += _spectral(C, np.log) if log else C
        k += 1
        prog.check()
    if k == 0:
        raise ValueError("mean_metric needs at least one frame")
    acc /= k
    if log:
        acc = _spectral(acc, np.exp)
    M = np.empty((F.shape[0], 2, 2))
    M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1] = acc[:, 0], acc[:, 1], acc[:, 1], acc[:, 2]
    M[~ok] = np.eye(2)
    return M


def _clamped(C: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Symmetric 2x2 matrices (t, 3) as (00, 01, 11) with their eigenvalues clamped to
    [lo, hi] (closed form; only the faces out of range are rebuilt)."""
    half_tr = 0.5 * (C[:, 0] + C[:, 2])
    r = np.sqrt(0.25 * (C[:, 0] - C[:, 2]) ** 2 + C[:, 1] ** 2)
    l_hi, l_lo = half_tr + r, half_tr - r
    out = (l_lo < lo) | (l_hi > hi)
    if not out.any():
        return C
    C = C.copy()
    c, rr = C[out], r[out]
    n_hi, n_lo = np.clip(l_hi[out], lo, hi), np.clip(l_lo[out], lo, hi)
    iso = rr <= 1e-15 * np.maximum(np.abs(half_tr[out]), 1e-300)
    # C = l_hi P + l_lo (I - P) with P = (C - l_lo I) / (l_hi - l_lo): the same projector, new eigenvalues
    den = np.where(iso, 1.0, 2.0 * rr)
    p00 = (c[:, 0] - l_lo[out]) / den
    p01 = c[:, 1] / den
    p11 = (c[:, 2] - l_lo[out]) / den
    d = n_hi - n_lo
    new = np.stack([n_lo + d * p00, d * p01, n_lo + d * p11], 1)
    new[iso] = np.stack([n_hi[iso], np.zeros(int(iso.sum())), n_hi[iso]], 1)
    C[out] = new
    return C


def _spectral(C: np.ndarray, fn) -> np.ndarray:
    """``fn`` applied to the eigenvalues of symmetric 2x2 matrices (t, 3) as (00, 01, 11)
    (closed form: the same eigenvectors)."""
    half_tr = 0.5 * (C[:, 0] + C[:, 2])
    r = np.sqrt(0.25 * (C[:, 0] - C[:, 2]) ** 2 + C[:, 1] ** 2)
    f_hi, f_lo = fn(half_tr + r), fn(half_tr - r)
    iso = r <= 1e-15 * np.maximum(np.abs(half_tr), 1e-300)
    den = np.where(iso, 1.0, 2.0 * r)
    # C = l_hi P + l_lo (I - P), P = (C - l_lo I) / (l_hi - l_lo)
    d = np.where(iso, 0.0, f_hi - f_lo)
    p00, p01, p11 = (C[:, 0] - half_tr + r) / den, C[:, 1] / den, (C[:, 2] - half_tr + r) / den
    return np.stack([f_lo + d * p00, d * p01, f_lo + d * p11], 1)


def metric_sqrt(M: np.ndarray) -> np.ndarray:
    """``A = M^(1/2)`` (m, 2, 2) of symmetric positive (semi-)definite 2x2 matrices."""
    w, U = np.linalg.eigh(M)
    w = np.maximum(w, MIN_EIGEN_RATIO * np.maximum(w[:, 1:2], 1e-300))
    return np.einsum("tij,tj,tkj->tik", U, np.sqrt(w), U)


def metric_connection(conn: FaceConnection, M: np.ndarray) -> FaceConnection:
    """``conn`` in the metric ``M`` (m, 2, 2) (given in the faces' bases of ``conn``).

    The returned connection has the same vertices, faces and topology; its basis,
    transport angles, areas, edge weights and angle defects are those of the metric,
    scaled so that the total area is the reference's: the field does not depend on
    the scale, and the map's quad edge (from the target count) and every length the
    map and the checks measure in quad edges on the reference keep their meaning on
    average. Input unchanged.
    """
    A = metric_sqrt(np.asarray(M, np.float64))
    detA = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    A = A * np.sqrt(conn.area.sum() / max(float((conn.area * detA).sum()), 1e-300))
    b = conn.basis
    x2 = A[:, 0, 0, None] * b.x + A[:, 0, 1, None] * b.y
    y2 = A[:, 1, 0, None] * b.x + A[:, 1, 1, None] * b.y
    basis = TangentBasis(x=x2, y=y2, n=b.n.copy())
    V, F, topo = conn.V, conn.F, conn.topo
    ef = conn.e_faces
    ev = V[topo.edges[conn.inner, 1]] - V[topo.edges[conn.inner, 0]]
    q0 = np.stack([(ev * x2[ef[:, 0]]).sum(1), (ev * y2[ef[:, 0]]).sum(1)], 1)
    q1 = np.stack([(ev * x2[ef[:, 1]]).sum(1), (ev * y2[ef[:, 1]]).sum(1)], 1)
    kappa = wrap_angle(np.arctan2(q1[:, 1], q1[:, 0]) - np.arctan2(q0[:, 1], q0[:, 0]))
    detA = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    area = conn.area * detA
    omega = edge_weights(0.5 * ((q0 * q0).sum(1) + (q1 * q1).sum(1)), area, ef)
    corners = np.zeros((F.shape[0], 3))
    for k in range(3):
        a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        c = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        qa = np.stack([(a * x2).sum(1), (a * y2).sum(1)], 1)
        qc = np.stack([(c * x2).sum(1), (c * y2).sum(1)], 1)
        cross = qa[:, 0] * qc[:, 1] - qa[:, 1] * qc[:, 0]
        corners[:, k] = np.arctan2(np.abs(cross), (qa * qc).sum(1))
    defect = angle_defects(F, corners, conn.boundary_vertex)
    return replace(
        conn,
        basis=basis,
        kappa=kappa,
        omega=omega,
        area=area,
        angle_defect=defect,
        metric=A,
        reference_basis=b,
    )
