"""Greedy rounding from one factorisation, and the local fold repair."""

import numpy as np

from core.analysis.deformation import analyze_sequence
from core.field.connection import face_connection
from core.field.smoothing import smooth_field
from core.geometry import uv_signed_area
from core.io import demo
from core.io.sequence import MeshSequence
from core.param.cut import cut_mesh
from core.param.parametrization import _pins, _Solver, _System, check_integer_grid, parametrize
from core.param.rounding import IncrementalFix
from core.param.untangle import repair_folds
from core.params import FieldParams, ParamParams


def _system(V, F):
    seq = MeshSequence.from_arrays(np.stack([V, V]), F)
    an = analyze_sequence(seq)
    conn = face_connection(seq.rest, seq.faces, an.basis)
    field = smooth_field(conn, an, FieldParams())
    cut = cut_mesh(conn, field.theta, field.period_jumps, field.singular_vertices)
    sysm = _System(conn, cut, True)
    X2 = np.stack([np.cos(cut.theta), np.sin(cut.theta)], 1)
    Y2 = np.stack([-np.sin(cut.theta), np.cos(cut.theta)], 1)
    return conn, field, cut, sysm, _Solver(conn, cut, sysm, X2, Y2)


def _sphere_rounding():
    """An icosphere's integer system and its rounding at grid scale 3, nothing fixed."""
    conn, _, _, sysm, solver = _system(*demo.icosphere(3))
    pins = np.array(_pins(conn, solver.cut, sysm), np.int64)
    inc = IncrementalFix(solver, np.ones(conn.n_faces), pins, sysm.integer)
    inc.reset(3.0)
    return sysm, inc


def test_schur_complement_values_match_a_full_solve_with_the_variables_eliminated():
    conn, _, _, sysm, solver = _system(*demo.icosphere(3))
    pins = np.array(_pins(conn, solver.cut, sysm), np.int64)
    w = np.ones(conn.n_faces)
    inc = IncrementalFix(solver, w, pins, sysm.integer)
    h = 4.0
    inc.reset(h)
    relaxed = solver.solve(h, w, pins, np.zeros(pins.size))
    assert np.allclose(inc.values(), relaxed[sysm.integer], atol=1e-7)
    # fix the singular vertices at their rounded values, one pair at a time
    for pair in sysm.sing_pairs:
        ok = inc.fix(pair, np.rint(inc.values(pair)))
        assert ok.all()
    fixed_idx = np.concatenate([pins, inc.fixed])
    fixed_val = np.concatenate([np.zeros(pins.size), inc.vals])
    exact = solver.solve(h, w, fixed_idx, fixed_val)
    assert np.allclose(inc.values(), exact[sysm.integer], atol=1e-6)
    assert not np.allclose(inc.values(), relaxed[sysm.integer], atol=1e-3)  # fixing did change the map


def test_a_variable_the_fixed_ones_determine_is_refused_unless_it_takes_that_value():
    sysm, inc = _sphere_rounding()
    # with every translation and singular vertex fixed, the seam relations leave no
    # freedom to at least one of the integer variables: find it by fixing all of them
    ints = sysm.integer
    vals = np.rint(inc.values(ints))
    ok = inc.fix(ints, vals)
    determined = [v for v in ints.tolist() if v not in inc.fixed]
    assert determined, "a sphere's cut has dependent translations"
    for v in determined:
        cur = float(inc.values([v])[0])
        assert not inc.fix([v], [cur + 1.0])[0]  # a different value contradicts the fixed ones
        assert inc.fix([v], [cur])[0]  # its own value is accepted (and adds no constraint)
    pos = {v: i for i, v in enumerate(ints.tolist())}
    assert ok[[pos[v] for v in inc.fixed]].all()  # every variable with a constraint of its own was accepted


def test_fold_repair_removes_a_planted_fold_and_keeps_the_grid_exact():
    V, F = demo.icosphere(3)
    conn, field, _, _, _ = _system(V, F)
    res = parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=300))
    assert res.report.flipped == 0
    cut = res.cut
    uvv = res.uv_vertices.copy()
    # a vertex with one copy, away from singularities: push it across its one-ring
    n_copies = np.bincount(cut.vertex_of)
    single = np.nonzero(n_copies[cut.vertex_of] == 1)[0]
    sing = set(res.singular_vertices.tolist())
    c = next(int(x) for x in single if int(cut.vertex_of[x]) not in sing)
    ring = np.unique(cut.Fc[(cut.Fc == c).any(1)])
    ring = ring[ring != c]
    uvv[c] = uvv[ring[0]] + 1.5 * (uvv[ring[0]] - uvv[c])
    assert (uv_signed_area(uvv[cut.Fc]) <= 0).sum() > 0
    pinned = np.zeros((cut.n_vertices, 2), bool)
    pinned[np.isin(cut.vertex_of, res.singular_vertices)] = True
    fixed, moved = repair_folds(cut, uvv, res.translations, pinned)
    assert moved >= 1
    assert (uv_signed_area(fixed[cut.Fc]) <= 0).sum() == 0
    chk = check_integer_grid(conn, fixed[cut.Fc], res.singular_vertices)
    assert chk["seam"] < 1e-9 and chk["singular"] < 1e-12


def test_an_ear_on_an_aligned_boundary_does_not_collapse():
    V, F = demo.grid(12, 12)
    # glue an ear on the boundary edge (a, b) of the first face: a thin triangle
    # whose two boundary edges run almost along the same axis
    a, b = 0, 1
    face = int(np.nonzero(((F == a) | (F == b)).sum(1) == 2)[0][0])
    d = V.shape[0]
    mid = 0.5 * (V[a] + V[b]) + np.array([-0.01, 0.0, 0.0])  # vertices 0, 1 run along y
    V2 = np.vstack([V, mid])
    tri = F[face].tolist()
    i = tri.index(a)
    # the new face runs the shared edge the other way round
    new = [b, a, d] if tri[(i + 1) % 3] == b else [a, b, d]
    F2 = np.vstack([F, new])
    seq = MeshSequence.from_arrays(np.stack([V2, V2]), F2)
    an = analyze_sequence(seq)
    conn = face_connection(seq.rest, seq.faces, an.basis)
    field = smooth_field(conn, an, FieldParams())
    res = parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=100))
    assert res.report.degenerate == 0 and res.report.flipped == 0
    assert res.report.boundary_residual < 1e-9


def test_refactoring_in_place_gives_the_same_solves_as_fresh_factorisations():
    from scipy import sparse

    from core.linalg import solve_kkt

    rng = np.random.default_rng(3)
    n, k = 40, 3
    A = sparse.random(60, n, density=0.02, random_state=4, format="csr") + sparse.eye(60, n)
    D = sparse.random(k, n, density=0.3, random_state=5, format="csr") + sparse.eye(k, n)
    reuse: dict = {}
    for _ in range(3):  # same pattern, new values: the factor is updated in place
        w = sparse.diags(rng.uniform(0.5, 2.0, 60))
        H = (A.T @ w @ A).tocsr()
        r = rng.normal(size=n + k)
        x_new = solve_kkt(H, D, r)
        x_re = solve_kkt(H, D, r, reuse=reuse)
        assert np.allclose(x_new, x_re, rtol=1e-10, atol=1e-12)
        K = sparse.bmat([[H, D.T], [D, None]]).toarray()
        assert np.allclose(K @ x_re, r, atol=1e-9)
    first = reuse["solver"]
    # another pattern (an extra coupling): a fresh factorisation replaces the kept one
    H2 = (A.T @ A).tocsr() + sparse.csr_matrix(([1.0, 1.0], ([0, n - 1], [n - 1, 0])), shape=(n, n))
    assert (H2 != 0).nnz > (H != 0).nnz
    x2 = solve_kkt(H2, D, np.ones(n + k), reuse=reuse)
    assert np.allclose(x2, solve_kkt(H2, D, np.ones(n + k)), rtol=1e-10, atol=1e-12)
    assert reuse["solver"] is not first


def test_the_parametrization_provides_what_rounding_needs():
    from core.param.solver_protocol import IntegerSystem, ReducedSolver

    _, _, _, sysm, solver = _system(*demo.icosphere(3))
    assert isinstance(sysm, IntegerSystem)
    assert isinstance(solver, ReducedSolver)
    fi, Hff, Df, rhs = solver.reduced(1.0, np.ones(solver.conn.n_faces), np.zeros(0, np.int64), np.zeros(0))
    assert Hff.shape == (fi.size, fi.size) and Df.shape[1] == fi.size and rhs.shape == (fi.size + Df.shape[0],)
    # a system without the integer bookkeeping is not one
    assert not isinstance(type("Plain", (), {"nvar": 3, "integer": np.zeros(0)})(), IntegerSystem)


def test_variables_of_two_components_are_in_independent_blocks():
    """Two spheres: fixing a variable of one can determine none of the other, so the
    rounding checks only its own component's translations."""
    V1, F1 = demo.icosphere(2)
    V = np.concatenate([V1, V1 + [3.0, 0.0, 0.0]])
    F = np.concatenate([F1, F1 + len(V1)])
    conn, _, cut, sysm, solver = _system(V, F)
    pins = np.array(_pins(conn, solver.cut, sysm), np.int64)
    inc = IncrementalFix(solver, np.ones(conn.n_faces), pins, sysm.integer)
    # the component of each watched variable, from the cut-mesh vertex copies it moves
    comp_of_face = np.repeat(np.arange(2), len(F1))
    copy_comp = np.full(cut.vertex_of.size, -1)
    copy_comp[cut.Fc.reshape(-1)] = np.repeat(comp_of_face, 3)
    P = sysm.P.tocsc()
    ints = [int(v) for v in sysm.integer if v not in inc.pinned]
    comp = {v: int(copy_comp[P[:, v].tocoo().row[0] // 2]) for v in ints if P[:, v].nnz}
    assert set(comp.values()) == {0, 1}  # both spheres have integer coordinates (singularities)
    a = next(v for v in ints if comp.get(v) == 0)
    same = set(inc.coupled(a, ints))
    assert a in same
    assert {v for v in same if v in comp} == {v for v in comp if comp[v] == 0}


def test_cached_triangular_solves_and_determined_fractions_match_fresh_ones_through_fixes_and_undos():
    import scipy.linalg as sla

    sysm, inc = _sphere_rounding()
    ints = sysm.integer
    rows = inc._row_of[ints]
    rng = np.random.default_rng(0)
    fractions_seen = 0
    for step, var in enumerate(ints.tolist()):
        mark = inc.mark()
        # some at half integers, so that what they determine can be a fraction
        inc.fix([var], [np.rint(inc.values([var])[0]) + rng.choice([-1.0, 0.0, 1.0, 0.5])])
        if step % 3 == 2:
            inc.undo(mark)  # the cache must forget the rows of what is undone
        if not inc.fixed:
            continue
        frows = inc._row_of[np.array(inc.fixed, np.int64)]
        # the factor (the leading square of a buffer grown by doubling, never copied
        # back on undo) is S[F, F]'s Cholesky factor
        np.testing.assert_allclose(inc._L @ inc._L.T, inc._S[np.ix_(frows, frows)], atol=1e-9)
        ask = rows[rng.permutation(rows.size)[: rows.size // 2]]
        fresh = sla.solve_triangular(inc._L, inc._S[np.ix_(frows, ask)], lower=True)
        assert np.allclose(inc._ell(ask), fresh, atol=1e-9)
        # the determined fractions the cache gives are those of a full solve of the values
        rest = [v for v in ints.tolist() if v not in inc.fixed]
        got = set(inc.determined_fractions(rest))
        x = inc.values(rest)
        d = inc._diagonal(rest) - (inc._ell(inc._row_of[np.array(rest, np.int64)]) ** 2).sum(axis=0)
        want = {
            v
            for v, xv, dv, own in zip(rest, x, d, inc._diagonal(rest))
            if not dv > 1e-7 * abs(own) and abs(xv - np.rint(xv)) > 1e-3 * max(1.0, abs(xv))
        }
        assert got == want
        fractions_seen += len(want)
    assert len(inc.fixed) > 10
    assert fractions_seen  # the comparison did meet determined fractions


def test_compiled_fold_smoothing_matches_the_vectorised_iteration():
    import scipy.sparse as sp

    from core.geometry import vertex_face_incidence
    from core.param.parametrization import _jacobi_folds

    V, F = demo.icosphere(3)
    conn, field, _, _, _ = _system(V, F)
    res = parametrize(conn, field.theta, field.period_jumps, field.singular_vertices, ParamParams(target_quads=300))
    Fc, nc = res.cut.Fc, res.cut.n_vertices
    rng = np.random.default_rng(5)
    uvv = res.uv_vertices + rng.normal(scale=0.4, size=(nc, 2))  # folds everywhere
    movable = rng.random(nc) < 0.8
    e = np.concatenate([Fc[:, [0, 1]], Fc[:, [1, 2]], Fc[:, [2, 0]]])
    ij = (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))
    A = sp.coo_matrix((np.ones(2 * e.shape[0]), ij), shape=(nc, nc)).tocsr()
    A.data[:] = 1.0
    deg = np.asarray(A.sum(1)).ravel()
    vf = vertex_face_incidence(Fc, nc)
    area = uv_signed_area(uvv[Fc])
    assert (area <= 0).sum() > 50
    for iterations in (1, 3, 200):
        # the reference: every step at once on the whole mesh
        ref, cur, moved_ref = uvv.copy(), area.copy(), np.zeros(nc, bool)
        for _ in range(iterations):
            seed = np.zeros(nc, bool)
            seed[Fc[cur <= 0].reshape(-1)] = True
            region = (seed | (A @ seed.astype(float) > 0)) & movable
            if not region.any():
                break
            idx = np.nonzero(region)[0]
            ref[idx] = (A[idx] @ ref) / deg[idx, None]
            moved_ref[idx] = True
            cur = uv_signed_area(ref[Fc])
            if not (cur <= 0).any():
                break
        out = uvv.copy()
        args = (Fc.astype(np.int64), A.indptr.astype(np.int64), A.indices.astype(np.int64), deg)
        moved = _jacobi_folds(
            *args, vf.indptr.astype(np.int64), vf.indices.astype(np.int64), movable, out, area.copy(), iterations
        )
        np.testing.assert_array_equal(moved, moved_ref)
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)
        assert not np.array_equal(out, uvv)


def test_fold_repair_moves_a_vertex_of_high_valence_through_the_general_solver():
    from core.param._chebyshev import MAX_ENUMERATED

    k = MAX_ENUMERATED + 8  # the centre's one-ring has more half-planes than the enumeration takes
    a = 2 * np.pi * np.arange(k) / k
    ring = np.column_stack([np.cos(a), np.sin(a), np.zeros(k)])
    V = np.vstack([[0.0, 0.0, 0.0], ring, 2 * ring])
    i = np.arange(k)
    j = (i + 1) % k
    F = np.vstack(
        [
            np.column_stack([np.zeros(k, int), 1 + i, 1 + j]),
            np.column_stack([1 + i, 1 + k + i, 1 + k + j]),
            np.column_stack([1 + i, 1 + k + j, 1 + j]),
        ]
    )
    _, _, cut, _, _ = _system(V, F)
    # the plane's own coordinates: a seam's copies coincide (no rotation, no translation)
    assert all(arc.rotation == 0 for arc in cut.arcs)
    uvv = V[cut.vertex_of, :2].copy()
    centre = int(np.nonzero(cut.vertex_of == 0)[0][0])
    assert (cut.vertex_of == 0).sum() == 1
    uvv[centre] = [1.3, 0.2]  # past the ring: the fan folds
    assert (uv_signed_area(uvv[cut.Fc]) <= 0).sum() > 0
    T = np.zeros((len(cut.arcs), 2))
    fixed, moved = repair_folds(cut, uvv, T, np.zeros((cut.n_vertices, 2), bool))
    assert moved >= 1
    assert (uv_signed_area(fixed[cut.Fc]) <= 0).sum() == 0
    assert np.linalg.norm(fixed[centre]) < 1.0  # inside the ring again
