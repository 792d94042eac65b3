import numpy as np
import pytest

from core.analysis.deformation import analyze_sequence
from core.field.connection import face_connection, period_jumps
from core.geometry import carry, carry_all
from core.io import demo
from core.io.sequence import MeshSequence
from core.io.validation import check_mesh
from core.param.parametrization import parametrize
from core.params import FieldParams, ParamParams, PipelineParams
from core.pipeline import Pipeline
from core.quads.animation import carry_sequence, embed_points
from core.quads.extraction import extract_quads


def _quads(seq, quads, **fp):
    """The connection, the map and the extracted quads (before hole filling) of ``seq``.

    Without the curvature fallback: the field follows the deformation (or, on a static
    mesh, is the smoothest one)."""
    pipe = Pipeline(
        seq, PipelineParams(field=FieldParams(curvature_weight=0.0, **fp), param=ParamParams(target_quads=quads))
    )
    conn, res = pipe.connection(), pipe.parametrization()
    return conn, res, extract_quads(conn, res.uv)


def _static(V, F):
    return MeshSequence.from_arrays(np.stack([V, V]), F)


def _assert_quads_face_outwards(qm, normals):
    """Every quad has four distinct corners in space and turns counter-clockwise seen from outside."""
    P = qm.V[qm.Q]  # (f, 4, 3)
    edges = np.linalg.norm(np.roll(P, -1, axis=1) - P, axis=2)
    assert edges.min() > 1e-6 * edges.mean()
    n = np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
    # the surface normal under the quad: its corners' reference triangles
    surface = normals[qm.face[qm.Q]].sum(axis=1)
    assert np.all((n * surface).sum(axis=1) > 0)


def _assert_valid(qm, chi, conn):
    r = qm.report
    assert qm.Q.shape[1] == 4 and r["quads"] == qm.Q.shape[0] > 0
    assert r["non_manifold_edges"] == 0 and r["inconsistent_edges"] == 0
    assert r["squares_missing"] == 0
    _assert_quads_face_outwards(qm, conn.basis.n)
    assert r["euler_characteristic"] == chi
    # every vertex lies on the reference surface where its barycentrics say
    assert np.all(qm.bary >= -1e-9) and np.allclose(qm.bary.sum(1), 1)


def test_sphere_gives_a_cube_like_quad_mesh():
    conn, res, qm = _quads(_static(*demo.icosphere(3)), 300, alpha=0.0)
    _assert_valid(qm, 2, conn)
    assert qm.report["valence"].get(3) == 8 and set(qm.report["valence"]) == {3, 4}
    # irregular vertices sit at the field's singularities
    irregular = np.nonzero(np.bincount(qm.Q.reshape(-1)) != 4)[0]
    assert len(irregular) == 8
    sv = conn.V[res.singular_vertices]
    d = np.linalg.norm(qm.V[irregular][:, None] - sv[None], axis=2).min(1)
    assert d.max() < 1e-9
    assert abs(qm.report["quads"] - res.report.quads_estimate) < 1e-6


def test_torus_grid_gives_exactly_the_expected_quads():
    V, F = demo.torus(48, 24)
    seq = _static(V, F)
    an = analyze_sequence(seq)
    conn = face_connection(V, F, an.basis)
    c = V[F].mean(1)
    d = np.stack([-c[:, 1], c[:, 0], np.zeros(len(F))], 1)
    theta = conn.basis.angle_of(d - (d * conn.basis.n).sum(1, keepdims=True) * conn.basis.n)
    res = parametrize(conn, theta, period_jumps(conn, theta), np.zeros(0, np.int64), ParamParams(target_quads=576))
    qm = extract_quads(conn, res.uv)
    _assert_valid(qm, 0, conn)
    assert qm.report["quads"] == round(res.report.quads_estimate)
    assert qm.report["valence"] == {4: qm.report["vertices"]}


def test_disk_with_boundary_alignment_ends_quads_on_the_boundary():
    V, F = demo.grid(12, 12)
    conn, res, qm = _quads(_static(V, F), 64)
    _assert_valid(qm, 1, conn)
    r = qm.report
    # the boundary of the quad mesh lies on the disk's boundary
    Q = qm.Q
    he = np.stack([Q, np.roll(Q, -1, 1)], 2).reshape(-1, 2)
    key = np.sort(he, 1)
    u, cnt = np.unique(key, axis=0, return_counts=True)
    bverts = np.unique(u[cnt == 1])
    on_bnd = np.minimum.reduce([qm.V[bverts, 0], 1 - qm.V[bverts, 0], qm.V[bverts, 1], 1 - qm.V[bverts, 1]])
    assert np.abs(on_bnd).max() < 1e-9
    assert r["boundary_edges"] > 0 and r["irregular_vertices"] == 0


@pytest.mark.parametrize("make", [lambda: demo.bending_tube(n_around=24, n_along=32, n_frames=8), demo.twisting_bar])
def test_generated_animations_give_valid_pure_quad_meshes(make):
    seq = make()
    conn, res, qm = _quads(seq, 400)
    chi = check_mesh(seq.rest, seq.faces).euler_characteristic
    _assert_valid(qm, chi, conn)


def test_carrying_through_the_bar_twist_reproduces_the_analytic_positions():
    seq = demo.twisting_bar(n_frames=6)
    conn, res, qm = _quads(seq, 300)
    frames = seq.load_all()
    # the twist maps a point (x, y, z) of the rest bar to a rotation about z by
    # angle(t) * z / length; quad vertices lie on triangle planes of the rest bar, and
    # the bar's faces stay planar under the twist only approximately, so compare with
    # the analytic map applied to the rest positions on the long sides' grid lines
    allpos = carry_all(frames, seq.faces, qm.face, qm.bary)
    for i, (_, P) in enumerate(carry_sequence(seq, qm.face, qm.bary)):
        np.testing.assert_allclose(P, allpos[i], atol=1e-12)
    # exact check: at vertices of the input the carried position is the input's
    at_vertex = np.isclose(qm.bary.max(1), 1.0)
    assert at_vertex.sum() > 0
    vid = seq.faces[qm.face[at_vertex], np.argmax(qm.bary[at_vertex], 1)]
    np.testing.assert_allclose(allpos[-1][at_vertex], frames[-1][vid], atol=1e-12)
    # analytic: the last frame rotates z-level h by max_twist * h / length
    P0 = allpos[0]
    ang = (np.pi / 2) * P0[:, 2] / 2.0
    expect = np.stack(
        [np.cos(ang) * P0[:, 0] - np.sin(ang) * P0[:, 1], np.sin(ang) * P0[:, 0] + np.cos(ang) * P0[:, 1], P0[:, 2]], 1
    )
    # barycentric interpolation of a rotation is exact at vertices and within the
    # chord error elsewhere (triangles are small against the twist)
    err = np.linalg.norm(allpos[-1] - expect, axis=1)
    assert err.max() < 5e-3


def test_closest_point_embedding_for_imported_quads():
    V, F = demo.icosphere(3)
    rng = np.random.default_rng(0)
    f = rng.integers(0, len(F), 50)
    b = rng.dirichlet([1, 1, 1], 50)
    P = carry(V, F, f, b)
    face, bary, dist = embed_points(V, F, P)
    np.testing.assert_allclose(carry(V, F, face, bary), P, atol=1e-12)
    assert dist.max() < 1e-12


def test_an_unaligned_boundary_is_reached_by_clipped_quads():
    # a square field at 0.3 rad to the edges of a square patch, boundary alignment off:
    # the grid lines cross the boundary obliquely
    V, F = demo.grid(30, 30)
    seq = _static(V, F)
    an = analyze_sequence(seq)
    conn = face_connection(V, F, an.basis)
    theta = np.full(len(F), 0.3) - conn.basis.angle_of(np.tile([1.0, 0.0, 0.0], (len(F), 1)))
    res = parametrize(
        conn,
        theta,
        period_jumps(conn, theta),
        np.zeros(0, np.int64),
        ParamParams(target_quads=100, boundary_alignment=False),
    )

    def covered(qm):
        P, Q = qm.V, qm.Q
        return 0.5 * np.linalg.norm(np.cross(P[Q[:, 2]] - P[Q[:, 0]], P[Q[:, 3]] - P[Q[:, 1]]), axis=1).sum()

    plain = extract_quads(conn, res.uv, clip_boundary=False)
    clip = extract_quads(conn, res.uv)
    for qm in (plain, clip):
        r = qm.report
        assert r["non_manifold_edges"] == 0 and r["inconsistent_edges"] == 0 and r["euler_characteristic"] == 1
        _assert_quads_face_outwards(qm, conn.basis.n)
        assert np.all(qm.bary >= -1e-9) and np.allclose(qm.bary.sum(1), 1)
    assert plain.report["clipped_at_boundary"] == 0
    assert clip.report["clipped_at_boundary"] > 10
    assert clip.report["squares_missing"] < plain.report["squares_missing"] / 4
    assert covered(plain) < 0.8 < 0.9 < covered(clip) <= 1.0 + 1e-9  # the patch has area 1
    # every clipped quad is convex and its new corners lie on the patch's boundary
    P = clip.V[clip.Q][:, :, :2]

    def cross2(a, b):
        return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]

    turn = np.stack([cross2(P[:, (k + 1) % 4] - P[:, k], P[:, (k + 2) % 4] - P[:, (k + 1) % 4]) for k in range(4)], 1)
    assert ((turn > 0).all(1) | (turn < 0).all(1)).all()
    # the corners that are not grid points are the clipped ones
    uvq = np.einsum("qi,qij->qj", clip.bary, res.uv[clip.face])
    off_grid = np.abs(uvq - np.rint(uvq)).max(1) > 1e-6
    assert off_grid.any()
    d = np.minimum.reduce([clip.V[off_grid, 0], 1 - clip.V[off_grid, 0], clip.V[off_grid, 1], 1 - clip.V[off_grid, 1]])
    assert np.abs(d).max() < 1e-9


def test_first_occurrences_number_keys_in_order_of_appearance():
    from core.quads.extraction import _first_occurrences

    keys = np.array([[2, 5, 1, 1], [0, 3, 0, 0], [2, 5, 1, 1], [1, 7, 9, 0], [0, 3, 0, 0], [0, 1, 0, 0]])
    first, number = _first_occurrences(keys)
    assert first.tolist() == [0, 1, 3, 5]
    assert number.tolist() == [0, 1, 0, 2, 1, 3]
    empty_first, empty_number = _first_occurrences(np.zeros((0, 4), np.int64))
    assert empty_first.size == 0 and empty_number.size == 0


def test_points_on_a_shared_edge_or_vertex_get_one_key_from_either_triangle():
    from core.quads.extraction import _location_keys

    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    F = np.array([[0, 1, 2], [1, 3, 2]])
    conn = face_connection(V, F)
    # the midpoint of edge 1-2 seen from both triangles, vertex 2 from both, and an inside point
    faces = np.array([0, 1, 0, 1, 0])
    bary = np.array([[0.0, 0.5, 0.5], [0.5, 0.0, 0.5], [0, 0, 1.0], [0, 0, 1.0], [0.2, 0.3, 0.5]])
    keys, snapped = _location_keys(conn, faces, bary)
    assert np.array_equal(keys[0], keys[1]) and keys[0, 0] == 1
    assert np.array_equal(keys[2], keys[3]) and keys[2].tolist() == [0, 2, 0, 0]
    assert keys[4, 0] == 2 and not np.array_equal(keys[4], keys[0])
    np.testing.assert_allclose(snapped.sum(axis=1), 1.0)


def test_points_on_triangles_of_zero_area_get_finite_coordinates():
    from core.geometry import carry
    from core.quads.animation import embed_points

    # a triangle collapsed to a segment and one collapsed to a point, beside a proper one
    V = np.array(
        [[0, 0, 0], [2, 0, 0], [1, 0, 0], [5, 5, 0], [5, 5, 0], [5, 5, 0], [0, 3, 0], [1, 3, 0], [0, 4, 0]], float
    )
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    P = np.array([[0.5, 0.1, 0.0], [5.0, 5.2, 0.0], [0.2, 3.2, 0.0]])
    face, bary, dist = embed_points(V, F, P)
    assert np.isfinite(bary).all()
    np.testing.assert_allclose(bary.sum(1), 1.0)
    assert (bary >= 0).all()
    # the embedded point is the closest one: on the segment at x = 0.5, at the point, in the triangle
    np.testing.assert_allclose(carry(V, F, face, bary), [[0.5, 0, 0], [5, 5, 0], [0.2, 3.2, 0]], atol=1e-9)
    np.testing.assert_allclose(dist, [0.1, 0.2, 0.0], atol=1e-9)


def test_a_map_spanning_far_more_grid_cells_than_asked_is_not_extracted():
    # a relaxed map that collapsed and was scaled back up spans billions of cells in
    # a few slivers; enumerating them would never end: such a map gives no quads
    import dataclasses

    from core.quads.fill import quad_mesh_from_map

    V, F = demo.icosphere(2)
    conn, res, _ = _quads(_static(V, F), 60)
    ok = quad_mesh_from_map(conn, res)
    assert ok.report["validity"]["valid"] and not ok.report.get("map_exploded")
    uv = res.uv.copy()
    uv[0] = uv[0] + np.array([[0.0, 0.0], [1e3, 0.0], [0.0, 1e3]])  # one triangle over 1e6 cells
    qm = quad_mesh_from_map(conn, dataclasses.replace(res, uv=uv))
    assert qm.report.get("map_exploded") and qm.Q.shape[0] == 0 and not qm.report["validity"]["valid"]


def test_when_every_map_spans_too_many_cells_the_fallback_gives_valid_quads(monkeypatch):
    import core.quads.fill as fill

    monkeypatch.setattr(fill, "MAX_GRID_CELLS_PER_QUAD", 0.0)  # every map "explodes"
    V, F = demo.icosphere(2)
    pipe = Pipeline(_static(V, F), PipelineParams(param=ParamParams(target_quads=60)))
    qm = pipe.extraction()
    assert qm.report["validity"]["valid"] and qm.report["fallback_components"] == [0]
    assert qm.report["maps_made"] > 1
