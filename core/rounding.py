"""Greedy rounding of an integer-grid map's integer variables, from one factorisation.

Each batch of the greedy rounding fixes some integer variables and re-solves. Doing
that by eliminating the fixed variables refactorises the whole KKT system per batch
(about 0.3 s at 58K faces, 26 batches there, times the size-control attempts). Here
the system with only the pins fixed is factorised once; fixing y_F = v is added as
constraints through the Schur complement

    S = E K^-1 E^T,   lambda = S^-1 (E x0 - v),   x = x0 - K^-1 E^T lambda,

where E selects the fixed variables. Every fixed variable costs one solve with the
factor (K^-1 e_j), kept only at the integer variables, which are all the rounding
looks at; S is small and dense (one row per integer variable) and is Cholesky
factorised column by column. A variable whose Schur pivot vanishes is already
determined by the ones fixed before it (seam relations with coefficients +-1):
it is accepted when that value is its rounded value and refused otherwise. The
map itself is solved exactly once at the end.

K does not depend on the gradient scale h (only the right-hand side does, linearly),
so the factor and the columns K^-1 e_j are shared by every size-control attempt.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .errors import StageError
from .linalg import factor_kkt

#: relative Schur pivot below which a variable counts as determined by the fixed ones
PIVOT_TOL = 1e-7
#: how far a determined variable may be from an integer (values from the regularised
#: factor are good to about 1e-6; determined values are integers or half-integers)
DETERMINED_TOL = 1e-3


class IncrementalFix:
    """Minimiser of the map's energy under a growing set of fixed variables.

    Parameters
    ----------
    solver : parametrization._Solver
    weights : (m,) float
        Per-face weights (fixed during the rounding).
    pin_idx : (p,) int
        Variables pinned at zero.
    watch : (w,) int
        The variables whose values are tracked (the integer variables).
    """

    def __init__(self, solver, weights, pin_idx, watch):
        fi, Hff, Df, r1 = solver.reduced(1.0, weights, pin_idx, np.zeros(len(pin_idx)))
        self.n_free = fi.size
        pos = np.full(solver.sys.nvar, -1, np.int64)
        pos[fi] = np.arange(fi.size)
        self.watch = np.asarray(watch, np.int64)
        if (pos[self.watch] < 0).any():
            raise ValueError("a watched variable is pinned")
        self._row = {int(v): i for i, v in enumerate(self.watch.tolist())}
        self._pos = pos
        self._n = fi.size + Df.shape[0]
        self._solve_exact, self._solve = factor_kkt(Hff, Df, "parametrization")
        self._x1 = self._solve_exact(r1)[pos[self.watch]]  # watched values at h = 1, nothing fixed
        self._cols: dict[int, np.ndarray] = {}  # var -> (K^-1 e_var) at the watched rows
        self.reset(1.0)

    def reset(self, h: float) -> None:
        """Forget the fixed variables; right-hand side for gradient scale ``h``."""
        self.h = float(h)
        self.fixed: list[int] = []
        self.vals: list[float] = []
        self.determined: dict[int, float] = {}  # integers the fixed ones determine
        self._L = np.zeros((0, 0))
        self._lam = np.zeros(0)

    def _column(self, var: int) -> np.ndarray:
        col = self._cols.get(var)
        if col is None:
            e = np.zeros(self._n)
            e[self._pos[var]] = 1.0
            col = self._solve(e)[self._pos[self.watch]]
            self._cols[var] = col
        return col

    def values(self, vars_: np.ndarray | None = None) -> np.ndarray:
        """Current values of watched variables (all of ``watch`` by default)."""
        x = self.h * self._x1
        if self.fixed:
            if self._lam.size != len(self.fixed):
                rhs = self.h * self._x1[[self._row[v] for v in self.fixed]] - np.array(self.vals)
                self._lam = sla.cho_solve((self._L, True), rhs, check_finite=False)
            Z = np.stack([self._cols[v] for v in self.fixed], 1)
            x = x - Z @ self._lam
        if vars_ is None:
            return x
        return x[[self._row[int(v)] for v in np.asarray(vars_).tolist()]]

    def fix(self, vars_, vals) -> np.ndarray:
        """Fix variables in the given order; returns which were accepted (bool array).

        A variable already determined by those fixed before it is accepted only if
        that value equals the one asked for (it then adds no constraint)."""
        vars_ = [int(v) for v in vars_]
        vals = [float(v) for v in vals]
        ok = np.zeros(len(vars_), bool)
        for i, (var, val) in enumerate(zip(vars_, vals)):
            col = self._column(var)
            rows = [self._row[v] for v in self.fixed]
            s_jj = col[self._row[var]]
            if self.fixed:
                c = col[rows]  # S[F, j] (S is symmetric: (K^-1 e_j)[F])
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
            L = np.zeros((n + 1, n + 1))
            L[:n, :n] = self._L
            L[n, :n] = ell
            L[n, n] = np.sqrt(d)
            self._L = L
            self.fixed.append(var)
            self.vals.append(val)
            ok[i] = True
        return ok


def _round_singularities(inc: IncrementalFix, sysm, params, prog) -> int:
    """Round singular vertices to grid points, in batches, never two onto one point.

    Two singularities closer than a quad edge would round to the same grid point and
    collapse the triangles between them; the later one then takes the free grid
    point nearest to its relaxed position instead. (All singular vertices of a
    component lie in one chart, the cut disk, so their points are comparable.)
    """
    pairs = sysm.sing_pairs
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
        order = np.nonzero(pick)[0][np.argsort(dist[pick], kind="stable")]
        for i in order.tolist():
            u, v = uvp[i]
            best = None
            for du, dv in offsets:
                cand = (int(np.rint(u)) + du, int(np.rint(v)) + dv)
                if cand not in taken:
                    d = (cand[0] - u) ** 2 + (cand[1] - v) ** 2
                    if best is None or d < best[0] - 1e-12:
                        best = (d, cand)
                if best is not None and du * du + dv * dv > 2:
                    break
            taken.add(best[1])
            if not inc.fix(pairs[i], best[1]).all():
                raise StageError("parametrization", "singular vertices could not be placed on the grid consistently")
        pairs = pairs[~pick]
        rounds += 1
    return rounds


def greedy_round(inc: IncrementalFix, sysm, h: float, params, prog) -> tuple[int, np.ndarray, np.ndarray]:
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
    rounds = _round_singularities(inc, sysm, params, prog)
    fixed = set(inc.fixed)
    t_all = np.concatenate([sysm.t_var, sysm.t_var + 1])
    tiers = [np.array([v for v in x.tolist() if v not in fixed], np.int64)
             for x in (np.intersect1d(sysm.integer, t_all), sysm.s_var)]
    partners: dict[int, list[int]] = {}
    for a, b in sysm.separated:
        partners.setdefault(int(sysm.s_var[a]), []).append(int(sysm.s_var[b]))
        partners.setdefault(int(sysm.s_var[b]), []).append(int(sysm.s_var[a]))
    for iso, other in getattr(sysm, "avoid", []):
        partners.setdefault(int(iso), []).append(int(other))
    total = max(sysm.integer.size, 1)
    done = sysm.sing_pairs.size
    for ints in tiers:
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
                known = dict(zip(inc.fixed, inc.vals))
                known.update(inc.determined)
                for i in order.tolist():
                    var = int(ints[i])
                    taken = {known[q] for q in partners.get(var, []) if q in known}
                    if rounded[i] in taken:
                        alt = [rounded[i] + d for d in (1.0, -1.0, 2.0, -2.0) if rounded[i] + d not in taken]
                        rounded[i] = min(alt, key=lambda a: abs(a - vals[i]))
                    known[var] = rounded[i]
            # refused variables are determined by the fixed ones: left to the constraints
            inc.fix(ints[order], rounded[order])
            done += int(pick.sum())
            ints = ints[~pick]
            rounds += 1
    det = list(inc.determined.items())
    return (rounds, np.array(inc.fixed + [v for v, _ in det], np.int64),
            np.array(inc.vals + [x for _, x in det], float))
