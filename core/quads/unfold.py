"""Quads turned inside out on some frame, made convex again.

The map's folds, the holes' fillings and the tips leave a few quads folded over the
surface: a corner bent the wrong way (scaled Jacobian below zero), most often where a
quad spans a crease or the rim of a thin sheet (an ear, an eyelid). The optimisation
(:mod:`core.quads.optimize`) never lowers a quad's Jacobian below its floor, but its
energy (the corners' cosines) does not tell such a corner from a square one either.

Here the vertices of those quads move one at a time on the reference surface, each to
the best of a few candidate points: the parallelogram completion and the edge midpoint
of each of its quads and the centroid of its neighbours, taken a quarter, half or all
the way from where the vertex is, then put on the surface by closest point (on its own
component, and not onto a part that only touches this one on the reference). The best
candidate is the one whose quads' smallest scaled Jacobian over the frames is largest;
the vertex moves only when that raises it. So the worst quad around a vertex never gets
worse and the quads elsewhere do not change: the pass cannot fold a quad that was not.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from ..geometry import carry_all
from .animation import barycentric
from .optimize import JUMP_RATIO, _min_jacobians

#: quads whose scaled Jacobian falls below this on some frame have their vertices moved
UNFOLD_FLOOR = 0.1
#: the frames measured on: at most this many, spread evenly over the sequence ...
UNFOLD_FRAMES = 64
#: ... and no more vertex positions in all (frames times vertices) than this, but never
#: fewer frames than the optimisation's
UNFOLD_POSITIONS = 1 << 22
#: passes over the vertices of such quads (each pass stops the search when no vertex moved)
MAX_ROUNDS = 8
#: fractions of the way to each candidate point tried
FRACTIONS = (0.25, 0.5, 1.0)
#: a move must raise its quads' smallest scaled Jacobian by at least this
MIN_GAIN = 1e-3


def unfold_frame_count(n_frames: int, n_vertices: int, at_least: int) -> int:
    """How many frames of a sequence of ``n_frames`` frames of ``n_vertices`` vertices
    the unfolding measures on (see :data:`UNFOLD_FRAMES`)."""
    by_size = UNFOLD_POSITIONS // max(int(n_vertices), 1)
    return int(min(n_frames, max(at_least, min(UNFOLD_FRAMES, by_size))))


def unfold_quads(
    V: np.ndarray,
    F: np.ndarray,
    frames: np.ndarray,
    Q: np.ndarray,
    face: np.ndarray,
    bary: np.ndarray,
    fixed: np.ndarray | None = None,
    components: np.ndarray | None = None,
    floor: float = UNFOLD_FLOOR,
    rounds: int = MAX_ROUNDS,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Move the vertices of quads folded on some frame until they are convex.

    Parameters
    ----------
    V : (n, 3) float
        Reference positions.
    F : (m, 3) int
        Reference triangles.
    frames : (k, n, 3) float
        The frames measured on (the reference among them).
    Q : (f, 4) int
        Quads (unchanged).
    face : (q,) int
    bary : (q, 3) float
        Each quad vertex's reference triangle and barycentric coordinates.
    fixed : (q,) bool, optional
        Vertices that stay (the quad mesh's boundary, the input's, the snapped tips).
    components : (m,) int, optional
        Component of each reference face: no vertex moves onto another one.
    floor : float
        Quads with a scaled Jacobian below it on some frame are worked on.
    rounds : int
        Most passes over their vertices.

    Returns
    -------
    face : (q,) int64
    bary : (q, 3) float64
        The new embedding (copies; the inputs are not changed).
    report : dict
        ``inverted_before`` / ``inverted_after`` (quads with a scaled Jacobian below 0
        on some frame), ``below_floor_before`` / ``below_floor_after``, ``moved``
        (vertex moves), ``rounds``, ``seconds``.
    """
    import igl

    t0 = time.perf_counter()
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int64)
    frames = np.asarray(frames, np.float64)
    Q = np.ascontiguousarray(Q, np.int64)
    face = np.asarray(face, np.int64).copy()
    bary = np.asarray(bary, np.float64).copy()
    q = face.size
    fixed = np.zeros(q, bool) if fixed is None else np.asarray(fixed, bool)
    report: dict = dict(
        inverted_before=0, inverted_after=0, below_floor_before=0, below_floor_after=0, moved=0, rounds=0
    )
    if Q.size == 0:
        return face, bary, dict(report, seconds=0.0)
    P = np.ascontiguousarray(carry_all(frames, F, face, bary))  # (k, q, 3)
    worst = _min_jacobians(P, Q).min(axis=0)
    report["inverted_before"] = int((worst < 0).sum())
    report["below_floor_before"] = int((worst < floor).sum())
    # the quads (and their corners) at each vertex
    flat = Q.reshape(-1)
    order = np.argsort(flat, kind="stable")
    ptr = np.searchsorted(flat[order], np.arange(q + 1))
    quad_of, corner_of = order // 4, order % 4
    tree = None
    for _ in range(rounds):
        if not (worst < floor).any():
            break
        if tree is None:
            tree = igl.AABB()
            tree.init(V, F)
        todo = np.unique(Q[worst < floor])
        todo = todo[~fixed[todo]]
        # the vertices of the worst quads first
        low = np.full(q, np.inf)
        np.minimum.at(low, Q.reshape(-1), np.repeat(worst, 4))
        todo = todo[np.argsort(low[todo], kind="stable")]
        moved = 0
        for v in todo.tolist():
            ts = quad_of[ptr[v] : ptr[v + 1]]
            cs = corner_of[ptr[v] : ptr[v + 1]]
            best = _best_move(V, F, frames, P, Q, face, v, ts, cs, tree, components)
            if best is None:
                continue
            face[v], bary[v], P[:, v] = best
            worst[ts] = _min_jacobians(P, Q[ts]).min(axis=0)
            moved += 1
        report["rounds"] += 1
        report["moved"] += moved
        if not moved:
            break
    report["inverted_after"] = int((worst < 0).sum())
    report["below_floor_after"] = int((worst < floor).sum())
    report["seconds"] = time.perf_counter() - t0
    return face, bary, report


def _best_move(V, F, frames, P, Q, face, v, ts, cs, tree, components):
    """(face, bary, positions (k, 3)) of vertex ``v``'s best candidate point, or None
    when none raises the smallest scaled Jacobian of its quads ``ts`` (``v`` at their
    corners ``cs``)."""
    X0 = P[0, v]
    a = Q[ts, (cs + 1) % 4]
    b = Q[ts, (cs + 2) % 4]
    c = Q[ts, (cs + 3) % 4]
    Pa, Pb, Pc = P[0, a], P[0, b], P[0, c]
    nbrs = np.unique(np.concatenate([a, c]))
    targets = np.concatenate([Pa + Pc - Pb, 0.5 * (Pa + Pc), P[0, nbrs].mean(axis=0, keepdims=True)])
    fr = np.asarray(FRACTIONS)[:, None, None]
    X = (X0 + fr * (targets[None] - X0)).reshape(-1, 3)
    d2, fi, C = tree.squared_distance(V, F, X)
    fi = np.asarray(fi, np.int64)
    reach = np.linalg.norm(P[0, nbrs] - X0, axis=1).max()
    ok = np.sqrt(np.maximum(d2, 0.0)) <= reach
    if components is not None:
        ok &= components[fi] == components[face[v]]
    if not ok.any():
        return None
    fi, C = fi[ok], np.asarray(C)[ok]
    bc = np.clip(barycentric(C, V[F[fi, 0]], V[F[fi, 1]], V[F[fi, 2]]), 0.0, 1.0)
    bc /= np.maximum(bc.sum(axis=1, keepdims=True), 1e-300)
    Pv = np.einsum("ci,kcij->kcj", bc, frames[:, F[fi]])  # (k, c, 3)
    # a point on a part that only touches this one on the reference moves far on another frame
    dk = np.linalg.norm(Pv - P[:, v, None], axis=2)  # (k, c)
    keep = dk.max(axis=0) <= JUMP_RATIO * dk[0] + 1e-12 * reach
    if not keep.any():
        return None
    fi, bc, Pv = fi[keep], bc[keep], Pv[:, keep]
    Pv = np.ascontiguousarray(Pv)
    score = _scores(P, Q, ts, v, Pv)
    now = _scores(P, Q, ts, v, np.ascontiguousarray(P[:, v : v + 1]))[0]
    j = int(np.argmax(score))
    if score[j] <= now + MIN_GAIN:
        return None
    return fi[j], bc[j], Pv[:, j]


@numba.njit(cache=True, error_model="numpy")
def _scores(P, Q, ts, v, Pv):  # pragma: no cover - compiled
    """(c,) smallest scaled Jacobian over the frames of quads ``ts`` with vertex ``v`` at
    each of the candidate positions ``Pv`` (k, c, 3) (``P`` (k, q, 3) elsewhere)."""
    k, n_c = Pv.shape[0], Pv.shape[1]
    out = np.full(n_c, np.inf)
    X = np.empty(12)
    for j in range(n_c):
        best = np.inf
        for fr in range(k):
            for t in ts:
                for i in range(4):
                    w = Q[t, i]
                    for d in range(3):
                        X[3 * i + d] = Pv[fr, j, d] if w == v else P[fr, w, d]
                best = min(best, _corner_min(X))
        out[j] = best
    return out


@numba.njit(cache=True, inline="always", error_model="numpy")
def _corner_min(X):  # pragma: no cover - compiled
    """Smallest corner scaled Jacobian of the quad with corners ``X`` (12,) (x, y, z of
    each), against the normal of its diagonals (as :func:`~core.quads.optimize._min_jacobians`)."""
    d1x, d1y, d1z = X[6] - X[0], X[7] - X[1], X[8] - X[2]
    d2x, d2y, d2z = X[9] - X[3], X[10] - X[4], X[11] - X[5]
    nx, ny, nz = d1y * d2z - d1z * d2y, d1z * d2x - d1x * d2z, d1x * d2y - d1y * d2x
    nn = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    best = np.inf
    for i in range(4):
        o, nxt, prv = 3 * i, 3 * ((i + 1) % 4), 3 * ((i + 3) % 4)
        ax, ay, az = X[nxt] - X[o], X[nxt + 1] - X[o + 1], X[nxt + 2] - X[o + 2]
        bx, by, bz = X[prv] - X[o], X[prv + 1] - X[o + 1], X[prv + 2] - X[o + 2]
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        den = max(np.sqrt(ax * ax + ay * ay + az * az) * np.sqrt(bx * bx + by * by + bz * bz), 1e-300)
        best = min(best, (cx * nx + cy * ny + cz * nz) / den)
    return best
