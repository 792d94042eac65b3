"""Optimisation of the quad mesh over the animation."""

from __future__ import annotations

import numpy as np
import pytest

from core.evaluation.metrics import evaluate_frames, summarize
from core.io import demo
from core.params import QuadParams
from core.pipeline import Pipeline, PipelineParams
from core.quads.optimize import optimize_quads, sample_frames


def _angle_dev(seq, Q, face, bary):
    s = summarize(evaluate_frames(seq, Q, face, bary, samples=4000))
    return s["angle_dev_deg_mean"], s["hausdorff_rel_mean"]


@pytest.fixture(scope="module")
def tube():
    seq = demo.bending_tube(n_frames=8)
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=300)))
    return seq, pipe


def test_optimisation_squares_the_quads_over_the_frames(tube):
    seq, pipe = tube
    raw = pipe.extraction()
    opt = pipe.quads()
    assert np.array_equal(raw.Q, opt.Q)  # connectivity kept
    a0, h0 = _angle_dev(seq, raw.Q, raw.face, raw.bary)
    a1, h1 = _angle_dev(seq, opt.Q, opt.face, opt.bary)
    assert a1 < 0.9 * a0
    assert h1 <= 1.05 * h0
    rep = opt.report["optimization"]
    assert rep["energy_after"] < rep["energy_before"] and rep["moved"] > 0
    # every vertex is still a point of its reference triangle
    assert np.all(opt.bary >= -1e-12) and np.allclose(opt.bary.sum(axis=1), 1.0)
    conn = pipe.connection()
    assert np.allclose(opt.V, np.einsum("qi,qij->qj", opt.bary, conn.V[conn.F[opt.face]]))


def test_optimisation_is_cached_apart_and_can_be_turned_off(tube):
    seq, pipe = tube
    pipe.quads()
    runs = dict(pipe.runs)
    p = pipe.params
    off = PipelineParams(p.analysis, p.field, p.param, QuadParams(optimize=False, snap_tips=False, unfold=False))
    qm = pipe.quads(off)
    assert qm is pipe.extraction(off)
    assert pipe.runs["param"] == runs["param"] and pipe.runs["extraction"] == runs["extraction"]
    more = PipelineParams(p.analysis, p.field, p.param, QuadParams(iterations=5))
    pipe.quads(more)
    assert pipe.runs["quads"] == runs["quads"] + 1 and pipe.runs["param"] == runs["param"]
    # tips alone: the extracted mesh with at most a few vertices moved, no optimisation
    tips_only = pipe.quads(PipelineParams(p.analysis, p.field, p.param, QuadParams(optimize=False, unfold=False)))
    assert "optimization" not in tips_only.report and "tips" in tips_only.report
    assert np.array_equal(tips_only.Q, qm.Q)
    assert (tips_only.face != qm.face).sum() <= tips_only.report["tips"]["snapped"]


def test_open_boundary_vertices_stay_and_the_inputs_are_not_changed():
    seq = demo.stretched_grid(0.5, factors=(1.0, 1.5, 2.0), n=16)
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=120)))
    qm = pipe.extraction()
    conn = pipe.connection()
    frames = seq.load_all()
    face0, bary0 = qm.face.copy(), qm.bary.copy()
    face, bary, rep = optimize_quads(
        conn, frames, qm.Q, qm.face, qm.bary, 1.0 / pipe.parametrization().h, slide_boundary=False
    )
    assert np.array_equal(qm.face, face0) and np.array_equal(qm.bary, bary0)
    P0 = np.einsum("qi,qij->qj", bary0, conn.V[conn.F[face0]])
    P1 = np.einsum("qi,qij->qj", bary, conn.V[conn.F[face]])
    lo, hi = conn.V.min(0), conn.V.max(0)
    on_rim = (np.abs(P0[:, :2] - lo[:2]) < 1e-9).any(1) | (np.abs(P0[:, :2] - hi[:2]) < 1e-9).any(1)
    assert on_rim.any()
    assert np.allclose(P1[on_rim], P0[on_rim])
    assert rep["iterations"] > 0


def test_sample_frames_spreads_and_keeps_the_reference():
    assert sample_frames(5, 16).tolist() == [0, 1, 2, 3, 4]
    s = sample_frames(48, 8, reference=13)
    assert 13 in s and len(s) <= 9 and s[0] == 0 and s[-1] == 47


def test_an_optimisation_that_breaks_a_valid_mesh_is_shortened_then_dropped(tube, monkeypatch):
    """An optimisation result that leaves part of the surface uncovered (here: every
    vertex slid onto one point) is tried once shorter, then dropped: the extracted
    quads stay, and the report says why."""
    import core.quads.optimize as opt

    seq, _ = tube
    base = PipelineParams()
    # the tips step off: this is about the optimisation's own guard
    quads = base.quads.replace(snap_tips=False)
    pipe = Pipeline(seq, PipelineParams(param=base.param.replace(target_quads=400), quads=quads))
    qe = pipe.extraction()
    assert qe.report["validity"]["valid"]
    calls = []

    def collapse(conn, frames, Q, face, bary, spacing, iterations, *args):
        calls.append(iterations)
        return np.full_like(face, face[0]), np.tile(bary[0], (face.size, 1)), {"iterations": iterations}

    monkeypatch.setattr(opt, "optimize_quads", collapse)
    qm = pipe.quads()
    assert calls == [quads.iterations, quads.iterations // 3]
    assert np.array_equal(qm.V, qe.V) and np.array_equal(qm.face, qe.face)
    assert "farther than a quad edge" in qm.report["optimization"]["reverted_because"]
    assert qm.report["validity"]["valid"]


def test_tips_that_break_a_valid_mesh_are_dropped(tube, monkeypatch):
    """A snapping result that collapses the mesh is not kept: the report says why."""
    import core.quads.tips as tips

    seq, _ = tube
    base = PipelineParams()
    pipe = Pipeline(
        seq, PipelineParams(param=base.param.replace(target_quads=400), quads=base.quads.replace(optimize=False))
    )
    qe = pipe.extraction()

    def collapse(V_ref, F, frames, Q, face, bary, spacing, fixed=None, progress=None, topo=None, components=None):
        snapped = np.ones(face.size, bool)
        rep = dict(snapped=int(face.size), tried=int(face.size), farthest_before=1.0, farthest_after=0.0)
        return np.full_like(face, face[0]), np.tile(bary[0], (face.size, 1)), snapped, rep

    monkeypatch.setattr(tips, "snap_to_tips", collapse)
    qm = pipe.quads()
    assert np.array_equal(qm.face, qe.face) and np.array_equal(qm.V, qe.V)
    assert qm.report["tips"]["reverted_because"]
    assert qm.report["validity"]["valid"]


def test_optimisation_stops_when_the_energy_stalls(tube):
    """Asked for far more steps than it needs, the optimisation stops once a few steps
    in a row change the energy by less than the tolerance, at the energy a run of
    the asked length would reach to within that tolerance."""
    from core.quads import optimize as opt_mod

    seq, pipe = tube
    raw = pipe.extraction()
    conn = pipe.connection()
    frames = np.stack([seq.frame(i) for i in sample_frames(seq.n_frames, 8)])
    spacing = 1.0 / pipe.parametrization().h
    _, _, rep = optimize_quads(conn, frames, raw.Q, raw.face, raw.bary, spacing, iterations=400)
    assert rep.get("stalled") and rep["iterations"] < 400
    assert rep["energy_after"] < rep["energy_before"]
    # without the stop: the energy it would have reached is no lower than the tolerance allows
    old = opt_mod.STALL_TOLERANCE
    try:
        opt_mod.STALL_TOLERANCE = -1.0
        _, _, full = optimize_quads(conn, frames, raw.Q, raw.face, raw.bary, spacing, iterations=rep["iterations"] + 40)
    finally:
        opt_mod.STALL_TOLERANCE = old
    assert not full.get("stalled")
    assert full["energy_after"] >= rep["energy_after"] * (1 - 10 * opt_mod.STALL_TOLERANCE)


def test_boundary_vertices_slide_along_the_boundary_and_corners_stay():
    """On a plate stretched along x, the vertices on its sides move along them (never
    off them), those on its corners stay, and the energy ends no higher than with the
    boundary held."""
    seq = demo.stretched_grid(0.5, factors=(1.0, 1.5, 2.0), n=16)
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=120)))
    qm = pipe.extraction()
    conn = pipe.connection()
    frames = seq.load_all()
    spacing = 1.0 / pipe.parametrization().h
    face, bary, rep = optimize_quads(conn, frames, qm.Q, qm.face, qm.bary, spacing)
    _, _, held = optimize_quads(conn, frames, qm.Q, qm.face, qm.bary, spacing, slide_boundary=False)
    assert rep["sliding"] > 0 and held["sliding"] == 0
    assert rep["energy_after"] <= held["energy_after"] + 1e-12
    P0 = np.einsum("qi,qij->qj", qm.bary, conn.V[conn.F[qm.face]])
    P1 = np.einsum("qi,qij->qj", bary, conn.V[conn.F[face]])
    lo, hi = conn.V.min(0)[:2], conn.V.max(0)[:2]
    side0 = np.abs(P0[:, :2] - lo) < 1e-9, np.abs(P0[:, :2] - hi) < 1e-9
    side1 = np.abs(P1[:, :2] - lo) < 1e-9, np.abs(P1[:, :2] - hi) < 1e-9
    rim0 = side0[0].any(1) | side0[1].any(1)
    assert (side1[0].any(1) | side1[1].any(1))[rim0].all()  # still on the boundary
    moved = rim0 & (np.linalg.norm(P1 - P0, axis=1) > 1e-6 * spacing)
    assert moved.any()
    corner = (side0[0] | side0[1]).sum(1) == 2
    assert corner.any() and np.allclose(P1[corner], P0[corner])


def test_local_closest_points_match_the_whole_mesh_query_near_the_start_face():
    import igl

    from core.geometry import vertex_face_incidence
    from core.quads.optimize import _local_closest

    V, F = demo.icosphere(3, radius=1.0)
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int64)
    # one degenerate triangle: its nearest corner, no division by its zero area
    V_deg = V.copy()
    V_deg[F[0, 2]] = 0.5 * (V_deg[F[0, 0]] + V_deg[F[0, 1]])
    rng = np.random.default_rng(3)
    start = rng.integers(0, F.shape[0], 300)
    edge = float(np.linalg.norm(V[F[0, 0]] - V[F[0, 1]]))
    for Vm in (V, V_deg):
        # points a fifth of an edge from their start face's centroid, off the surface
        X = Vm[F[start]].mean(axis=1) + 0.2 * edge * rng.normal(size=(300, 3)) / np.sqrt(3)
        vf = vertex_face_incidence(F, Vm.shape[0])
        d2, fi, C = _local_closest(X, start, Vm, F, vf.indptr.astype(np.int64), vf.indices.astype(np.int64))
        tree = igl.AABB()
        tree.init(Vm, F)
        d2g, _, Cg = tree.squared_distance(Vm, F, X)
        assert np.all(fi >= 0)
        # never nearer than the true closest point, and equal to it here (it lies
        # among the faces around the start face); the distance is the point's
        assert np.all(d2 >= d2g - 1e-12)
        np.testing.assert_allclose(d2, d2g, atol=1e-12)
        np.testing.assert_allclose(C, Cg, atol=1e-9)
        np.testing.assert_allclose(((C - X) ** 2).sum(1), d2, atol=1e-12)
