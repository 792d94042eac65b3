import numpy as np
import pytest

from core.analysis.deformation import analyze_sequence, local_analysis, tangent_basis
from core.errors import ParameterError
from core.io import demo
from core.io.sequence import MeshSequence
from core.params import AnalysisParams


def _mod_quarter(a):
    """Distance of angles modulo pi/2."""
    d = np.mod(a + np.pi / 4, np.pi / 2) - np.pi / 4
    return np.abs(d)


def reference_analysis(frames, F, ref, s_min=0.25, s_max=4.0):
    """The paper's definitions written out directly, with numpy's SVD (independent of the kernel)."""
    V0 = frames[ref]
    basis = tangent_basis(V0, F)

    def frame2d(V, x, y):
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        return np.stack(
            [
                np.stack([((b - a) * x).sum(1), ((b - a) * y).sum(1)], 1),
                np.stack([((c - a) * x).sum(1), ((c - a) * y).sum(1)], 1),
            ],
            axis=2,
        )  # (m, 2, 2) columns

    P = frame2d(V0, basis.x, basis.y)
    num = np.zeros(F.shape[0], complex)
    sw = np.zeros(F.shape[0])
    sw2 = np.zeros(F.shape[0])
    for V in frames:
        bt = tangent_basis(V, F)  # deformed triangle's own frame: origin a, x along b - a
        Q = frame2d(V, bt.x, bt.y)
        J = Q @ np.linalg.inv(P)
        _, S, Vt = np.linalg.svd(J)
        S = np.clip(S, s_min, s_max)
        s = S[:, 0] / S[:, 1] - 1
        th = np.arctan2(Vt[:, 0, 1], Vt[:, 0, 0])
        num += s * np.exp(4j * th)
        sw += s
        sw2 += s * s
    return 0.25 * np.angle(num), sw2 / np.maximum(sw, 1e-300), sw


@pytest.mark.parametrize("phi", [0.0, 0.3, np.pi / 4, 1.2, -0.7])
def test_planar_stretch_by_two_gives_phi_and_unit_stretch(phi):
    seq = demo.stretched_grid(phi, factors=(1.0, 2.0))
    r = analyze_sequence(seq)
    basis = r.basis
    # angle of phi's direction in each face's basis
    d = np.array([np.cos(phi), np.sin(phi), 0.0])
    expected = np.arctan2(basis.y @ d, basis.x @ d)
    assert np.max(_mod_quarter(r.theta_bar - expected)) < 1e-9
    np.testing.assert_allclose(r.stretch, 1.0, atol=1e-12)
    np.testing.assert_allclose(r.consistency, 1.0, atol=1e-12)
    # the 3D direction lies along +-d or its perpendicular
    dots = np.abs(r.direction @ d)
    assert np.all((np.abs(dots - 1) < 1e-9) | (dots < 1e-9))
    assert not r.flagged.any()


def test_kernel_matches_direct_svd_on_random_deformations():
    V0, F = demo.icosphere(2)
    rng = np.random.default_rng(7)
    frames = [V0] + [
        V0 @ (np.eye(3) + 0.3 * rng.normal(size=(3, 3))) + 0.02 * rng.normal(size=V0.shape) for _ in range(5)
    ]
    frames = np.stack(frames)
    seq = MeshSequence.from_arrays(frames, F)
    r = analyze_sequence(seq)
    th, st, sw = reference_analysis(frames, F, 0)
    np.testing.assert_allclose(r.stretch, st, rtol=1e-9)
    np.testing.assert_allclose(r.weight, sw, rtol=1e-9)
    assert np.max(_mod_quarter(r.theta_bar - th)) < 1e-7


def test_rigid_motion_and_uniform_scaling_give_zero_stretch():
    V0, F = demo.torus(24, 12)
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    frames = np.stack([V0, V0 @ Q.T + [1.0, -2.0, 0.5], 1.7 * V0, 0.6 * (V0 @ Q) - 3.0])
    r = analyze_sequence(MeshSequence.from_arrays(frames, F))
    assert np.max(r.weight) < 1e-9
    assert r.flagged.all() and np.all(r.stretch == 0)


def test_rigid_motion_of_every_frame_changes_nothing(tube):
    frames = tube.load_all()
    rng = np.random.default_rng(5)
    moved = []
    for V in frames:
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        Q *= np.sign(np.linalg.det(Q))
        moved.append(V @ Q.T + rng.normal(size=3))
    a = analyze_sequence(tube)
    b = analyze_sequence(MeshSequence.from_arrays(np.stack(moved), tube.faces))
    np.testing.assert_allclose(a.stretch, b.stretch, rtol=1e-7, atol=1e-10)
    live = a.stretch > 1e-3
    # reference moved too: compare the 3D directions mapped back, modulo quarter turns through angles
    assert np.max(_mod_quarter(a.theta_bar - b.theta_bar)[live]) < 1e-6


def test_clamping_of_singular_values():
    # stretch 10x along x: s1 = 10 clamps to s_max
    for s_max, expected in [(4.0, 3.0), (20.0, 9.0)]:
        seq = demo.stretched_grid(0.0, factors=(1.0, 10.0))
        r = analyze_sequence(seq, AnalysisParams(s_max=s_max))
        np.testing.assert_allclose(r.stretch, expected, rtol=1e-12)
    # compression to 0.1: s2 = 0.1 clamps to s_min = 0.25 -> 1 / 0.25 - 1 = 3
    r = analyze_sequence(demo.stretched_grid(0.0, factors=(1.0, 0.1)))
    np.testing.assert_allclose(r.stretch, 3.0, rtol=1e-12)
    # a collapsed frame gives no NaN
    seq = demo.stretched_grid(0.5, factors=(1.0, 0.0))
    r = analyze_sequence(seq)
    assert np.all(np.isfinite(r.theta_bar)) and np.allclose(r.stretch, 3.0)


def test_reference_frame_swap():
    seq = demo.stretched_grid(0.4, factors=(2.0, 1.0))
    r = analyze_sequence(seq, AnalysisParams(reference=1))
    np.testing.assert_allclose(r.stretch, 1.0, atol=1e-12)
    # from frame 0 (stretched) frame 1 is a compression by 1/2 along the same direction
    r0 = analyze_sequence(seq, AnalysisParams(reference=0))
    np.testing.assert_allclose(r0.stretch, 1.0, atol=1e-12)
    d = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    for res in (r, r0):  # on either reference pose the cross is aligned with d
        dots = np.abs(res.direction @ d)
        assert np.all((np.abs(dots - 1) < 1e-9) | (dots < 1e-9))
    with pytest.raises(ParameterError, match="Reference frame"):
        analyze_sequence(seq, AnalysisParams(reference=2))


def test_deterministic_and_chunk_independent(tube):
    frames = tube.load_all()
    p = AnalysisParams(keep_frame_stretch=True)
    a = local_analysis(frames[0], tube.faces, iter(frames), len(frames), p, chunk=16)
    b = local_analysis(frames[0], tube.faces, iter(frames), len(frames), p, chunk=1)
    c = local_analysis(frames[0], tube.faces, iter(frames), len(frames), p, chunk=16)
    np.testing.assert_array_equal(a.theta_bar, c.theta_bar)
    np.testing.assert_allclose(a.stretch, b.stretch, rtol=1e-12)
    np.testing.assert_array_equal(a.frame_stretch, b.frame_stretch)
    assert a.frame_stretch.shape == (len(frames), tube.n_faces) and a.frame_stretch.dtype == np.float32
    assert np.all(a.frame_stretch[0] < 1e-6)  # the reference frame itself


def test_degenerate_reference_faces_get_zero_weight():
    V, F = demo.grid(4, 4)
    V = V.copy()
    a, b, c = F[3]
    V[c] = 0.5 * (V[a] + V[b])
    frames = np.stack([V, V * [2.0, 1.0, 1.0]])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seq = MeshSequence.from_arrays(frames, F)
    r = analyze_sequence(seq)
    assert r.degenerate[3] and r.flagged[3] and r.weight[3] == 0
    assert np.all(np.isfinite(r.theta_bar)) and np.all(np.isfinite(r.stretch))


def test_parameter_bounds_are_enforced():
    with pytest.raises(ParameterError, match="s_min"):
        AnalysisParams(s_min=2.0, s_max=1.5)
    with pytest.raises(ParameterError, match=r"Minimum singular value \(s_min\) must be in"):
        AnalysisParams(s_min=-1.0)
    with pytest.raises(ParameterError):
        AnalysisParams(reference=-1)


def test_tube_field_follows_axis_or_circumference():
    seq = demo.bending_tube(n_around=24, n_along=32, n_frames=8)
    r = analyze_sequence(seq)
    live = r.stretch > 0.05
    assert live.sum() > 0.2 * seq.n_faces
    axis = np.array([0.0, 0.0, 1.0])
    dots = np.abs(r.direction[live] @ axis)
    # each cross has one arm along the axis and one around: |cos| near 1 or near 0
    assert np.median(np.minimum(dots, np.sqrt(1 - np.minimum(dots, 1) ** 2))) < 0.1
