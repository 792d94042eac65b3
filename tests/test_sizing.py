"""The sizing field (core/layout/sizing.py) and its use by the map."""

from __future__ import annotations

import numpy as np

from core.geometry import face_areas
from core.io import demo
from core.layout import sizing_density
from core.pipeline import Pipeline, PipelineParams


def _grid(n: int = 20):
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    idx = np.arange(V.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F


def test_uniform_at_strength_zero_and_denser_where_it_bends():
    V, F = _grid()
    cen = V[F].mean(axis=1)
    bending = np.where(cen[:, 0] > 0.5, 50.0, 0.0)  # the right half curved, the left flat
    assert np.array_equal(sizing_density(V, F, bending, None, 0.0, 1.0), np.ones(F.shape[0]))
    rho = sizing_density(V, F, bending, None, 1.0, 1.0)
    A = face_areas(V, F)
    assert np.isclose(np.average(rho**2, weights=A), 1.0)  # the same number of quads
    right, left = cen[:, 0] > 0.7, cen[:, 0] < 0.3
    assert rho[right].mean() > 1.5 * rho[left].mean()
    assert rho.max() / rho.min() <= 4.0 + 1e-9  # MAX_RATIO both ways
    # stretch counts like bending; half strength is in between
    s = np.where(cen[:, 1] > 0.5, 1.0, 0.0)
    rho_s = sizing_density(V, F, np.zeros(F.shape[0]), s, 1.0, 1.0)
    assert rho_s[cen[:, 1] > 0.7].mean() > rho_s[cen[:, 1] < 0.3].mean()
    half = sizing_density(V, F, bending, None, 0.5, 1.0)
    assert 1.0 < half[right].mean() / half[left].mean() < rho[right].mean() / rho[left].mean()


def test_the_map_makes_smaller_quads_where_the_density_is_higher():
    seq = demo.bending_tube(n_frames=6)
    base = PipelineParams()
    pipe = Pipeline(seq, PipelineParams(param=base.param.replace(target_quads=400, sizing=1.0)))
    rho = pipe.density()
    assert rho is not None and rho.std() > 0.05
    qm = pipe.run()
    assert qm.report["validity"]["valid"]
    # quad edge lengths against the density under the quads: denser, shorter
    P = qm.V[qm.Q]
    edge = np.linalg.norm(np.roll(P, -1, axis=1) - P, axis=2).mean(axis=1)
    dens = rho[qm.face[qm.Q]].mean(axis=1)
    hi, lo = dens > np.quantile(dens, 0.75), dens < np.quantile(dens, 0.25)
    assert edge[hi].mean() < 0.9 * edge[lo].mean()
    uniform = Pipeline(seq, PipelineParams(param=base.param.replace(target_quads=400)))
    assert uniform.density() is None
    n = uniform.run().Q.shape[0]
    assert abs(qm.Q.shape[0] / n - 1.0) < 0.2  # about the same count
