import numpy as np
import pytest

from core.analysis.curvature import curvature_over_poses
from core.analysis.deformation import analyze_sequence
from core.errors import ParameterError
from core.field.connection import HALF_PI, edge_residual, face_connection, period_jumps, vertex_indices, wrap_angle
from core.field.smoothing import build_constraints, field_energy, smooth_field
from core.io import demo
from core.io.sequence import MeshSequence
from core.params import FieldParams


def _quarter_dist(a, b):
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b), HALF_PI))


def _static(V, F):
    seq = MeshSequence.from_arrays(np.stack([V, V]), F)
    return seq, analyze_sequence(seq), face_connection(V, F)


@pytest.fixture(scope="module")
def tube_case():
    seq = demo.bending_tube(n_around=20, n_along=28, n_frames=8)
    an = analyze_sequence(seq)
    conn = face_connection(seq.rest, seq.faces, an.basis)
    cur = curvature_over_poses(seq, max_frames=4)
    return seq, an, conn, cur


def test_constant_field_on_a_folded_strip_has_zero_energy():
    # two squares folded by 90 degrees along their shared edge (the y axis)
    V = np.array([[0, 0, 0], [-1, 0, 0], [-1, 1, 0], [0, 1, 0], [0, 0, 1], [0, 1, 1]], float)
    F = np.array([[0, 3, 2], [0, 2, 1], [0, 4, 5], [0, 5, 3]])
    seq, an, conn = _static(V, F)
    # a field along the fold line (y) in every face is parallel across the fold
    theta = conn.basis.angle_of(np.tile([0.0, 1.0, 0.0], (4, 1)))
    r = edge_residual(conn, theta, period_jumps(conn, theta))
    assert np.max(np.abs(r)) < 1e-12
    # and so is a field crossing the fold at right angles: x on the flat part, z up the fold
    d = np.array([[-1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    theta = conn.basis.angle_of(d)
    assert np.max(np.abs(edge_residual(conn, theta, period_jumps(conn, theta)))) < 1e-12


@pytest.mark.parametrize("solver", ["relaxed", "miq"])
@pytest.mark.parametrize("mesh, chi", [("sphere", 2), ("torus", 0), ("disk", 1), ("tube", 0), ("box", 2)])
def test_poincare_hopf(mesh, chi, solver):
    V, F = {
        "sphere": demo.icosphere(2),
        "torus": demo.torus(24, 12),
        "disk": demo.grid(10, 10),
        "tube": demo.cylinder(16, 12),
        "box": demo.box(4, 4, 8),
    }[mesh]
    rng = np.random.default_rng(0)
    frames = np.stack([V, V + 0.05 * rng.normal(size=V.shape)])
    seq = MeshSequence.from_arrays(frames, F)
    an = analyze_sequence(seq)
    conn = face_connection(V, F, an.basis)
    r = smooth_field(conn, an, FieldParams(alpha=0.5, solver=solver, cancel_pairs=False))
    idx = vertex_indices(conn, r.theta, r.period_jumps)
    assert idx.sum() == 4 * chi
    total = r.singular_index.sum() + r.boundary_singular_index.sum()
    assert total == 4 * chi
    # random fields too (the identity does not depend on the field)
    th = rng.uniform(-3, 3, F.shape[0])
    assert vertex_indices(conn, th).sum() == 4 * chi


def test_smoothest_field_on_the_sphere_has_eight_valence3_singularities():
    V, F = demo.icosphere(3)
    seq, an, conn = _static(V, F)
    for solver in ("relaxed", "miq"):
        r = smooth_field(conn, an, FieldParams(alpha=0.0, solver=solver))
        assert r.singular_index.tolist() == [1] * 8, solver


def test_alpha_one_reproduces_theta_bar(tube_case):
    seq, an, conn, cur = tube_case
    r = smooth_field(conn, an, FieldParams(alpha=1.0, boundary_alignment=False), cur)
    live = ~an.flagged
    assert live.sum() > 0.5 * len(live)
    assert np.max(_quarter_dist(r.theta[live], an.theta_bar[live])) < 1e-9


@pytest.mark.parametrize("solver", ["relaxed", "miq"])
def test_solution_is_a_minimum_of_energy_one(tube_case, solver):
    seq, an, conn, cur = tube_case
    params = FieldParams(alpha=0.4, solver=solver, cancel_pairs=False)
    r = smooth_field(conn, an, params, cur)
    cons = build_constraints(conn, an, params, cur)
    e0 = field_energy(conn, cons, params.alpha, r.theta, r.period_jumps)
    E0 = (1 - params.alpha) * e0[0] + params.alpha * e0[1]
    rng = np.random.default_rng(1)
    free = np.ones(conn.n_faces, bool)
    free[cons.hard_faces] = False
    worse = 0
    for _ in range(20):
        d = np.where(free, 0.02 * rng.normal(size=conn.n_faces), 0.0)
        e = field_energy(conn, cons, params.alpha, r.theta + d, r.period_jumps)
        worse += (1 - params.alpha) * e[0] + params.alpha * e[1] > E0
    if solver == "miq":
        assert worse == 20  # exact minimiser for its integers
    else:
        assert worse >= 18  # the 4th-power relaxation is minimal up to its normalisation
    # and the smoothed field beats the raw deformation field on energy (1)
    er = field_energy(conn, cons, params.alpha, an.theta_bar, period_jumps(conn, an.theta_bar))
    assert (1 - params.alpha) * er[0] + params.alpha * er[1] > E0


def test_rigid_motion_changes_nothing(tube_case):
    seq, an, conn, cur = tube_case
    frames = seq.load_all()
    rng = np.random.default_rng(4)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    moved = MeshSequence.from_arrays(frames @ Q.T + [0.3, -1.0, 2.0], seq.faces)
    an2 = analyze_sequence(moved)
    conn2 = face_connection(moved.rest, moved.faces, an2.basis)
    cur2 = curvature_over_poses(moved, max_frames=4)
    p = FieldParams(alpha=0.4)
    a = smooth_field(conn, an, p, cur)
    b = smooth_field(conn2, an2, p, cur2)
    assert np.array_equal(a.singular_vertices, b.singular_vertices)
    assert np.max(_quarter_dist(a.theta, b.theta)) < 1e-6
    np.testing.assert_allclose(b.direction, a.direction @ Q.T, atol=1e-6)


def test_hard_constraints_are_kept_exactly(tube_case):
    seq, an, conn, cur = tube_case
    for solver in ("relaxed", "miq"):
        r = smooth_field(
            conn, an, FieldParams(alpha=0.4, solver=solver, hard_constraints=True, anisotropy_threshold=0.3), cur
        )
        src = r.constraint_source
        assert (src == 2).sum() > 10 and (src == 1).sum() > 10  # curvature and boundary faces
        assert np.max(_quarter_dist(r.theta[r.constrained_faces], r.constrained_angle)) < 1e-9
        # curvature-constrained faces are those anisotropic in every sampled pose
        cf = r.constrained_faces[src == 2]
        assert np.all(cur.anisotropy_min[cf] > 0.3)


def test_boundary_alignment_aligns_boundary_faces(tube_case):
    seq, an, conn, cur = tube_case
    r = smooth_field(conn, an, FieldParams(alpha=0.4), cur)
    bf = r.constrained_faces[r.constraint_source == 1]
    # on the tube's circular ends the boundary runs around the tube: one arm is horizontal
    assert np.max(np.abs(np.minimum(np.abs(r.direction[bf, 2]), np.abs(r.direction2[bf, 2])))) < 0.05


def test_deterministic(tube_case):
    seq, an, conn, cur = tube_case
    a = smooth_field(conn, an, FieldParams(solver="miq"), cur)
    b = smooth_field(conn, an, FieldParams(solver="miq"), cur)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.period_jumps, b.period_jumps)


def test_no_stretch_gives_the_smoothest_field_and_several_components():
    V1, F1 = demo.icosphere(2)
    V2, F2 = demo.torus(24, 12)
    V = np.vstack([V1, V2 + 4.0])
    F = np.vstack([F1, F2 + len(V1)])
    seq, an, conn = _static(V, F)
    assert an.flagged.all()
    r = smooth_field(conn, an, FieldParams(alpha=0.5))
    sph = r.singular_vertices < len(V1)
    assert r.singular_index[sph].sum() == 8 and r.singular_index[~sph].sum() == 0
    assert np.all(np.isfinite(r.theta))


def test_zero_area_faces_do_not_break_the_solver():
    V, F = demo.grid(6, 6)
    V = V.copy()
    a, b, c = F[10]
    V[c] = 0.5 * (V[a] + V[b])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seq = MeshSequence.from_arrays(np.stack([V, V * [1.5, 1, 1]]), F)
    an = analyze_sequence(seq)
    conn = face_connection(V, F, an.basis)
    for solver in ("relaxed", "miq"):
        r = smooth_field(conn, an, FieldParams(alpha=0.5, solver=solver))
        assert np.all(np.isfinite(r.theta))


def test_parameter_validation():
    with pytest.raises(ParameterError, match="Alpha"):
        FieldParams(alpha=1.2)
    with pytest.raises(ParameterError, match="Anisotropy threshold"):
        FieldParams(anisotropy_threshold=-0.1)
    with pytest.raises(ParameterError, match="Solver"):
        FieldParams(solver="newton")


def test_field_cli_writes_documented_arrays(tmp_path, capsys):
    from core.cli import main

    out = tmp_path / "field.npz"
    assert (
        main(
            ["field", "--demo", "--alpha", "0.3", "--hard-constraints", "--anisotropy", "0.6", "--reference-metric"]
            + ["--out", str(out)]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "singularities" in text and "energy" in text and "misalignment" in text
    with np.load(out) as d:
        m = d["faces"].shape[0]
        assert d["direction"].shape == (m, 3) and d["theta"].shape == (m,)
        assert d["singular_vertices"].dtype.kind == "i" and d["singular_index"].shape == d["singular_vertices"].shape
        assert set(np.unique(d["singular_index"])) <= {-2, -1, 1, 2}
        assert d["constrained_faces"].size > 0
        assert '"alpha": 0.3' in str(d["params"])
        np.testing.assert_allclose(np.abs((d["direction"] * d["direction2"]).sum(1)), 0, atol=1e-12)
        assert "metric" not in d
    # in the animation's averaged metric (the default) the arms are perpendicular in the metric
    out2 = tmp_path / "field_metric.npz"
    assert main(["field", "--demo", "--out", str(out2)]) == 0
    with np.load(out2) as d:
        M = d["metric"]
        assert M.shape == (d["faces"].shape[0], 2, 2)
        c1 = np.stack([(d["direction"] * d[k]).sum(1) for k in ("basis_x", "basis_y")], 1)
        c2 = np.stack([(d["direction2"] * d[k]).sum(1) for k in ("basis_x", "basis_y")], 1)
        inner = np.einsum("ti,tij,tj->t", c1, M, c2)
        scale = np.sqrt(np.einsum("ti,tij,tj->t", c1, M, c1) * np.einsum("ti,tij,tj->t", c2, M, c2))
        np.testing.assert_allclose(inner / scale, 0, atol=1e-9)
        np.testing.assert_allclose(d["theta"], np.arctan2(c1[:, 1], c1[:, 0]), atol=1e-12)
        assert np.abs((d["direction"] * d["direction2"]).sum(1)).max() > 1e-4  # not on the reference


def test_alpha_means_the_same_balance_at_any_resolution():
    # the same animation at two resolutions (4x the faces), alpha fixed: the soft term
    # (area-normalised) comes out the same and the field follows the deformation about
    # as closely. (The smoothness term of a field with singularities grows slowly with
    # resolution, as the Dirichlet energy of any singular field does.)
    from core.analysis.deformation import misalignment

    out = []
    for n_around, n_along in ((32, 40), (64, 80)):
        seq = demo.bending_tube(n_around=n_around, n_along=n_along, n_frames=8)
        an = analyze_sequence(seq)
        conn = face_connection(seq.rest, seq.faces, an.basis)
        frames = seq.load_all()
        row = []
        for alpha in (0.0, 0.3):
            r = smooth_field(conn, an, FieldParams(alpha=alpha, curvature_weight=0.0, boundary_alignment=False))
            row.append((misalignment(frames[0], seq.faces, frames, r.theta)[0], r.energy_soft))
        out.append(row)
    (lo0, lo3), (hi0, hi3) = out
    assert abs(lo0[1] / hi0[1] - 1) < 0.2 and abs(lo3[1] / hi3[1] - 1) < 0.2
    assert abs(lo3[0] - hi3[0]) < 0.4 * max(lo3[0], hi3[0])
    assert lo3[0] < 0.5 * lo0[0] and hi3[0] < 0.5 * hi0[0]


def test_spreading_moves_same_sign_singularities_apart_and_keeps_every_index():
    from core.layout import spread_clusters

    V, F = demo.icosphere(3)
    seq = MeshSequence.from_arrays(np.stack([V, V]), F)
    an = analyze_sequence(seq)
    conn = face_connection(V, F, an.basis)
    field = smooth_field(conn, an, FieldParams())
    idx = vertex_indices(conn, field.theta, field.period_jumps)
    sv = np.nonzero(idx)[0]
    assert idx[sv].sum() == 8 and (idx[sv] == 1).all()  # eight +1/4 cones on a sphere
    d = np.linalg.norm(V[sv][:, None] - V[sv][None], axis=2) + 10 * np.eye(sv.size)
    want = 1.2 * d.min()  # the closest pair is too close for this distance
    p, paths = spread_clusters(conn, field.theta, field.period_jumps, want, max_hops=40)
    assert paths
    idx2 = vertex_indices(conn, field.theta, p)  # the same angles: only the jumps moved
    sv2 = np.nonzero(idx2)[0]
    assert idx2[sv2].sum() == 8 and (idx2[sv2] == 1).all() and sv2.size == 8
    d2 = np.linalg.norm(V[sv2][:, None] - V[sv2][None], axis=2) + 10 * np.eye(sv2.size)
    assert d2.min() > d.min()
    for path in paths:  # each moved cone ends where it is at least `want` from the others
        others = np.setdiff1d(sv2, [path[0]])
        assert np.linalg.norm(V[others] - V[path[0]], axis=1).min() >= want


def test_angle_resolves_sharing_one_ordering_match_fresh_solves(tube_case):
    # the pair cancellation's re-solves differ only in which faces' soft targets are
    # released: one ordering serves them all, numerically refactored
    from core.field.smoothing import resolve_angles

    seq, an, conn, cur = tube_case
    params = FieldParams(alpha=0.4, cancel_pairs=False)
    r = smooth_field(conn, an, params, cur)
    cons = build_constraints(conn, an, params, cur)
    rng = np.random.default_rng(3)
    reuse: dict = {}
    solvers = []
    for k in range(3):
        released = rng.choice(conn.n_faces, size=conn.n_faces // 5, replace=False)
        c = cons.with_released(released)
        shared = resolve_angles(conn, c, params.alpha, r.theta, r.period_jumps, reuse)
        fresh = resolve_angles(conn, c, params.alpha, r.theta, r.period_jumps)
        assert np.max(np.abs(shared - fresh)) < 1e-9, k
        solvers.append(reuse["solver"])
    assert solvers[1] is solvers[0] and solvers[2] is solvers[0]
