"""Tubes of quads grown down the thin parts a coarse map leaves uncovered.

A part thinner than the grid (a horn, a finger, a hoof at a few hundred quads) is
where a map folds: its squares are left out, the hole at its base would be closed
by a fan, and the part beyond stays uncovered. Instead, from such a hole's loop,
rings of vertices are grown down the part one quad edge apart: each ring is the
previous one moved towards the input still uncovered ahead and shaped to its
radius around that direction, then put on the surface by closest point; a strip of
quads joins consecutive rings, and the last ring is closed like any hole. Each
ring keeps its vertices and their order, so the quads of a strip are the loop's
edges carried down the part, and every vertex is embedded in the reference surface
like any other (it follows the part on every frame).
"""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

#: most rings grown from one hole
STUMP_MAX_RINGS = 64
#: uncovered input within this many quad edges beyond a ring's radius lies ahead of it
AHEAD_QUAD_EDGES = 4.0
#: a hole grows a tube only with at least this many uncovered input vertices ahead
MIN_AHEAD_VERTICES = 3
#: a part wider than this many quad edges (radius of the uncovered input around
#: the direction grown in) gets no tube
MAX_PART_RADIUS_QUAD_EDGES = 1.5
#: a ring narrower than this many quad edges (radius) is the last
MIN_RING_RADIUS_QUAD_EDGES = 0.2
#: a ring would be shaped narrower than this many quad edges: not made
COLLAPSED_RING_QUAD_EDGES = 0.05
#: a needle's end is looked for this many quad edges beyond the last ring
TIP_QUAD_EDGES = 8.0
#: a ring that moves less than this many quad edges is not made
MIN_STEP_QUAD_EDGES = 0.25
#: the direction grown in is at most about 70 degrees from the ring's normal (a
#: flap's flattened ring has a less certain one) ...
MIN_NORMAL_COSINE = 0.3
#: ... and at most 60 degrees from the previous direction
MIN_AXIS_COSINE = 0.5


def grow_stumps(
    V_ref: np.ndarray,
    F_ref: np.ndarray,
    labels: np.ndarray,
    P: np.ndarray,
    face: np.ndarray,
    loops: list,
    hole: np.ndarray,
    far: np.ndarray,
    spacing: float,
    max_radius: float = MAX_PART_RADIUS_QUAD_EDGES,
    aims: dict | None = None,
) -> tuple[list[list[int]], np.ndarray, np.ndarray, int, list]:
    """Tubes of quads from the holes that open onto uncovered input.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
        The reference mesh.
    labels : (m,) int
        Component of each reference triangle.
    P : (q, 3) float
        Reference positions of the quad vertices.
    face : (q,) int
        Reference triangle of each quad vertex.
    loops : list of (k,) int
        The quads' boundary loops (in the quads' orientation).
    hole : (l,) bool
        Which loops are holes to close (only those grow).
    far : (n,) bool
        Input vertices farther than a quad edge from the quads.
    spacing : float
        Quad edge length.
    max_radius : float
        Widest part a tube is grown down (its radius ahead, in quad edges).
    aims : dict, optional
        Loops (as the sorted tuple of their vertices) opened for one part
        (:func:`stump_openings`) -> an input vertex of that part: such a loop grows
        down that part only, whatever else lies uncovered ahead of it.

    Returns
    -------
    quads : list of 4-lists of int
        The strips' quads; vertex ids from ``q`` on refer to ``points``.
    points : (p, 3) float64
        New vertices, on the reference surface.
    like : (p,) int64
        A quad vertex on the same input component as each new vertex.
    grown : int
        Holes that grew a tube.
    tips : list of ((k,) int, (3,) float)
        Last rings with a needle beyond them, and the needle's end: the ring's fan
        is to be centred there.
    """
    V_ref = np.ascontiguousarray(V_ref, np.float64)
    F_ref = np.asarray(F_ref, np.int64)
    P = np.asarray(P, np.float64)
    face = np.asarray(face, np.int64)
    far = np.asarray(far, bool)
    quads: list[list[int]] = []
    tips: list[tuple[np.ndarray, np.ndarray]] = []
    points: list[np.ndarray] = []
    like: list[int] = []
    grown = 0
    if not far.any():
        return quads, np.zeros((0, 3)), np.zeros(0, np.int64), 0, []
    # the uncovered input in connected parts (along the input's edges): a hole that
    # opens onto two parts (a horse's hind legs under its rump) is no stump
    part = _uncovered_parts(F_ref, far)
    vertex_comp = np.full(V_ref.shape[0], -1, np.int64)
    vertex_comp[F_ref.reshape(-1)] = np.repeat(labels, 3)
    per_comp: dict[int, tuple] = {}
    claimed = np.zeros(V_ref.shape[0], bool)
    next_id = P.shape[0]
    for lp, is_hole in zip(loops, np.asarray(hole, bool).tolist()):
        if not is_hole or lp.size < 4:
            continue
        c = int(labels[face[lp[0]]])
        if c not in per_comp:
            ids = np.nonzero(far & (vertex_comp == c))[0]
            Fc = np.ascontiguousarray(F_ref[labels == c])
            surface = igl.AABB()  # one closest-point tree per component, for every ring
            surface.init(V_ref, Fc)
            per_comp[c] = (ids, cKDTree(V_ref[ids]) if ids.size else None, (surface, Fc))
        ids, tree, (surface, Fc) = per_comp[c]
        if tree is None:
            continue
        aim = (aims or {}).get(tuple(sorted(lp.tolist())))
        aim_part = int(part[aim]) if aim is not None and far[aim] else None
        ring = P[lp]
        ring_ids = np.asarray(lp, np.int64)
        axis_prev = None
        made = 0
        for _ in range(STUMP_MAX_RINGS):
            centre = ring.mean(axis=0)
            radius = float(np.linalg.norm(ring - centre, axis=1).max())
            near = np.asarray(tree.query_ball_point(centre, radius + AHEAD_QUAD_EDGES * spacing), np.int64)
            near = near[~claimed[ids[near]]]
            ahead_ids = ids[near]
            if axis_prev is not None and near.size:
                ahead_ids = ahead_ids[(V_ref[ahead_ids] - centre) @ axis_prev > 0.0]
            if aim_part is not None:
                ahead_ids = ahead_ids[part[ahead_ids] == aim_part]
            X = V_ref[ahead_ids]
            if X.shape[0] < MIN_AHEAD_VERTICES:
                break
            labels_ahead, counts = np.unique(part[ahead_ids], return_counts=True)
            if axis_prev is None and (counts >= MIN_AHEAD_VERTICES).sum() > 1:
                break
            X = X[part[ahead_ids] == labels_ahead[np.argmax(counts)]]
            target = X.mean(axis=0)
            axis = target - centre
            dist = float(np.linalg.norm(axis))
            if dist < MIN_STEP_QUAD_EDGES * spacing:
                break
            axis /= dist
            # a stump's uncovered part lies beyond its ring, not across it (the
            # middle of a wide flat hole is uncovered too, but in the ring's plane)
            normal = np.cross(ring - centre, np.roll(ring, -1, axis=0) - centre).sum(axis=0)
            normal /= max(float(np.linalg.norm(normal)), 1e-300)
            if abs(float(axis @ normal)) < MIN_NORMAL_COSINE:
                break
            if axis_prev is not None and float(axis @ axis_prev) < MIN_AXIS_COSINE:
                break
            step = min(spacing, dist)
            # the part's radius ahead: the uncovered input's distance from the axis
            rel = X - target
            perp = rel - np.outer(rel @ axis, axis)
            r_ahead = float(np.percentile(np.linalg.norm(perp, axis=1), 90.0))
            if r_ahead > max_radius * spacing:
                break  # a part that wide is for a map to cover, not a tube
            if min(r_ahead, radius) < COLLAPSED_RING_QUAD_EDGES * spacing:
                break  # a ring of one point: its quads would have no area
            moved = ring + step * axis
            off = moved - (centre + step * axis)
            off -= np.outer(off @ axis, axis)
            norm = np.linalg.norm(off, axis=1, keepdims=True)
            shaped = centre + step * axis + off / np.maximum(norm, 1e-300) * min(r_ahead, radius)
            _, _, new = surface.squared_distance(V_ref, Fc, np.ascontiguousarray(shaped))
            new = np.asarray(new, np.float64)
            if np.linalg.norm(new.mean(axis=0) - centre) < MIN_STEP_QUAD_EDGES * spacing:
                break
            new_ids = np.arange(next_id, next_id + new.shape[0], dtype=np.int64)
            next_id += new.shape[0]
            k = ring_ids.size
            for i in range(k):
                j = (i + 1) % k
                quads.append([int(ring_ids[j]), int(ring_ids[i]), int(new_ids[i]), int(new_ids[j])])
            points.append(new)
            like += [int(lp[0])] * new.shape[0]
            # the input the new ring passes is covered now
            new_centre = new.mean(axis=0)
            new_radius = float(np.linalg.norm(new - new_centre, axis=1).max())
            done = tree.query_ball_point(new_centre, new_radius + 0.5 * spacing)
            claimed[ids[np.asarray(done, np.int64)]] = True
            ring, ring_ids, axis_prev = new, new_ids, axis
            made += 1
            if new_radius < MIN_RING_RADIUS_QUAD_EDGES * spacing:
                break
        if made and axis_prev is not None:
            # a needle beyond the last ring (a horn's tip, thinner than a fifth of a
            # quad edge): the ring's fan takes its centre at the needle's end
            centre = ring.mean(axis=0)
            radius = float(np.linalg.norm(ring - centre, axis=1).max())
            near = np.asarray(tree.query_ball_point(centre, TIP_QUAD_EDGES * spacing), np.int64)
            X = V_ref[ids[near[~claimed[ids[near]]]]]
            if X.size:
                along = (X - centre) @ axis_prev
                perp = np.linalg.norm(X - centre - np.outer(along, axis_prev), axis=1)
                ok = (along > 0.0) & (perp <= max(radius, 0.5 * spacing) + 0.25 * along)
                if ok.any() and along[ok].max() > 0.5 * spacing:
                    tips.append((ring_ids.copy(), X[ok][np.argmax(along[ok])]))
        grown += int(made > 0)
    if not points:
        return quads, np.zeros((0, 3)), np.zeros(0, np.int64), 0, []
    return quads, np.concatenate(points), np.asarray(like, np.int64), grown, tips


def stump_openings(
    V_ref: np.ndarray,
    F_ref: np.ndarray,
    labels: np.ndarray,
    Q: np.ndarray,
    P: np.ndarray,
    face: np.ndarray,
    far: np.ndarray,
    spacing: float,
) -> tuple[np.ndarray, dict]:
    """Quads to take out so that a tube can grow down each thin part the quads pass by.

    A part thinner than the grid that the map did not fold on (a tusk, a tail at a
    few hundred quads) is not at a hole: the quads cross its base and leave it
    uncovered, so no tube grows. Taking out the fan of quads around the quad vertex
    nearest each uncovered part's base (where it meets the covered input) makes that
    hole, which :func:`grow_stumps` then grows from.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
        The reference mesh.
    labels : (m,) int
        Component of each reference triangle.
    Q : (f, 4) int
        Quads (no holes but the input's).
    P : (q, 3) float
        Reference positions of the quad vertices.
    face : (q,) int
        Reference triangle of each quad vertex.
    far : (n,) bool
        Input vertices farther than a quad edge from the quads.
    spacing : float
        Quad edge length.

    Returns
    -------
    opening : (f,) bool
        The quads to take out (none when no part has a base to open at).
    aims : dict
        For :func:`grow_stumps`: each opened fan's outer loop (the sorted tuple of its
        vertices) -> the input vertex of its part farthest from the base.
    """
    from .check import quad_boundary_vertices

    F_ref = np.asarray(F_ref, np.int64)
    Q = np.asarray(Q, np.int64)
    out = np.zeros(Q.shape[0], bool)
    aims: dict[tuple, int] = {}
    far = np.asarray(far, bool)
    if not far.any() or Q.size == 0:
        return out, aims
    n = V_ref.shape[0]
    part = _uncovered_parts(F_ref, far)
    # the base: uncovered vertices with an edge to covered ones
    E = np.concatenate([F_ref[:, [0, 1]], F_ref[:, [1, 2]], F_ref[:, [2, 0]]])
    rim = E[far[E[:, 0]] != far[E[:, 1]]]
    base = np.zeros(n, bool)
    base[np.where(far[rim[:, 0]], rim[:, 0], rim[:, 1])] = True
    vertex_comp = np.full(n, -1, np.int64)
    vertex_comp[F_ref.reshape(-1)] = np.repeat(np.asarray(labels), 3)
    used = np.zeros(P.shape[0], bool)
    used[Q.reshape(-1)] = True
    free = used & ~quad_boundary_vertices(Q, P.shape[0])
    quad_comp = np.asarray(labels)[np.asarray(face, np.int64)]
    trees: dict[int, tuple] = {}
    for p in np.unique(part[far]).tolist():
        members = np.nonzero(far & (part == p))[0]
        at = members[base[members]]
        if members.size < MIN_AHEAD_VERTICES or at.size == 0:
            continue
        c = int(vertex_comp[members[0]])
        if c not in trees:
            ids = np.nonzero(free & (quad_comp == c))[0]
            trees[c] = (ids, cKDTree(P[ids]) if ids.size else None)
        ids, tree = trees[c]
        if tree is None:
            continue
        foot = V_ref[at].mean(axis=0)
        _, j = tree.query(foot)
        centre = int(ids[int(j)])
        fan = (Q == centre).any(axis=1)
        if (fan & out).any():
            continue  # one fan per vertex: the part nearer the first is grown from it
        out |= fan
        ring = np.setdiff1d(Q[fan].reshape(-1), [centre])
        aims[tuple(ring.tolist())] = int(members[np.argmax(np.linalg.norm(V_ref[members] - foot, axis=1))])
    return out, aims


def _uncovered_parts(F_ref: np.ndarray, far: np.ndarray) -> np.ndarray:
    """(n,) int: the connected part (along the input's edges) of each uncovered input
    vertex ``far`` (n,) bool; covered vertices get parts of their own."""
    E = np.concatenate([F_ref[:, [0, 1]], F_ref[:, [1, 2]], F_ref[:, [2, 0]]])
    E = E[far[E[:, 0]] & far[E[:, 1]]]
    n = far.size
    _, part = connected_components(sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)), directed=False)
    return part
