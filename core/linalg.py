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

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import StageError


def _factor(K: sp.spmatrix, stage: str, reuse: dict | None = None):
    """A solve function for K. With ``reuse`` (a dict the caller keeps), a matrix with
    the same sparsity pattern as the previous one is refactored numerically only
    (qdldl's update skips the ordering);
    the previous solve function is then no longer valid."""
    try:
        import qdldl

        K = sp.csc_matrix(K)
        if reuse is not None:
            prev = reuse.get("solver")
            if (
                prev is not None
                and reuse.get("shape") == K.shape
                and np.array_equal(reuse["indptr"], K.indptr)
                and np.array_equal(reuse["indices"], K.indices)
            ):
                prev.update(K)
                return prev.solve
            solver = qdldl.Solver(K)
            reuse.update(solver=solver, shape=K.shape, indptr=K.indptr.copy(), indices=K.indices.copy())
            return solver.solve
        return qdldl.Solver(K).solve
    except Exception:  # not installed, or not quasi-definite numerically
        try:
            return spla.splu(sp.csc_matrix(K)).solve
        except Exception as exc:
            raise StageError(stage, f"sparse factorisation failed ({exc})") from None


def _refine(solve, Kex, r, stage, steps: int = 20):
    """Iterative refinement until the componentwise backward error is at rounding
    level: each row's residual against |K| |x| + |r| of that row, so that rows with
    small entries (seam constraints beside heavily weighted energy rows) are met as
    exactly as the others."""
    sol = solve(r)
    Kabs = abs(Kex)
    for _ in range(steps):
        res = r - Kex @ sol
        bound = Kabs @ np.abs(sol) + np.abs(r)
        if np.all(np.abs(res) <= 1e-13 * bound + 1e-300):
            break
        sol = sol + solve(res)
    if not np.all(np.isfinite(sol)):
        raise StageError(stage, "the linear solve produced non-finite values")
    return sol


def solve_spd(A: sp.spmatrix, b: np.ndarray, stage: str = "solve") -> np.ndarray:
    """Solve A x = b, A (n, n) sparse symmetric positive definite, b (n,) or (n, k)."""
    A = sp.csc_matrix(A)
    n = A.shape[0]
    if n == 0:
        return np.zeros_like(b)
    mean = float(np.abs(A.diagonal()).mean()) or 1.0
    solve = _factor(A + 1e-13 * mean * sp.eye(n, format="csc"), stage)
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
    n, k = H.shape[0], D.shape[0]
    dg = H.diagonal()
    mean = float(dg.mean()) if n else 1.0
    r1 = np.where(dg > 1e-9 * mean, 1e-10 * mean, 1e-7 * mean)
    Kex = sp.bmat([[H, D.T], [D, None]], format="csc") if k else sp.csc_matrix(H)
    Kreg = (Kex + sp.diags(np.concatenate([r1, np.full(k, -1e-10 * mean)]))).tocsc()
    fac = _factor(Kreg, stage, reuse)
    return (lambda r: _refine(fac, Kex, np.asarray(r, float), stage)), fac


def solve_kkt(
    H: sp.spmatrix, D: sp.spmatrix, r: np.ndarray, stage: str = "solve", reuse: dict | None = None
) -> np.ndarray:
    """Solve [[H, D^T], [D, 0]] x = r, H symmetric positive semi-definite, D (k, n)
    (see :func:`factor_kkt`)."""
    return factor_kkt(H, D, stage, reuse)[0](r)
