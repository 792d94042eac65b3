"""Quads bent over on some frame made convex (core.quads.unfold)."""

from __future__ import annotations

import numpy as np
import pytest

from core.evaluation import scaled_jacobians
from core.geometry import carry
from core.io.corpus import corpus_sequence
from core.pipeline import Pipeline, PipelineParams
from core.quads.animation import embed_points
from core.quads.check import quad_boundary_vertices
from core.quads.unfold import unfold_frame_count, unfold_quads


def _plane(n: int = 8, size: float = 4.0):
    """A triangulated square [0, size]^2 in z = 0, n x n cells."""
    t = np.linspace(0.0, size, n + 1)
    X, Y = np.meshgrid(t, t, indexing="ij")
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return V, F


def _quad_grid(m: int = 4):
    """Quads of unit size on the integer points of [0, m]^2, counter-clockwise from +z."""
    t = np.arange(m + 1, dtype=float)
    X, Y = np.meshgrid(t, t, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange((m + 1) ** 2).reshape(m + 1, m + 1)
    Q = np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()])
    return P, Q


def _folded_case():
    V, F = _plane()
    P, Q = _quad_grid()
    P = P.copy()
    P[12] = [2.9, 2.9, 0.0]  # the centre vertex pushed past its neighbours' diagonal
    face, bary, _ = embed_points(V, F, P)
    return V, F, Q, face, bary


def test_a_folded_quad_is_made_convex_and_the_inputs_are_kept():
    V, F, Q, face, bary = _folded_case()
    assert (scaled_jacobians(carry(V, F, face, bary), Q) < 0).sum() >= 1
    face0, bary0 = face.copy(), bary.copy()
    held = quad_boundary_vertices(Q, face.size)
    f2, b2, rep = unfold_quads(V, F, V[None], Q, face, bary, held)
    assert np.array_equal(face, face0) and np.array_equal(bary, bary0)
    assert rep["bent_before"] >= 1 and rep["bent_after"] == 0 and rep["moved"] >= 1
    sj = scaled_jacobians(carry(V, F, f2, b2), Q)
    assert sj.min() > 0.1
    # only the free vertex moved, and it stays a point of its triangle
    moved = np.nonzero(np.abs(carry(V, F, f2, b2) - carry(V, F, face, bary)).sum(1) > 1e-12)[0]
    assert set(moved.tolist()) <= {6, 7, 8, 11, 12, 13, 16, 17, 18} and not held[moved].any()
    assert np.all(b2 >= 0) and np.allclose(b2.sum(1), 1.0)


def test_held_vertices_stay_and_a_good_mesh_is_left_alone():
    V, F, Q, face, bary = _folded_case()
    held = np.ones(face.size, bool)
    f2, b2, rep = unfold_quads(V, F, V[None], Q, face, bary, held)
    assert rep["moved"] == 0 and np.array_equal(f2, face) and np.array_equal(b2, bary)
    P, Q = _quad_grid()
    face, bary, _ = embed_points(V, F, P)
    f2, b2, rep = unfold_quads(V, F, V[None], Q, face, bary)
    assert rep["moved"] == 0 and rep["bent_before"] == 0 and np.array_equal(b2, bary)


def test_a_fold_on_another_frame_only_is_unfolded():
    V, F = _plane()
    P, Q = _quad_grid()
    face, bary, _ = embed_points(V, F, P)
    # on frame 1 the input vertex under the centre quad vertex moves past its neighbours
    V1 = V.copy()
    centre = int(np.argmin(np.linalg.norm(V - [2.0, 2.0, 0.0], axis=1)))
    V1[centre] = [2.8, 2.8, 0.0]
    frames = np.stack([V, V1])
    before = np.minimum(scaled_jacobians(carry(V, F, face, bary), Q), scaled_jacobians(carry(V1, F, face, bary), Q))
    assert (before < 0).any()
    held = quad_boundary_vertices(Q, face.size)
    f2, b2, rep = unfold_quads(V, F, frames, Q, face, bary, held)
    after = np.minimum(scaled_jacobians(carry(V, F, f2, b2), Q), scaled_jacobians(carry(V1, F, f2, b2), Q))
    # the worst quad gets better, none gets worse than the worst was
    assert after.min() > before.min() and rep["bent_after"] < rep["bent_before"]
    assert rep["bent_after"] == int((after < 0).sum())


def test_the_frames_measured_on_are_bounded():
    assert unfold_frame_count(48, 8_000, 8) == 48
    assert unfold_frame_count(960, 8_000, 8) == 64
    assert unfold_frame_count(960, 1_000_000, 8) == 8  # never fewer than the optimisation's
    assert unfold_frame_count(3, 10, 8) == 3


@pytest.mark.parametrize("name, target", [("fingers", 150), ("triangle_holes", 400)])
def test_the_pipeline_unfolds_and_stays_valid(name, target):
    seq = corpus_sequence(name)
    base = PipelineParams(param=PipelineParams().param.replace(target_quads=target))
    on = PipelineParams(base.analysis, base.field, base.param, base.quads.replace(unfold=True))
    pipe = Pipeline(seq, base)
    off = pipe.quads()  # the default: off
    qm = pipe.quads(on)
    rep = qm.report["unfold"]
    assert qm.report["validity"]["valid"] and off.report["validity"]["valid"]
    assert "unfold" not in off.report

    def worst(m):
        return min(
            scaled_jacobians(carry(seq.frame(i), seq.faces, m.face, m.bary), m.Q).min() for i in range(seq.n_frames)
        )

    assert worst(qm) >= worst(off) - 1e-9
    # these meshes have quads folded after the optimisation and the tips (11 and 6)
    assert rep["bent_after"] < rep["bent_before"]


def test_no_vertex_moves_farther_than_half_a_quad_edge():
    from core.quads.unfold import MAX_SHIFT

    V, F, Q, face, bary = _folded_case()
    held = quad_boundary_vertices(Q, face.size)
    f2, b2, rep = unfold_quads(V, F, V[None], Q, face, bary, held, spacing=1.0)
    shift = np.linalg.norm(carry(V, F, f2, b2) - carry(V, F, face, bary), axis=1)
    assert rep["moved"] >= 1 and shift.max() <= MAX_SHIFT + 1e-9
    # within that the fold is undone all the same
    assert rep["bent_after"] == 0 and scaled_jacobians(carry(V, F, f2, b2), Q).min() > 0.0
