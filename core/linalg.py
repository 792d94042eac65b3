"""Sparse direct solves shared by the field and parametrization stages.

scipy ships SuperLU, a general LU. The systems here are symmetric: positive definite
(field angles, relaxed fields in real form) or quasi-definite (KKT systems with a
small regularisation). qdldl, an LDL^T factorisation with AMD ordering (the one in
OSQP), factors them several times faster (tests/benchmarks/bench_param.py); SuperLU
is the fallback. Iterative refinement
against the exact matrix removes the effect of any regularisation.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import StageError


def _factor(K: sp.spmatrix, stage: str, reuse: dict | None = None):
    """A solve function for K: qdldl's (:func:`_qdldl_factor`), else SuperLU's."""
    solve = _qdldl_factor(K, reuse)
    if solve is not None:
        return solve
    try:
        return spla.splu(sp.csc_matrix(K)).solve
    except Exception as exc:
        raise StageError(stage, f"sparse factorisation failed ({exc})") from None


def _canonical(K: sp.spmatrix) -> sp.csc_matrix:
    """A copy of K in canonical CSC: sorted rows, no duplicates."""
    K = sp.csc_matrix(K, copy=True)
    K.sum_duplicates()
    return K


def _qdldl_factor(K: sp.spmatrix, reuse: dict | None = None):
    """qdldl's solve function for K, None when qdldl is not installed or meets a
    zero pivot. With ``reuse`` (a dict the caller keeps), a matrix with the same
    sparsity pattern as the previous one is refactored numerically only (qdldl's
    update skips the ordering); the previous solve function is then no longer valid.
    ``reuse["solver"]`` is the qdldl solver, ``reuse["K"]`` the matrix it factored
    last (canonical CSC, on the pattern of its ordering: explicit zeros where K
    lacks an entry of it)."""
    try:
        import qdldl

        K = _canonical(K)
        if reuse is not None:
            prev, factored = reuse.get("solver"), reuse.get("K")
            on_prev = None
            if prev is not None and factored is not None and factored.shape == K.shape:
                # the same pattern (the common case) needs no search for K's entries in it
                same = np.array_equal(K.indptr, factored.indptr) and np.array_equal(K.indices, factored.indices)
                on_prev = K if same else _on_pattern(K, factored.indptr, factored.indices)
            if prev is not None and on_prev is not None:
                reuse.pop("K")  # a failed update below leaves no factor of it
                prev.update(on_prev)
                reuse["K"] = on_prev
                return prev.solve
            reuse.clear()  # a failed factorisation below leaves nothing to update
            solver = qdldl.Solver(K)
            reuse.update(solver=solver, K=K)
            return solver.solve
        return qdldl.Solver(K).solve
    except Exception:  # not installed, or not quasi-definite numerically
        if reuse is not None:
            reuse.clear()
        return None


def _on_pattern(K: sp.csc_matrix, indptr: np.ndarray, indices: np.ndarray) -> sp.csc_matrix | None:
    """K (canonical CSC) stored on another sparsity pattern (sorted rows per column)
    holding all of K's entries, with explicit zeros elsewhere; None when K has an
    entry outside it. An entry that cancels to zero is dropped by scipy's arithmetic,
    which would otherwise make a matrix of the same structure look like a new one
    and cost a new ordering and symbolic factorisation."""
    n_rows, n_cols = K.shape
    if indptr.size != n_cols + 1 or K.nnz > indices.size:
        return None
    key_prev = np.repeat(np.arange(n_cols, dtype=np.int64), np.diff(indptr)) * n_rows + indices
    key = np.repeat(np.arange(n_cols, dtype=np.int64), np.diff(K.indptr)) * n_rows + K.indices
    pos = np.searchsorted(key_prev, key)
    if pos.size and (pos[-1] >= key_prev.size or not np.array_equal(key_prev[np.minimum(pos, key_prev.size - 1)], key)):
        return None
    data = np.zeros(indices.size)
    data[pos] = K.data
    return sp.csc_matrix((data, indices, indptr), shape=K.shape)


def _refine(solve, Kex, r, stage, steps: int = 20):
    """Iterative refinement of K x = r (K = ``Kex``, symmetric) until the componentwise
    backward error is at rounding level: each row's residual against |K| |x| + |r| of
    that row, so that rows with small entries (seam constraints beside heavily
    weighted energy rows) are met as exactly as the others.

    A row whose unknowns are all zero in the solution (a constraint x_j = 0, given
    twice when two seams end at one pinned vertex) has |K| |x| + |r| at round-off,
    and no solve meets a bound relative to it: there the residual is measured
    against the row's largest entry times the solution's size (``ROW_FLOOR``), which
    it does meet. Without it such rows took every refinement step of the many KKT
    solves of a map (21 solves each where 2-4 do)."""
    sol = solve(r)
    Kabs = abs(Kex)
    # K is symmetric: its rows' largest entries are its columns', read off CSC
    Kc = sp.csc_matrix(Kabs)
    row_max = np.zeros(Kc.shape[1])
    filled = np.diff(Kc.indptr) > 0
    if filled.any():
        row_max[filled] = np.maximum.reduceat(Kc.data, Kc.indptr[:-1][filled])
    if np.ndim(r) == 2:
        row_max = row_max[:, None]
    for _ in range(steps):
        res = r - Kex @ sol
        bound = Kabs @ np.abs(sol) + np.abs(r)
        floor = ROW_FLOOR * row_max * np.abs(sol).max(axis=0, initial=0.0)
        if np.all(np.abs(res) <= 1e-13 * bound + floor + 1e-300):
            break
        sol = sol + solve(res)
    if not np.all(np.isfinite(sol)):
        raise StageError(stage, "the linear solve produced non-finite values")
    return sol


#: the refinement's floor for a row: this many times its largest |entry| times the
#: solution's largest |value| (see :func:`_refine`)
ROW_FLOOR = 1e-15


def solve_spd(A: sp.spmatrix, b: np.ndarray, stage: str = "solve", reuse: dict | None = None) -> np.ndarray:
    """Solve A x = b, A (n, n) sparse symmetric positive definite, b (n,) or (n, k).

    ``reuse``: a dict the caller keeps across solves of matrices with one sparsity
    pattern (see :func:`_qdldl_factor`): the ordering and symbolic factorisation are
    done once, the result is the same."""
    A = sp.csc_matrix(A)
    n = A.shape[0]
    if n == 0:
        return np.zeros_like(b)
    mean = float(np.abs(A.diagonal()).mean()) or 1.0
    solve = _factor(A + 1e-13 * mean * sp.eye(n, format="csc"), stage, reuse)
    return _refine(solve, A, np.asarray(b, float), stage)


def solve_hermitian(K: sp.spmatrix, r: np.ndarray, stage: str = "solve") -> np.ndarray:
    """Solve K u = r for a Hermitian positive definite K (complex), through its real form."""
    K = sp.csr_matrix(K)
    A, B = K.real, K.imag
    R = sp.bmat([[A, -B], [B, A]], format="csc")
    x = solve_spd(R, np.concatenate([r.real, r.imag]), stage)
    n = K.shape[0]
    return x[:n] + 1j * x[n:]


def factor_kkt(
    H: sp.spmatrix, D: sp.spmatrix, stage: str = "solve", reuse: dict | None = None
) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
    """Factorise [[H, D^T], [D, 0]], H (n, n) symmetric positive semi-definite, D (k, n).

    Regularised into a quasi-definite matrix (+eps on H's diagonal, larger where H's
    diagonal vanishes, i.e. for variables only the constraints see; -eps on the
    constraints' block). ``reuse``: see :func:`_factor` (a solve function returned
    earlier with the same dict is invalidated).

    Returns
    -------
    solve : callable
        ``solve(r)`` for r (n + k,), refined against the exact matrix.
    solve_approx : callable
        One solve with the regularised factor (relative error about 1e-10), no
        refinement: for the many right-hand sides of a Schur complement.
    """
    for boost in KKT_BOOSTS:
        Kex, Kreg = _kkt_matrices(H, D, boost)
        fac = _qdldl_factor(Kreg, reuse)
        if fac is not None:
            break
    else:  # SuperLU, on the least regularised matrix
        Kex, Kreg = _kkt_matrices(H, D)
        fac = _factor(Kreg, stage)
    return (lambda r: _refine(fac, Kex, np.asarray(r, float), stage)), fac


#: the KKT matrices' regularisation is multiplied by these in turn until qdldl factors
#: them: with many constraints on variables only they see (a genus-48 lattice at 200
#: quads: 2,176 constraint rows on 3,876 variables), the eliminations' cancellations
#: can meet an exact zero pivot at the smallest
KKT_BOOSTS = (1.0, 100.0, 1e4)


def _kkt_matrices(H: sp.spmatrix, D: sp.spmatrix, boost: float = 1.0) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """The exact KKT matrix and its quasi-definite regularisation (see :func:`factor_kkt`),
    ``boost`` times the usual one."""
    n, k = H.shape[0], D.shape[0]
    dg = H.diagonal()
    mean = float(dg.mean()) if n else 1.0
    r1 = boost * np.where(dg > 1e-9 * mean, 1e-10 * mean, 1e-7 * mean)
    Kex = sp.bmat([[H, D.T], [D, None]], format="csc") if k else sp.csc_matrix(H)
    Kreg = (Kex + sp.diags(np.concatenate([r1, np.full(k, -1e-10 * boost * mean)]))).tocsc()
    return Kex, Kreg


#: largest block :func:`kkt_inverse_block` computes (it is dense: 288 MB at 6,000, and
#: the rounding's caches of its columns up to four times that): beyond it the
#: rounding solves once per variable, which on elephant-gallop (85K faces) at 26,511
#: quads with hard constraints and pairs kept (about 4,500 integers) took 72 s of a
#: 111 s map, 40 s with the block (1.3 GB at most)
MAX_INVERSE_BLOCK = 6000


def kkt_inverse_block(
    H: sp.spmatrix, D: sp.spmatrix, idx: np.ndarray, stage: str = "solve", reuse: dict | None = None
) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray] | None:
    """The block of the inverse of the (regularised) KKT matrix of :func:`factor_kkt`
    at the variables ``idx``, from one factorisation.

    With the factor P K P^T = L D L^T, K^-1[idx, idx] = Y^T D^-1 Y where
    Y = L^-1 P E (E selects ``idx``): each column of Y is a forward solve from a unit
    vector, which only touches the columns of L on its elimination-tree path, a small
    part of L, where a full solve per variable reads all of it.

    Parameters
    ----------
    H : (n, n) sparse, D : (k, n) sparse
    idx : (w,) int
        Variables (indices into the n + k unknowns).
    reuse : dict, optional
        Of :func:`factor_kkt`: when the matrix it factored last has this one's
        sparsity pattern (the relaxed map's last solve; the rounding starts from its
        weights or an earlier round's), its solver is taken over (and the dict
        emptied: the block's solve keeps it) and refactored numerically where the
        entries differ, instead of a new factorisation with its own ordering.

    Returns
    -------
    (solve, S) or None
        ``solve(r)``: an exact solve (refined against the unregularised matrix);
        ``S`` (w, w) float64 the block. None when the block would be larger than
        MAX_INVERSE_BLOCK or no LDL^T factor was found (see :func:`_ldl_factors`):
        the caller then solves per variable with :func:`factor_kkt`.
    """
    idx = np.asarray(idx, np.int64)
    if idx.size > MAX_INVERSE_BLOCK:
        return None
    tree = True  # qdldl's factor: the structure of its elimination tree
    for boost in KKT_BOOSTS:
        Kex, Kreg = _kkt_matrices(H, D, boost)
        factors = _factored_before(Kreg, reuse) or _ldl_factors(Kreg, qdldl_only=True)
        if factors is not None:
            break
    else:  # SuperLU, on the least regularised matrix (its supernodes may pad L)
        Kex, Kreg = _kkt_matrices(H, D)
        factors = _ldl_factors(Kreg)
        if factors is None:
            return None
        tree = False
    solve, L, d, p = factors
    if not (np.all(np.isfinite(d)) and np.all(d != 0)):
        return None
    pinv = np.empty_like(p)
    pinv[p] = np.arange(p.size)
    ptr, rows, vals = _unit_forward_columns(
        L.indptr.astype(np.int64), L.indices.astype(np.int64), L.data, pinv[idx], L.shape[0], tree
    )
    Y = sp.csc_matrix((vals, rows, ptr), shape=(L.shape[0], idx.size))
    S = weighted_gram(Y, 1.0 / d)
    if not np.all(np.isfinite(S)):
        return None
    return (lambda r: _refine(solve, Kex, np.asarray(r, float), stage)), 0.5 * (S + S.T)


#: rows of Y with more than this fraction of its columns nonzero are multiplied dense
DENSE_ROW_FRACTION = 1.0 / 16
#: ... this many at a time (bounds the dense copy: 2,000 x 4,000 doubles, 64 MB)
DENSE_ROW_CHUNK = 2000


def weighted_gram(Y: sp.spmatrix, w: np.ndarray) -> np.ndarray:
    """Y^T diag(w) Y as a dense array.

    The columns of Y = L^-1 P E are elimination-tree paths: they share the rows near
    the tree's root, which are nearly full, and hardly any other. A sparse product
    with a dense result spends its time on those few rows (21 s of a 65 s map for
    3,420 integer variables on an 85K-face mesh); here they are multiplied as dense
    blocks (BLAS) and only the rest sparse.

    Parameters
    ----------
    Y : (n, w) sparse
    w : (n,) float

    Returns
    -------
    (w, w) float
    """
    Yr = sp.csr_matrix(Y)
    counts = np.diff(Yr.indptr)
    dense = np.nonzero(counts > DENSE_ROW_FRACTION * Yr.shape[1])[0]
    rest = np.nonzero((counts > 0) & (counts <= DENSE_ROW_FRACTION * Yr.shape[1]))[0]
    Ys = Yr[rest]
    S = np.asarray((Ys.T @ sp.diags(w[rest]) @ Ys).toarray(), float)
    for i in range(0, dense.size, DENSE_ROW_CHUNK):
        rows = dense[i : i + DENSE_ROW_CHUNK]
        Yd = Yr[rows].toarray()
        S += (Yd.T * w[rows]) @ Yd
    return S


def _factored_before(K: sp.csc_matrix, reuse: dict | None):
    """:func:`_ldl_factors` of K from the qdldl solver in ``reuse`` when it factored a
    matrix of K's sparsity pattern: as it is when that matrix was K (bit for bit),
    else refactored numerically with K's entries (its ordering is the one a new
    factorisation would choose: the same factor, without the ordering's cost). The
    dict is then emptied, the solver handed over. Else None."""
    if reuse is None or reuse.get("K") is None or reuse["K"].shape != K.shape:
        return None
    factored = reuse["K"]
    K = _canonical(K)
    if not (np.array_equal(factored.indptr, K.indptr) and np.array_equal(factored.indices, K.indices)):
        return None
    if not np.array_equal(factored.data, K.data) and _qdldl_factor(K, reuse) is None:
        return None  # a zero pivot: the caller's next regularisation
    solver = reuse["solver"]
    reuse.clear()  # later factorisations must not update the factor handed over
    L, d, p = solver.factors()
    return solver.solve, sp.csc_matrix(L), np.asarray(d, float), np.asarray(p, np.int64)


def _ldl_factors(K: sp.csc_matrix, qdldl_only: bool = False):
    """(solve, L, d, p) with K = P (I + L) diag(d) (I + L)^T P^T, P e_j = e_p[j]:
    qdldl's factor, else (unless ``qdldl_only``) SuperLU's when it kept to the
    diagonal; None if neither."""
    try:
        import qdldl

        solver = qdldl.Solver(K)
        L, d, p = solver.factors()
        return solver.solve, sp.csc_matrix(L), np.asarray(d, float), np.asarray(p, np.int64)
    except Exception:
        if qdldl_only:
            return None
    try:
        lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
    except Exception:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    # Pr K Pr^T = L U with U = diag(d) L^T; Pr maps row i to perm_r[i]
    p = np.empty(K.shape[0], np.int64)
    p[lu.perm_r] = np.arange(K.shape[0])
    L = (lu.L - sp.eye(K.shape[0], format="csc")).tocsc()
    return lu.solve, L, lu.U.diagonal(), p


@numba.njit(cache=True)
def _unit_forward_columns(indptr, indices, data, starts, n, tree=False):  # pragma: no cover - compiled
    """Columns L^-1 e_s for s in ``starts`` (L unit lower triangular in CSC, its
    diagonal stored or not), as CSC arrays (indptr, rows, values).

    With ``tree`` (L's structure that of a symbolic factorisation: the rows of column
    j are ancestors of j in the elimination tree, whose parent of j is the first row
    below j in column j), the nonzeros of L^-1 e_s lie on the path from s to the root,
    and only that path is walked; else every row after s is looked at (on an
    85K-face map's system that scan was most of this function's time)."""
    m = starts.size
    parent = np.full(n, -1, np.int64)  # the next row to look at after each
    for j in range(n):
        best = j + 1  # without the tree: the next row, whatever the structure
        if tree:
            best = n
            for p in range(indptr[j], indptr[j + 1]):
                i = indices[p]
                if i > j and i < best:
                    best = i
        if best < n:
            parent[j] = best
    ptr = np.zeros(m + 1, np.int64)
    cap = max(1024, 16 * n)
    rows = np.empty(cap, np.int64)
    vals = np.empty(cap)
    x = np.zeros(n)
    nnz = 0
    for c in range(m):
        x[starts[c]] = 1.0
        j = starts[c]
        while j >= 0:
            xj = x[j]
            here = j
            j = parent[j]
            if xj == 0.0:
                continue
            if nnz == cap:
                cap *= 2
                r2 = np.empty(cap, np.int64)
                v2 = np.empty(cap)
                r2[:nnz] = rows[:nnz]
                v2[:nnz] = vals[:nnz]
                rows, vals = r2, v2
            rows[nnz] = here
            vals[nnz] = xj
            nnz += 1
            x[here] = 0.0
            for p in range(indptr[here], indptr[here + 1]):
                i = indices[p]
                if i > here:
                    x[i] -= data[p] * xj
        ptr[c + 1] = nnz
    return ptr, rows[:nnz], vals[:nnz]


def solve_kkt(
    H: sp.spmatrix, D: sp.spmatrix, r: np.ndarray, stage: str = "solve", reuse: dict | None = None
) -> np.ndarray:
    """Solve [[H, D^T], [D, 0]] x = r, H symmetric positive semi-definite, D (k, n)
    (see :func:`factor_kkt`)."""
    return factor_kkt(H, D, stage, reuse)[0](r)
