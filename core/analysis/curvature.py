"""Per-face principal curvature directions and their stability over the poses.

Used for the shape fallback of the field (soft constraints where the deformation says
little) and for the optional hard constraints (faces whose curvature anisotropy is
high in *every* pose, as in the paper).

Per face, a shape operator is fitted to the change of the vertex normals along its
edges and smoothed over two rings (see :func:`face_shape_operators`; rigid-motion
invariant, unlike libigl's quadric fitting, whose results changed by up to 0.08 in
anisotropy under a rotation here). Anisotropy of a face in one pose:

    a = |k1 - k2| / (|k1| + |k2| + k_ref),  k_ref = 10 / sqrt(surface area)

in [0, 1): 0 on flat or umbilic regions, near 1 on thin cylinders; k_ref keeps
curvature radii above a tenth of the model's size from counting (the surface area
sets the size because, unlike a bounding box, it does not change with rotation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..geometry import TangentBasis, face_areas, tangent_basis, vertex_normals
from ..io import MeshSequence
from ..progress import Progress, as_progress


@dataclass(frozen=True)
class CurvatureResult:
    """Curvature facts per face of the reference mesh.

    Attributes
    ----------
    angle : (m,) float64
        Principal direction (a cross: mod pi/2) on the reference pose, in the
        reference faces' tangent basis.
    anisotropy_ref : (m,) float64
        Anisotropy on the reference pose.
    anisotropy_min : (m,) float64
        Smallest anisotropy over the sampled poses.
    stability : (m,) float64
        Resultant length of the per-pose cross directions (weighted by anisotropy),
        in [0, 1]: 1 when every pose has the same principal cross.
    frames : (f,) int64
        The poses used.
    bending_max : (m,) float64
        Largest max(|k1|, |k2|) over the sampled poses (inverse length): where the
        surface bends most in some pose.
    k_ref : float
        The curvature scale of the anisotropy, 10 / sqrt(reference surface area).
    """

    angle: np.ndarray
    anisotropy_ref: np.ndarray
    anisotropy_min: np.ndarray
    stability: np.ndarray
    frames: np.ndarray
    bending_max: np.ndarray
    k_ref: float


def face_shape_operators(V: np.ndarray, F: np.ndarray, basis: TangentBasis, rings: int = 2) -> np.ndarray:
    """Smoothed shape operator of each face as a 3D tensor, (m, 3, 3) float64.

    Per face, the 2x2 shape operator S fits the change of the vertex normals along
    its edges (S e = dn, least squares, as Rusinkiewicz 2004); it is lifted to a 3D
    tensor and averaged ``rings`` times over the faces around each vertex (area
    weighted), which is invariant to rigid motions.
    """
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int64)
    N = np.ascontiguousarray(vertex_normals(V, F), np.float64)
    x = np.ascontiguousarray(basis.x, np.float64)
    y = np.ascontiguousarray(basis.y, np.float64)
    T = _face_tensors(V, F, N, x, y)
    area = np.ascontiguousarray(face_areas(V, F), np.float64)
    for _ in range(rings):
        T = _ring_average(T, F, area, V.shape[0])
    return T


@numba.njit(cache=True, nogil=True)
def _face_tensors(V, F, N, x, y):  # pragma: no cover - compiled
    """Per face, the least-squares S (S e = dn on the three edges, unknowns s00, s01,
    s11 with a ridge of 1e-12 of the trace) lifted to 3D: T = s00 x x^T + s01 (x y^T + y x^T) + s11 y y^T."""
    m = F.shape[0]
    T = np.empty((m, 3, 3))
    A = np.empty((3, 3))
    r = np.empty(3)
    for f in range(m):
        A[:] = 0.0
        r[:] = 0.0
        for k in range(3):
            a, b = F[f, k], F[f, (k + 1) % 3]
            ex = ey = dx = dy = 0.0
            for d in range(3):
                e = V[b, d] - V[a, d]
                dn = N[b, d] - N[a, d]
                ex += e * x[f, d]
                ey += e * y[f, d]
                dx += dn * x[f, d]
                dy += dn * y[f, d]
            # rows (ex, ey, 0) -> dx and (0, ex, ey) -> dy
            A[0, 0] += ex * ex
            A[0, 1] += ex * ey
            A[1, 1] += ey * ey + ex * ex
            A[1, 2] += ex * ey
            A[2, 2] += ey * ey
            r[0] += ex * dx
            r[1] += ey * dx + ex * dy
            r[2] += ey * dy
        A[1, 0] = A[0, 1]
        A[2, 1] = A[1, 2]
        A[0, 2] = A[2, 0] = 0.0
        # the ridge relative to the face's size: an absolute one outweighs the edges of
        # a mesh in small units (edges of 1e-5 give entries of 1e-10)
        tr = A[0, 0] + A[1, 1] + A[2, 2]
        if not tr > 0.0:  # all three corners at one point
            T[f] = 0.0
            continue
        for i in range(3):
            A[i, i] += 1e-12 * tr
        # symmetric 3x3 solve by cofactors (A is positive definite thanks to the ridge)
        c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[1, 2]
        c01 = A[0, 2] * A[1, 2] - A[0, 1] * A[2, 2]
        c02 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
        c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[0, 2]
        c12 = A[0, 2] * A[0, 1] - A[0, 0] * A[1, 2]
        c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[0, 1]
        det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
        s0 = (c00 * r[0] + c01 * r[1] + c02 * r[2]) / det
        s1 = (c01 * r[0] + c11 * r[1] + c12 * r[2]) / det
        s2 = (c02 * r[0] + c12 * r[1] + c22 * r[2]) / det
        for i in range(3):
            for j in range(3):
                T[f, i, j] = (
                    s0 * x[f, i] * x[f, j] + s1 * (x[f, i] * y[f, j] + y[f, i] * x[f, j]) + s2 * y[f, i] * y[f, j]
                )
    return T


@numba.njit(cache=True, nogil=True)
def _ring_average(T, F, area, n):  # pragma: no cover - compiled
    """Area-weighted mean of T over the faces around each vertex, then the mean of a
    face's three vertices."""
    acc = np.zeros((n, 3, 3))
    w = np.zeros(n)
    m = F.shape[0]
    for f in range(m):
        for k in range(3):
            v = F[f, k]
            w[v] += area[f]
            for i in range(3):
                for j in range(3):
                    acc[v, i, j] += area[f] * T[f, i, j]
    for v in range(n):
        inv = 1.0 / max(w[v], 1e-300)
        for i in range(3):
            for j in range(3):
                acc[v, i, j] *= inv
    out = np.empty((m, 3, 3))
    for f in range(m):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        for i in range(3):
            for j in range(3):
                out[f, i, j] = (acc[a, i, j] + acc[b, i, j] + acc[c, i, j]) / 3.0
    return out


def curvature_scale(V: np.ndarray, F: np.ndarray) -> float:
    """k_ref = 10 / sqrt(surface area) (see the module docstring)."""
    area = face_areas(V, F).sum()
    return 10.0 / max(float(np.sqrt(area)), 1e-300)


def face_curvature(
    V: np.ndarray, F: np.ndarray, basis: TangentBasis | None = None, rings: int = 2, k_ref: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Principal cross angle and anisotropy per face of one pose (see
    :func:`face_principal_curvature`)."""
    angle, aniso, _ = face_principal_curvature(V, F, basis, rings, k_ref)
    return angle, aniso


def face_principal_curvature(
    V: np.ndarray, F: np.ndarray, basis: TangentBasis | None = None, rings: int = 2, k_ref: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Principal cross angle, anisotropy and bending per face of one pose.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    basis : TangentBasis, optional
        Basis the angle is expressed in (default: the pose's own face bases).
    rings : int
        Smoothing rings of the shape operator.
    k_ref : float, optional
        Curvature scale (default 10 / sqrt(surface area)).

    Returns
    -------
    angle : (m,) float64
        Direction of the larger (algebraic) principal curvature, mod pi/2 as a cross.
    anisotropy : (m,) float64
    bending : (m,) float64
        max(|k1|, |k2|), in inverse length units.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    basis = basis or tangent_basis(V, F)
    if k_ref is None:
        k_ref = curvature_scale(V, F)
    T = face_shape_operators(V, F, basis, rings)
    x, y = basis.x, basis.y
    sxx = np.einsum("mi,mij,mj->m", x, T, x)
    sxy = np.einsum("mi,mij,mj->m", x, T, y)
    syy = np.einsum("mi,mij,mj->m", y, T, y)
    diff = np.hypot(sxx - syy, 2.0 * sxy)
    tr = sxx + syy
    l1 = 0.5 * (tr + diff)
    l2 = 0.5 * (tr - diff)
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    aniso = diff / (np.abs(l1) + np.abs(l2) + k_ref)
    return angle, aniso, np.maximum(np.abs(l1), np.abs(l2))


def curvature_over_poses(
    seq: MeshSequence, reference: int = 0, max_frames: int = 12, rings: int = 2, progress: Progress | None = None
) -> CurvatureResult:
    """Curvature of the reference pose and its stability over (up to ``max_frames``) poses.

    Per-pose directions are measured in each pose's own face frame (x along the first
    edge), which matches the reference frame's up to the deformation's rotation;
    for the near-isometric motion of characters this is what "the same direction in
    every pose" means.
    """
    prog = as_progress(progress)
    k = seq.n_frames
    idx = np.unique(np.round(np.linspace(0, k - 1, min(max_frames, k))).astype(np.int64))
    idx = np.unique(np.append(idx, reference))
    F = seq.faces
    V_ref = seq.frame(reference)
    ref_basis = tangent_basis(V_ref, F)
    k_ref = curvature_scale(V_ref, F)
    amin = np.full(F.shape[0], np.inf)
    bend = np.zeros(F.shape[0])
    res = np.zeros(F.shape[0], dtype=complex)
    wsum = np.zeros(F.shape[0])
    angle_ref = aniso_ref = np.zeros(0)  # set on the reference frame, which idx holds
    for j, i in enumerate(idx):
        prog.update("curvature", j / len(idx))
        V = V_ref if i == reference else seq.frame(int(i))
        basis = ref_basis if i == reference else tangent_basis(V, F)
        ang, an, b = face_principal_curvature(V, F, basis, rings=rings, k_ref=k_ref)
        bend = np.maximum(bend, b)
        if i == reference:
            angle_ref, aniso_ref = ang, an
        amin = np.minimum(amin, an)
        res += an * np.exp(4j * ang)
        wsum += an
    prog.update("curvature", 1.0)
    stability = np.where(wsum > 0, np.abs(res) / np.maximum(wsum, 1e-300), 0.0)
    return CurvatureResult(
        angle=angle_ref,
        anisotropy_ref=aniso_ref,
        anisotropy_min=amin,
        stability=np.clip(stability, 0.0, 1.0),
        frames=idx,
        bending_max=bend,
        k_ref=float(k_ref),
    )
