"""The fallback quads of a component no map serves are valid by construction."""

import numpy as np
import pytest

from core.field.connection import face_connection
from core.geometry import point_mesh_distances
from core.quads.check import check_quad_mesh, quad_boundary_loops, reference_topology
from core.quads.components import invalid_components, with_fallback_components
from core.quads.extraction import QuadMesh
from core.quads.fallback import component_quads, decimated, split_quads


def _uv_sphere(nu=12, nv=6, centre=(0.0, 0.0, 0.0), radius=1.0, open_caps=False):
    u = 2 * np.pi * np.arange(nu) / nu
    v = np.linspace(0, np.pi, nv + 1)[1:-1]
    uu, vv = np.meshgrid(u, v)
    V = radius * np.stack([np.sin(vv) * np.cos(uu), np.sin(vv) * np.sin(uu), np.cos(vv)], -1).reshape(-1, 3)
    F = []
    for i in range(nv - 2):
        for j in range(nu):
            a, b = i * nu + j, i * nu + (j + 1) % nu
            c, d = (i + 1) * nu + (j + 1) % nu, (i + 1) * nu + j
            F += [[a, d, c], [a, c, b]]
    if not open_caps:
        top, bottom = len(V), len(V) + 1
        V = np.concatenate([V, [[0, 0, radius], [0, 0, -radius]]])
        last = (nv - 2) * nu
        F += [[top, j, (j + 1) % nu] for j in range(nu)]
        F += [[bottom, last + (j + 1) % nu, last + j] for j in range(nu)]
    return V + np.asarray(centre), np.array(F, np.int64)


def _euler(Q):
    e = np.unique(np.sort(np.concatenate([Q[:, [0, 1]], Q[:, [1, 2]], Q[:, [2, 3]], Q[:, [3, 0]]]), 1), axis=0)
    return np.unique(Q).size - len(e) + len(Q)


def test_split_quads_keep_topology_and_orientation():
    V, F = _uv_sphere()
    P, Q = split_quads(V, F)
    assert Q.shape == (3 * len(F), 4) and _euler(Q) == 2 and not quad_boundary_loops(Q)
    directed = {(q[k], q[(k + 1) % 4]) for q in Q.tolist() for k in range(4)}
    assert len(directed) == 4 * len(Q)  # consistently oriented: no edge twice the same way


def test_decimation_keeps_topology_or_backs_off():
    V, F = _uv_sphere(open_caps=True)  # an open tube: two boundary loops
    U, G = decimated(V, F, 10)
    assert len(G) < len(F)
    P, Q = split_quads(U, G)
    assert _euler(Q) == 0 and len(quad_boundary_loops(Q)) == 2


def test_decimation_does_not_depend_on_the_units():
    # libigl's collapses test against absolute tolerances; a power of two scales exactly
    V, F = _uv_sphere(nu=24, nv=12, centre=(0.3, -0.2, 0.1))
    U, G = decimated(V, F, 60)
    for scale in (2.0**-30, 2.0**30):
        Us, Gs = decimated(V * scale, F, 60)
        np.testing.assert_array_equal(Gs, G)
        np.testing.assert_array_equal(Us, U * scale)


def test_fallback_component_is_valid_and_replaces_an_invalid_one():
    # two balls; the quads of the second are garbage (one loose quad)
    V1, F1 = _uv_sphere()
    V2, F2 = _uv_sphere(centre=(3.0, 0.0, 0.0), radius=0.5)
    V = np.concatenate([V1, V2])
    F = np.concatenate([F1, F2 + len(V1)])
    conn = face_connection(V, F)
    ref = reference_topology(V, F)
    spacing = 0.3
    Q1, f1, b1 = component_quads(V, F, np.nonzero(ref.labels == ref.labels[0])[0], ref.area[ref.labels[0]] / spacing**2)
    other = np.nonzero(ref.labels != ref.labels[0])[0]
    # a single quad on the second ball: an open patch where the input is closed
    f2 = other[[0, 0, 0, 0]]
    b2 = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]], float)
    Q = np.concatenate([Q1, np.arange(4)[None] + len(f1)])
    face, bary = np.concatenate([f1, f2]), np.concatenate([b1, b2])
    P = np.einsum("qi,qij->qj", bary, V[F[face]])
    qm = QuadMesh(P, Q, face, bary, dict(validity=check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)))
    assert not qm.report["validity"]["valid"]
    assert invalid_components(conn, qm, spacing, ref) == [int(ref.labels[other[0]])]
    fixed = with_fallback_components(conn, qm, spacing, invalid_components(conn, qm, spacing, ref), ref)
    v = fixed.report["validity"]
    assert v["valid"], v["problems"]
    assert v["euler_characteristic"] == 4
    assert fixed.report["fallback_components"] == [int(ref.labels[other[0]])]
    # the first ball's quads are untouched
    assert np.array_equal(fixed.Q[: len(Q1)], Q1)


def test_run_summary_names_the_fallback_and_the_tubes(capsys):
    from core.cli import _print_validity

    rep = dict(validity=dict(valid=True), fallback_components=[3, 5], handles_joined=1, stumps_grown=2)
    rep.update(refined_where_coarse=True, refined_because="x", components_made_finer=[{"component": 2}])
    _print_validity("ours", rep)
    out = capsys.readouterr().out
    assert "quads made smaller where the grid was too coarse" in out
    assert "1 component(s) from a finer map" in out
    assert "2 component(s) the map could not serve" in out
    assert "1 thin handle(s) left out by the map joined by a tube" in out
    assert "2 thin part(s) the map left uncovered covered by a tube of quads" in out
    assert "no map tried covered them" not in out
    _print_validity("ours", dict(rep, wide_tubes_because="x"))
    assert (
        "covered by a tube of quads (up to 8 quad edges across: no map tried covered them)" in capsys.readouterr().out
    )


def _two_balls(spacing=0.3):
    """Two balls, and for each its fallback quads (valid) and one loose quad (not)."""
    V1, F1 = _uv_sphere()
    V2, F2 = _uv_sphere(centre=(3.0, 0.0, 0.0), radius=0.5)
    V = np.concatenate([V1, V2])
    F = np.concatenate([F1, F2 + len(V1)])
    ref = reference_topology(V, F)
    good, bad = {}, {}
    for c in np.unique(ref.labels).tolist():
        tri = np.nonzero(ref.labels == c)[0]
        good[c] = component_quads(V, F, tri, ref.area[c] / spacing**2)
        bary = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]], float)
        bad[c] = (np.arange(4)[None], tri[[0, 0, 0, 0]], bary)
    return V, F, ref, good, bad


def _quad_mesh(V, F, ref, spacing, parts):
    Qs, fs, bs, n = [], [], [], 0
    for Q, f, b in parts:
        Qs.append(Q + n)
        fs.append(f)
        bs.append(b)
        n += len(f)
    Q, face, bary = np.concatenate(Qs), np.concatenate(fs), np.concatenate(bs)
    P = np.einsum("qi,qij->qj", bary, V[F[face]])
    return QuadMesh(P, Q, face, bary, dict(validity=check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)))


def test_components_taken_from_another_quad_mesh():
    from core.quads.components import with_components_from

    spacing = 0.3
    V, F, ref, good, bad = _two_balls(spacing)
    conn = face_connection(V, F)
    a, b = sorted(good)
    qm_a = _quad_mesh(V, F, ref, spacing, [good[a], bad[b]])
    qm_b = _quad_mesh(V, F, ref, spacing, [bad[a], good[b]])
    assert invalid_components(conn, qm_a, spacing, ref) == [b]
    assert invalid_components(conn, qm_b, spacing, ref) == [a]
    out = with_components_from(conn, qm_a, spacing, {b: qm_b}, ref, {"components_made_finer": [b]})
    assert out.report["validity"]["valid"], out.report["validity"]["problems"]
    assert out.Q.shape[0] == good[a][0].shape[0] + good[b][0].shape[0]
    assert np.array_equal(out.Q[: len(good[a][0])], good[a][0])
    assert out.report["components_made_finer"] == [b]


def test_map_and_quads_keeps_each_component_from_the_first_map_valid_on_it(monkeypatch):
    """The large ball fails at the target and holds at the first finer try, the small
    one holds at the target and fails finer: each keeps the quads of its own valid
    map, and the result is valid (neither map is on its own)."""
    from types import SimpleNamespace

    import core.param
    import core.quads.fill as fill
    from core.params import ParamParams

    spacing = 0.3
    V, F, ref, good, bad = _two_balls(spacing)
    conn = face_connection(V, F)
    big, small = sorted(good, key=lambda c: -ref.area[c])
    target = 100
    meshes = {
        target: _quad_mesh(V, F, ref, spacing, [bad[big], good[small]]),
        int(round(target * fill.FINER_FACTORS[0])): _quad_mesh(V, F, ref, spacing, [good[big], bad[small]]),
    }
    made = []

    def fake_parametrize(conn, theta, pj, singular, p, progress=None, **kw):
        made.append((p.target_quads, p.min_singularity_distance))
        if p.target_quads not in meshes or p.min_singularity_distance != 1.0:
            raise fill.StageError("parametrization", "no map here")
        rep = SimpleNamespace(quads_estimate=float(p.target_quads))
        return SimpleNamespace(h=1.0 / spacing, report=rep, timings={}, params=p)

    monkeypatch.setattr(core.param, "parametrize", fake_parametrize)
    monkeypatch.setattr(fill, "quad_mesh_from_map", lambda conn, pr: meshes[pr.params.target_quads])
    # no refinement at the target (its map is the target's again here)
    monkeypatch.setattr(fill, "_coarse_faces", lambda conn, pr, qm: np.zeros(len(conn.F), bool))
    params = ParamParams(target_quads=target, min_singularity_distance=1.0)
    pr, qm = fill.map_and_quads(conn, None, None, None, params)
    v = qm.report["validity"]
    assert v["valid"], v["problems"]
    assert qm.report["target_raised_to"] == int(round(target * fill.FINER_FACTORS[0]))
    assert not qm.report.get("fallback_components")
    assert qm.Q.shape[0] == good[big][0].shape[0] + good[small][0].shape[0]
    # the alternate distance was tried (and failed) before the finer map; no map after it
    assert made == [(100, 1.0), (100, fill.ALTERNATE_DISTANCE), (125, 1.0)]
    assert qm.report["maps_made"] == 3  # the one that failed counts


def test_fallback_closes_a_hole_smaller_than_its_quads():
    # a disc of radius 1 with a pupil of radius 0.02 at its centre (an eye's lid)
    rings, around = 12, 24
    r = np.linspace(0.02, 1.0, rings + 1)
    t = 2 * np.pi * np.arange(around) / around
    V = np.stack([np.outer(r, np.cos(t)).ravel(), np.outer(r, np.sin(t)).ravel(), np.zeros(r.size * around)], 1)
    F = []
    for i in range(rings):
        for j in range(around):
            a, b = i * around + j, i * around + (j + 1) % around
            F += [[a, b, b + around], [a, b + around, a + around]]
    F = np.array(F, np.int64)
    spacing = 0.3
    ref = reference_topology(V, F)
    assert len(ref.loops) == 2
    Q, face, bary = component_quads(V, F, np.arange(len(F)), ref.area[0] / spacing**2)
    P = np.einsum("qi,qij->qj", bary, V[F[face]])
    chk = check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)
    assert chk["valid"], chk["problems"]
    # one loop, along the outline; the pupil is closed, as the check allows
    assert chk["boundary_loops"] == 1 and chk["closed_small_holes"] == 1 and _euler(Q) == 1


def test_fallback_decimates_as_far_as_the_coverage_check_allows():
    from core.geometry import face_areas, point_mesh_distances, quads_to_triangles
    from core.quads.fallback import FALLBACK_TOLERANCE

    # a ball with one needle three radii long: within 0.8 quad edges of every vertex
    # the needle keeps a string of triangles; by area its tip, cut short, counts little
    V, F = _uv_sphere(nu=48, nv=24)
    V = np.asarray(V, np.float64).copy()
    tip = int(np.argmax(V[:, 2]))
    V[tip] *= 3.0
    quads = 30.0
    spacing = np.sqrt(face_areas(V, F).sum() / quads)
    out = {}
    for by_area in (True, False):
        Q, f, b = component_quads(V, F, np.arange(F.shape[0]), quads, by_area)
        P = np.einsum("qi,qij->qj", b, V[F[f]])
        out[by_area] = (Q.shape[0], check_quad_mesh(V, F, Q, P, f, spacing), P, Q)
    assert out[True][0] < out[False][0]
    for _, check, _, _ in out.values():
        assert check["valid"], check["problems"]
    # the strict one keeps every vertex, the tip too, within the tolerance (by area the
    # decimation may cut the tip short; whether libigl's collapses do depends on them)
    far = point_mesh_distances(V[tip : tip + 1], out[False][2], quads_to_triangles(out[False][3]))[0]
    assert far <= FALLBACK_TOLERANCE * spacing + 1e-9


def test_subdivided_quads_keep_topology_and_orientation():
    from core.quads.fallback import subdivided_quads

    V, F = _uv_sphere(open_caps=True)
    P, Q = split_quads(V, F)
    R, S = subdivided_quads(P, Q)
    assert S.shape == (4 * len(Q), 4) and _euler(S) == _euler(Q) == 0
    assert len(quad_boundary_loops(S)) == len(quad_boundary_loops(Q)) == 2
    directed = {(q[k], q[(k + 1) % 4]) for q in S.tolist() for k in range(4)}
    assert len(directed) == 4 * len(S)


@pytest.mark.parametrize("n", [2, 3, 5])
@pytest.mark.parametrize("on_diagonal", [False, True])
def test_quads_split_into_a_grid_keep_topology_orientation_and_the_surface(n, on_diagonal):
    from core.quads.fallback import subdivided_quads
    from core.quads.pairing import paired_quads

    V, F = _uv_sphere(open_caps=True)
    P, Q = split_quads(V, F) if not on_diagonal else (V, paired_quads(V, F)[0])
    R, S = subdivided_quads(P, Q, on_diagonal=on_diagonal, n=n)
    assert S.shape == (n * n * len(Q), 4) and _euler(S) == _euler(Q)
    assert len(quad_boundary_loops(S)) == len(quad_boundary_loops(Q))
    directed = {(q[k], q[(k + 1) % 4]) for q in S.tolist() for k in range(4)}
    assert len(directed) == 4 * len(S)  # consistently oriented, no edge twice one way
    assert np.unique(S).size == R.shape[0]  # every point used: shared edges split alike
    if on_diagonal:  # every point on the two triangles of its quad
        d = point_mesh_distances(R, V, F)[0]
        assert d.max() < 1e-12
    # the corners' grid points are the corners themselves
    assert np.array_equal(S.reshape(len(Q), n, n, 4)[:, 0, 0, 0], Q[:, 0])


def test_split_in_two_a_side_is_the_split_through_midpoints_and_centre():
    from core.quads.fallback import subdivided_quads
    from core.quads.pairing import split_faces

    V, F = _uv_sphere()
    P, Q = split_quads(V, F)
    for diag in (False, True):
        R2, _ = subdivided_quads(P, Q, on_diagonal=diag, n=2)
        R1, _ = split_faces(P, [Q], [diag])
        np.testing.assert_allclose(np.unique(np.round(R2, 12), axis=0), np.unique(np.round(R1, 12), axis=0))


def test_fallback_of_a_tetrahedron_nears_any_count():
    """Split in four repeatedly, the counts were powers of four times 12 (8,192 for
    5,493: 1.49x); a grid per quad comes within (1 +- 1/n)^2."""
    V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    ref = reference_topology(V, F)
    for quads in (200.0, 603.0, 5493.0, 16572.0):
        Q, face, bary = component_quads(V, F, np.arange(4), quads)
        assert abs(len(Q) / quads - 1) < 0.12, (quads, len(Q))
        spacing = np.sqrt(ref.area[0] / quads)
        P = np.einsum("qi,qij->qj", bary, V[F[face]])
        chk = check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)
        assert chk["valid"], chk["problems"]


def test_fallback_nears_a_count_beyond_three_quads_per_triangle():
    # 120 triangles asked for 1,500 quads: three per triangle (360) would be a quarter
    # of it; the 60 pairs of triangles each a 5 x 5 grid, 1,500 (split in four, 1,440
    # before), and still valid
    V, F = _uv_sphere()
    ref = reference_topology(V, F)
    for quads, expected in ((400.0, 3 * len(F)), (1500.0, 25 * len(F) // 2)):
        Q, face, bary = component_quads(V, F, np.arange(len(F)), quads)
        assert len(Q) == expected
        spacing = np.sqrt(ref.area[0] / quads)
        P = np.einsum("qi,qij->qj", bary, V[F[face]])
        chk = check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)
        assert chk["valid"], chk["problems"]


def _banana(offset):
    """A thin closed spindle bent on an arc: decimated, its ends are cut short."""
    V, F = _uv_sphere(nu=6, nv=6)
    V = V[:, [2, 0, 1]] * np.array([3.3, 0.3, 0.3])
    x, R = V[:, 0].copy(), 1.5
    V[:, 0], V[:, 1] = (R + V[:, 1]) * np.sin(x / R), R - (R - V[:, 1]) * np.cos(x / R)
    return V + np.asarray(offset, float), F


def test_fallback_components_cover_the_input_together():
    # four bent spindles: by area each one's fallback leaves a third of a quad's area
    # uncovered, within the tolerance alone and past it together
    parts = [_banana((10.0 * i, 0.0, 0.0)) for i in range(4)]
    V = np.concatenate([p[0] for p in parts])
    F = np.concatenate([p[1] + sum(len(q[0]) for q in parts[:i]) for i, p in enumerate(parts)])
    conn = face_connection(V, F)
    ref = reference_topology(V, F)
    spacing = 1.0
    # one loose quad on each: every component invalid
    Q, face, bary = [], [], []
    for c in range(ref.euler.size):
        t = int(np.nonzero(ref.labels == c)[0][0])
        Q.append(np.arange(4) + 4 * c)
        face += [t] * 4
        bary += [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]]
    Q, face, bary = np.array(Q), np.array(face), np.array(bary, float)
    P = np.einsum("qi,qij->qj", bary, V[F[face]])
    qm = QuadMesh(P, Q, face, bary, dict(validity=check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)))
    by_area = [
        check_quad_mesh(
            V,
            F[ref.labels == c],
            *_local(component_quads(V, F, np.nonzero(ref.labels == c)[0], ref.area[c]), V, F, ref.labels == c),
            spacing,
        )["uncovered_quads"]
        for c in range(ref.euler.size)
    ]
    assert all(0.0 < u < 1.0 for u in by_area) and sum(by_area) >= 1.0
    fixed = with_fallback_components(conn, qm, spacing, list(range(ref.euler.size)), ref)
    v = fixed.report["validity"]
    assert v["valid"], v["problems"]
    assert v["uncovered_quads"] < 1.0 and v["euler_characteristic"] == 8


def _local(quads, V, F, sel):
    """(Q, P, face) of component quads, ``face`` indexed in ``F[sel]``."""
    Q, f, b = quads
    local = np.full(F.shape[0], -1, np.int64)
    local[np.nonzero(sel)[0]] = np.arange(int(sel.sum()))
    return Q, np.einsum("qi,qij->qj", b, V[F[f]]), local[f]


def test_paired_triangles_make_half_as_many_quads_on_a_closed_mesh():
    from core.quads.pairing import paired_quads

    V, F = _uv_sphere(nu=14, nv=9)
    Q, single = paired_quads(V, F)
    assert single.size == 0 and Q.shape == (len(F) // 2, 4)  # a perfect matching
    assert _euler(Q) == 2 and not quad_boundary_loops(Q)
    directed = {(q[k], q[(k + 1) % 4]) for q in Q.tolist() for k in range(4)}
    assert len(directed) == 4 * len(Q)  # oriented like the triangles
    # split along their 0-2 diagonal, the quads are the triangles
    tri = {tuple(np.roll(t, -int(np.argmin(t)))) for t in np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]]).tolist()}
    assert tri == {tuple(np.roll(t, -int(np.argmin(t)))) for t in F.tolist()}


def test_unpaired_triangles_and_quads_split_together_into_pure_quads():
    from core.quads.pairing import paired_quads, split_faces

    V, F = _uv_sphere(nu=12, nv=6)
    Q, _ = paired_quads(V, F)
    # two pairs taken apart again: four triangles among the quads
    single = np.concatenate([Q[:2, [0, 1, 2]], Q[:2, [0, 2, 3]]])
    P, S = split_faces(V, [Q[2:], single])
    assert S.shape == (4 * (len(Q) - 2) + 3 * 4, 4)
    # vertices, then a midpoint per edge (the triangles' less the quads' diagonals), a centre per face
    edges = 3 * len(F) // 2 - (len(Q) - 2)
    assert len(P) == len(V) + edges + (len(Q) - 2 + 4)
    # closed and oriented: every edge midpoint shared, no T-junction
    assert _euler(S) == 2 and not quad_boundary_loops(S)
    directed = {(q[k], q[(k + 1) % 4]) for q in S.tolist() for k in range(4)}
    assert len(directed) == 4 * len(S)


def test_fallback_pairs_triangles_where_covering_takes_many():
    from core.geometry import face_areas

    # the needle ball at few quads, decimated until every vertex is within the
    # tolerance: many more triangles than a third of the count
    V, F = _uv_sphere(nu=48, nv=24)
    V = np.asarray(V, np.float64).copy()
    V[int(np.argmax(V[:, 2]))] *= 3.0
    quads = 30.0
    spacing = np.sqrt(face_areas(V, F).sum() / quads)
    Q, f, b = component_quads(V, F, np.arange(F.shape[0]), quads, by_area=False)
    P = np.einsum("qi,qij->qj", b, V[F[f]])
    check = check_quad_mesh(V, F, Q, P, f, spacing)
    assert check["valid"], check["problems"]
    U, G = decimated(V, F, 10, 0.8 * spacing)
    assert len(G) > 20 and Q.shape[0] in (len(G) // 2, 4 * (len(G) // 2)) and Q.shape[0] < 3 * len(G)


def test_split_paired_quads_keep_their_centres_on_the_shared_edge():
    from core.quads.pairing import split_faces

    # two triangles folded at right angles over their shared edge 0-2
    P = np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    Q = np.array([[0, 1, 2, 3]])
    R, _ = split_faces(P, [Q], [True])
    np.testing.assert_allclose(R[-1], [1.0, 0.0, 0.0])  # on the edge, not the corners' mean
    R, _ = split_faces(P, [Q])
    np.testing.assert_allclose(R[-1], P.mean(axis=0))


def test_run_summary_names_the_tips_that_covered_the_input(capsys):
    from core.cli import _print_validity

    _print_validity(
        "ours", dict(validity=dict(valid=True), tips_for_coverage=dict(snapped=6, uncovered_quads_before=7.14))
    )
    assert "6 quad vertex(es) put on tips the quads cut across, to cover 7.14 quads' area" in capsys.readouterr().out
    _print_validity("ours", dict(validity=dict(valid=True)))
    assert "tips" not in capsys.readouterr().out
