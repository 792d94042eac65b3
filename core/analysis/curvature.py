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
    """

    angle: np.ndarray
    anisotropy_ref: np.ndarray
    anisotropy_min: np.ndarray
    stability: np.ndarray
    frames: np.ndarray


def face_shape_operators(V: np.ndarray, F: np.ndarray, basis: TangentBasis, rings: int = 2) -> np.ndarray:
    """Smoothed shape operator of each face as a 3D tensor, (m, 3, 3) float64.

    Per face, the 2x2 shape operator S fits the change of the vertex normals along
    its edges (S e = dn, least squares, as Rusinkiewicz 2004); it is lifted to a 3D
    tensor and averaged ``rings`` times over the faces around each vertex (area
    weighted), which is invariant to rigid motions.
    """
    N = vertex_normals(V, F)
    x, y = basis.x, basis.y
    m = F.shape[0]
    rows = []
    rhs = []
    for k in range(3):
        a, b = F[:, k], F[:, (k + 1) % 3]
        e = V[b] - V[a]
        dn = N[b] - N[a]
        ex, ey = (e * x).sum(1), (e * y).sum(1)
        dx, dy = (dn * x).sum(1), (dn * y).sum(1)
        # unknowns (s00, s01, s11): [ex ey 0; 0 ex ey] s = [dx; dy]
        z = np.zeros(m)
        rows += [np.stack([ex, ey, z], 1), np.stack([z, ex, ey], 1)]
        rhs += [dx, dy]
    A = np.stack(rows, 1)  # (m, 6, 3)
    r = np.stack(rhs, 1)  # (m, 6)
    AtA = np.einsum("mki,mkj->mij", A, A) + 1e-12 * np.eye(3)
    Atr = np.einsum("mki,mk->mi", A, r)
    sol = np.linalg.solve(AtA, Atr[..., None])[..., 0]
    S2 = np.stack([np.stack([sol[:, 0], sol[:, 1]], 1), np.stack([sol[:, 1], sol[:, 2]], 1)], 1)  # (m, 2, 2)
    B = np.stack([x, y], 2)  # (m, 3, 2)
    T = np.einsum("mik,mkl,mjl->mij", B, S2, B)
    area = face_areas(V, F)
    n = V.shape[0]
    for _ in range(rings):
        acc = np.zeros((n, 3, 3))
        w = np.zeros(n)
        for k in range(3):
            np.add.at(acc, F[:, k], area[:, None, None] * T)
            np.add.at(w, F[:, k], area)
        acc /= np.maximum(w, 1e-300)[:, None, None]
        T = (acc[F[:, 0]] + acc[F[:, 1]] + acc[F[:, 2]]) / 3.0
    return T


def curvature_scale(V: np.ndarray, F: np.ndarray) -> float:
    """k_ref = 10 / sqrt(surface area) (see the module docstring)."""
    area = face_areas(V, F).sum()
    return 10.0 / max(float(np.sqrt(area)), 1e-300)


def face_curvature(
    V: np.ndarray, F: np.ndarray, basis: TangentBasis | None = None, rings: int = 2, k_ref: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Principal cross angle and anisotropy per face of one pose.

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
    return angle, aniso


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
    res = np.zeros(F.shape[0], dtype=complex)
    wsum = np.zeros(F.shape[0])
    angle_ref = aniso_ref = np.zeros(0)  # set on the reference frame, which idx holds
    for j, i in enumerate(idx):
        prog.update("curvature", j / len(idx))
        V = V_ref if i == reference else seq.frame(int(i))
        basis = ref_basis if i == reference else tangent_basis(V, F)
        ang, an = face_curvature(V, F, basis, rings=rings, k_ref=k_ref)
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
    )
