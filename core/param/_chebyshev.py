"""The Chebyshev centre of a small 2D polygon given by half-planes, solved exactly.

The fold repair solves one such problem per vertex and sweep, tens of thousands on a
large mesh; a general LP solver spends milliseconds per call in its Python set-up for
a problem of three variables and a dozen constraints. Here the linear program

    maximise r  subject to  u_i . x - r >= d_i   (u_i unit normals),
                            |x - p|_inf <= span,  r <= span,  [a . x = b]

is solved by enumerating its vertices: the optimum of a bounded LP in three variables
lies where three constraints are active (two on the optional line), so every triple
is solved as a 3x3 system, kept when it satisfies all the constraints, and the largest
r wins (among equal r, the point nearest ``p``, so the result does not depend on the
constraints' order). The work grows as the cube of the constraint count; callers with
many constraints use a general solver instead (``MAX_ENUMERATED``).
"""

from __future__ import annotations

import numba
import numpy as np

#: most half-planes solved by enumeration (a vertex of valence 12 with two seam copies
#: has 24); beyond, C(n, 3) systems cost more than a general LP solve
MAX_ENUMERATED = 40


@numba.njit(cache=True)
def _best_vertex3(G, h, p, tol):  # pragma: no cover - compiled
    """max r over {z = (x, y, r): G z <= h}, by vertex enumeration. Returns (x, y, r, found)."""
    m = G.shape[0]
    best_r = -np.inf
    best_d = np.inf
    bx = 0.0
    by = 0.0
    found = False
    for i in range(m):
        for j in range(i + 1, m):
            for k in range(j + 1, m):
                a0, a1, a2 = G[i, 0], G[i, 1], G[i, 2]
                b0, b1, b2 = G[j, 0], G[j, 1], G[j, 2]
                c0, c1, c2 = G[k, 0], G[k, 1], G[k, 2]
                det = a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
                if abs(det) < 1e-12:
                    continue
                hi, hj, hk = h[i], h[j], h[k]
                # Cramer's rule
                x = (hi * (b1 * c2 - b2 * c1) - a1 * (hj * c2 - b2 * hk) + a2 * (hj * c1 - b1 * hk)) / det
                y = (a0 * (hj * c2 - b2 * hk) - hi * (b0 * c2 - b2 * c0) + a2 * (b0 * hk - hj * c0)) / det
                r = (a0 * (b1 * hk - hj * c1) - a1 * (b0 * hk - hj * c0) + hi * (b0 * c1 - b1 * c0)) / det
                if r < best_r - tol:
                    continue
                ok = True
                for t in range(m):
                    if G[t, 0] * x + G[t, 1] * y + G[t, 2] * r > h[t] + tol:
                        ok = False
                        break
                if not ok:
                    continue
                d = (x - p[0]) ** 2 + (y - p[1]) ** 2
                if r > best_r + tol or d < best_d:
                    best_r, best_d, bx, by, found = r, d, x, y, True
    return bx, by, best_r, found


@numba.njit(cache=True)
def _best_vertex2(G, h, t0, tol):  # pragma: no cover - compiled
    """max r over {(t, r): G (t, r) <= h}, by vertex enumeration; ties: t nearest t0."""
    m = G.shape[0]
    best_r = -np.inf
    best_d = np.inf
    bt = 0.0
    found = False
    for i in range(m):
        for j in range(i + 1, m):
            det = G[i, 0] * G[j, 1] - G[i, 1] * G[j, 0]
            if abs(det) < 1e-12:
                continue
            t = (h[i] * G[j, 1] - G[i, 1] * h[j]) / det
            r = (G[i, 0] * h[j] - h[i] * G[j, 0]) / det
            if r < best_r - tol:
                continue
            ok = True
            for k in range(m):
                if G[k, 0] * t + G[k, 1] * r > h[k] + tol:
                    ok = False
                    break
            if not ok:
                continue
            d = abs(t - t0)
            if r > best_r + tol or d < best_d:
                best_r, best_d, bt, found = r, d, t, True
    return bt, best_r, found


@numba.njit(cache=True)
def enumerated_centre(normals, offsets, p0, p1, span, has_line, a0, a1, b):  # pragma: no cover - compiled
    """:func:`chebyshev_centre` by vertex enumeration (for at most ``MAX_ENUMERATED``
    nonzero normals), callable from compiled code; the line is a0 x + a1 y = b when
    ``has_line``. Returns (x, y, r, found)."""
    m = normals.shape[0]
    mk = 0
    for i in range(m):
        if np.sqrt(normals[i, 0] * normals[i, 0] + normals[i, 1] * normals[i, 1]) > 0:
            mk += 1
    # rows G z <= h, z = (x, y, r): -u . x + r <= -d; the box; r <= span
    G = np.zeros((mk + 5, 3))
    h = np.zeros(mk + 5)
    k = 0
    for i in range(m):
        nn = np.sqrt(normals[i, 0] * normals[i, 0] + normals[i, 1] * normals[i, 1])
        if nn > 0:
            G[k, 0] = -(normals[i, 0] / nn)
            G[k, 1] = -(normals[i, 1] / nn)
            G[k, 2] = 1.0
            h[k] = -(offsets[i] / nn)
            k += 1
    G[mk, 0], h[mk] = 1.0, p0 + span
    G[mk + 1, 0], h[mk + 1] = -1.0, -p0 + span
    G[mk + 2, 1], h[mk + 2] = 1.0, p1 + span
    G[mk + 3, 1], h[mk + 3] = -1.0, -p1 + span
    G[mk + 4, 2], h[mk + 4] = 1.0, span
    tol = 1e-9 * (1.0 + max(abs(p0), abs(p1)) + span)
    if not has_line:
        p = np.empty(2)
        p[0], p[1] = p0, p1
        return _best_vertex3(G, h, p, tol)
    aa = a0 * a0 + a1 * a1
    if aa == 0.0:
        return 0.0, 0.0, -np.inf, False
    x0, y0 = a0 * (b / aa), a1 * (b / aa)
    sq = np.sqrt(aa)
    e0, e1 = -a1 / sq, a0 / sq  # x = x0 + t e
    G2 = np.empty((mk + 5, 2))
    h2 = np.empty(mk + 5)
    keep = np.ones(mk + 5, np.bool_)
    for i in range(mk + 5):
        G2[i, 0] = G[i, 0] * e0 + G[i, 1] * e1
        G2[i, 1] = G[i, 2]
        h2[i] = h[i] - (G[i, 0] * x0 + G[i, 1] * y0)
        # rows with no t and no r (the box along the line's normal) are plain feasibility tests
        if abs(G2[i, 0]) < 1e-15 and abs(G2[i, 1]) < 1e-15:
            if h2[i] < -tol:
                return 0.0, 0.0, -np.inf, False
            keep[i] = False
    t, r, found = _best_vertex2(G2[keep], h2[keep], (p0 - x0) * e0 + (p1 - y0) * e1, tol)
    return x0 + t * e0, y0 + t * e1, r, found


def chebyshev_centre(
    normals: np.ndarray,
    offsets: np.ndarray,
    p: np.ndarray,
    span: float,
    line: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray | None, float]:
    """Point x maximising r with n_i . x - |n_i| r >= c_i, |x - p|_inf <= span and
    r <= span, optionally on the line a . x = b.

    Parameters
    ----------
    normals : (m, 2) float
    offsets : (m,) float
        The half-planes n_i . x >= c_i (zero normals are ignored).
    p : (2,) float
        Centre of the box.
    span : float
    line : ((2,) float, float), optional

    Returns
    -------
    x : (2,) float or None
        None when the constraints leave no point (only possible with ``line``).
    r : float
        The inscribed radius (negative when the half-planes have no common point in
        the box: the least violation), -inf with ``x`` None.
    """
    normals = np.ascontiguousarray(normals, np.float64)
    offsets = np.ascontiguousarray(offsets, np.float64)
    p = np.asarray(p, np.float64)
    if int((np.linalg.norm(normals, axis=1) > 0).sum()) > MAX_ENUMERATED:
        return _linprog_centre(normals, offsets, p, span, line)
    a = np.zeros(2) if line is None else np.asarray(line[0], np.float64)
    b = 0.0 if line is None else float(line[1])
    x, y, r, found = enumerated_centre(
        normals, offsets, float(p[0]), float(p[1]), float(span), line is not None, a[0], a[1], b
    )
    return (np.array([x, y]), float(r)) if found else (None, -np.inf)


def _linprog_centre(normals, offsets, p, span, line):
    """The same problem through scipy's HiGHS, for many constraints."""
    from scipy.optimize import linprog

    nn = np.linalg.norm(normals, axis=1)
    keep = nn > 0
    A = np.column_stack([-normals[keep], nn[keep]])
    b = -np.asarray(offsets)[keep]
    bounds = [(p[0] - span, p[0] + span), (p[1] - span, p[1] + span), (None, span)]
    A_eq = b_eq = None
    if line is not None:
        A_eq = np.array([[line[0][0], line[0][1], 0.0]])
        b_eq = np.array([line[1]])
    res = linprog(np.array([0.0, 0.0, -1.0]), A_ub=A, b_ub=b, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0:
        return None, -np.inf
    return res.x[:2], float(res.x[2])
