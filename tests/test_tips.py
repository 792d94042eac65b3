"""Quad vertices put on the surface's tips (core/quads/tips.py)."""

from __future__ import annotations

import numpy as np
import pytest

from core.geometry import carry_all
from core.io.corpus import animate
from core.pipeline import Pipeline, PipelineParams
from core.quads.nearby import farthest_over_frames
from core.quads.tips import TIP_FALLBACK_FRACTIONS, snap_to_tips


def _spiky_sphere(n_lat: int = 24, n_lon: int = 48, spikes=((0.3, 0.5), (2.0, 2.6))):
    """A latitude-longitude unit sphere with a few vertices pulled out to 1.5: sharp tips
    that quads a few triangles wide cut across."""
    V = [[0.0, 0.0, 1.0]]
    for i in range(1, n_lat):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            V.append([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    V.append([0.0, 0.0, -1.0])
    V = np.array(V)
    F = []
    ring = lambda i, j: 1 + (i - 1) * n_lon + j % n_lon  # noqa: E731
    for j in range(n_lon):
        F.append([0, ring(1, j), ring(1, j + 1)])
        F.append([len(V) - 1, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)])
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)
            F += [[a, d, c], [a, c, b]]
    tips = []
    for th, ph in spikes:
        d = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        k = int(np.argmax(V @ d))
        V[k] *= 1.5
        tips.append(k)
    return V, np.array(F, np.int64), tips


def _unsnapped(pipe):
    """The quads optimised, not snapped (the optimisation slides vertices off the tips)."""
    p = pipe.params
    return pipe.quads(PipelineParams(p.analysis, p.field, p.param, p.quads.replace(snap_tips=False)))


@pytest.fixture(scope="module")
def spiky():
    V, F, tips = _spiky_sphere()
    seq = animate(V, F, "spiky_sphere", n_frames=4)
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=300)))
    return seq, pipe, tips


def test_tips_get_a_quad_vertex_and_the_mesh_stays_valid(spiky):
    seq, pipe, tips = spiky
    qm = pipe.quads()
    rep = qm.report["tips"]
    assert rep["snapped"] >= 1
    assert rep["farthest_after"] <= rep["farthest_before"]
    assert qm.report["validity"]["valid"]
    # the farthest tip over the frames is nearer the final quads than the unsnapped
    # ones' (a tip whose snap is refused may stay the farthest the step measured)
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])
    raw = _unsnapped(pipe)
    far = [
        farthest_over_frames(frames, carry_all(frames, seq.faces, m.face, m.bary), m.Q)[tips].max() for m in (qm, raw)
    ]
    assert far[0] < far[1]
    # a quad vertex sits exactly on a tip, or (where a quad would fold on the tip
    # itself) a given fraction down one of the tip's edges
    V0, F = seq.frame(0), seq.faces

    def nearest_snap_point(t):
        ring = np.setdiff1d(np.unique(F[(F == t).any(axis=1)]), [t])
        points = [V0[t]] + [V0[t] + f * (V0[u] - V0[t]) for u in ring for f in TIP_FALLBACK_FRACTIONS]
        return min(np.linalg.norm(qm.V - x, axis=1).min() for x in points)

    assert min(nearest_snap_point(t) for t in tips) < 1e-9
    # and the quads do not cut across that tip any more on a later frame either
    conn = pipe.connection()
    assert np.allclose(qm.V, np.einsum("qi,qij->qj", qm.bary, conn.V[conn.F[qm.face]]))


def test_tips_can_be_turned_off(spiky):
    seq, pipe, _ = spiky
    p = pipe.params
    off = PipelineParams(p.analysis, p.field, p.param, p.quads.replace(snap_tips=False))
    assert "tips" not in pipe.quads(off).report


def test_snap_keeps_fixed_vertices_and_does_not_change_its_inputs(spiky):
    seq, pipe, _ = spiky
    raw = _unsnapped(pipe)
    conn = pipe.connection()
    spacing = 1.0 / pipe.parametrization().h
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])
    face, bary = raw.face.copy(), raw.bary.copy()
    fixed = np.ones(face.size, bool)
    f1, b1, snapped, rep = snap_to_tips(conn.V, conn.F, frames, raw.Q, face, bary, spacing, fixed)
    assert rep["snapped"] == 0 and not snapped.any()
    assert np.array_equal(f1, face) and np.array_equal(b1, bary)
    f2, b2, snapped, rep = snap_to_tips(conn.V, conn.F, frames, raw.Q, face, bary, spacing)
    assert np.array_equal(face, raw.face) and np.array_equal(bary, raw.bary)  # inputs unchanged
    assert rep["snapped"] == snapped.sum() >= 1
    # snapped vertices are input vertices (one barycentric coordinate 1), or points a
    # given fraction down one of a tip's edges where a quad would fold on the tip itself
    top = np.sort(b2[snapped], axis=1)
    allowed = [1.0] + [1.0 - t for t in TIP_FALLBACK_FRACTIONS]
    assert np.allclose(top[:, 0], 0.0)
    assert all(np.isclose(top[i, -1], allowed).any() for i in range(top.shape[0]))
    assert np.array_equal(f2[~snapped], face[~snapped])


def test_snapping_can_be_cancelled(spiky):
    from core.errors import Cancelled
    from core.progress import CancelToken, Progress

    seq, pipe, _ = spiky
    raw = _unsnapped(pipe)
    conn = pipe.connection()
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        snap_to_tips(
            conn.V,
            conn.F,
            frames,
            raw.Q,
            raw.face,
            raw.bary,
            1.0 / pipe.parametrization().h,
            None,
            Progress(None, token),
        )


def test_a_vertex_no_quad_uses_is_never_moved(spiky):
    seq, pipe, _ = spiky
    raw = _unsnapped(pipe)
    conn = pipe.connection()
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])
    # an extra vertex placed right on the first tip, used by no quad
    v_tip = int(np.argmax(np.linalg.norm(conn.V, axis=1)))
    f = int(np.nonzero((conn.F == v_tip).any(axis=1))[0][0])
    b = (conn.F[f] == v_tip).astype(float)
    face = np.append(raw.face, f)
    bary = np.vstack([raw.bary, b])
    f2, b2, snapped, rep = snap_to_tips(conn.V, conn.F, frames, raw.Q, face, bary, 1.0 / pipe.parametrization().h)
    assert not snapped[-1] and f2[-1] == f and np.array_equal(b2[-1], b)
    assert rep["snapped"] >= 1  # the quads' own vertices still go to the tips


def test_when_no_map_is_valid_the_last_resort_snaps_the_tips_to_cover(monkeypatch):
    """Quads valid but for input left farther than the coverage distance from them, on
    every map tried, are mended by snapping vertices onto the tips; the snapped
    vertices stay pinned through the optimisation. The coverage distance and area are
    lowered so that the sphere's spikes count as uncovered at 450 quads, and neither
    the map with more pairs cancelled nor a finer one is tried."""
    import core.quads.check as check
    import core.quads.fill as fill

    monkeypatch.setattr(check, "UNCOVERED_DISTANCE_QUAD_EDGES", 0.75)
    monkeypatch.setattr(check, "UNCOVERED_QUADS", 0.1)
    monkeypatch.setattr(fill, "UNCOVERED_QUADS", 0.1)
    monkeypatch.setattr(fill, "FINER_FACTORS", ())
    monkeypatch.setattr(fill, "ALTERNATE_DISTANCE", 0.0)
    V, F, tips = _spiky_sphere()
    seq = animate(V, F, "spiky_sphere", n_frames=4)
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=450)))
    ex = pipe.extraction()
    rep = ex.report["tips_for_coverage"]
    assert rep["snapped"] >= 1 and rep["uncovered_quads_before"] >= fill.UNCOVERED_QUADS
    assert ex.report["validity"]["valid"] and ex.report["validity"]["uncovered_quads"] < fill.UNCOVERED_QUADS
    assert "target_raised_to" not in ex.report
    assert ex.pinned is not None and int(ex.pinned.sum()) == rep["snapped"]
    on_tip = [np.linalg.norm(ex.V - V[t], axis=1).min() for t in tips]
    assert min(on_tip) < 1e-9
    qm = pipe.quads()
    assert qm.report["validity"]["valid"]
    assert qm.report["optimization"]["moved"] > 0
    np.testing.assert_array_equal(qm.face[ex.pinned], ex.face[ex.pinned])
    np.testing.assert_allclose(qm.bary[ex.pinned], ex.bary[ex.pinned])


def _grid(n: int, size: float = 1.0):
    """An n x n grid of vertices over [0, size]^2 (z = 0) and its quads."""
    x = np.linspace(0.0, size, n)
    V = np.array([[a, b, 0.0] for b in x for a in x])
    Q = np.array(
        [[j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i] for j in range(n - 1) for i in range(n - 1)]
    )
    return V, Q


def test_the_quad_boundary_moves_onto_an_uncovered_corner_of_the_input_boundary():
    """A square sheet whose quads leave out the square at one corner (as squares left
    out at a zig-zag outline do): a quad-boundary vertex next to the corner goes onto
    the input's corner vertex, and stays on the input's boundary."""
    from core.quads.animation import embed_points

    Vi, Qi = _grid(21)
    F = np.concatenate([Qi[:, [0, 1, 2]], Qi[:, [0, 2, 3]]])
    Vq, Q = _grid(11)
    Q = Q[~(Vq[Q].mean(axis=1)[:, :2] > 0.9).all(axis=1)]  # the corner square left out
    face, bary, _ = embed_points(Vi, F, Vq)
    frames = np.stack([Vi, Vi * [1.2, 0.9, 1.0]])
    f2, b2, snapped, rep = snap_to_tips(Vi, F, frames, Q, face, bary, 0.1)
    assert rep["snapped"] >= 1 and rep["on_boundary"] >= 1
    assert rep["farthest_after"] < rep["farthest_before"]
    P = np.einsum("qi,qij->qj", b2, Vi[F[f2]])
    corner = int(np.argmin(np.linalg.norm(Vi - [1.0, 1.0, 0.0], axis=1)))
    assert np.linalg.norm(P[snapped] - Vi[corner], axis=1).min() < 1e-12
    # every quad-boundary vertex that moved is on the square's boundary
    on_edge = (np.abs(P[snapped, :2] - 0.5) > 0.5 - 1e-12).any(axis=1)
    assert on_edge.all()


def test_an_interior_tip_never_pulls_the_quad_boundary():
    """A spike in the middle of a sheet whose only nearby quad vertices are on the quad
    mesh's boundary (a hole in the quads around it): they stay put."""
    from core.quads.animation import embed_points

    Vi, Qi = _grid(21)
    F = np.concatenate([Qi[:, [0, 1, 2]], Qi[:, [0, 2, 3]]])
    Vi = Vi.copy()
    tip = int(np.argmin(np.linalg.norm(Vi - [0.5, 0.5, 0.0], axis=1)))
    Vi[tip, 2] = 0.3
    Vq, Q = _grid(11)
    c = Vq[Q].mean(axis=1)[:, :2]
    Q = Q[~(np.abs(c - 0.5) < 0.1).all(axis=1)]  # the four quads around the tip left out
    face, bary, _ = embed_points(Vi, F, Vq)
    frames = np.stack([Vi, Vi])
    _, _, snapped, rep = snap_to_tips(Vi, F, frames, Q, face, bary, 0.1)
    used = np.zeros(Vq.shape[0], bool)
    used[Q.reshape(-1)] = True
    near_hole = (np.abs(Vq[:, :2] - 0.5) < 0.1 + 1e-9).all(axis=1) & used
    assert not snapped[near_hole].any()
    assert rep["on_boundary"] == 0


def test_a_tip_too_narrow_for_its_quads_gets_a_point_lower_on_it(spiky, monkeypatch):
    import core.quads.tips as tips_mod

    seq, pipe, _ = spiky
    raw = _unsnapped(pipe)
    conn = pipe.connection()
    spacing = 1.0 / pipe.parametrization().h
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])
    args = (conn.V, conn.F, frames, raw.Q, raw.face, raw.bary, spacing)
    _, b_with, s_with, rep_with = snap_to_tips(*args)
    monkeypatch.setattr(tips_mod, "TIP_FALLBACK_FRACTIONS", ())
    _, _, _, rep_without = snap_to_tips(*args)
    # on this sphere a quad folds when its vertex goes onto one of the spikes' tips
    assert rep_without["refused"]["jacobian"] >= 1
    assert rep_with["snapped"] > rep_without["snapped"]
    assert rep_with["farthest_after"] < rep_without["farthest_after"]
    assert (np.sort(b_with[s_with], axis=1)[:, -1] < 1.0 - 1e-9).any()  # one lower on its tip


def test_covering_goes_on_to_a_lower_tip_the_farthest_one_hides():
    """Past the farthest tip, a lower one farther than ``cover`` quad edges is snapped
    too when covering the input (without it, one within TIP_FRACTION of the farthest
    distance is left)."""
    V, F, tips = _spiky_sphere()
    V[tips[1]] *= 1.3 / 1.5  # the second tip lower
    seq = animate(V, F, "two_tips", n_frames=3)
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=300)))
    raw = _unsnapped(pipe)
    conn = pipe.connection()
    spacing = 1.0 / pipe.parametrization().h
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])

    def tip_distances(face, bary):
        return farthest_over_frames(frames, carry_all(frames, seq.faces, face, bary), raw.Q)[tips] / spacing

    d0 = tip_distances(raw.face, raw.bary)
    assert d0[1] < 0.6 * d0[0] and d0[1] > 0.6  # hidden by the first, yet more than 0.6 quad edges away
    f1, b1, _, _ = snap_to_tips(conn.V, conn.F, frames, raw.Q, raw.face, raw.bary, spacing)
    f2, b2, _, _ = snap_to_tips(conn.V, conn.F, frames, raw.Q, raw.face, raw.bary, spacing, cover=0.5)
    plain, covering = tip_distances(f1, b1), tip_distances(f2, b2)
    assert plain[1] > 0.6 and covering[1] < 0.5 and covering[0] <= plain[0] + 1e-9
