"""Validity of a quad mesh against the triangle mesh it was built on.

A quad mesh is *valid* for its input when it is made of proper quads (four distinct
vertices), edge- and vertex-manifold and consistently oriented, when it has no hole
that the input does not have, when every input boundary loop longer than a few quad
edges stays exactly one boundary loop, and when its Euler characteristic is the
input's (for the components it covers), allowing for input holes smaller than a few
quads, which the quads may close, and when the quads cover the input (no region of a
quad's area farther than a quad edge from them: no squares left out). :func:`check_quad_mesh` measures each condition
independently of how the quads were made; the sweep benchmark and the robustness
tests judge every run by it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..geometry import (
    boundary_loops,
    edge_topology,
    face_areas,
    face_components,
    point_mesh_distances,
    quads_to_triangles,
)

#: input holes shorter than this many quad edges around are closed by the hole filling
SMALL_LOOP_QUAD_EDGES = 4.0
#: input boundary loops at least this many quad edges long must stay one boundary loop;
#: shorter ones are not aligned with grid lines (see the map's boundary alignment) and
#: the quads may cover them
KEPT_LOOP_QUAD_EDGES = 8.0
#: a quad boundary vertex farther than this many quad edges from every input
#: boundary lies on a new hole
BOUNDARY_DISTANCE_QUAD_EDGES = 1.5
#: a component of at least this many quads' area must get quads
MIN_COMPONENT_QUADS = 4.0
#: input surface farther than this many quad edges from every quad is uncovered ...
UNCOVERED_DISTANCE_QUAD_EDGES = 1.0
#: ... and at least this many quads' area of it is a problem (squares left out)
UNCOVERED_QUADS = 1.0


def uncovered_area(
    V_ref: np.ndarray,
    F_ref: np.ndarray,
    Q: np.ndarray,
    Vq: np.ndarray,
    distance: float,
    faces: np.ndarray | None = None,
) -> float:
    """Area of the triangle mesh farther than ``distance`` from the quads.

    Measured on points spread over every triangle (about eight per ``distance``
    squared, at least one: the centroid; at most 200,000 in all), each standing for
    its share of its triangle's area.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
    Q : (f, 4) int
    Vq : (q, 3) float
    distance : float
    faces : (m,) bool, optional
        Only these triangles (the components the quads cover).
    """
    F_ref = np.asarray(F_ref, np.int64)
    area = face_areas(V_ref, F_ref)
    sel = np.ones(F_ref.shape[0], bool) if faces is None else np.asarray(faces, bool)
    if Q.size == 0 or not sel.any():
        return float(area[sel].sum())
    idx = np.nonzero(sel)[0]
    per = 8.0 * area[idx] / max(distance * distance, 1e-300)
    per *= min(1.0, 200000.0 / max(per.sum(), 1.0))
    # barycentric points of a triangular lattice of r rows: r (r + 1) / 2 points
    rows = np.clip(np.ceil((np.sqrt(8.0 * per + 1.0) - 1.0) / 2.0), 1, 40).astype(np.int64)
    pts, wts = [], []
    for r in np.unique(rows).tolist():
        t = idx[rows == r]
        ij = np.array([(i, j) for i in range(r) for j in range(r - i)], float)
        b = np.stack([(ij[:, 0] + 1.0 / 3.0) / r, (ij[:, 1] + 1.0 / 3.0) / r], 1)
        b = np.concatenate([1.0 - b.sum(1, keepdims=True), b], 1)  # (p, 3)
        P = np.einsum("pi,tij->tpj", b, V_ref[F_ref[t]]).reshape(-1, 3)
        pts.append(P)
        wts.append(np.repeat(area[t] / b.shape[0], b.shape[0]))
    P = np.concatenate(pts)
    w = np.concatenate(wts)
    return float(w[farther_than(P, Vq, Q, distance)].sum())


def farther_than(P: np.ndarray, Vq: np.ndarray, Q: np.ndarray, distance: float) -> np.ndarray:
    """(p,) bool: which points P (p, 3) lie farther than ``distance`` from the quads
    (Q (f, 4) on Vq (q, 3), f >= 1).

    A point within ``distance`` of a quad vertex is within it of the quads: only the
    others (a few, mostly) need the distance to the quads' triangles."""
    P = np.asarray(P, np.float64)
    used = np.unique(np.asarray(Q, np.int64))
    near, _ = cKDTree(np.asarray(Vq, np.float64)[used]).query(P, distance_upper_bound=distance)
    out = np.zeros(P.shape[0], bool)
    rest = np.nonzero(~(near <= distance))[0]
    if rest.size:
        out[rest] = point_mesh_distances(P[rest], Vq, quads_to_triangles(Q)) > distance
    return out


def _edge_keys(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directed half-edges (4f, 2), their undirected keys (4f,) and the edge count per key."""
    he = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
    n = int(Q.max()) + 1 if Q.size else 1
    key = np.minimum(he[:, 0], he[:, 1]) * n + np.maximum(he[:, 0], he[:, 1])
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return he, key, cnt[inv]


def quad_boundary_vertices(Q: np.ndarray, n_vertices: int) -> np.ndarray:
    """(n_vertices,) bool: the vertices of quads ``Q`` (f, 4) on an edge of one quad only."""
    out = np.zeros(n_vertices, bool)
    if Q.size:
        he, _, count = _edge_keys(np.asarray(Q, np.int64))
        out[he[count == 1].reshape(-1)] = True
    return out


def quad_boundary_loops(Q: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a quad mesh, each an ordered (k,) int64 array of vertices.

    Loops follow the quads' orientation. At a vertex where several loops meet
    (a pinch), the half-edges are paired in the order they were met, so each loop
    is still a closed cycle of boundary edges.
    """
    Q = np.asarray(Q, dtype=np.int64)
    if Q.size == 0:
        return []
    he, _, count = _edge_keys(Q)
    bnd = he[count == 1]
    out: dict[int, list[int]] = {}
    for s, d in bnd.tolist():
        out.setdefault(s, []).append(d)
    loops = []
    for s0 in list(out):
        while out.get(s0):
            loop = [s0]
            v = out[s0].pop()
            steps = 0
            while v != s0 and out.get(v) and steps <= bnd.shape[0]:
                loop.append(v)
                v = out[v].pop()
                steps += 1
            loops.append(np.array(loop, np.int64))
    return loops


def corner_fans(Q: np.ndarray) -> np.ndarray:
    """Fan label (f, 4) of every quad corner: corners at one vertex share a label
    when their quads are joined around it through shared edges."""
    Q = np.asarray(Q, dtype=np.int64)
    f = Q.shape[0]
    corner = np.arange(4 * f).reshape(f, 4)
    v = Q.reshape(-1)
    nxt = np.roll(Q, -1, axis=1).reshape(-1)
    prv = np.roll(Q, 1, axis=1).reshape(-1)
    # corner (v, next) and the corner at v of the quad across edge (v, next) share it:
    # that quad runs the edge next -> v, so its corner at v has prev == next
    n = int(Q.max()) + 1
    k_out = v * n + nxt
    k_in = v * n + prv
    order = np.argsort(k_in, kind="stable")
    pos = np.searchsorted(k_in[order], k_out)
    pos = np.minimum(pos, order.size - 1)
    hit = k_in[order[pos]] == k_out
    a = corner.reshape(-1)[hit]
    b = order[pos[hit]]
    g = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(4 * f, 4 * f))
    _, lab = connected_components(g, directed=False)
    return lab.reshape(f, 4)


def non_manifold_vertices(Q: np.ndarray) -> np.ndarray:
    """Vertices (k,) whose quads form more than one fan (joined through shared edges)."""
    Q = np.asarray(Q, dtype=np.int64)
    if Q.size == 0:
        return np.zeros(0, np.int64)
    n = int(Q.max()) + 1
    fans = np.unique(np.stack([Q.reshape(-1), corner_fans(Q).reshape(-1)], 1), axis=0)
    per_vertex = np.bincount(fans[:, 0], minlength=n)
    return np.nonzero(per_vertex > 1)[0].astype(np.int64)


def _loop_perimeter(V: np.ndarray, loop: np.ndarray) -> float:
    return float(np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1).sum())


@dataclass(frozen=True)
class ReferenceTopology:
    """What the checks need of the reference triangle mesh, computed once.

    Attributes
    ----------
    loops : list of (k,) int64
        Boundary loops.
    perimeter : (l,) float64
        Their lengths.
    loop_component : (l,) int64
    labels : (m,) int64
        Component of each face.
    euler : (c,) int64
        Euler characteristic of each component.
    area : (c,) float64
        Area of each component.
    """

    loops: list
    perimeter: np.ndarray
    loop_component: np.ndarray
    labels: np.ndarray
    euler: np.ndarray
    area: np.ndarray


def reference_topology(V_ref: np.ndarray, F_ref: np.ndarray, topo=None) -> ReferenceTopology:
    """:class:`ReferenceTopology` of a triangle mesh (``topo``: its edge topology, if known)."""
    F_ref = np.asarray(F_ref, np.int64)
    topo = topo or edge_topology(F_ref)
    loops = boundary_loops(F_ref, topo)
    per = np.array([_loop_perimeter(V_ref, lp) for lp in loops], float)
    ncomp, lab = face_components(F_ref, topo)
    lab_v = np.full(V_ref.shape[0], -1, np.int64)
    lab_v[F_ref.reshape(-1)] = np.repeat(lab, 3)
    ef = topo.edge_faces
    lab_e = lab[np.where(ef[:, 0] >= 0, ef[:, 0], ef[:, 1])]
    euler = (
        np.bincount(lab_v[lab_v >= 0], minlength=ncomp)
        - np.bincount(lab_e, minlength=ncomp)
        + np.bincount(lab, minlength=ncomp)
    )
    loop_comp = np.array([lab_v[lp[0]] for lp in loops], np.int64)
    return ReferenceTopology(
        loops,
        per,
        loop_comp,
        lab,
        euler.astype(np.int64),
        np.bincount(lab, weights=face_areas(V_ref, F_ref), minlength=ncomp),
    )


#: most points :func:`boundary_samples` puts on one edge
MAX_EDGE_SAMPLES = 1000


def boundary_samples(V: np.ndarray, loops: list[np.ndarray], step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along closed vertex loops, at most ``step`` apart on every edge (and at
    most ``MAX_EDGE_SAMPLES`` on one: a map at an absurd scale, made on flat faces,
    asked for 10^14 points on one edge).

    Parameters
    ----------
    V : (n, 3) float
    loops : list of (k,) int
    step : float

    Returns
    -------
    points : (p, 3) float64
    labels : (p,) int64
        Index of the loop each point lies on.
    """
    pts: list[np.ndarray] = [np.zeros((0, 3))]
    labs: list[np.ndarray] = [np.zeros(0, np.int64)]
    for i, lp in enumerate(loops):
        a, b = V[lp], V[np.roll(lp, -1)]
        k = np.clip(np.ceil(np.linalg.norm(b - a, axis=1) / step), 1, MAX_EDGE_SAMPLES).astype(int)
        t = np.concatenate([np.arange(kk) / kk for kk in k.tolist()])
        rep = np.repeat(np.arange(lp.size), k)
        pts.append(a[rep] + t[:, None] * (b - a)[rep])
        labs.append(np.full(rep.size, i, np.int64))
    return np.concatenate(pts), np.concatenate(labs)


def classify_quad_loops(
    V_ref: np.ndarray,
    F_ref: np.ndarray,
    Vq: np.ndarray,
    loops: list[np.ndarray],
    spacing: float,
    ref: ReferenceTopology | None = None,
    component: np.ndarray | None = None,
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Which input boundary loop each quad boundary loop follows.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
        The reference triangle mesh.
    Vq : (q, 3) float
        Quad vertex positions on the reference frame.
    loops : list of (k,) int
        Quad boundary loops (:func:`quad_boundary_loops`).
    spacing : float
        Quad edge length.
    ref : ReferenceTopology, optional
        Of ``V_ref, F_ref`` (computed when not given).
    component : (q,) int, optional
        Input component of each quad vertex: a loop then follows only the loops of
        its own component (an eye's socket is not the eyeball's boundary).

    Returns
    -------
    owner : (len(loops),) int64
        Index of the input loop each quad loop follows (by the majority of its
        vertices within ``BOUNDARY_DISTANCE_QUAD_EDGES`` quad edges), -1 for a new hole.
    input_loops : list of (k,) int64
        The input's boundary loops.
    input_perimeter : (len(input_loops),) float
    """
    ref = ref or reference_topology(V_ref, F_ref)
    in_loops, per = ref.loops, ref.perimeter
    owner = np.full(len(loops), -1, np.int64)
    if not in_loops or not loops:
        return owner, in_loops, per
    # points along every input boundary edge, a quarter quad edge apart
    pts, lab = boundary_samples(V_ref, in_loops, 0.25 * spacing)
    trees: dict[int, tuple] = {}

    def tree_of(c: int):  # the samples of the loops of input component c (-1: all)
        if c not in trees:
            keep = np.ones(lab.size, bool) if c < 0 else ref.loop_component[lab] == c
            trees[c] = (cKDTree(pts[keep]) if keep.any() else None, lab[keep])
        return trees[c]

    for j, lp in enumerate(loops):
        c = -1 if component is None else int(np.bincount(np.asarray(component)[lp]).argmax())
        tree, lab_c = tree_of(c)
        if tree is None:
            continue
        d, idx = tree.query(Vq[lp])
        near = d <= BOUNDARY_DISTANCE_QUAD_EDGES * spacing
        if near.mean() >= 0.5:
            owner[j] = int(np.bincount(lab_c[idx[near]]).argmax())
    return owner, in_loops, per


def check_quad_mesh(
    V_ref: np.ndarray,
    F_ref: np.ndarray,
    Q: np.ndarray,
    Vq: np.ndarray,
    face: np.ndarray,
    spacing: float,
    flipped: int = 0,
    ref: ReferenceTopology | None = None,
) -> dict:
    """Measure every validity condition of a quad mesh built on a triangle mesh.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
        The reference triangle mesh.
    Q : (f, 4) int
        Quads.
    Vq : (q, 3) float
        Quad vertex positions on the reference frame.
    face : (q,) int
        Reference triangle of each quad vertex.
    spacing : float
        Target quad edge length (sets which input holes count as small).
    flipped : int
        Folded UV triangles of the map the quads came from.
    ref : ReferenceTopology, optional
        Of ``V_ref, F_ref`` (computed when not given).

    Returns
    -------
    dict
        ``valid`` (bool), ``problems`` (list of str, empty when valid) and the
        figures: ``quads``, ``non_quads``, ``non_manifold_edges``,
        ``inconsistent_edges``, ``non_manifold_vertices``, ``new_holes``,
        ``split_boundaries``, ``lost_boundaries``, ``closed_small_holes``,
        ``euler_characteristic``, ``expected_euler_characteristic``,
        ``components_covered``, ``components_dropped``, ``quad_components``,
        ``boundary_loops``, ``flipped``, ``uncovered_quads`` (area of the input
        farther than a quad edge from the quads, in quads).
    """
    Q = np.asarray(Q, dtype=np.int64).reshape(-1, 4)
    F_ref = np.asarray(F_ref, dtype=np.int64)
    problems: list[str] = []
    out: dict = {"quads": int(Q.shape[0]), "flipped": int(flipped)}
    if Q.shape[0] == 0:
        out.update(valid=False, problems=["no quads"])
        return out
    distinct = np.array([len(set(q)) for q in Q.tolist()])
    out["non_quads"] = int((distinct < 4).sum())
    he, key, count = _edge_keys(Q)
    uniq, first = np.unique(key, return_index=True)
    cnt_u = count[first]
    fwd = np.bincount(np.searchsorted(uniq, key), weights=(he[:, 0] < he[:, 1]).astype(float), minlength=uniq.size)
    out["non_manifold_edges"] = int((cnt_u > 2).sum())
    out["inconsistent_edges"] = int(((cnt_u == 2) & (fwd != 1)).sum())
    out["non_manifold_vertices"] = int(non_manifold_vertices(Q).size)
    used = np.unique(Q)
    chi = int(used.size - uniq.size + Q.shape[0])
    out["euler_characteristic"] = chi
    loops = quad_boundary_loops(Q)
    ref = ref or reference_topology(V_ref, F_ref)
    vcomp = ref.labels[np.asarray(face, np.int64)] if len(face) else None
    owner, in_loops, per = classify_quad_loops(V_ref, F_ref, Vq, loops, spacing, ref, vcomp)
    out["boundary_loops"] = len(loops)
    out["new_holes"] = int((owner < 0).sum())
    followers = np.bincount(owner[owner >= 0], minlength=len(in_loops)) if len(in_loops) else np.zeros(0, int)
    small = per < KEPT_LOOP_QUAD_EDGES * spacing
    # which input components the quads cover
    lab, ncomp = ref.labels, ref.euler.size
    covered = np.zeros(ncomp, bool)
    covered[lab[np.asarray(face, np.int64)[used]]] = True
    out["components_covered"] = int(covered.sum())
    out["components_dropped"] = int(ncomp - covered.sum())
    # a component left without quads is fine when it is too small to carry a few
    out["large_components_dropped"] = int(((ref.area >= MIN_COMPONENT_QUADS * spacing**2) & ~covered).sum())
    in_cov = covered[ref.loop_component] if len(in_loops) else np.zeros(0, bool)
    out["split_boundaries"] = int(((followers > 1) & ~small & in_cov).sum())
    out["lost_boundaries"] = int(((followers == 0) & ~small & in_cov).sum())
    # counted as the small input holes less the quad loops that follow one: two small
    # holes closer than a quad edge may both be taken as followed by one loop
    kept_small = int(followers[small & in_cov].sum()) if len(in_loops) else 0
    closed_small = max(0, int((small & in_cov).sum()) - kept_small)
    out["closed_small_holes"] = closed_small
    # Euler characteristic of the covered input components, plus the small holes closed
    out["expected_euler_characteristic"] = int(ref.euler[covered].sum()) + closed_small
    cov_faces = covered[lab]
    out["uncovered_quads"] = round(
        uncovered_area(V_ref, F_ref, Q, Vq, UNCOVERED_DISTANCE_QUAD_EDGES * spacing, cov_faces) / spacing**2, 2
    )
    nq = int(Q.max()) + 1
    g = sp.coo_matrix(
        (np.ones(Q.size), (np.repeat(np.arange(Q.shape[0]), 4), Q.reshape(-1))), shape=(Q.shape[0], nq)
    ).tocsr()
    out["quad_components"] = int(connected_components(g @ g.T, directed=False)[0])
    for name in (
        "non_quads",
        "non_manifold_edges",
        "inconsistent_edges",
        "non_manifold_vertices",
        "new_holes",
        "split_boundaries",
        "lost_boundaries",
        "large_components_dropped",
        "flipped",
    ):
        if out[name]:
            problems.append(f"{out[name]} {name.replace('_', ' ')}")
    if chi != out["expected_euler_characteristic"]:
        problems.append(f"euler characteristic {chi}, expected {out['expected_euler_characteristic']}")
    if out["uncovered_quads"] >= UNCOVERED_QUADS:
        problems.append(f"{out['uncovered_quads']:g} quads' area of the input farther than a quad edge from the quads")
    if out["quad_components"] != out["components_covered"]:
        problems.append(f"{out['quad_components']} quad components for {out['components_covered']} input ones")
    out["valid"] = not problems
    out["problems"] = problems
    return out
