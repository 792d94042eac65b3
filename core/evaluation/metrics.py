"""The paper's evaluation: how well a quad mesh carried over the animation fits it.

Per frame: the symmetric Hausdorff distance between the input frame and the quad
mesh, sampled in the manner of Metro (vertices plus area-uniform samples on both
surfaces, distances to the other surface through libigl's AABB tree), and the mean
distance, both relative to the reference frame's bounding-box diagonal; the mean
|corner angle - 90 deg| of the quads and the share of corners more than 45 degrees
off. Per mesh: the minimum scaled Jacobian over all frames.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..geometry import carry, face_areas, point_mesh_distances, quads_to_triangles
from ..io import MeshSequence
from ..progress import Progress, as_progress


def sample_surface(V: np.ndarray, F: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points (n, 3) uniformly distributed by area on a triangle mesh."""
    A = face_areas(V, F)
    total = A.sum()
    if total <= 0 or n <= 0:
        return np.zeros((0, 3))
    f = rng.choice(F.shape[0], size=n, p=A / total)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    b = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    return np.einsum("ni,nij->nj", b, V[F[f]])


def surface_distance(
    VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, samples: int = 20000, seed: int = 0
) -> tuple[float, float]:
    """Sampled symmetric Hausdorff and mean distance between two triangle meshes.

    Returns
    -------
    hausdorff : float
        max over both directions of the largest sampled distance.
    mean : float
        Mean of all sampled distances (both directions).
    """
    rng = np.random.default_rng(seed)
    PA = np.concatenate([VA[np.unique(FA)], sample_surface(VA, FA, samples, rng)])
    PB = np.concatenate([VB[np.unique(FB)], sample_surface(VB, FB, samples, rng)])
    dab = point_mesh_distances(PA, VB, FB)
    dba = point_mesh_distances(PB, VA, FA)
    return float(max(dab.max(initial=0), dba.max(initial=0))), float(np.concatenate([dab, dba]).mean())


def corner_angles(V: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Corner angles (f, 4) of quads, in degrees."""
    P = V[Q]
    prev = np.roll(P, 1, axis=1) - P
    nxt = np.roll(P, -1, axis=1) - P
    c = (prev * nxt).sum(2) / np.maximum(np.linalg.norm(prev, axis=2) * np.linalg.norm(nxt, axis=2), 1e-300)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def scaled_jacobians(V: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Scaled Jacobian of each quad (f,): the smallest over its corners of
    (e_next x e_prev) . n / (|e_next| |e_prev|), n the quad's normal (1 for a square,
    <= 0 for a fold or a non-convex quad)."""
    P = V[Q]
    n = np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    prev = np.roll(P, 1, axis=1) - P
    nxt = np.roll(P, -1, axis=1) - P
    cr = np.cross(nxt, prev)
    sj = (cr * n[:, None]).sum(2) / np.maximum(np.linalg.norm(prev, axis=2) * np.linalg.norm(nxt, axis=2), 1e-300)
    return sj.min(axis=1)


@dataclass(frozen=True)
class FrameMetrics:
    frame: int
    hausdorff_rel: float
    mean_dist_rel: float
    angle_dev_deg: float
    corners_off_45: float
    min_scaled_jacobian: float

    def to_dict(self) -> dict:
        return {
            "frame": self.frame,
            "hausdorff_rel": self.hausdorff_rel,
            "mean_dist_rel": self.mean_dist_rel,
            "angle_dev_deg": self.angle_dev_deg,
            "corners_off_45": self.corners_off_45,
            "min_scaled_jacobian": self.min_scaled_jacobian,
        }


def evaluate_frames(
    seq: MeshSequence,
    Q: np.ndarray,
    face: np.ndarray,
    bary: np.ndarray,
    samples: int = 20000,
    frames: Iterable[int] | None = None,
    progress: Progress | None = None,
) -> list[FrameMetrics]:
    """Metrics of a quad mesh, embedded by (face, bary) in the reference mesh, on every frame.

    Parameters
    ----------
    seq : MeshSequence
    Q : (f, 4) int
    face : (q,) int, bary : (q, 3) float
        The quad vertices' embedding in the reference mesh.
    samples : int
        Area samples per surface and frame (plus all vertices).
    frames : iterable of int, optional
        Frames to measure (default: all).
    """
    prog = as_progress(progress)
    ref = seq.frame(0)
    diag = float(np.linalg.norm(ref.max(0) - ref.min(0)))
    T = quads_to_triangles(Q)
    out = []
    idx = list(range(seq.n_frames)) if frames is None else list(frames)
    for j, i in enumerate(idx):
        prog.update("evaluation", j / max(len(idx), 1))
        V = seq.frame(i)
        P = carry(V, seq.faces, face, bary)
        h, md = surface_distance(V, seq.faces, P, T, samples, seed=i)
        ang = corner_angles(P, Q)
        dev = np.abs(ang - 90.0)
        out.append(
            FrameMetrics(
                i,
                h / diag,
                md / diag,
                float(dev.mean()),
                float((dev > 45).mean()),
                float(scaled_jacobians(P, Q).min(initial=1.0)),
            )
        )
    prog.update("evaluation", 1.0)
    return out


def summarize(frames: list[FrameMetrics], reference: int = 0) -> dict:
    """Sequence summary: mean and max of each per-frame figure, the reference frame's
    angle deviation and its growth over the animation."""
    h = np.array([f.hausdorff_rel for f in frames])
    md = np.array([f.mean_dist_rel for f in frames])
    ang = np.array([f.angle_dev_deg for f in frames])
    ref = next((f.angle_dev_deg for f in frames if f.frame == reference), float(ang[0]))
    return {
        "hausdorff_rel_mean": float(h.mean()),
        "hausdorff_rel_max": float(h.max()),
        "mean_dist_rel_mean": float(md.mean()),
        "angle_dev_deg_mean": float(ang.mean()),
        "angle_dev_deg_max": float(ang.max()),
        "angle_dev_deg_reference": float(ref),
        "angle_dev_growth_deg": float(ang.mean() - ref),
        "min_scaled_jacobian": float(min(f.min_scaled_jacobian for f in frames)),
    }
