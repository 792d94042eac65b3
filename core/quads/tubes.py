"""Tubes of quads across a handle the extraction lost.

A handle thinner than a few quads (a tunnel between the nostrils of a scanned
head, a hand fused to a hip) is where a coarse map folds: extraction leaves it
out, and the quad mesh gets two holes, one at each end of the tunnel. Closing
each with a fan, as :func:`~core.quads.fill.fill_holes` does any hole, would
pinch the handle off (the Euler characteristic rises by 2). When the quads of a
component would end with more than the input's Euler characteristic, the holes
nearest each other are joined instead by a ring of quads between their loops,
one pair per missing handle.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: two holes are joined by a tube only when every vertex of each lies within this
#: many quad edges of the other's
TUBE_MAX_QUAD_EDGES = 4.0
#: loops longer than this many vertices are not joined (the alignment below is
#: quadratic in their lengths, and a handle that wide is not one a map loses)
TUBE_MAX_LOOP = 96
#: alignments of the two loops tried
SHIFTS = 8


def handles_lost(
    Q: np.ndarray, face: np.ndarray, loops: list, hole: np.ndarray, owner: np.ndarray, ref, spacing: float
) -> dict[int, int]:
    """Per input component, how many handles the quads lose when every hole is
    closed by a disk.

    Parameters
    ----------
    Q : (f, 4) int
        Quads, with holes.
    face : (q,) int
        Reference triangle of each quad vertex.
    loops : list of (k,) int
        The quads' boundary loops.
    hole : (l,) bool
        Which loops will be closed.
    owner : (l,) int
        The input boundary loop each follows (-1: none).
    ref : ReferenceTopology
        Of the input.
    spacing : float
        Quad edge length.

    Returns
    -------
    dict
        Component -> handles lost (only components that lose some).
    """
    from .check import KEPT_LOOP_QUAD_EDGES

    lab = ref.labels[np.asarray(face, np.int64)]
    comp_q = lab[Q[:, 0]]
    used = np.unique(Q)
    e = np.sort(np.concatenate([Q[:, [0, 1]], Q[:, [1, 2]], Q[:, [2, 3]], Q[:, [3, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    ncomp = ref.euler.size
    chi = (
        np.bincount(lab[used], minlength=ncomp)
        - np.bincount(lab[e[:, 0]], minlength=ncomp)
        + np.bincount(comp_q, minlength=ncomp)
    )
    for i, lp in enumerate(loops):
        if hole[i]:
            chi[lab[lp[0]]] += 1  # a disk
    expected = ref.euler.copy()
    kept = np.zeros(len(ref.loops), bool)
    for i in range(len(loops)):
        if owner[i] >= 0 and not hole[i]:
            kept[owner[i]] = True
    covered = np.zeros(ncomp, bool)
    covered[comp_q] = True
    for o in range(len(ref.loops)):
        if not kept[o] and ref.perimeter[o] < KEPT_LOOP_QUAD_EDGES * spacing:
            expected[ref.loop_component[o]] += 1  # a small input hole the quads close
    surplus = np.where(covered, chi - expected, 0)
    return {int(c): int(s // 2) for c, s in enumerate(surplus.tolist()) if s >= 2}


def _loop_distance(Pa: np.ndarray, Pb: np.ndarray) -> float:
    """Symmetric Hausdorff distance between two loops' vertex sets."""
    da, _ = cKDTree(Pb).query(Pa)
    db, _ = cKDTree(Pa).query(Pb)
    return float(max(da.max(), db.max()))


def tube_quads(A: np.ndarray, B: np.ndarray, P: np.ndarray, edges: set) -> list[list[int]] | None:
    """The quads of a ring between two boundary loops.

    Both loops run the way their quads traverse them; the ring traverses them the
    other way. A quad spans one edge of each loop, or two edges of one; the rungs
    (edges from one loop to the other) are chosen by dynamic programming to be
    shortest in all, over the alignments that start nearest.

    Parameters
    ----------
    A, B : (a,) int, (b,) int
        The loops (a + b even, no vertex in both).
    P : (q, 3) float
        Quad vertex positions.
    edges : set of (int, int)
        Existing edges (sorted pairs): no rung may repeat one.

    Returns
    -------
    list of 4-lists of int, or None
        None when no ring avoids the existing edges.
    """
    a, b = len(A), len(B)
    if (a + b) % 2 or a < 2 or b < 2:
        return None
    inf = np.inf
    D0 = np.linalg.norm(P[A][:, None, :] - P[B][None, :, :], axis=2)
    for i in range(a):
        for j in range(b):
            x, y = int(A[i]), int(B[j])
            if ((x, y) if x < y else (y, x)) in edges:
                D0[i, j] = inf
    best_cost, best_path = inf, None
    # alignments: B's vertices nearest A's first one start the ring
    for shift in np.argsort(D0[0])[:SHIFTS].tolist():
        # rung (i, j) joins A[i % a] to B[(shift - j) % b]
        ia, ib = np.arange(a + 1) % a, (shift - np.arange(b + 1)) % b
        As, Bs = A[ia], B[ib]
        d = D0[ia][:, ib]
        cost = np.full((a + 1, b + 1), inf)
        back = np.zeros((a + 1, b + 1, 2), np.int64)
        cost[0, 0] = d[0, 0]
        for i in range(a + 1):
            for j in range(b + 1):
                if (i + j) % 2 or (i == 0 and j == 0):
                    continue
                for di, dj in ((1, 1), (2, 0), (0, 2)):
                    pi, pj = i - di, j - dj
                    if pi >= 0 and pj >= 0 and cost[pi, pj] + d[i, j] < cost[i, j]:
                        cost[i, j] = cost[pi, pj] + d[i, j]
                        back[i, j] = (pi, pj)
        if cost[a, b] < best_cost:
            path = [(a, b)]
            while path[-1] != (0, 0):
                path.append(tuple(back[path[-1]]))
            best_cost, best_path = cost[a, b], (path[::-1], As, Bs)
    if best_path is None or not np.isfinite(best_cost):
        return None
    path, As, Bs = best_path
    quads = []
    for (i0, j0), (i1, j1) in zip(path[:-1], path[1:]):
        # A descending from i1 to i0, then B descending (in its own order) from j0 to j1
        quad = [int(As[i]) for i in range(i1, i0 - 1, -1)] + [int(Bs[j]) for j in range(j0, j1 + 1)]
        quads.append(quad)
    return quads


def join_lost_handles(
    Q: np.ndarray,
    P: np.ndarray,
    face: np.ndarray,
    loops: list,
    hole: np.ndarray,
    owner: np.ndarray,
    ref,
    spacing: float,
) -> tuple[np.ndarray, int]:
    """Join pairs of holes by tubes, as many per component as it loses handles.

    Parameters are those of :func:`handles_lost`, with ``P`` (q, 3) the quad
    vertices' reference positions. Only new holes (following no input boundary)
    of the same parity, at most ``TUBE_MAX_QUAD_EDGES`` apart, are joined, nearest
    first.

    Returns
    -------
    Q : (f', 4) int64
        The quads with the tubes appended.
    joined : int
        Tubes made.
    """
    lost = handles_lost(Q, face, loops, hole, owner, ref, spacing)
    if not lost:
        return Q, 0
    lab = ref.labels[np.asarray(face, np.int64)]
    e = np.sort(np.concatenate([Q[:, [0, 1]], Q[:, [1, 2]], Q[:, [2, 3]], Q[:, [3, 0]]]), axis=1)
    edges = set(map(tuple, np.unique(e, axis=0).tolist()))
    new: list[list[int]] = []
    joined = 0
    for c, n in lost.items():
        cand = [
            i
            for i, lp in enumerate(loops)
            if hole[i] and owner[i] < 0 and lab[lp[0]] == c and 3 <= lp.size <= TUBE_MAX_LOOP
        ]
        pairs = []
        for x in range(len(cand)):
            for y in range(x + 1, len(cand)):
                i, j = cand[x], cand[y]
                if (loops[i].size + loops[j].size) % 2:
                    continue
                dist = _loop_distance(P[loops[i]], P[loops[j]])
                if dist <= TUBE_MAX_QUAD_EDGES * spacing:
                    pairs.append((dist, i, j))
        done: set[int] = set()
        for _, i, j in sorted(pairs):
            if n == 0:
                break
            if i in done or j in done:
                continue
            if np.intersect1d(loops[i], loops[j]).size:
                continue  # loops touching at a vertex: no ring between them
            quads = tube_quads(loops[i], loops[j], P, edges)
            if quads is None or any(len(set(q)) < 4 for q in quads):
                continue
            new += quads
            for quad in quads:
                for k in range(4):
                    x, y = quad[k], quad[(k + 1) % 4]
                    edges.add((x, y) if x < y else (y, x))
            done.update((i, j))
            n -= 1
            joined += 1
    if not new:
        return Q, 0
    return np.concatenate([Q, np.array(new, np.int64)]), joined
