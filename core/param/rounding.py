"""Greedy rounding of an integer-grid map's integer variables, from one factorisation.

Each batch of the greedy rounding fixes some integer variables and re-solves. Doing
that by eliminating the fixed variables refactorises the whole KKT system per batch,
times the size-control attempts (tests/benchmarks/bench_param.py times it). Here
the system with only the pins fixed is factorised once; fixing y_F = v is added as
constraints through the Schur complement

    S = E K^-1 E^T,   lambda = S^-1 (E x0 - v),   x = x0 - K^-1 E^T lambda,

where E selects the fixed variables. Only K^-1 at the integer variables is needed,
which are all the rounding looks at: that block is computed at once from the LDL^T
factor (:func:`core.linalg.kkt_inverse_block`, forward solves that touch only the
elimination-tree paths of those variables), or, where no such factor is had, one
solve per variable as it is first fixed. S is small and dense (one row per integer
variable) and is Cholesky factorised column by column. A variable whose Schur pivot vanishes is already
determined by the ones fixed before it (seam relations with coefficients +-1):
it is accepted when that value is its rounded value and refused otherwise. A seam
relation whose other variables are all fixed is also checked exactly, since the
pivot only shows it up to the factor's conditioning (near-zero-area slivers). Which
translations the fixed ones determine at a fraction is asked after every fix; the
factor's solves for them, L^-1 S[F, j], are kept and extended by a row per variable
fixed (a fresh solve each time is cubic in the integers per translation). The
map itself is solved exactly once at the end.

K does not depend on the gradient scale h (only the right-hand side does, linearly),
so the factor and the columns K^-1 e_j are shared by every size-control attempt.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..linalg import factor_kkt, kkt_inverse_block
from .solver_protocol import IntegerSystem, ReducedSolver

#: relative Schur pivot below which a variable counts as determined by the fixed ones
PIVOT_TOL = 1e-7
#: how far a determined variable may be from an integer (values from the regularised
#: factor are good to about 1e-6; determined values are integers or half-integers)
DETERMINED_TOL = 1e-3


class IncrementalFix:
    """Minimiser of the map's energy under a growing set of fixed variables.

    Parameters
    ----------
    solver : ReducedSolver
    weights : (m,) float
        Per-face weights (fixed during the rounding).
    pin_idx : (p,) int
        Variables pinned at zero.
    watch : (w,) int
        The variables whose values are tracked (the integer variables).
    """

    def __init__(self, solver: ReducedSolver, weights: np.ndarray, pin_idx: np.ndarray, watch: np.ndarray):
        fi, Hff, Df, r1 = solver.reduced(1.0, weights, pin_idx, np.zeros(len(pin_idx)))
        self.n_free = fi.size
        pos = np.full(solver.sys.nvar, -1, np.int64)
        pos[fi] = np.arange(fi.size)
        # a pinned variable is fixed at 0, an integer: it is no longer rounded
        self.pinned = {int(v) for v in np.asarray(pin_idx, np.int64).tolist()}
        self.watch = np.setdiff1d(np.asarray(watch, np.int64), np.asarray(pin_idx, np.int64))
        self._row = {int(v): i for i, v in enumerate(self.watch.tolist())}
        self._row_of = np.full(solver.sys.nvar, -1, np.int64)  # the same, as an array
        self._row_of[self.watch] = np.arange(self.watch.size)
        self._pos = pos
        self._n = fi.size + Df.shape[0]
        self._cols: dict[int, np.ndarray] = {}  # var -> (K^-1 e_var) at the watched rows
        # the whole block K^-1[watch, watch] at once when the factor allows it; else a
        # solve per variable, as it is first needed
        # the relaxed map's last solve factored this very matrix when its weights are
        # the ones kept: its factor is taken over
        reuse = getattr(solver, "factor_cache", None)
        block = kkt_inverse_block(Hff, Df, pos[self.watch], "parametrization", reuse)
        self._S: np.ndarray | None = None
        if block is not None:
            self._solve_exact, self._S = block
        else:
            self._solve_exact, self._solve = factor_kkt(Hff, Df, "parametrization")
        self._x1 = self._solve_exact(r1)[pos[self.watch]]  # watched values at h = 1, nothing fixed
        # the seam constraints, to see exactly when the fixed variables force another
        # (the Schur pivot tells it only up to the factor's conditioning: slivers)
        D = solver.sys.D
        self._D_rows = sp.csr_matrix(D)
        self._D_cols = sp.csc_matrix(D)
        self._block = _coupled_blocks(Hff, Df)[pos[self.watch]]
        self.reset(1.0)

    def coupled(self, var: int, vars_) -> list[int]:
        """Those of the watched ``vars_`` in the same block of the system as ``var``
        (the same connected component of the mesh): no other can be determined by
        fixing ``var``."""
        row = int(self._row_of[int(var)])
        v = np.asarray(vars_, np.int64).reshape(-1)
        if row < 0:  # not watched: no block to restrict to
            return v.tolist()
        r = self._row_of[v]
        keep = r >= 0
        keep[keep] = self._block[r[keep]] == self._block[row]
        return v[keep].tolist()

    def coupled_to_any(self, vars_a, vars_) -> list[int]:
        """Those of the watched ``vars_`` coupled (:meth:`coupled`) to any of ``vars_a``."""
        v = np.asarray(vars_, np.int64).reshape(-1)
        rows_a = self._row_of[np.asarray(vars_a, np.int64).reshape(-1)]
        if (rows_a < 0).any():
            return v.tolist()
        r = self._row_of[v]
        keep = r >= 0
        keep[keep] = np.isin(self._block[r[keep]], self._block[rows_a])
        return v[keep].tolist()

    def reset(self, h: float) -> None:
        """Forget the fixed variables; right-hand side for gradient scale ``h``."""
        self.h = float(h)
        self.fixed: list[int] = []
        self.vals: list[float] = []
        self._fixed_at: dict[int, int] = {}  # var -> its index in fixed
        self.determined: dict[int, float] = {}  # integers the fixed ones determine
        # once determined, a variable stays so at its value while the variables fixed
        # then stay fixed (its Schur pivot only falls as more are fixed), so it is not
        # asked again (on an 85K-face elephant with 3,420 integers the asks took 24 s
        # of a 50 s map): per variable, how many were fixed when it was found
        # determined (-1: not known to be) and whether at a fraction; the variables in
        # the order found (their counts never fall along it: undo cuts its tail)
        self._det_at = np.full(self._row_of.size, -1, np.int64)
        self._det_frac = np.zeros(self._row_of.size, bool)
        self._det_order: list[int] = []
        self._is_fixed = np.zeros(self._row_of.size, bool)
        # the Cholesky factor of S[F, F] is the leading len(fixed) square of this
        # buffer, grown by doubling: a new factor per fix copied O(n^2) each time
        self._Lbuf = np.zeros((0, 0))
        self._lam = np.zeros(0)
        # L^-1 S[F, j] for the watched rows j asked of determined_fractions (the
        # translations, asked again after every fix), column c valid on its first
        # _wvalid[c] rows
        self._W = np.zeros((0, 0))
        self._C = np.zeros((0, 0))  # running sums of W's squares down each column
        self._wcols = np.zeros(0, np.int64)
        self._wcol_of = np.full(self.watch.size, -1, np.int64)
        self._wvalid = np.zeros(0, np.int64)  # rows of W up to date, per column
        self._z = np.zeros(0)  # L^-1 (h x1[F] - v), valid on its first _zn entries
        self._zn = 0

    @property
    def _L(self) -> np.ndarray:
        """The Cholesky factor of S[F, F] (len(fixed), len(fixed)), lower: a view."""
        n = len(self.fixed)
        return self._Lbuf[:n, :n]

    def mark(self) -> tuple:
        """The current state, for :meth:`undo`."""
        return len(self.fixed), dict(self.determined)

    def undo(self, mark: tuple) -> None:
        """Forget the variables fixed since ``mark``."""
        n, det = mark
        for v in self.fixed[n:]:
            del self._fixed_at[v]
        self._is_fixed[self.fixed[n:]] = False
        del self.fixed[n:]
        del self.vals[n:]
        self._lam = np.zeros(0)  # recomputed on demand
        self._wvalid = np.minimum(self._wvalid, n)
        self._zn = min(self._zn, n)
        self.determined = det
        while self._det_order and self._det_at[self._det_order[-1]] > n:
            self._det_at[self._det_order.pop()] = -1

    def determined_fractions(self, vars_) -> list[int]:
        """Those of ``vars_`` (not fixed) that the fixed ones determine at a value that
        is not an integer: no rounding of them can then be consistent."""
        if not self.fixed:
            return []
        v = np.asarray(vars_, np.int64).reshape(-1)
        v = v[~self._is_fixed[v]]
        known = self._det_at[v] >= 0
        out = v[known & self._det_frac[v]].tolist()
        cand = v[~known].tolist()
        if not cand:
            return out
        rows = self._row_of[np.array(cand, np.int64)]
        own = self._diagonal(cand)
        if self._S is not None:
            d = self._schur_diagonal(rows, own)
        else:
            frows = self._row_of[np.array(self.fixed, np.int64)]
            ell = sla.solve_triangular(self._L, self._entries(frows, cand), lower=True, check_finite=False)
            d = own - (ell * ell).sum(axis=0)
        det = ~(d > PIVOT_TOL * np.abs(own))
        if not det.any():
            return out
        ell_det = self._ell(rows[det]) if self._S is not None else ell[:, det]
        # x = h x1 - S[k, F] S[F, F]^-1 (h x1[F] - v) = h x1 - ell^T L^-1 (h x1[F] - v)
        x = self.h * self._x1[rows[det]] - ell_det.T @ self._zvec()
        frac = np.abs(x - np.rint(x)) > DETERMINED_TOL * np.maximum(1.0, np.abs(x))
        found = np.array(cand, np.int64)[det]
        self._det_at[found] = len(self.fixed)
        self._det_frac[found] = frac
        self._det_order += found.tolist()
        return out + found[frac].tolist()

    def _zvec(self) -> np.ndarray:
        """L^-1 (h x1[F] - v) (len(fixed),), extended by an entry per variable fixed."""
        n, m = len(self.fixed), self._zn
        if m < n:
            frows = self._row_of[np.array(self.fixed[m:], np.int64)]
            rhs = self.h * self._x1[frows] - np.array(self.vals[m:])
            z = np.empty(n)
            z[:m] = self._z[:m]
            Lmm = np.ascontiguousarray(self._L[m:n, m:n])
            z[m:] = sla.solve_triangular(Lmm, rhs - self._L[m:n, :m] @ z[:m], lower=True, check_finite=False)
            self._z, self._zn = z, n
        return self._z[:n]

    def _ell(self, rows: np.ndarray) -> np.ndarray:
        """L^-1 S[F, rows] (len(fixed), len(rows)) for watched ``rows``, from the cache
        (:meth:`_up_to_date`)."""
        cols = self._up_to_date(rows)  # first: it may reallocate W
        return self._W[: len(self.fixed), cols]

    def _schur_diagonal(self, rows: np.ndarray, own: np.ndarray) -> np.ndarray:
        """S[j, j] - |L^-1 S[F, j]|^2 for the watched ``rows`` j (``own`` = S[j, j]): the
        pivot each would have if fixed next, from the columns' running sums of squares
        (no copy of the columns: thousands of translations each asked after every fix
        made that copy most of a genus-48 lattice's rounding)."""
        cols = self._up_to_date(rows)  # first: it may reallocate C
        return own - self._C[len(self.fixed) - 1, cols]

    def _up_to_date(self, rows: np.ndarray) -> np.ndarray:
        """The cache columns of the watched ``rows``, brought up to date: each column
        asked before gets the rows of the variables fixed since it was last asked (a
        solve per ask cost O(n^2) per column: minutes for a thousand integers);
        columns of other components are left as they are. Keeps W (rows: the fixed
        variables, in order) and C, the running sums of W's squares down each column."""
        S, L, n = self._S, self._L, len(self.fixed)
        assert S is not None, "the cache slices the block K^-1[watch, watch]"
        new = np.unique(rows[self._wcol_of[rows] < 0])
        c0 = self._wcols.size
        if c0 + new.size > self._W.shape[1] or self._W.shape[0] < n:
            # rows and columns grown by doubling: the translations' columns arrive a
            # few at a time, and copying W and C for each cost seconds
            size = self.watch.size  # neither exceeds the watched variables
            rows_cap = max(min(2 * n, size), n, self._W.shape[0])
            cols_cap = max(min(2 * (c0 + new.size), size), c0 + new.size, self._W.shape[1])
            W, C = np.zeros((rows_cap, cols_cap)), np.zeros((rows_cap, cols_cap))
            W[: self._W.shape[0], :c0] = self._W[:, :c0]
            C[: self._C.shape[0], :c0] = self._C[:, :c0]
            self._W, self._C = W, C
        if new.size:
            self._wcol_of[new] = c0 + np.arange(new.size)
            self._wcols = np.concatenate([self._wcols, new])
            self._wvalid = np.concatenate([self._wvalid, np.zeros(new.size, np.int64)])
        cols = self._wcol_of[rows]
        ucols = np.unique(cols)
        stale = ucols[self._wvalid[ucols] < n]
        if stale.size:
            frows = self._row_of[np.array(self.fixed, np.int64)]
            for m in np.unique(self._wvalid[stale]).tolist():
                g = stale[self._wvalid[stale] == m]
                B = S[np.ix_(frows[m:], self._wcols[g])] - L[m:n, :m] @ self._W[:m, g]
                Lmm = np.ascontiguousarray(L[m:n, m:n])
                Wg = sla.solve_triangular(Lmm, B, lower=True, check_finite=False)
                self._W[m:n, g] = Wg
                start = self._C[m - 1, g] if m > 0 else 0.0
                self._C[m:n, g] = start + np.cumsum(Wg * Wg, axis=0)
                self._wvalid[g] = n
        return cols

    def _entries(self, rows: np.ndarray, vars_: list[int]) -> np.ndarray:
        """(K^-1)[rows, vars_] with ``rows`` watched-row indices: (len(rows), len(vars_)),
        sliced from the block when it is had (only the rows asked: the block has a row
        per integer variable, thousands on meshes of many components)."""
        if self._S is not None:
            return self._S[np.ix_(np.asarray(rows, np.int64), self._row_of[np.array(vars_, np.int64)])]
        if not len(vars_):
            return np.zeros((len(rows), 0))
        return np.stack([self._column(v)[rows] for v in vars_], 1)

    def _diagonal(self, vars_: list[int]) -> np.ndarray:
        """(K^-1)[var, var] for each of ``vars_``."""
        rows = self._row_of[np.array(vars_, np.int64)]
        if self._S is not None:
            return self._S[rows, rows]
        return np.array([self._column(v)[r] for v, r in zip(vars_, rows.tolist())])

    def _column(self, var: int) -> np.ndarray:
        if self._S is not None:
            return self._S[:, self._row[var]]
        col = self._cols.get(var)
        if col is None:
            e = np.zeros(self._n)
            e[self._pos[var]] = 1.0
            col = self._solve(e)[self._pos[self.watch]]
            self._cols[var] = col
        return col

    def values(self, vars_: np.ndarray | list[int] | None = None) -> np.ndarray:
        """Current values of watched variables (all of ``watch`` by default)."""
        if vars_ is None:
            rows = np.arange(self.watch.size)
        else:
            rows = self._row_of[np.asarray(vars_, np.int64)]
            if (rows < 0).any():
                raise KeyError("not a watched variable")
        x = self.h * self._x1[rows]
        if self.fixed:
            frows = self._row_of[np.array(self.fixed, np.int64)]
            if self._lam.size != len(self.fixed):
                rhs = self.h * self._x1[frows] - np.array(self.vals)
                self._lam = sla.cho_solve((self._L, True), rhs, check_finite=False)
            x = x - self._entries(rows, self.fixed) @ self._lam
        return x

    def fix(self, vars_, vals) -> np.ndarray:
        """Fix variables in the given order; returns which were accepted (bool array).

        A variable already determined by those fixed before it is accepted only if
        that value equals the one asked for (it then adds no constraint)."""
        vars_ = [int(v) for v in vars_]
        vals = [float(v) for v in vals]
        ok = np.zeros(len(vars_), bool)
        for i, (var, val) in enumerate(zip(vars_, vals)):
            forced = self._forced(var)
            if forced is not None:
                # a seam constraint whose other variables are all fixed gives its value
                ok[i] = abs(forced - val) <= DETERMINED_TOL * max(1.0, abs(val))
                if abs(forced - np.rint(forced)) <= DETERMINED_TOL * max(1.0, abs(forced)):
                    self.determined[var] = float(np.rint(forced))
                continue
            col = self._column(var)
            s_jj = col[self._row[var]]
            if self.fixed and self._S is not None and self._wcol_of[self._row[var]] >= 0:
                ell = self._ell(np.array([self._row[var]]))[:, 0]
                d = s_jj - ell @ ell
            elif self.fixed:
                c = col[self._row_of[np.array(self.fixed, np.int64)]]  # S[F, j] (S is symmetric: (K^-1 e_j)[F])
                ell = sla.solve_triangular(self._L, c, lower=True, check_finite=False)
                d = s_jj - ell @ ell
            else:
                ell = np.zeros(0)
                d = s_jj
            if not (d > PIVOT_TOL * abs(s_jj)):
                current = float(self.values([var])[0])
                ok[i] = abs(current - val) <= DETERMINED_TOL * max(1.0, abs(val))
                if abs(current - np.rint(current)) <= DETERMINED_TOL * max(1.0, abs(current)):
                    # fixed at its integer too: later solves, weighted up to 1e6, then
                    # need not keep it integral through the seam constraints alone
                    self.determined[var] = float(np.rint(current))
                continue
            n = len(self.fixed)
            if n + 1 > self._Lbuf.shape[0]:
                buf = np.zeros((max(min(2 * (n + 1), self.watch.size), n + 1, min(64, self.watch.size)),) * 2)
                buf[:n, :n] = self._Lbuf[:n, :n]
                self._Lbuf = buf
            # rows past the factor hold nothing used: row n is written up to its diagonal
            self._Lbuf[n, :n] = ell
            self._Lbuf[n, n] = np.sqrt(d)
            self._fixed_at[var] = len(self.fixed)
            self._is_fixed[var] = True
            self.fixed.append(var)
            self.vals.append(val)
            ok[i] = True
        return ok

    def _forced(self, var: int) -> float | None:
        """The value a seam constraint forces on ``var`` when all its other variables
        are fixed (pinned, fixed or determined), else None."""
        D = self._D_cols
        rows = D.indices[D.indptr[var] : D.indptr[var + 1]]
        if rows.size == 0:
            return None
        for r in rows.tolist():
            lo, hi = self._D_rows.indptr[r], self._D_rows.indptr[r + 1]
            cols, coef = self._D_rows.indices[lo:hi], self._D_rows.data[lo:hi]
            rest, own = 0.0, 0.0
            for c, a in zip(cols.tolist(), coef.tolist()):
                if c == var:
                    own += a
                elif c in self._fixed_at:
                    rest += a * self.vals[self._fixed_at[c]]
                elif c in self.determined:
                    rest += a * self.determined[c]
                elif c not in self.pinned:  # pinned: at 0
                    break
            else:
                if own != 0.0:
                    return -rest / own
        return None


def _coupled_blocks(Hff, Df) -> np.ndarray:
    """(f,) int: the independent block of the reduced system each free variable is in
    (variables joined by the energy or by a constraint)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    G = abs(sp.csr_matrix(Hff))
    if Df.shape[0]:
        A = abs(sp.csr_matrix(Df))
        G = G + A.T @ A
    return connected_components(G, directed=False)[1]


#: singular vertices rounded together before the check for fractions they determine
#: (see :func:`_round_singularities`)
SINGULAR_CHUNK = 16


def _round_singularities(inc: IncrementalFix, sysm: IntegerSystem, params, prog, translations=()) -> int:
    """Round singular vertices to grid points, in batches, never two onto one point.

    Two singularities closer than a quad edge would round to the same grid point and
    collapse the triangles between them; the later one then takes the free grid
    point nearest to its relaxed position instead. (All singular vertices of a
    component lie in one chart, the cut disk, so their points are comparable.)

    Singular points have parities: a seam between two of them, or around a handle,
    ties its translation to their positions, and a wrong pair of points leaves it
    at a half integer (seen on a genus-2 plate). A point that makes one of the
    ``translations`` a determined fraction is undone and the next nearest tried.
    """
    pairs = sysm.sing_pairs
    if inc.pinned and pairs.size:  # a pinned singular vertex sits at the grid point (0, 0)
        pinned = np.isin(pairs, np.array(sorted(inc.pinned), np.int64))
        pairs = pairs[~pinned.any(axis=1)]
    taken: set[tuple[int, int]] = set()
    rounds = 0
    offsets = sorted(((du, dv) for du in range(-2, 3) for dv in range(-2, 3)), key=lambda o: o[0] ** 2 + o[1] ** 2)
    while pairs.size:
        prog.update("parametrization: rounding singularities", 0.2)
        uvp = inc.values(pairs.reshape(-1)).reshape(-1, 2)
        dist = np.abs(uvp - np.rint(uvp)).max(axis=1)
        pick = dist <= params.rounding_tolerance
        if not pick.any():
            k = min(len(pairs), max(1, int(np.ceil(params.batch_fraction * len(pairs)))))
            pick[np.argpartition(dist, k - 1)[:k]] = True
        order = np.nonzero(pick)[0][np.argsort(dist[pick], kind="stable")].tolist()
        # SINGULAR_CHUNK at a time at their nearest free points, checked once: when
        # all are accepted and no translation is then a determined fraction, that is
        # what one by one gives (a fraction, once determined, stays); else one by one
        for c0 in range(0, len(order), SINGULAR_CHUNK):
            chunk = order[c0 : c0 + SINGULAR_CHUNK]
            mark, taken_before, held = inc.mark(), set(taken), True
            for i in chunk:
                _, cands = _free_points(uvp[i], taken, offsets)
                if not cands or not inc.fix(pairs[i], cands[0]).all():
                    held = False
                    break
                taken.add(cands[0])
            if held and not _fractions(inc, pairs[chunk, 0], translations):
                continue
            inc.undo(mark)
            taken.clear()
            taken.update(taken_before)
            for i in chunk:
                taken.add(_place_singularity(inc, pairs[i], uvp[i], taken, offsets, translations))
        pairs = pairs[~pick]
        rounds += 1
    return rounds


def _free_points(uv, taken, offsets):
    """The grid point nearest ``uv`` and the points round it not ``taken``, nearest first."""
    u, v = uv
    base = (int(np.rint(u)), int(np.rint(v)))
    cands = sorted(
        ((base[0] + du, base[1] + dv) for du, dv in offsets if (base[0] + du, base[1] + dv) not in taken),
        key=lambda c: (c[0] - u) ** 2 + (c[1] - v) ** 2,
    )
    return base, cands


def _fractions(inc: IncrementalFix, vars_, translations) -> list[int]:
    """The ``translations`` coupled to ``vars_`` that are determined at a fraction."""
    if not len(translations):
        return []
    return inc.determined_fractions(inc.coupled_to_any(vars_, translations))


def _place_singularity(inc: IncrementalFix, pair, uv, taken, offsets, translations) -> tuple[int, int]:
    """Fix one singular vertex's coordinates ``pair`` at the nearest free grid point
    that leaves no translation a determined fraction (of the nine nearest), else at
    the nearest; returns the point."""
    base, cands = _free_points(uv, taken, offsets)
    for cand in cands[:9]:
        mark = inc.mark()
        if inc.fix(pair, cand).all() and not _fractions(inc, pair[:1], translations):
            return cand
        inc.undo(mark)
    # no nearby point keeps every translation integral: the nearest
    chosen = cands[0] if cands else base
    # a coordinate the fixed ones already determine (elsewhere) is left to them: the
    # map stays consistent and the report shows any fraction
    for var, val in zip(pair.tolist(), chosen):
        mark = inc.mark()
        if not inc.fix([var], [val]).all():
            inc.undo(mark)
    return chosen


#: translations fixed together before the check for fractions they determine (see
#: :func:`_fix_translations`)
TRANSLATION_CHUNK = 32


def _fix_translations(inc: IncrementalFix, vars_, rounded, relaxed, rest) -> None:
    """Fix seam translations one by one at their rounded values, or at the next
    integers when that value would leave another translation (of this batch or
    ``rest``) determined at a fraction: translations around handles and between
    singularities have parities (seen on a genus-2 plate, where batch rounding left
    half-integer translations).

    ``TRANSLATION_CHUNK`` of them at a time are first fixed at their nearest
    integers and checked once: when every one is accepted and no later translation
    is then determined at a fraction, that is what the one-by-one fixing gives (a
    fraction seen after one of them would stay to the end of the chunk, or refuse a
    later one); else the chunk is undone and fixed one by one. Checking after every
    fix brings thousands of cached columns up to date a row at a time (18 s of a
    50 s map for 3,420 integers on an 85K-face elephant)."""
    others = [int(v) for v in np.concatenate([np.asarray(vars_), np.asarray(rest)])]
    items = list(zip(vars_.tolist(), rounded.tolist(), relaxed.tolist()))

    def tries(r, x):
        return sorted({r, np.floor(x), np.ceil(x), r + 1.0, r - 1.0}, key=lambda c: (abs(c - x), c))

    def one_by_one(k, var, r, x):
        later = inc.coupled(var, others[k + 1 :])
        for c in tries(r, x):
            mark = inc.mark()
            accepted = bool(inc.fix([var], [c]).all())
            if accepted and not inc.determined_fractions(later):
                break
            inc.undo(mark)
            if not accepted:
                # the fixed ones determine it (at another value): no value of its own
                # can be tried; nor can one be refused for what follows from them
                inc.fix([var], [r])
                break
        else:
            inc.fix([var], [r])  # no choice keeps them integral: the report shows the residual

    for k0 in range(0, len(items), TRANSLATION_CHUNK):
        chunk = items[k0 : k0 + TRANSLATION_CHUNK]
        mark = inc.mark()
        held = all(inc.fix([var], [tries(r, x)[0]]).all() for var, r, x in chunk)
        if held:
            later = inc.coupled_to_any([var for var, _, _ in chunk], others[k0 + len(chunk) :])
            held = not inc.determined_fractions(later)
        if held:
            continue
        inc.undo(mark)
        for k, (var, r, x) in enumerate(chunk, start=k0):
            one_by_one(k, var, r, x)


def greedy_round(
    inc: IncrementalFix, sysm: IntegerSystem, h: float, params, prog
) -> tuple[int, np.ndarray, np.ndarray]:
    """Batched greedy rounding of every integer variable (see the module docstring).

    Order: singular-vertex coordinates, then seam translations, then boundary
    iso-values. A dead-end seam at a singular vertex ties them by (I - R) uv = T, so
    T follows from an integer uv as an integer, whereas uv from an integer T (or from
    iso-values) may be a half integer; iso-values and translations are tied by
    relations with coefficients +-1, so whichever comes last follows as an integer.
    A variable that the fixed ones already determine is not rounded itself; when its
    determined value is an integer it is returned among the fixed ones (the report's
    integer residual shows if one is ever left a fraction).

    Returns
    -------
    rounds : int
        Batches.
    fixed_idx : (f,) int
    fixed_val : (f,) float
        The variables fixed (pins excluded) and their integer values.
    """
    inc.reset(h)
    t_all = np.concatenate([sysm.t_var, sysm.t_var + 1])
    rounds = _round_singularities(inc, sysm, params, prog, np.intersect1d(sysm.integer, t_all))
    fixed = set(inc.fixed) | inc.pinned
    tiers = [
        np.array([v for v in x.tolist() if v not in fixed], np.int64)
        for x in (np.intersect1d(sysm.integer, t_all), np.intersect1d(sysm.integer, sysm.s_var))
    ]
    partners: dict[int, list[int]] = {}
    for a, b in sysm.separated:
        partners.setdefault(int(sysm.s_var[a]), []).append(int(sysm.s_var[b]))
        partners.setdefault(int(sysm.s_var[b]), []).append(int(sysm.s_var[a]))
    for iso, other in getattr(sysm, "avoid", []):
        partners.setdefault(int(iso), []).append(int(other))
    total = max(sysm.integer.size, 1)
    done = sysm.sing_pairs.size
    for tier, ints in enumerate(tiers):
        while ints.size:
            prog.update("parametrization: rounding", 0.2 + 0.7 * min(done / total, 1.0))
            vals = inc.values(ints)
            dist = np.abs(vals - np.rint(vals))
            pick = dist <= params.rounding_tolerance
            if not pick.any():
                k = min(ints.size, max(1, int(np.ceil(params.batch_fraction * ints.size))))
                pick[np.argpartition(dist, k - 1)[:k]] = True
            rounded = np.rint(vals)
            order = np.nonzero(pick)[0][np.argsort(dist[pick], kind="stable")]
            if partners:
                # an iso-value must differ from those across a boundary run from it
                known = dict.fromkeys(inc.pinned, 0.0)
                known.update(zip(inc.fixed, inc.vals))
                known.update(inc.determined)
                for i in order.tolist():
                    var = int(ints[i])
                    taken = {known[q] for q in partners.get(var, []) if q in known}
                    if rounded[i] in taken:
                        alt = [rounded[i] + d for d in (1.0, -1.0, 2.0, -2.0) if rounded[i] + d not in taken]
                        rounded[i] = min(alt, key=lambda a: abs(a - vals[i]))
                    known[var] = rounded[i]
            # refused variables are determined by the fixed ones: left to the constraints
            if tier == 0:
                _fix_translations(inc, ints[order], rounded[order], vals[order], ints[~pick])
            else:
                inc.fix(ints[order], rounded[order])
            done += int(pick.sum())
            ints = ints[~pick]
            rounds += 1
    det = list(inc.determined.items())
    return (
        rounds,
        np.array(inc.fixed + [v for v, _ in det], np.int64),
        np.array(inc.vals + [x for _, x in det], float),
    )
