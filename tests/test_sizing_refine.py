"""A density refined where the grid was too coarse keeps the quad count."""

import numpy as np

from core.geometry import face_areas
from core.layout.sizing import REFINE_FALLOFF_QUAD_EDGES, refined_density


def _plate(n=30):
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    a = (i * (n + 1) + j).ravel()
    F = np.concatenate([np.stack([a, a + 1, a + n + 2], 1), np.stack([a, a + n + 2, a + n + 1], 1)])
    return V, F


def test_refined_density_is_raised_on_the_faces_and_keeps_the_count():
    V, F = _plate()
    C = V[F].mean(1)
    faces = np.linalg.norm(C - [0.2, 0.2, 0], axis=1) < 0.05
    spacing = 0.1
    rho = refined_density(V, F, faces, spacing, 3.0)
    area = face_areas(V, F)
    # the quad count goes with the integral of the density squared: unchanged
    assert np.isclose(np.average(rho**2, weights=area), 1.0)
    far = np.linalg.norm(C - [0.2, 0.2, 0], axis=1) > 0.05 + REFINE_FALLOFF_QUAD_EDGES * spacing
    assert np.allclose(rho[faces] / rho[far].mean(), 3.0)
    assert np.allclose(rho[far], rho[far][0])  # the rest is uniform, a little coarser
    assert rho[far][0] < 1.0
    # a base density is refined, not replaced
    base = np.where(C[:, 0] > 0.5, 2.0, 1.0)
    rho_b = refined_density(V, F, faces, spacing, 3.0, base)
    assert np.allclose(rho_b[far] / rho_b[far].min(), base[far] / base[far].min())
    # nothing to refine: the base, normalised
    assert np.allclose(refined_density(V, F, np.zeros(len(F), bool), spacing, 3.0), 1.0)
