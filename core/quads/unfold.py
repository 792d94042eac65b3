"""Quads bent over on some frame, made convex (an option, off by default).

The map's folds, the holes' fillings and the tips leave about 1 % of the quads with a
corner bent the wrong way against the quad's own normal (the cross product of its
diagonals): a scaled Jacobian below zero, most often where a quad spans a crease or
the rim of a thin sheet (an ear, an eyelid) and is strongly non-planar rather than
flipped. The optimisation (:mod:`core.quads.optimize`) never lowers a quad's Jacobian
below its floor, but its energy (the corners' cosines) does not raise a low one.

Here the vertices of those quads move, those sharing no quad together, each to the
best of a few candidate points: the parallelogram completion and the edge midpoint of
each of its quads and the centroid of its neighbours, taken a quarter, half or all the
way, put on the reference surface by closest point (on its own component, not onto a
part that only touches this one on the reference, and no farther than half a quad edge
from where the vertex started). The best candidate raises the smallest scaled Jacobian
of its quads over the frames up to the floor and, of those reaching it, leaves their
corners squarest; the vertex moves only when that minimum rises. So the worst quad
around a vertex never gets worse and quads elsewhere do not change. It costs squareness
around them (the mean corner angle rises; see the README), hence off by default.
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
#: no vertex ends farther than this many quad edges from where it was (the passes
#: could walk it away: the fix of a fold is local)
MAX_SHIFT = 0.5
#: a move must raise its quads' smallest scaled Jacobian by at least this
MIN_GAIN = 1e-3
#: candidates per vertex put on the surface and measured on every frame: the best on
#: the reference as they are
PROJECTED = 4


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
    spacing: float | None = None,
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
    spacing : float, optional
        Quad edge length: no vertex ends farther than ``MAX_SHIFT`` of it from where it
        was (without it, than its farthest neighbour was).

    Returns
    -------
    face : (q,) int64
    bary : (q, 3) float64
        The new embedding (copies; the inputs are not changed).
    report : dict
        ``bent_before`` / ``bent_after`` (quads with a scaled Jacobian below 0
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
    report: dict = dict(bent_before=0, bent_after=0, below_floor_before=0, below_floor_after=0, moved=0, rounds=0)
    if Q.size == 0:
        return face, bary, dict(report, seconds=0.0)
    P = np.ascontiguousarray(carry_all(frames, F, face, bary))  # (k, q, 3)
    worst = _min_jacobians(P, Q).min(axis=0)
    report["bent_before"] = int((worst < 0).sum())
    report["below_floor_before"] = int((worst < floor).sum())
    # the quads (and their corners) at each vertex
    flat = Q.reshape(-1)
    order = np.argsort(flat, kind="stable")
    ptr = np.searchsorted(flat[order], np.arange(q + 1))
    quad_of, corner_of = order // 4, order % 4
    start = P[0].copy()
    if spacing is not None:
        limit = np.full(q, MAX_SHIFT * float(spacing))
    else:  # the farthest neighbour along a quad edge
        ends = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
        length = np.linalg.norm(start[ends[:, 0]] - start[ends[:, 1]], axis=1)
        limit = np.zeros(q)
        np.maximum.at(limit, ends[:, 0], length)
        np.maximum.at(limit, ends[:, 1], length)
    tree = None
    retry = np.ones(q, bool)
    for _ in range(rounds):
        if not (worst < floor).any():
            break
        if tree is None:
            tree = igl.AABB()
            tree.init(V, F)
        todo = np.unique(Q[worst < floor])
        todo = todo[~fixed[todo] & retry[todo]]
        # the vertices of the worst quads first
        low = np.full(q, np.inf)
        np.minimum.at(low, Q.reshape(-1), np.repeat(worst, 4))
        todo = todo[np.argsort(low[todo], kind="stable")]
        moved = 0
        # a vertex that found no move is tried again only once a vertex of its quads moved
        retry[:] = False
        while todo.size:
            # vertices that share no quad move together: each quad sees one move at most
            first = _independent(todo, ptr, quad_of, Q.shape[0])
            batch, todo = todo[first], todo[~first]
            verts, fi, bc, Pv = _best_moves(
                V, F, frames, P, Q, face, batch, ptr, quad_of, corner_of, tree, components, start, limit, floor
            )
            if verts.size:
                face[verts], bary[verts] = fi, bc
                P[:, verts] = Pv
                touched = np.unique(np.concatenate([quad_of[ptr[v] : ptr[v + 1]] for v in verts.tolist()]))
                worst[touched] = _min_jacobians(P, Q[touched]).min(axis=0)
                retry[Q[touched].reshape(-1)] = True
                moved += int(verts.size)
        report["rounds"] += 1
        report["moved"] += moved
        if not moved:
            break
    report["bent_after"] = int((worst < 0).sum())
    report["below_floor_after"] = int((worst < floor).sum())
    report["seconds"] = time.perf_counter() - t0
    return face, bary, report


#: candidates times frames evaluated at once (their positions on every frame are held)
CHUNK_POSITIONS = 1 << 20


def _best_moves(V, F, frames, P, Q, face, batch, ptr, quad_of, corner_of, tree, components, start, limit, floor):
    """The moves of the vertices ``batch`` (no two on one quad) to their best candidate
    points, each within ``limit`` of its ``start`` on the reference: (vertices, faces,
    barycentric coordinates, positions (k, b, 3)) of those whose best candidate raises
    the smallest scaled Jacobian of their quads."""
    counts = ptr[batch + 1] - ptr[batch]
    owner_c = np.repeat(np.arange(batch.size), counts)  # per corner: which batch vertex
    starts = np.repeat(ptr[batch] - np.cumsum(counts) + counts, counts)
    at = starts + np.arange(owner_c.size)
    ts, cs = quad_of[at], corner_of[at]
    a, b, c = Q[ts, (cs + 1) % 4], Q[ts, (cs + 2) % 4], Q[ts, (cs + 3) % 4]
    Pa, Pb, Pc = P[0, a], P[0, b], P[0, c]
    X0 = P[0, batch]
    centroid = np.zeros((batch.size, 3))
    np.add.at(centroid, owner_c, Pa + Pc)
    centroid /= 2.0 * counts[:, None]
    reach = np.zeros(batch.size)
    np.maximum.at(
        reach, owner_c, np.maximum(np.linalg.norm(Pa - X0[owner_c], axis=1), np.linalg.norm(Pc - X0[owner_c], axis=1))
    )
    targets = np.concatenate([Pa + Pc - Pb, 0.5 * (Pa + Pc), centroid])
    owner_t = np.concatenate([owner_c, owner_c, np.arange(batch.size)])
    fr = np.repeat(np.asarray(FRACTIONS), targets.shape[0])[:, None]
    owner = np.tile(owner_t, len(FRACTIONS))
    X = X0[owner] + fr * (np.tile(targets, (len(FRACTIONS), 1)) - X0[owner])
    # only the best few are put on the surface and measured on every frame (the
    # closest-point queries and the measures are most of the cost): ranked first with
    # each carried over by the vertex's own triangle (its barycentric coordinates
    # there, outside it too), on the reference and the frame where the vertex's quads
    # are worst
    fv = face[batch[owner]]
    guess = barycentric(X, V[F[fv, 0]], V[F[fv, 1]], V[F[fv, 2]])
    worst_frame = np.argmin(_frame_scores(P, Q, ptr, quad_of, batch), axis=0)  # (b,)
    on = np.stack([np.zeros(owner.size, np.int64), worst_frame[owner]])  # (2, c)
    guessed = np.einsum("ci,fcij->fcj", guess, frames[on[:, :, None], F[fv][None]])
    pre_low, pre_cos2 = _scores(P, Q, ptr, quad_of, batch[owner], guessed, on)
    order = np.lexsort((pre_cos2, -np.minimum(pre_low, floor), owner))
    rank = np.arange(order.size) - np.searchsorted(owner[order], owner[order])
    pick = np.sort(order[rank < PROJECTED])
    owner, X = owner[pick], X[pick]
    d2, fi, C = tree.squared_distance(V, F, X)
    fi = np.asarray(fi, np.int64)
    ok = np.sqrt(np.maximum(d2, 0.0)) <= reach[owner]
    ok &= np.linalg.norm(np.asarray(C) - start[batch[owner]], axis=1) <= limit[batch[owner]]
    if components is not None:
        ok &= components[fi] == components[face[batch[owner]]]
    owner, fi, C = owner[ok], fi[ok], np.asarray(C)[ok]
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((P.shape[0], 0, 3)))
    if not owner.size:
        return empty
    bc = np.clip(barycentric(C, V[F[fi, 0]], V[F[fi, 1]], V[F[fi, 2]]), 0.0, 1.0)
    bc /= np.maximum(bc.sum(axis=1, keepdims=True), 1e-300)
    score = np.full(owner.size, -np.inf)
    cos2 = np.zeros(owner.size)
    keep_pos = []
    step = max(1, CHUNK_POSITIONS // max(P.shape[0], 1))
    for s0 in range(0, owner.size, step):
        sl = slice(s0, s0 + step)
        Pv = np.ascontiguousarray(carry_all(frames, F, fi[sl], bc[sl]))  # (k, c, 3)
        # a point on a part that only touches this one on the reference moves far on another frame
        dk = np.linalg.norm(Pv - P[:, batch[owner[sl]]], axis=2)
        jump = dk.max(axis=0) > JUMP_RATIO * dk[0] + 1e-12 * reach[owner[sl]]
        sc, c2 = _scores(P, Q, ptr, quad_of, batch[owner[sl]], Pv)
        sc[jump] = -np.inf
        score[sl], cos2[sl] = sc, c2
        keep_pos.append(Pv)
    now = np.minimum(_scores(P, Q, ptr, quad_of, batch, P[:, batch])[0], floor)
    # per vertex its best candidate: the smallest scaled Jacobian raised up to the
    # floor, and of those that reach it the one with the squarest corners (raising it
    # further would skew the quads around for nothing)
    clipped = np.minimum(score, floor)
    order = np.lexsort((cos2, -clipped, owner))
    first = np.ones(order.size, bool)
    first[1:] = owner[order[1:]] != owner[order[:-1]]
    best = order[first]
    gain = clipped[best] > now[owner[best]] + MIN_GAIN
    best = best[gain]
    if not best.size:
        return empty
    Pv_all = np.concatenate(keep_pos, axis=1)
    return batch[owner[best]], fi[best], bc[best], Pv_all[:, best]


@numba.njit(cache=True)
def _independent(todo, ptr, quad_of, n_quads):  # pragma: no cover - compiled
    """(t,) bool: greedily, in order, the vertices of ``todo`` sharing no quad with an
    earlier chosen one."""
    taken = np.zeros(n_quads, np.bool_)
    out = np.zeros(todo.size, np.bool_)
    for i in range(todo.size):
        v = todo[i]
        free = True
        for j in range(ptr[v], ptr[v + 1]):
            if taken[quad_of[j]]:
                free = False
                break
        if free:
            out[i] = True
            for j in range(ptr[v], ptr[v + 1]):
                taken[quad_of[j]] = True
    return out


def _scores(P, Q, ptr, quad_of, owner, Pv, on=None):
    """Each vertex ``owner[j]`` at the candidate position ``Pv[:, j]`` (``Pv`` (f, c, 3),
    on the frames ``on[:, j]``, default all; ``P`` (k, q, 3) elsewhere): the smallest
    scaled Jacobian (c,) of its quads over those frames, and the mean squared cosine
    (c,) of their corners (0 for square ones)."""
    if on is None:
        on = np.repeat(np.arange(Pv.shape[0], dtype=np.int64)[:, None], Pv.shape[1], axis=1)
    return _measure(P, Q, ptr, quad_of, owner, np.ascontiguousarray(Pv), np.ascontiguousarray(on, np.int64))


@numba.njit(cache=True, error_model="numpy", parallel=True)
def _measure(P, Q, ptr, quad_of, owner, Pv, on):  # pragma: no cover - compiled
    n_f, n_c = Pv.shape[0], Pv.shape[1]
    low = np.full(n_c, np.inf)
    cos2 = np.zeros(n_c)
    for j in numba.prange(n_c):
        X = np.empty(12)
        v = owner[j]
        best, total, count = np.inf, 0.0, 0
        for g in range(n_f):
            fr = on[g, j]
            for e in range(ptr[v], ptr[v + 1]):
                t = quad_of[e]
                for i in range(4):
                    w = Q[t, i]
                    for d in range(3):
                        X[3 * i + d] = Pv[g, j, d] if w == v else P[fr, w, d]
                m, c2 = _corner_stats(X)
                best = min(best, m)
                total += c2
                count += 4
        low[j] = best
        cos2[j] = total / max(count, 1)
    return low, cos2


@numba.njit(cache=True, error_model="numpy", parallel=True)
def _frame_scores(P, Q, ptr, quad_of, verts):  # pragma: no cover - compiled
    """(k, b) smallest scaled Jacobian of the quads of each vertex ``verts[j]`` on each frame."""
    k = P.shape[0]
    out = np.full((k, verts.size), np.inf)
    for j in numba.prange(verts.size):
        X = np.empty(12)
        v = verts[j]
        for fr in range(k):
            for e in range(ptr[v], ptr[v + 1]):
                t = quad_of[e]
                for i in range(4):
                    w = Q[t, i]
                    for d in range(3):
                        X[3 * i + d] = P[fr, w, d]
                out[fr, j] = min(out[fr, j], _corner_stats(X)[0])
    return out


@numba.njit(cache=True, inline="always", error_model="numpy")
def _corner_stats(X):  # pragma: no cover - compiled
    """Smallest corner scaled Jacobian of the quad with corners ``X`` (12,) (x, y, z of
    each), against the normal of its diagonals (as :func:`~core.quads.optimize._min_jacobians`),
    and the sum of its corners' squared cosines."""
    d1x, d1y, d1z = X[6] - X[0], X[7] - X[1], X[8] - X[2]
    d2x, d2y, d2z = X[9] - X[3], X[10] - X[4], X[11] - X[5]
    nx, ny, nz = d1y * d2z - d1z * d2y, d1z * d2x - d1x * d2z, d1x * d2y - d1y * d2x
    nn = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    best = np.inf
    cos2 = 0.0
    for i in range(4):
        o, nxt, prv = 3 * i, 3 * ((i + 1) % 4), 3 * ((i + 3) % 4)
        ax, ay, az = X[nxt] - X[o], X[nxt + 1] - X[o + 1], X[nxt + 2] - X[o + 2]
        bx, by, bz = X[prv] - X[o], X[prv + 1] - X[o + 1], X[prv + 2] - X[o + 2]
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        den = max(np.sqrt(ax * ax + ay * ay + az * az) * np.sqrt(bx * bx + by * by + bz * bz), 1e-300)
        best = min(best, (cx * nx + cy * ny + cz * nz) / den)
        dot = (ax * bx + ay * by + az * bz) / den
        cos2 += dot * dot
    return best, cos2
