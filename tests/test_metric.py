"""The animation's averaged metric (core/field/metric.py) and the pipeline's use of it."""

from __future__ import annotations

import numpy as np
import pytest

from core.field import face_connection
from core.field.metric import mean_metric, metric_connection
from core.io import demo
from core.io.corpus import animate
from core.io.sequence import MeshSequence
from core.pipeline import Pipeline, PipelineParams

STRETCH = (1.0, 1.5, 2.0, 2.5)  # the plate's x scale on each frame


@pytest.fixture(scope="module")
def plate():
    """A square plate whose frames stretch it along x; frame 0 is the rest pose."""
    V, F = demo.grid(24, 24, size=(2.0, 2.0))
    frames = np.stack([V * np.array([s, 1.0, 1.0]) for s in STRETCH])
    return MeshSequence.from_arrays(frames, F, source="stretched plate")


def _params(metric: bool, target: int = 300) -> PipelineParams:
    p = PipelineParams()
    return PipelineParams(p.analysis, p.field.replace(animation_metric=metric), p.param.replace(target_quads=target))


def test_identity_metric_gives_the_same_connection():
    seq = animate(*demo.icosphere(2), "sphere", n_frames=3)
    conn = face_connection(seq.frame(0), seq.faces)
    c2 = metric_connection(conn, np.tile(np.eye(2), (conn.n_faces, 1, 1)))
    np.testing.assert_allclose(c2.kappa, conn.kappa, atol=1e-12)
    np.testing.assert_allclose(c2.area, conn.area, rtol=1e-12)
    np.testing.assert_allclose(c2.omega, conn.omega, rtol=1e-10)
    np.testing.assert_allclose(c2.angle_defect, conn.angle_defect, atol=1e-12)
    assert conn.metric is None and c2.metric is not None  # the input is not changed


def test_mean_metric_of_a_stretch_and_of_rigid_motions(plate):
    conn = face_connection(plate.frame(0), plate.faces)
    M = mean_metric((plate.frame(i) for i in range(plate.n_frames)), conn.F, conn.basis, conn.V)
    # in each face's basis the stretch is diag(mean s^2, 1) rotated into that basis
    x = conn.basis.x
    ex = np.array([1.0, 0.0, 0.0])
    c = x @ ex
    s = conn.basis.y @ ex
    along_x = np.einsum("ti,tij,tj->t", np.stack([c, s], 1), M, np.stack([c, s], 1))
    np.testing.assert_allclose(along_x, np.mean(np.square(STRETCH)), rtol=1e-9)
    # rotated and moved copies of the rest pose: the reference metric
    rng = np.random.default_rng(3)
    rigid = []
    for _ in range(3):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rigid.append(plate.frame(0) @ q.T + rng.normal(size=3))
    M2 = mean_metric(rigid, conn.F, conn.basis, conn.V)
    np.testing.assert_allclose(M2, np.tile(np.eye(2), (conn.n_faces, 1, 1)), atol=1e-9)


def test_angles_go_to_the_metric_and_back_to_the_same_directions(plate):
    conn = face_connection(plate.frame(0), plate.faces)
    M = mean_metric((plate.frame(i) for i in range(plate.n_frames)), conn.F, conn.basis, conn.V)
    cm = metric_connection(conn, M)
    th = np.random.default_rng(0).uniform(-np.pi, np.pi, conn.n_faces)
    np.testing.assert_allclose(cm.to_3d(cm.from_reference_angles(th)), conn.basis.to_3d(th), atol=1e-12)
    sel = np.arange(0, conn.n_faces, 7)
    np.testing.assert_allclose(cm.from_reference_angles(th[sel], sel), cm.from_reference_angles(th)[sel])
    # the metric's corner angles still sum to pi per face: Gauss-Bonnet holds
    np.testing.assert_allclose(cm.angle_defect.sum(), conn.angle_defect.sum(), atol=1e-9)


def _aspect(qm) -> float:
    """Mean quad edge length along x over the mean along y, on the reference."""
    e = qm.V[np.roll(qm.Q, -1, axis=1)] - qm.V[qm.Q]
    e = e.reshape(-1, 3)
    along_x = np.abs(e[:, 0]) > np.abs(e[:, 1])
    return float(np.linalg.norm(e[along_x], axis=1).mean() / np.linalg.norm(e[~along_x], axis=1).mean())


def test_quads_are_square_on_average_over_the_frames(plate):
    """In the averaged metric the map's quads are narrower along the stretch on the
    reference by about 1 / sqrt(mean s^2); in the reference metric they are square there."""
    pipe = Pipeline(plate)
    ref = pipe.extraction(_params(False))
    avg = pipe.extraction(_params(True))
    assert ref.report["validity"]["valid"] and avg.report["validity"]["valid"]
    assert 0.85 < _aspect(ref) < 1.15
    expected = 1.0 / np.sqrt(np.mean(np.square(STRETCH)))
    assert abs(_aspect(avg) / expected - 1.0) < 0.15
    # the analysis is shared; the metric is computed once and only the field onwards rerun
    assert pipe.runs["analysis"] == 1 and pipe.runs["metric"] == 1 and pipe.runs["field"] == 2
    # the displayed cross arms are unit vectors along the plate's axes
    fr = pipe.field(_params(True))
    np.testing.assert_allclose(np.linalg.norm(fr.direction, axis=1), 1.0)
    axis = np.abs(fr.direction[:, :2]).max(axis=1)
    assert np.median(axis) > 0.99


def test_the_baseline_never_uses_the_metric(plate):
    from core.evaluation.baseline import baseline_quads

    field, _, qm = baseline_quads(plate, _params(True), 200)
    assert not field.params.animation_metric
    assert qm.report["validity"]["valid"]


def test_each_frames_stretch_is_clamped_like_the_analysis():
    """A frame stretching the plate tenfold counts as s_max (4) along x; one squashing it
    to a hundredth as s_min (0.25): the metric of a sliver-like frame stays bounded."""
    V, F = demo.grid(6, 6)
    conn = face_connection(V, F)
    frames = [V * np.array([10.0, 1.0, 1.0]), V * np.array([1.0, 0.01, 1.0])]
    M = mean_metric(frames, conn.F, conn.basis, conn.V, (0.25, 4.0))
    c, s = conn.basis.x[:, 0], conn.basis.y[:, 0]  # the x axis in each face's basis
    u = np.stack([c, s], 1)
    w = np.stack([-s, c], 1)  # the y axis
    np.testing.assert_allclose(np.einsum("ti,tij,tj->t", u, M, u), (16.0 + 1.0) / 2, rtol=1e-9)
    np.testing.assert_allclose(np.einsum("ti,tij,tj->t", w, M, w), (1.0 + 0.0625) / 2, rtol=1e-9)
    np.testing.assert_allclose(np.einsum("ti,tij,tj->t", u, M, w), 0.0, atol=1e-9)


def test_the_logarithmic_mean_weighs_stretching_and_shrinking_alike():
    """Frames that stretch the plate twice along x and shrink it to half: the arithmetic
    mean is stretched along x ((4 + 1/4) / 2), the logarithmic one is the rest metric."""
    V, F = demo.grid(6, 6)
    conn = face_connection(V, F)
    frames = [V * np.array([2.0, 1.0, 1.0]), V * np.array([0.5, 1.0, 1.0])]
    u = np.stack([conn.basis.x[:, 0], conn.basis.y[:, 0]], 1)  # the x axis in each face's basis
    Ma = mean_metric(frames, conn.F, conn.basis, conn.V)
    np.testing.assert_allclose(np.einsum("ti,tij,tj->t", u, Ma, u), (4.0 + 0.25) / 2, rtol=1e-9)
    Ml = mean_metric(frames, conn.F, conn.basis, conn.V, mean="logarithmic")
    np.testing.assert_allclose(Ml, np.tile(np.eye(2), (conn.n_faces, 1, 1)), atol=1e-9)
    with pytest.raises(ValueError, match="unknown mean"):
        mean_metric(frames, conn.F, conn.basis, conn.V, mean="median")


def test_the_logarithmic_mean_matches_the_matrix_log_and_exp():
    """Random affine frames of a plate, against scipy's logm / expm face by face."""
    from scipy.linalg import expm, logm

    V, F = demo.grid(4, 4)
    conn = face_connection(V, F)
    rng = np.random.default_rng(5)
    frames = []
    for _ in range(4):
        A = np.eye(3)
        A[:2, :2] = np.eye(2) + 0.4 * rng.normal(size=(2, 2))
        frames.append(V @ A.T)
    M = mean_metric(frames, conn.F, conn.basis, conn.V, (0.01, 100.0), mean="logarithmic")
    for t in (0, 7, conn.n_faces - 1):
        logs = [logm(mean_metric([W], conn.F, conn.basis, conn.V, (0.01, 100.0))[t]).real for W in frames]
        np.testing.assert_allclose(M[t], expm(np.mean(logs, axis=0)), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("variant_valid", [False, True])
def test_the_baselines_variants_never_replace_its_quads_by_worse(plate, monkeypatch, variant_valid):
    # the variants tried on a folded map return another map, whose quads are made
    # without the search: kept only when no worse than the search's (cat-poses at 300
    # quads: a variant's left three quads' area uncovered where the search's were valid)
    import dataclasses

    import core.evaluation.baseline as bl

    params = _params(False, 200)
    pipe = Pipeline(plate, params)
    conn, field = pipe.connection(), pipe.field()
    pr, qm = pipe.parametrization(), pipe.extraction()
    assert qm.report["validity"]["valid"]
    folded = dataclasses.replace(pr, report=dataclasses.replace(pr.report, flipped=3))
    other = dataclasses.replace(pr, report=dataclasses.replace(pr.report, flipped=0))
    made = []

    def variant(conn, theta, jumps, singular, pp, prog, first=None, **kw):
        assert first is folded and pp.retries == 4
        return other

    def quads_of(conn, pr2):
        q = dataclasses.replace(qm, Q=qm.Q[:-1]) if not variant_valid else qm
        made.append(pr2)
        return dataclasses.replace(q, report=dict(q.report, validity={"valid": variant_valid, "problems": []}))

    monkeypatch.setattr(bl, "parametrize", variant)
    monkeypatch.setattr(bl, "quad_mesh_from_map", quads_of)
    pr2, qm2 = bl._with_variants(conn, field, params.param.replace(retries=4), folded, qm, None)
    assert made == [other]
    if variant_valid:
        assert pr2 is other and qm2.report["validity"]["valid"]
    else:
        assert pr2 is folded and qm2 is qm
