import dataclasses
import warnings

import numpy as np
import pytest

from core.analysis.deformation import analyze_sequence
from core.cli import main
from core.errors import InputWarning, ParameterError
from core.field.connection import face_connection, period_jumps
from core.field.smoothing import smooth_field
from core.geometry import ROT, uv_signed_area
from core.io import demo
from core.io.sequence import MeshSequence
from core.param.parametrization import check_integer_grid, parametrize
from core.params import FieldParams, ParamParams, PipelineParams
from core.pipeline import Pipeline


def _field_case(V, F, frames=None, **fp):
    frames = np.stack([V, V]) if frames is None else frames
    pipe = Pipeline(MeshSequence.from_arrays(frames, F), PipelineParams(field=FieldParams(curvature_weight=0.0, **fp)))
    return pipe.connection(), pipe.field()


def _assert_integer_grid(conn, res, tol=1e-9):
    chk = check_integer_grid(conn, res.uv, res.singular_vertices)
    assert chk["seam"] < tol and chk["translation"] < tol and chk["singular"] < tol
    assert res.report.integer_residual < tol
    # and, explicitly, every seam arc's two sides differ by its rotation and an integer translation
    uvv = res.uv_vertices
    for arc, T in zip(res.cut.arcs, res.translations):
        d = uvv[arc.right] - uvv[arc.left] @ ROT[arc.rotation].T
        assert np.abs(d - T).max() < tol and np.abs(T - np.rint(T)).max() == 0
    return chk


def _valid_map(V, F, quads):
    """The map of the smoothed field at ``quads``, checked: exact integer grid, no
    flipped triangle, quad count within 10 % of the target."""
    conn, field = _field_case(V, F)
    res = parametrize(
        conn,
        field.theta,
        field.period_jumps,
        field.singular_vertices,
        ParamParams(target_quads=quads),
        hard_faces=field.constrained_faces,
        hard_angle=field.constrained_angle,
    )
    _assert_integer_grid(conn, res)
    assert res.report.flipped == 0 and np.all(np.isfinite(res.uv))
    assert abs(res.report.quads_estimate / quads - 1) <= 0.1
    return conn, res


@pytest.mark.parametrize("mesh, quads", [("sphere", 300), ("box", 200), ("tube", 300), ("annulus", 150)])
def test_integer_grid_property_on_generated_meshes(mesh, quads):
    V, F = {"sphere": demo.icosphere(3), "box": demo.box(), "tube": demo.cylinder(), "annulus": demo.annulus()}[mesh]
    conn, res = _valid_map(V, F, quads)
    # boundary edges lie on integer iso-lines
    if conn.boundary_edges.size:
        assert res.report.boundary_residual < 1e-9
        chk = check_integer_grid(conn, res.uv, res.singular_vertices, conn.boundary_edges)
        assert chk["boundary"] < 1e-9
    if mesh == "sphere":
        assert res.singular_vertices.size == 8
        uv_s = [res.uv[np.nonzero(conn.F == v)] for v in res.singular_vertices]
        assert all(np.abs(c - np.rint(c)).max() < 1e-12 for c in uv_s)


def test_torus_with_a_singularity_free_field_gives_a_regular_grid():
    V, F = demo.torus(48, 24)
    seq = MeshSequence.from_arrays(np.stack([V, V]), F)
    an = analyze_sequence(seq)
    conn = face_connection(V, F, an.basis)
    # field along the torus' parallels (d/du of the parametrisation)
    c = V[F].mean(1)
    d = np.stack([-c[:, 1], c[:, 0], np.zeros(len(F))], 1)
    theta = conn.basis.angle_of(d - (d * conn.basis.n).sum(1, keepdims=True) * conn.basis.n)
    p = period_jumps(conn, theta)
    res = parametrize(conn, theta, p, np.zeros(0, np.int64), ParamParams(target_quads=48 * 12))
    _assert_integer_grid(conn, res)
    assert res.report.flipped == 0 and res.report.degenerate == 0
    assert abs(res.report.quads_estimate / (48 * 12) - 1) <= 0.1
    assert (
        float(res.report.quads_estimate).is_integer()
        or abs(res.report.quads_estimate - round(res.report.quads_estimate)) < 1e-6
    )


def test_generated_animations_parametrize_without_flips():
    for seq in (demo.bending_tube(n_around=24, n_along=32, n_frames=8), demo.twisting_bar()):
        an = analyze_sequence(seq)
        conn = face_connection(seq.rest, seq.faces, an.basis)
        field = smooth_field(conn, an, FieldParams())
        res = parametrize(
            conn,
            field.theta,
            field.period_jumps,
            field.singular_vertices,
            ParamParams(target_quads=400),
            hard_faces=field.constrained_faces,
            hard_angle=field.constrained_angle,
        )
        _assert_integer_grid(conn, res)
        assert res.report.flipped == 0, seq.source
        assert abs(res.report.quads_estimate / 400 - 1) <= 0.1
        assert np.all(np.isfinite(res.uv))


def test_size_control_and_bad_targets():
    V, F = demo.icosphere(2)
    conn, field = _field_case(V, F)
    with pytest.raises(ParameterError, match="too few for any component"):
        parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=2))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        parametrize(
            conn,
            field.theta,
            field.period_jumps,
            field.singular_vertices,
            ParamParams(target_quads=2 * len(F), stiffening_iterations=0, untangle_iterations=0),
        )
    assert any(issubclass(w.category, InputWarning) and "triangles" in str(w.message) for w in rec)
    # an edge length gives the grid scale directly
    res = parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(edge_length=0.25))
    assert abs(res.h - 4.0) < 1e-12


def test_checker_detects_a_broken_map():
    V, F = demo.icosphere(2)
    conn, field = _field_case(V, F)
    res = parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=200))
    uv = res.uv.copy()
    uv[5, 0] += 0.3  # one corner moved: breaks the seamless property around face 5
    chk = check_integer_grid(conn, uv, res.singular_vertices)
    assert chk["seam"] > 0.1 or chk["translation"] > 0.1
    uv2 = res.uv.copy()
    uv2[:, :, 1] *= -1  # mirrored: every triangle flips
    assert check_integer_grid(conn, uv2, res.singular_vertices)["flipped"] == len(F)
    assert (uv_signed_area(res.uv) > 0).all()


def test_param_cli_writes_documented_arrays(tmp_path, capsys):
    out = tmp_path / "param.npz"
    assert main(["param", "--demo", "twisting-bar", "--quads", "300", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "validity" in text and "integer residual" in text
    with np.load(out) as d:
        m = d["faces"].shape[0]
        assert d["uv"].shape == (m, 3, 2)
        assert int(d["flipped"]) == 0
        assert d["singular_vertices"].dtype.kind == "i"
        assert '"target_quads": 300' in str(d["params"])
        assert d["seam_rotation"].shape[0] == d["seam_translation"].shape[0]


def test_stiff_disks_around_singularities_keep_an_exact_integer_grid():
    from core.param.parametrization import _disks

    V, F = demo.icosphere(3)
    conn, field = _field_case(V, F)
    # the disk of a vertex holds exactly the faces reached through the mesh within the radius
    v = int(field.singular_vertices[0])
    r = 0.3
    disk = _disks(conn, np.array([v]), r)
    cen = V[F].mean(1)
    near = np.linalg.norm(cen - V[v], axis=1) <= r
    assert disk.any() and (disk == near).all()  # on a sphere the near faces are all connected
    assert (F[disk] == v).any()  # the faces around the vertex itself
    plain = parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=300))
    stiff = parametrize(
        conn,
        field.theta,
        field.period_jumps,
        field.singular_vertices,
        ParamParams(target_quads=300, singularity_stiffness=50.0),
    )
    for res in (plain, stiff):
        _assert_integer_grid(conn, res)
        assert res.report.flipped == 0
    # the stiffness changes the map (it is not a no-op) but not its grid size
    assert np.abs(plain.uv - stiff.uv).max() > 1e-3
    assert abs(stiff.report.quads_estimate / 300 - 1) <= 0.1


def test_several_components_and_a_handle_in_one_mesh():
    # a sphere and a torus side by side: one map, pinned per component, exact on both
    Vs, Fs = demo.icosphere(3, radius=0.6)
    Vt, Ft = demo.torus(40, 20)
    V = np.concatenate([Vs, Vt + np.array([3.0, 0.0, 0.0])])
    F = np.concatenate([Fs, Ft + len(Vs)])
    conn, res = _valid_map(V, F, 600)
    # both components carry quads (area in the map), the sphere with its eight cones
    area = uv_signed_area(res.uv)
    on_sphere = np.arange(len(F)) < len(Fs)
    assert area[on_sphere].sum() > 50 and area[~on_sphere].sum() > 50
    assert np.isin(res.singular_vertices, np.arange(len(Vs))).sum() == 8


@pytest.mark.parametrize("quads", [100, 200, 400])
def test_genus_two_plate_gives_an_exact_grid_and_a_closed_quad_mesh(quads):
    # 200 quads used to leave half-integer seam translations: their parities
    from core.geometry import edge_topology
    from core.quads.extraction import extract_quads

    V, F = demo.holed_plate(holes=2)
    topo = edge_topology(F)
    assert V.shape[0] - topo.edges.shape[0] + F.shape[0] == -2  # genus 2
    conn, res = _valid_map(V, F, quads)
    qm = extract_quads(conn, res.uv)
    assert qm.report["non_manifold_edges"] == 0
    if res.report.degenerate == 0:  # a closed genus-2 quad mesh
        assert qm.report["squares_missing"] == 0 and qm.report["euler_characteristic"] == -2
    else:  # triangles whose three corners are grid-fixed and collinear: reported, not hidden
        # (a square left out, or the hole it leaves in the closed surface)
        assert qm.report["squares_missing"] >= 1 or qm.report["boundary_edges"] > 0


def test_long_slivers_weigh_as_strips_of_quad_edge_width():
    from core.param.parametrization import long_triangle_weights

    # a fan: regular triangles and one sliver 1.0 long and 0.01 high
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.01, 0], [0, 0.1, 0], [0.1, 0.1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 4], [0, 4, 3]])
    conn = face_connection(V, F)
    spacing = 0.3  # the sliver is over two quad edges long, the others are not
    w = long_triangle_weights(conn, spacing, 2.0)
    assert np.isclose(w[0], 2.0 * 1.0 * spacing / conn.area[0])  # area 0.005 -> weight 120
    assert w[0] > 100 and (w[1:] == 1.0).all()  # the short ones (< 2 quad edges) keep their area
    assert (long_triangle_weights(conn, spacing, 0.0) == 1.0).all()
    assert (long_triangle_weights(conn, spacing, 2.0, skip=np.array([True, False, False])) == 1.0).all()


def test_a_failing_variant_is_skipped_not_fatal(monkeypatch):
    import core.param.parametrization as P
    from core.errors import StageError

    V, F = demo.icosphere(2)
    conn, field = _field_case(V, F)
    real = P._parametrize_once
    calls = []

    def flaky(conn_, theta, pj, sing, params, *a, **k):
        calls.append(params)
        if len(calls) == 1:  # the first map: folded, so variants are tried
            res = real(conn_, theta, pj, sing, params, *a, **k)
            return dataclasses.replace(res, report=dataclasses.replace(res.report, flipped=3))
        raise StageError("parametrization", "the rounded integers contradict the seam constraints")

    monkeypatch.setattr(P, "_parametrize_once", flaky)
    res = P.parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=200))
    assert len(calls) > 2 and res.report.flipped == 3  # every variant failed: the first map is kept
    assert res.timings["variants failed"] == res.timings["variants tried"] >= 2


def test_variants_can_start_from_a_map_already_computed(monkeypatch):
    import core.param.parametrization as P

    V, F = demo.icosphere(2)
    conn, field = _field_case(V, F)
    first = parametrize(
        conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=200, retries=0)
    )
    folded = dataclasses.replace(first, report=dataclasses.replace(first.report, flipped=2))
    calls = []
    real = P._parametrize_once
    monkeypatch.setattr(P, "_parametrize_once", lambda *a, **k: calls.append(a[4]) or real(*a, **k))
    res = parametrize(
        conn,
        field.theta,
        field.period_jumps,
        field.singular_vertices,
        ParamParams(target_quads=200, retries=2),
        first=folded,
    )
    # the first map is not recomputed: every call is a variant, and a fold-free one wins
    base = ParamParams(target_quads=200, retries=2)
    assert calls and all(c != base for c in calls)
    assert res.report.flipped == 0 and res is not folded


@pytest.mark.parametrize("mesh", ["genus2", "sphere"])
def test_rounding_in_chunks_gives_the_map_of_rounding_one_by_one(monkeypatch, mesh):
    """Singular vertices and translations are fixed in chunks and checked once per
    chunk for the fractions they determine; where a chunk leaves one, it is fixed
    one by one. Either way the map is the one of fixing one at a time (the genus-2
    plate's translations have parities, so its chunks do meet fractions)."""
    import core.param.rounding as rounding

    V, F = demo.holed_plate(holes=2) if mesh == "genus2" else demo.icosphere(4)
    conn, field = _field_case(V, F)

    def run():
        return parametrize(
            conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=200)
        )

    undone = []
    orig = rounding.IncrementalFix.undo
    monkeypatch.setattr(rounding.IncrementalFix, "undo", lambda self, m: (undone.append(m[0]), orig(self, m))[1])
    chunked = run()
    undone_in_chunks = len(undone)
    monkeypatch.setattr(rounding, "TRANSLATION_CHUNK", 1)
    monkeypatch.setattr(rounding, "SINGULAR_CHUNK", 1)
    single = run()
    np.testing.assert_array_equal(chunked.uv, single.uv)
    assert chunked.report.flipped == single.report.flipped
    if mesh == "genus2":
        assert undone_in_chunks  # chunks were undone for a fraction
