"""The shared sparse solves: the KKT inverse block against a dense inverse."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from core import linalg


def _kkt(n: int = 60, k: int = 7, seed: int = 0, pin: bool = True):
    """A graph-Laplacian-like H (positive semi-definite, one null direction) and
    constraints D of full row rank, with a row that removes the null space (``pin``)."""
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, 4 * n)
    j = rng.integers(0, n, 4 * n)
    keep = i != j
    W = sp.coo_matrix((rng.uniform(0.5, 2.0, keep.sum()), (i[keep], j[keep])), shape=(n, n))
    W = W + W.T + sp.diags(np.ones(n - 1), 1, shape=(n, n)) + sp.diags(np.ones(n - 1), -1, shape=(n, n))
    H = (sp.diags(np.asarray(W.sum(1)).ravel()) - W).tocsc()
    D = sp.csr_matrix(rng.normal(size=(k, n)) * (rng.uniform(size=(k, n)) < 0.2))
    if pin:
        D = sp.vstack([D, sp.csr_matrix(np.eye(1, n))]).tocsr()
    return H, D


def _dense_inverse(H, D):
    K = sp.bmat([[H, D.T], [D, None]]).toarray()
    return np.linalg.inv(K)


def test_inverse_block_matches_the_dense_inverse():
    H, D = _kkt()
    idx = np.array([0, 3, 17, 59, 61, 64])  # unknowns and multipliers
    solve, S = linalg.kkt_inverse_block(H, D, idx)
    Kinv = _dense_inverse(H, D)
    np.testing.assert_allclose(S, Kinv[np.ix_(idx, idx)], rtol=1e-6, atol=1e-8 * np.abs(Kinv).max())
    r = np.arange(H.shape[0] + D.shape[0], dtype=float)
    np.testing.assert_allclose(solve(r), Kinv @ r, rtol=1e-9, atol=1e-9 * np.abs(Kinv @ r).max())


def test_inverse_block_takes_over_the_factor_of_the_same_matrix(monkeypatch):
    # the rounding's block is of the matrix the relaxed map's last solve factored:
    # that factor is handed over (not made again); another matrix gets its own
    H, D = _kkt()
    idx = np.array([0, 3, 17, 59, 61, 64])
    _, S_new = linalg.kkt_inverse_block(H, D, idx)
    reuse: dict = {}
    linalg.factor_kkt(H, D, "test", reuse)
    solver = reuse["solver"]
    made = []
    real = linalg._ldl_factors
    monkeypatch.setattr(linalg, "_ldl_factors", lambda *a, **k: made.append(1) or real(*a, **k))
    solve, S = linalg.kkt_inverse_block(H, D, idx, "test", reuse)
    assert made == [] and reuse == {}  # handed over: a later solve cannot update it
    np.testing.assert_array_equal(S, S_new)
    r = np.arange(H.shape[0] + D.shape[0], dtype=float)
    np.testing.assert_allclose(solve(r), _dense_inverse(H, D) @ r, rtol=1e-9, atol=1e-9)
    linalg.factor_kkt(H, D, "test", reuse)  # a new solver: the handed-over one is kept as it is
    assert reuse["solver"] is not solver
    # other weights on the same pattern (an earlier stiffening round kept): the solver
    # refactored numerically, the block the same as a new factorisation's
    H2 = (H @ sp.diags(np.linspace(1.0, 3.0, H.shape[0])) + sp.diags(np.linspace(1.0, 3.0, H.shape[0])) @ H) * 0.5
    H2 = sp.csc_matrix(H2)
    _, S2_new = linalg.kkt_inverse_block(H2, D, idx)
    made.clear()
    _, S2 = linalg.kkt_inverse_block(H2, D, idx, "test", reuse)
    assert made == [] and reuse == {}
    np.testing.assert_array_equal(S2, S2_new)
    # another pattern: factored anew, the dict left to its owner
    linalg.factor_kkt(H, D, "test", reuse)
    linalg.kkt_inverse_block(H2[:-1, :-1], D[:, :-1], idx[:3], "test", reuse)
    assert made == [1] and "solver" in reuse


def test_forward_columns_along_the_elimination_tree_match_the_full_scan():
    """L^-1 e_s walked along the elimination tree's path from s (qdldl's factor) is the
    column the scan of every row after s gives, entry for entry."""
    import qdldl

    H, D = _kkt(n=400, k=20, seed=3)
    K = sp.bmat([[H + 1e-8 * sp.eye(H.shape[0]), D.T], [D, -1e-8 * sp.eye(D.shape[0])]]).tocsc()
    L, _, _ = qdldl.Solver(K).factors()
    L = sp.csc_matrix(L)
    starts = np.arange(L.shape[0], dtype=np.int64)
    args = (L.indptr.astype(np.int64), L.indices.astype(np.int64), L.data, starts, L.shape[0])
    walked = linalg._unit_forward_columns(*args, True)
    scanned = linalg._unit_forward_columns(*args, False)
    for a, b in zip(walked, scanned):
        np.testing.assert_array_equal(a, b)
    dense = np.linalg.solve((sp.eye(L.shape[0]) + L).toarray(), np.eye(L.shape[0]))
    Y = sp.csc_matrix((walked[2], walked[1], walked[0]), shape=L.shape).toarray()
    np.testing.assert_allclose(Y, dense, atol=1e-9 * np.abs(dense).max())


def test_inverse_block_without_qdldl_uses_superlu(monkeypatch):
    import qdldl

    H, D = _kkt(seed=1)
    idx = np.array([1, 2, 30, 45])

    def refuse(*args, **kwargs):
        raise RuntimeError("no qdldl")

    monkeypatch.setattr(qdldl, "Solver", refuse)
    _, S = linalg.kkt_inverse_block(H, D, idx)
    Kinv = _dense_inverse(H, D)
    np.testing.assert_allclose(S, Kinv[np.ix_(idx, idx)], rtol=1e-6, atol=1e-8 * np.abs(Kinv).max())


def test_inverse_block_declines_a_block_too_large(monkeypatch):
    H, D = _kkt()
    monkeypatch.setattr(linalg, "MAX_INVERSE_BLOCK", 3)
    assert linalg.kkt_inverse_block(H, D, np.arange(4)) is None


@pytest.mark.parametrize("block", [True, False])
def test_rounding_is_the_same_with_and_without_the_block(monkeypatch, block):
    """IncrementalFix's values after fixing variables: the block path and the
    per-variable path agree (a Schur complement against the dense solution)."""
    from core.param.rounding import IncrementalFix

    H, D = _kkt(n=40, k=3, seed=2, pin=False)  # variable 0 is pinned instead
    rhs = np.linspace(-1.0, 1.0, H.shape[0])
    if not block:
        monkeypatch.setattr("core.param.rounding.kkt_inverse_block", lambda *a, **k: None)
    watch = np.array([2, 5, 9, 20, 33])
    inc = IncrementalFix(_reduced_solver(H, D, rhs), np.ones(1), np.array([0]), watch)
    assert (inc._S is not None) == block
    inc.fix([5, 20], [1.0, -2.0])
    got = inc.values()
    # dense: minimise with y0 = 0, y5 = 1, y20 = -2 and D y = 0
    y = _dense_fixed_solution(H, D, rhs, [0, 5, 20], [0.0, 1.0, -2.0])
    np.testing.assert_allclose(got, y[np.setdiff1d(watch, [0])], rtol=1e-5, atol=1e-7)


def _reduced_solver(H, D, rhs):
    """The part of the ReducedSolver protocol IncrementalFix uses, for min 1/2 y^T H y
    - h rhs^T y subject to D y = 0."""
    n, seams = H.shape[0], D

    class Solver:
        class sys:
            nvar = n
            D = seams

        def reduced(self, h, weights, pin_idx, pin_val):
            free = np.setdiff1d(np.arange(n), pin_idx)
            return free, H[free][:, free], D[:, free], np.concatenate([h * rhs[free], np.zeros(D.shape[0])])

    return Solver()


def _dense_fixed_solution(H, D, rhs, fixed, values):
    """(n,): the minimiser of :func:`_reduced_solver`'s problem at h = 1 with y[fixed] =
    values, from the dense KKT system."""
    n = H.shape[0]
    val = np.zeros(n)
    val[np.asarray(fixed, np.int64)] = values
    free = np.setdiff1d(np.arange(n), fixed)
    K = sp.bmat([[H[free][:, free], D[:, free].T], [D[:, free], None]]).toarray()
    r = np.concatenate([rhs[free] - H[free] @ val, -(D @ val)])
    y = val.copy()
    y[free] = np.linalg.lstsq(K, r, rcond=None)[0][: free.size]
    return y


def test_incremental_fixes_past_the_factor_buffer_match_dense_solves():
    """Hundreds of fixes with undos between them: the factor (a buffer grown by
    doubling, never copied back on undo) stays S[F, F]'s Cholesky factor and the values
    those of the dense constrained solve."""
    from core.param.rounding import IncrementalFix

    H, D = _kkt(n=300, k=5, seed=4, pin=False)
    rhs = np.sin(np.arange(H.shape[0], dtype=float))
    watch = np.arange(1, 241)
    inc = IncrementalFix(_reduced_solver(H, D, rhs), np.ones(1), np.array([0]), watch)
    assert inc._S is not None
    rng = np.random.default_rng(5)
    order = rng.permutation(watch)
    for step, start in enumerate(range(0, 200, 8)):
        mark = inc.mark()
        block = order[start : start + 8]
        inc.fix(block, np.rint(inc.values(block)) + rng.choice([-1.0, 0.0, 1.0], block.size))
        if step % 4 == 3:
            inc.undo(mark)
        frows = inc._row_of[np.array(inc.fixed, np.int64)]
        np.testing.assert_allclose(inc._L @ inc._L.T, inc._S[np.ix_(frows, frows)], atol=1e-9)
    assert len(inc.fixed) > 128 and inc._Lbuf.shape[0] > 64  # past the buffer's first size
    # dense: minimise with y0 = 0, the fixed at their values, and D y = 0
    y = _dense_fixed_solution(H, D, rhs, [0] + inc.fixed, [0.0] + inc.vals)
    np.testing.assert_allclose(inc.values(), y[watch], rtol=1e-5, atol=1e-6)


def test_refactoring_keeps_the_ordering_when_an_entry_cancels():
    """A matrix whose pattern lies inside the previous one's (an entry summed to an
    exact zero and dropped) is refactored in place and solved exactly; one with a
    new entry gets a new factorisation."""
    H, D = _kkt(pin=True)
    _, K = linalg._kkt_matrices(H, D)  # quasi-definite, as factor_kkt factors it
    reuse: dict = {}
    linalg._factor(K, "test", reuse)
    first = reuse["solver"]
    # drop one off-diagonal pair, scale the rest: same structure but for the dropped entry
    C = K.tocoo()
    off = np.nonzero((C.row != C.col) & (C.row < H.shape[0]) & (C.col < H.shape[0]))[0][0]
    r, c = C.row[off], C.col[off]
    keep = ~(((C.row == r) & (C.col == c)) | ((C.row == c) & (C.col == r)))
    K2 = sp.csc_matrix((1.5 * C.data[keep], (C.row[keep], C.col[keep])), shape=K.shape)
    assert K2.nnz == K.nnz - 2
    solve = linalg._factor(K2, "test", reuse)
    assert reuse["solver"] is first
    b = np.linspace(1.0, 2.0, K.shape[0])
    fresh = linalg._factor(K2, "test")  # no reuse: its own ordering
    np.testing.assert_allclose(solve(b), fresh(b), rtol=1e-6)  # the same factor up to rounding
    np.testing.assert_allclose(K2 @ linalg._refine(solve, K2, b, "test"), b, atol=1e-10)
    # an entry outside the pattern: a new factorisation, still exact
    dense = K.toarray()
    i, j = (int(a[0]) for a in np.nonzero((dense == 0) & ~np.eye(K.shape[0], dtype=bool))[:2])
    K3 = (K2 + sp.csc_matrix(([0.1, 0.1], ([i, j], [j, i])), shape=K.shape)).tocsc()
    solve3 = linalg._factor(K3, "test", reuse)
    assert reuse["solver"] is not first
    np.testing.assert_allclose(K3 @ linalg._refine(solve3, K3, b, "test"), b, atol=1e-10)


def test_a_zero_pivot_at_the_smallest_regularisation_is_met_with_a_larger_one(monkeypatch):
    """qdldl meets an exact zero pivot on some KKT matrices at the usual regularisation
    (a genus-48 lattice at 200 quads); the factorisation and the inverse block are then
    made on a more regularised matrix, and the solves refined against the exact one
    stay exact. SuperLU is refused here, so no block is had without the larger one."""
    import qdldl
    import scipy.sparse.linalg as spla

    H, D = _kkt(seed=2)
    real = qdldl.Solver
    seen = []

    def picky(K, *args, **kwargs):
        # the constraints' diagonal block: -1e-10 mean at the usual regularisation
        reg = -K.diagonal()[H.shape[0] :].max()
        seen.append(reg)
        if reg < 1e-9 * float(H.diagonal().mean()):
            raise RuntimeError("Input matrix is not quasi-definite")
        return real(K, *args, **kwargs)

    def no_superlu(*args, **kwargs):
        raise RuntimeError("refused")

    monkeypatch.setattr(qdldl, "Solver", picky)
    monkeypatch.setattr(spla, "splu", no_superlu)
    idx = np.array([0, 5, 22, 41])
    block = linalg.kkt_inverse_block(H, D, idx)
    assert block is not None
    solve, S = block
    Kinv = _dense_inverse(H, D)
    np.testing.assert_allclose(S, Kinv[np.ix_(idx, idx)], rtol=1e-5, atol=1e-7 * np.abs(Kinv).max())
    r = np.linspace(-1.0, 2.0, H.shape[0] + D.shape[0])
    np.testing.assert_allclose(solve(r), Kinv @ r, rtol=1e-9, atol=1e-9 * np.abs(Kinv @ r).max())
    assert max(seen) > 1e-9 * float(H.diagonal().mean())  # the larger one was asked for
    x = linalg.solve_kkt(H, D, r)
    np.testing.assert_allclose(x, Kinv @ r, rtol=1e-9, atol=1e-9 * np.abs(Kinv @ r).max())


@pytest.mark.parametrize("fraction", [0.0, 1.0 / 16, 2.0])
def test_weighted_gram_matches_the_sparse_product(monkeypatch, fraction):
    """Y^T diag(w) Y with its nearly full rows multiplied dense (all of them, some, none)."""
    rng = np.random.default_rng(3)
    Y = sp.random(500, 64, density=0.02, random_state=4, format="csr")
    Y = sp.vstack([Y, sp.csr_matrix(rng.normal(size=(30, 64)))]).tocsc()  # rows near a root: full
    w = rng.uniform(-2.0, 2.0, Y.shape[0])
    monkeypatch.setattr(linalg, "DENSE_ROW_FRACTION", fraction)
    monkeypatch.setattr(linalg, "DENSE_ROW_CHUNK", 7)
    want = (Y.T @ sp.diags(w) @ Y).toarray()
    np.testing.assert_allclose(linalg.weighted_gram(Y, w), want, rtol=1e-12, atol=1e-12)


def test_refinement_stops_where_a_constraint_pins_a_variable_at_zero_twice():
    # two seams ending at one pinned vertex give the row x_j = 0 twice: its
    # |K| |x| + |r| is round-off, which no solve meets relative to itself
    H, D = _kkt(pin=False)
    n = H.shape[0]
    pin = sp.csr_matrix(np.eye(1, n, 7))
    D2 = sp.vstack([D, pin, pin]).tocsr()
    Kex, Kreg = linalg._kkt_matrices(H, D2)
    import qdldl

    solver = qdldl.Solver(Kreg)
    calls = []
    r = np.concatenate([np.random.default_rng(2).normal(size=n), np.zeros(D2.shape[0])])
    x = linalg._refine(lambda b: calls.append(1) or solver.solve(b), Kex, r, "test")
    assert len(calls) <= 5  # 21 (every step) before the row floor
    assert abs(x[7]) < 1e-12
    res = r - Kex @ x
    assert np.abs(res).max() <= 1e-12 * np.abs(r).max()
