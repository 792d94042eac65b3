"""A sizing field: smaller quads where the surface bends or stretches most.

With quads of edge L, a quad cuts across a surface of curvature k by about
k L^2 / 8 (its sagitta), and a quad that the animation stretches by a factor sigma
is sigma L long on that frame. Keeping that error even over the surface, at a given
number of quads, asks for a quad density (quad edges per unit length)

    rho  proportional to  sigma * sqrt(k + k_ref)

(k_ref keeps flat regions at a finite size). ``strength`` in [0, 1] blends from
uniform (0) to that density (1); the density is smoothed over the surface and kept
within ``[1 / MAX_RATIO, MAX_RATIO]`` of its mean, so that the grid changes size
slowly and never by more than MAX_RATIO^2 between the largest and the smallest quads.
"""

from __future__ import annotations

import numpy as np

from ..geometry import face_areas, vertex_face_incidence

#: most a quad's edge may be below or above the mean edge
MAX_RATIO = 2.0
#: stretch beyond this (s = s1 / s2 - 1) counts as this much
MAX_STRETCH = 1.0


def sizing_density(
    V: np.ndarray,
    F: np.ndarray,
    bending: np.ndarray,
    stretch: np.ndarray | None,
    strength: float,
    k_ref: float,
    rings: int = 4,
) -> np.ndarray:
    """Relative quad density per face (quad edges per unit length, area-weighted mean
    of its square 1, so the number of quads stays the same).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
        The reference mesh.
    bending : (m,) float
        Largest absolute principal curvature per face over the poses (1 / length).
    stretch : (m,) float or None
        The analysis' average stretch s_t per face (None: no animation).
    strength : float
        0 (uniform, returns ones) to 1 (the density of the module docstring).
    k_ref : float
        Curvature below which the surface counts as flat (1 / length).
    rings : int
        Smoothing rounds (face -> vertex -> face averages).

    Returns
    -------
    (m,) float64
    """
    F = np.asarray(F, np.int64)
    m = F.shape[0]
    strength = float(np.clip(strength, 0.0, 1.0))
    if strength == 0.0 or m == 0:
        return np.ones(m)
    area = face_areas(np.asarray(V, float), F)
    w = np.maximum(area, 1e-300)
    k = np.maximum(np.nan_to_num(np.asarray(bending, float), nan=0.0, posinf=0.0), 0.0)
    log_rho = 0.5 * np.log(k + max(k_ref, 1e-300))
    if stretch is not None:
        s = np.clip(np.nan_to_num(np.asarray(stretch, float), nan=0.0), 0.0, MAX_STRETCH)
        log_rho += np.log1p(s)
    log_rho *= strength
    # area-weighted smoothing in the log domain: face -> vertex -> face
    inc = vertex_face_incidence(F, int(F.max()) + 1)
    wv = inc @ w
    for _ in range(rings):
        lv = (inc @ (w * log_rho)) / np.maximum(wv, 1e-300)
        log_rho = lv[F].mean(axis=1)
    log_rho -= np.average(log_rho, weights=w)
    log_rho = np.clip(log_rho, -np.log(MAX_RATIO), np.log(MAX_RATIO))
    rho = np.exp(log_rho)
    return rho / np.sqrt(np.average(rho * rho, weights=w))


#: the refined density keeps the quad count by coarsening the rest, by at most this
#: factor on the quad edge
MAX_COARSENING = 1.25
#: the refined density falls from its raised value to the base over this many
#: (coarse) quad edges from the faces it is raised on
REFINE_FALLOFF_QUAD_EDGES = 2.0


def refined_density(
    V: np.ndarray,
    F: np.ndarray,
    faces: np.ndarray,
    spacing: float,
    ratio: float,
    base: np.ndarray | None = None,
) -> np.ndarray:
    """A density raised ``ratio`` times on ``faces`` and around them, the same quad
    count in all.

    Where a grid is too coarse for the surface (a tail thinner than a quad that the
    map folds over and the quads cut off), more quad edges per unit length there,
    and slightly fewer everywhere else, give the part its quads without raising the
    whole mesh's count.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    faces : (m,) bool
        Faces to refine.
    spacing : float
        Quad edge length of the coarse grid (sets how far the raise reaches:
        ``REFINE_FALLOFF_QUAD_EDGES`` of them).
    ratio : float
        Density factor on ``faces`` (> 1).
    base : (m,) float, optional
        Density to refine (uniform when omitted).

    Returns
    -------
    (m,) float64
        Normalised like :func:`sizing_density` (area-weighted mean of its square 1),
        unless that would make the rest's quad edges more than ``MAX_COARSENING``
        times longer: then the count rises.
    """
    from scipy.spatial import cKDTree

    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    faces = np.asarray(faces, bool)
    area = np.maximum(face_areas(V, F), 1e-300)
    rho = np.ones(F.shape[0]) if base is None else np.asarray(base, np.float64).copy()
    base_norm = np.sqrt(np.average(rho * rho, weights=area))
    if faces.any():
        C = V[F].mean(axis=1)
        d, _ = cKDTree(C[faces]).query(C)
        w = np.clip(1.0 - d / (REFINE_FALLOFF_QUAD_EDGES * spacing), 0.0, 1.0)
        rho = rho * np.exp(np.log(ratio) * w)
    # the same count as far as the rest may be coarsened (a part thinner than the grid
    # that is much of the surface raises the count instead)
    return rho / min(np.sqrt(np.average(rho * rho, weights=area)), MAX_COARSENING * base_norm)
