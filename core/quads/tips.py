"""Quad vertices put on the surface's tips.

How far the input lies from the quad mesh (the Hausdorff distance) is set by a few
input vertices: sharp tips (ears, hooves, fingertips, the nose) that the quads cut
across, whatever their size elsewhere. A quad vertex on the tip itself removes that
error. Greedily, the input vertex farthest from the quads (largest over a sample of
frames, from the quads around it: :func:`~core.quads.nearby.farthest_over_frames`)
takes the nearest free quad vertex (of the ``CANDIDATES`` nearest) for which

- that quad vertex is within ``SNAP_REACH`` quad edges of it on the reference, plus
  the tip's distance from the quads (a spike taller than the reach is cut across
  the farthest), and no more than ``APART_RATIO`` times that on every sampled frame
  (the same part of the surface, not a part that touches it on one pose),
- no quad around it gets a scaled Jacobian below ``min(MIN_JACOBIAN, its current
  value)`` on any sampled frame, and
- no input vertex around it ends farther from the quads than before, unless by less
  than ``RISE_FRACTION`` of the tip's distance (measured on the quads around the
  moved vertex, before and after).

Where every candidate would fold a quad on the tip itself (a needle narrower than
the quads around it), a point lower on the tip is tried instead: on the tip's edge
towards the candidate, ``TIP_FALLBACK_FRACTIONS`` of the way down.

It stops when the farthest input vertex left is within ``TIP_TOLERANCE`` quad edges
or ``TIP_FRACTION`` of the farthest distance before (each snap distorts the quads
around it a little; vertices closer than that set no distance that counts), after
a number of snaps proportional to the quad count, or after ten times as many tries.
Vertices the caller fixes stay where they are, and those on the quad mesh's
boundary move only onto the input's open boundary (where squares left out at a
zig-zag outline leave a corner of the input uncovered), so the boundary stays on
the boundary. The snapped ones are returned so that later steps (the optimisation
over the animation) keep them.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..geometry import (
    EdgeTopology,
    carry_all,
    edge_topology,
    face_components,
    vertex_face_incidence,
)
from ..progress import Progress, as_progress
from .check import quad_boundary_vertices
from .nearby import distances_to_quads, farthest_over_frames
from .optimize import _min_jacobians

#: farthest a quad vertex may be from the tip it is moved to, in quad edges, beyond
#: the tip's distance from the quads
SNAP_REACH = 1.25
#: nor those closer than this fraction of the farthest input vertex's distance
TIP_FRACTION = 0.6
#: a quad vertex farther than this times its reference distance from the tip on some
#: frame lies on another part of the surface
APART_RATIO = 2.0
#: a snap may leave a vertex around the tip farther than before, up to this
#: fraction of the tip's distance
RISE_FRACTION = 0.8
#: nearest quad vertices tried per tip
CANDIDATES = 3
#: input vertices closer than this to the quads (in quad edges) are left alone: the
#: sagitta of a quad edge on a radius of half a quad edge, so only features sharper
#: than the grid can follow count as tips
TIP_TOLERANCE = 0.25
#: a snap may not bring a quad's scaled Jacobian below this on any frame
MIN_JACOBIAN = 0.05
#: most snaps, as a fraction of the quad vertices (and at least MIN_SNAPS)
MAX_SNAP_FRACTION = 0.01
MIN_SNAPS = 20
#: where every quad vertex near a tip would fold a quad on it, a point this far down
#: the tip's edge (as a fraction of the edge) is tried instead
TIP_FALLBACK_FRACTIONS = (0.25, 0.5)


def snap_to_tips(
    V_ref: np.ndarray,
    F: np.ndarray,
    frames: np.ndarray,
    Q: np.ndarray,
    face: np.ndarray,
    bary: np.ndarray,
    spacing: float,
    fixed: np.ndarray | None = None,
    progress: Progress | None = None,
    topo: EdgeTopology | None = None,
    components: np.ndarray | None = None,
    cover: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Move quad vertices onto the input's tips (see the module docstring).

    Parameters
    ----------
    V_ref : (n, 3) float
    F : (m, 3) int
        The reference mesh.
    frames : (k, n, 3) float
        Vertex positions of the frames measured on (a sample; the reference among them).
    Q : (f, 4) int
    face : (q,) int
    bary : (q, 3) float
        The quads and their vertices' embedding in the reference mesh.
    spacing : float
        Quad edge length.
    fixed : (q,) bool, optional
        Quad vertices that must not move (the quad mesh's boundary is added).
    progress : Progress, optional
        Checked for cancelling between tips.
    topo : EdgeTopology, optional
        Of ``F`` (computed when not given), for the input's open boundary.
    components : (m,) int, optional
        The component of each face of ``F`` (computed when not given): a tip is
        given a quad vertex of its own component only.
    cover : float, optional
        Also go on to the input vertices farther than this many quad edges, however
        much closer than the farthest (to cover the input: after the farthest needle
        is snapped, another farther than a quad edge is no longer within
        ``TIP_FRACTION`` of it).

    Returns
    -------
    face : (q,) int64
    bary : (q, 3) float64
        The new embedding (inputs unchanged).
    snapped : (q,) bool
    report : dict
        ``snapped`` (``on_boundary`` of them on the quad mesh's boundary), ``tried``,
        ``refused`` (tries by reason: ``apart`` on some frame, a quad's ``jacobian``,
        another vertex left ``farther``), ``farthest_before`` /
        ``farthest_after`` (largest input-vertex distance to the quads over the frames,
        in quad edges; after: measured again only within reach of the snaps, where the
        quads moved), ``seconds``.
    """
    t0 = time.perf_counter()
    prog = as_progress(progress)
    F = np.asarray(F, np.int64)
    Q = np.asarray(Q, np.int64)
    frames = np.asarray(frames, np.float64)
    face = np.asarray(face, np.int64).copy()
    bary = np.asarray(bary, np.float64).copy()
    nq = face.size
    report: dict = dict(snapped=0, tried=0, on_boundary=0, farthest_before=0.0, farthest_after=0.0, seconds=0.0)
    refused = dict(apart=0, jacobian=0, farther=0)
    if Q.size == 0 or nq == 0 or spacing <= 0:
        return face, bary, np.zeros(nq, bool), report
    frozen = np.zeros(nq, bool) if fixed is None else np.asarray(fixed, bool).copy()
    on_rim = quad_boundary_vertices(Q, nq)
    topo = edge_topology(F) if topo is None else topo
    comp = face_components(F, topo)[1] if components is None else np.asarray(components)
    input_rim = np.zeros(V_ref.shape[0], bool)
    input_rim[topo.edges[topo.edge_count == 1].reshape(-1)] = True
    rim_edges = set(map(frozenset, topo.edges[topo.edge_count == 1].tolist()))
    # quads around each quad vertex, and the patch of quads sharing a vertex with them
    vq = sp.csr_matrix((np.ones(Q.size), (Q.reshape(-1), np.repeat(np.arange(Q.shape[0]), 4))), shape=(nq, Q.shape[0]))
    unused = np.diff(vq.indptr) == 0
    P = carry_all(frames, F, face, bary)  # (k, q, 3)
    d = farthest_over_frames(frames, P, Q)
    report["farthest_before"] = float(d.max() / spacing)
    v_face = vertex_face_incidence(F, V_ref.shape[0])
    snapped = np.zeros(nq, bool)
    limit = max(MIN_SNAPS, int(MAX_SNAP_FRACTION * nq))
    in_tree = cKDTree(V_ref)
    order = np.argsort(-d)
    first = d.copy()
    touched = np.zeros(V_ref.shape[0], bool)
    # only the tips: vertices much closer than the farthest set no distance that counts
    floor = TIP_FRACTION * float(d.max())
    if cover is not None:
        floor = min(floor, cover * spacing)
    floor = max(TIP_TOLERANCE * spacing, floor)
    for v in order.tolist():
        if first[v] <= floor or report["snapped"] >= limit or report["tried"] >= 10 * limit:
            break
        if d[v] <= floor:  # brought close by an earlier snap
            continue
        prog.check()
        if v_face[v].indices.size == 0:
            continue
        # the nearest quad vertices that may move, on the reference, within reach, on
        # the tip's component (a fin or an eye beside the surface is another's tip)
        dq = np.linalg.norm(P[0] - V_ref[v], axis=1)
        dq[frozen | snapped | unused | (comp[face] != comp[v_face[v].indices[0]])] = np.inf
        if not input_rim[v]:
            dq[on_rim] = np.inf
        near_q = np.argsort(dq)[:CANDIDATES]
        reach = SNAP_REACH * spacing + d[v]
        near_q = near_q[dq[near_q] <= reach]
        if near_q.size == 0:
            continue
        report["tried"] += 1
        # every input vertex whose distance the moved quads can change
        near = np.array(in_tree.query_ball_point(V_ref[v], reach + 2.0 * spacing), np.int64)
        X_near = frames[:, near]
        # the tip itself first; where every candidate would fold a quad there, a point
        # lower on the tip: on the tip's edge towards the candidate, a quarter and
        # then half of the way down
        ring_v = np.unique(F[v_face[v].indices])
        ring_v = ring_v[ring_v != v]
        if input_rim[v]:  # along the open boundary only, so that the boundary stays on it
            ring_v = ring_v[[frozenset((v, int(u))) in rim_edges for u in ring_v.tolist()]]
        chosen, after, f, new_b = None, np.zeros(0), -1, np.zeros(3)
        for down in (0.0,) + TIP_FALLBACK_FRACTIONS:
            if down > 0.0 and ring_v.size == 0:
                break
            chosen, after, folds, f, new_b = _first_snap(
                v, down, ring_v, near_q, dq, P, frames, F, v_face, Q, vq, X_near, d[v], spacing, refused
            )
            if chosen is not None or not folds:
                break
        if chosen is None:
            continue
        c = chosen
        face[c], bary[c] = f, new_b
        snapped[c] = True
        report["snapped"] += 1
        d[near] = np.minimum(d[near], after)  # for the order of the next candidates only
        touched[near] = True
    if report["snapped"]:
        # only the input vertices around a snap can have moved away from or towards
        # the quads; the others keep their distance
        d = first.copy()
        sel = np.nonzero(touched)[0]
        d[sel] = farthest_over_frames(frames[:, sel], P, Q)
    report["farthest_after"] = float(d.max() / spacing)
    report["refused"] = refused
    report["seconds"] = time.perf_counter() - t0
    report["on_boundary"] = int((snapped & on_rim).sum())
    return face, bary, snapped, report


def _first_snap(
    v: int,
    down: float,
    ring_v: np.ndarray,
    candidates: np.ndarray,
    dq: np.ndarray,
    P: np.ndarray,
    frames: np.ndarray,
    F: np.ndarray,
    v_face: sp.csr_matrix,
    Q: np.ndarray,
    vq: sp.csr_matrix,
    X_near: np.ndarray,
    tip_distance: float,
    spacing: float,
    refused: dict,
) -> tuple[int | None, np.ndarray, bool, int, np.ndarray]:
    """The first of ``candidates`` (quad vertices) that may move onto tip ``v`` (input
    vertex), or ``down`` of the way from it along its edge to the one of its
    neighbours ``ring_v`` nearest the candidate (see the module docstring); moved
    there in ``P`` (k, q, 3).

    Returns the candidate (None when every one is refused); the distances (p,) of
    the input vertices around the tip (their positions ``X_near`` (k, p, 3) on the
    frames) from the quads around it after the move; whether every refusal was a
    quad folding (a point lower on the tip may do); and the point's triangle and
    barycentric coordinates (3,). ``refused`` counts the refusals by reason.
    """
    folds_only = True
    for c in candidates.tolist():
        u = v
        if down > 0.0:
            u = int(ring_v[np.argmin(np.linalg.norm(frames[0, ring_v] - P[0, c], axis=1))])
        target = (1.0 - down) * frames[:, v] + down * frames[:, u]  # (k, 3): linear on the edge
        # the same part of the surface on every frame, not one that touches it on one pose
        apart = np.linalg.norm(P[:, c] - target, axis=1)
        if (apart > np.maximum(APART_RATIO * dq[c], TIP_TOLERANCE * spacing)).any():
            refused["apart"] += 1
            folds_only = False
            continue
        ring = vq[c].indices  # never empty: vertices no quad uses are no candidates
        # moved in place and put back when refused (a copy of P per try costs
        # more than the tests at tens of thousands of quads)
        old = P[:, c].copy()
        sj_old = _min_jacobians(P, Q[ring])
        P[:, c] = target
        sj_new = _min_jacobians(P, Q[ring])
        if (sj_new < np.minimum(sj_old, MIN_JACOBIAN)).any():
            P[:, c] = old
            refused["jacobian"] += 1
            continue
        # the input vertices around, against the patch of quads after and before
        patch = Q[np.unique(vq[np.unique(Q[ring])].indices)]
        after = distances_to_quads(X_near, P, patch)
        P[:, c] = old
        before = distances_to_quads(X_near, P, patch)
        # no vertex around may end farther than it was, unless it stays well
        # below this tip's distance (the farthest then still decreases)
        if (after > np.maximum(before, RISE_FRACTION * tip_distance) + 1e-12 * spacing).any():
            refused["farther"] += 1
            folds_only = False
            continue
        P[:, c] = target
        # a triangle holding the edge (v, u), or any of v's when the point is v
        faces_v = v_face[v].indices
        f = int(faces_v[0])
        if u != v:
            f = int(next(t for t in faces_v.tolist() if u in F[t]))
        b = np.zeros(3)
        b[int(np.nonzero(F[f] == v)[0][0])] = 1.0 - down
        if u != v:
            b[int(np.nonzero(F[f] == u)[0][0])] = down
        return c, after, False, f, b
    return None, np.zeros(0), folds_only, -1, np.zeros(3)
