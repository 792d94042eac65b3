"""Closing the holes an integer-grid map leaves in a quad mesh.

Extraction leaves a square out where the map folds, collapses or cannot be walked.
On a surface without a boundary there the quad mesh would get a hole the input does
not have. Every such hole is closed here with quads, so the result is valid whatever
the map did (what was filled is reported):

- a hole bounded by an odd number of quad edges cannot be tiled by quads (each quad
  adds an even number of edge sides), so first a *chord* is inserted along the
  shortest path of quads from one of its edges to another odd hole or the input's
  boundary: a quad the path crosses straight becomes two, one where it turns becomes
  three around a new centre vertex; both ends gain one edge.
- a hole of four edges becomes one quad; a longer one a fan of quads around a new
  vertex at its centre (placed on the reference surface by closest point).
- but where the quads of a component would then have a higher Euler characteristic
  than the input's (a thin handle left out pinched off), the two holes at its ends
  are first joined by a tube of quads (:mod:`core.quads.tubes`).

Holes are the quad mesh's boundary loops that do not follow an input boundary
(:func:`~core.quads.check.classify_quad_loops`), or follow one smaller than a few quads.
Before, vertices where quads touch at a corner only are split, and pieces cut off
from the rest of their component are dropped.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import StageError
from ..geometry import carry, face_components
from ..layout.sizing import refined_density
from ..param import fold_region
from .animation import embed_points
from .check import (
    MIN_COMPONENT_QUADS,
    SMALL_LOOP_QUAD_EDGES,
    UNCOVERED_QUADS,
    boundary_samples,
    check_quad_mesh,
    classify_quad_loops,
    farther_than,
    quad_boundary_loops,
    reference_topology,
)
from .components import invalid_components, quad_components, with_components_from, with_fallback_components
from .stumps import MAX_PART_RADIUS_QUAD_EDGES, grow_stumps, stump_openings
from .tubes import join_lost_handles


def _edge_map(Q: np.ndarray) -> dict[tuple[int, int], list[tuple[int, int]]]:
    """Undirected edge -> [(quad, local edge j: Q[q, j] -> Q[q, j + 1])]."""
    emap: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for q, quad in enumerate(Q.tolist()):
        for j in range(4):
            a, b = quad[j], quad[(j + 1) % 4]
            emap.setdefault((a, b) if a < b else (b, a), []).append((q, j))
    return emap


def _chord_path(Q: np.ndarray, emap: dict, loop_of: dict, h: int, accept) -> list[tuple[int, int, int]] | None:
    """The shortest path of quads from a boundary edge of loop ``h`` to a boundary edge
    of a loop ``accept`` takes: [(quad, entry edge, exit edge)], local edge indices."""
    from collections import deque

    def key(q, j):
        a, b = int(Q[q, j]), int(Q[q, (j + 1) % 4])
        return (a, b) if a < b else (b, a)

    parent: dict[int, tuple[int, int] | None] = {}
    entry: dict[int, int] = {}
    todo: deque[int] = deque()
    for k, lp in loop_of.items():
        if lp == h:
            sides = emap.get(k, [])
            if len(sides) != 1:  # not a boundary edge of a quad (a degenerate loop step)
                continue
            ((q, j),) = sides
            if q not in parent:
                parent[q], entry[q] = None, j
                todo.append(q)
    while todo:
        q = todo.popleft()
        for j in range(4):
            if j == entry[q]:
                continue
            k = key(q, j)
            others = [x for x in emap[k] if x[0] != q]
            if not others:
                lp = loop_of.get(k)
                if lp is not None and lp != h and accept(lp):
                    path: list[tuple[int, int, int]] = []
                    cur, exit_j = q, j
                    while True:
                        path.append((cur, entry[cur], exit_j))
                        prev = parent[cur]
                        if prev is None:
                            return path[::-1]
                        cur, exit_j = prev
                continue
            q2, j2 = others[0]
            if q2 not in parent:
                parent[q2], entry[q2] = (q, j), j2
                todo.append(q2)
    return None


def _split_along(
    Q: np.ndarray, path: list[tuple[int, int, int]], mid: dict[tuple[int, int], int], centre: dict[int, int]
) -> np.ndarray:
    """Split the quads of a chord: a quad crossed to its opposite edge becomes two, one
    where the chord turns becomes three around a centre vertex."""
    out = [quad for quad in Q.tolist()]
    drop = set()

    def m(q, j):
        a, b = int(Q[q, j]), int(Q[q, (j + 1) % 4])
        return mid[(a, b) if a < b else (b, a)]

    for q, ji, jo in path:
        drop.add(q)
        if (jo - ji) % 2 == 0:  # straight through: the split pair is (r, r + 2)
            r = min(ji, jo)
            v0, v1, v2, v3 = Q[q, [r, (r + 1) % 4, (r + 2) % 4, (r + 3) % 4]].tolist()
            ma, mb = m(q, r), m(q, (r + 2) % 4)
            out += [[v0, ma, mb, v3], [ma, v1, v2, mb]]
        else:  # a turn through consecutive edges (a, a + 1), around their shared corner
            a = ji if (jo - ji) % 4 == 1 else jo
            v0, v1, v2, v3 = Q[q, [a, (a + 1) % 4, (a + 2) % 4, (a + 3) % 4]].tolist()
            ma, mb, c = m(q, a), m(q, (a + 1) % 4), centre[q]
            out += [[ma, v1, mb, c], [v0, ma, c, v3], [c, mb, v2, v3]]
    # a split edge's other quad is on the path too (it was crossed), or it is a boundary
    keep = [quad for i, quad in enumerate(out) if i >= Q.shape[0] or i not in drop]
    return np.array(keep, np.int64).reshape(-1, 4)


def _drop_fragments(in_lab: np.ndarray, Q: np.ndarray, face: np.ndarray) -> tuple[np.ndarray, int]:
    """Keep, per input component (``in_lab``: component of each reference face), only its
    largest connected piece of quads."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = int(Q.max()) + 1
    inc = sp.coo_matrix(
        (np.ones(Q.size), (np.repeat(np.arange(Q.shape[0]), 4), Q.reshape(-1))), shape=(Q.shape[0], n)
    ).tocsr()
    k, lab = connected_components(inc @ inc.T, directed=False)
    if k <= 1:
        return Q, 0
    comp_of_piece = np.array([np.bincount(in_lab[face[np.unique(Q[lab == i])]]).argmax() for i in range(k)])
    size = np.bincount(lab, minlength=k)
    keep_piece = np.zeros(k, bool)
    for c in np.unique(comp_of_piece).tolist():
        pieces = np.nonzero(comp_of_piece == c)[0]
        keep_piece[pieces[np.argmax(size[pieces])]] = True
    keep = keep_piece[lab]
    return Q[keep], int((~keep_piece).sum())


def _split_pinched(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One vertex per fan of quads; returns the new quads and, for every vertex
    appended, the vertex it copies."""
    from .check import corner_fans

    lab = corner_fans(Q).reshape(-1)
    v = Q.reshape(-1)
    pairs, first = np.unique(np.stack([v, lab], 1), axis=0, return_inverse=True)
    first = first.reshape(-1)
    # the first fan of each vertex keeps it; the others get copies
    keeps = np.ones(pairs.shape[0], bool)
    keeps[1:] = pairs[1:, 0] != pairs[:-1, 0]
    copies = pairs[~keeps, 0]
    new_id = np.empty(pairs.shape[0], np.int64)
    new_id[keeps] = pairs[keeps, 0]
    new_id[~keeps] = int(Q.max()) + 1 + np.arange(copies.size)
    return new_id[first].reshape(Q.shape), copies.astype(np.int64)


def fill_holes(
    V_ref: np.ndarray,
    F_ref: np.ndarray,
    Q: np.ndarray,
    face: np.ndarray,
    bary: np.ndarray,
    spacing: float,
    ref=None,
    grow: bool = False,
    tube_radius: float = MAX_PART_RADIUS_QUAD_EDGES,
    aims: dict | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Close every hole of a quad mesh that the input surface does not have.

    Parameters
    ----------
    V_ref : (n, 3) float
    F_ref : (m, 3) int
        The reference triangle mesh.
    Q : (f, 4) int
        Quads (edge-manifold, consistently oriented).
    face : (q,) int
    bary : (q, 3) float
        Each quad vertex's reference triangle and barycentric coordinates.
    spacing : float
        Quad edge length.
    ref : ReferenceTopology, optional
        Of ``V_ref, F_ref`` (computed when not given).
    grow : bool
        Before the even holes are closed, those opening onto input left uncovered
        grow tubes down it (:func:`~core.quads.stumps.grow_stumps`).
    tube_radius : float
        The widest part they grow down (radius, in quad edges).
    aims : dict, optional
        Holes opened for one part each, for :func:`~core.quads.stumps.grow_stumps`.

    Returns
    -------
    Q : (f', 4) int64
    face : (q', ) int64
    bary : (q', 3) float64
        The quad mesh with the holes closed (new vertices appended).
    report : dict
        ``holes_filled``, ``filled_quads``, ``chords_inserted``, ``handles_joined``
        (tubes across lost handles), ``stumps_grown`` (holes that grew a tube down
        a thin part, with ``grow``), ``holes_left`` (holes
        that could not be closed: an odd hole whose every strip returns to it, or a
        hole whose boundary touches itself where a fan would need it twice).
    """
    V_ref = np.asarray(V_ref, np.float64)
    F_ref = np.asarray(F_ref, np.int64)
    Q = np.asarray(Q, np.int64).reshape(-1, 4).copy()
    face = np.asarray(face, np.int64).copy()
    bary = np.asarray(bary, np.float64).copy()
    ref = ref or reference_topology(V_ref, F_ref)
    report = dict(
        holes_filled=0,
        filled_quads=0,
        chords_inserted=0,
        holes_left=0,
        fragments_dropped=0,
        pinched_vertices_split=0,
        handles_joined=0,
        stumps_grown=0,
    )
    if Q.size == 0:
        return Q, face, bary, report

    def positions(fc, bc):
        return np.einsum("qi,qij->qj", bc, V_ref[F_ref[fc]])

    def add_vertices(points, like):
        """Append vertices at ``points``, each on the input component of the quad
        vertex ``like`` (the closest point could be on another: an eye in its socket)."""
        nonlocal face, bary
        points = np.asarray(points, np.float64).reshape(-1, 3)
        comp = ref.labels[face[np.asarray(like, np.int64)]]
        f_new = np.zeros(len(points), np.int64)
        b_new = np.zeros((len(points), 3))
        for c in np.unique(comp).tolist():
            tri = np.nonzero(ref.labels == c)[0]
            sel = comp == c
            fl, bl, _ = embed_points(V_ref, F_ref[tri], points[sel])
            f_new[sel], b_new[sel] = tri[fl], bl
        start = face.size
        face = np.concatenate([face, f_new])
        bary = np.concatenate([bary, b_new])
        return np.arange(start, start + len(points))

    def holes_now():
        loops = quad_boundary_loops(Q)
        comp = ref.labels[face] if face.size else None
        owner, _, per = classify_quad_loops(V_ref, F_ref, positions(face, bary), loops, spacing, ref, comp)
        # a loop around an input hole smaller than a few quads is closed too: the
        # quads cannot outline it, and what they leave of it pinches and frays
        # (when even: an odd one stays open, which the input allows, rather than
        # take a chord across the mesh)
        small = np.zeros(len(loops), bool)
        small[owner >= 0] = per[owner[owner >= 0]] < SMALL_LOOP_QUAD_EDGES * spacing
        even = np.array([lp.size % 2 == 0 for lp in loops], bool)
        # an input boundary is one loop: beside the longest loop that follows it, others
        # near it are holes next to the boundary
        extra = np.zeros(len(loops), bool)
        for o in np.unique(owner[owner >= 0]).tolist():
            mine = np.nonzero(owner == o)[0]
            if mine.size > 1:
                extra[mine[np.argsort([-loops[i].size for i in mine])[1:]]] = True
        return loops, (owner < 0) | (small & even) | extra, owner

    # a quad with a repeated corner is no quad: left out, its hole filled with the others
    degenerate = (np.sort(Q, axis=1)[:, 1:] == np.sort(Q, axis=1)[:, :-1]).any(axis=1)
    if degenerate.any():
        Q = Q[~degenerate]
        report["degenerate_quads_dropped"] = int(degenerate.sum())
    # a vertex where two fans of quads touch (holes meeting at a corner) becomes one
    # vertex per fan, so that every boundary loop is a simple cycle
    Q, copies = _split_pinched(Q)
    if copies.size:
        face = np.concatenate([face, face[copies]])
        bary = np.concatenate([bary, bary[copies]])
    report["pinched_vertices_split"] = int(np.unique(copies).size)
    # a piece of quads cut off from the rest of its input component (by squares left
    # out all around it) would become a closed component of its own: dropped, and the
    # hole it leaves is filled with the others
    Q, report["fragments_dropped"] = _drop_fragments(ref.labels, Q, face)
    # a handle the extraction left out would be pinched off by closing the hole at
    # each of its ends: those are joined by a tube instead
    loops, hole, owner = holes_now()
    n_before = Q.shape[0]
    Q, report["handles_joined"] = join_lost_handles(Q, positions(face, bary), face, loops, hole, owner, ref, spacing)
    report["filled_quads"] = Q.shape[0] - n_before
    # odd holes first: one poly-chord each, towards another odd hole or the input's boundary
    given_up: set[tuple[int, ...]] = set()
    for _ in range(4 * len(quad_boundary_loops(Q)) + 4):
        loops, hole, _ = holes_now()
        odd = [
            i
            for i, lp in enumerate(loops)
            if hole[i] and lp.size % 2 == 1 and tuple(sorted(lp.tolist())) not in given_up
        ]
        if not odd:
            break
        h = odd[0]
        loop_of = {}
        for i, lp in enumerate(loops):
            for a, b in zip(lp.tolist(), np.roll(lp, -1).tolist()):
                loop_of[(a, b) if a < b else (b, a)] = i
        emap = _edge_map(Q)

        def accept(lp, strict=True, hole=hole, loops=loops):
            # another odd hole or an input boundary takes the extra edge; an even
            # hole would only pass the problem on
            return not hole[lp] or loops[lp].size % 2 == 1 or not strict

        path = _chord_path(Q, emap, loop_of, h, accept) or _chord_path(
            Q, emap, loop_of, h, lambda lp: accept(lp, strict=False)
        )
        if path is None:
            given_up.add(tuple(sorted(loops[h].tolist())))
            continue
        P = positions(face, bary)
        key_set: set[tuple[int, int]] = set()
        for q, ji, jo in path:
            for j in (ji, jo):
                a, b = int(Q[q, j]), int(Q[q, (j + 1) % 4])
                key_set.add((a, b) if a < b else (b, a))
        keys = sorted(key_set)
        ids = add_vertices(np.array([0.5 * (P[a] + P[b]) for a, b in keys]), [a for a, _ in keys])
        mid = dict(zip(keys, ids.tolist()))
        turns = [q for q, ji, jo in path if (jo - ji) % 2]
        centre = {}
        if turns:
            centre = dict(zip(turns, add_vertices(P[Q[turns]].mean(axis=1), Q[turns, 0]).tolist()))
        Q = _split_along(Q, path, mid, centre)
        report["chords_inserted"] += 1

    if grow:
        # holes opening onto a thin part left uncovered grow a tube down it first
        loops, hole, _ = holes_now()
        Pq = positions(face, bary)
        far = farther_than(V_ref, Pq, Q, spacing)
        quads, pts, like, report["stumps_grown"], needles = grow_stumps(
            V_ref, F_ref, ref.labels, Pq, face, loops, hole, far, spacing, tube_radius, aims
        )
        fan_centre = {tuple(sorted(ring.tolist())): tip for ring, tip in needles}
        if quads:
            add_vertices(pts, like)
            Q = np.concatenate([Q, np.array(quads, np.int64)])
            report["filled_quads"] += len(quads)
    else:
        fan_centre = {}
    # then every even hole: one quad, or a fan around a centre vertex
    loops, hole, _ = holes_now()
    new_quads: list[list[int]] = []
    centres: list[np.ndarray] = []
    centre_like: list[int] = []
    for lp, is_hole in zip(loops, hole.tolist()):
        if not is_hole:
            continue
        n = lp.size
        if n % 2 or n < 4:
            report["holes_left"] += 1
            continue
        if n == 4:
            new_quads.append(lp[::-1].tolist())
            report["holes_filled"] += 1
            continue
        # the fan joins the centre to every other loop vertex: those must be distinct
        for r in (0, 1):
            spokes = np.roll(lp, -r)[::2]
            if np.unique(spokes).size == spokes.size:
                break
        else:
            report["holes_left"] += 1
            continue
        ring = np.roll(lp, -r)
        c = face.size + len(centres)
        centres.append(fan_centre.get(tuple(sorted(ring.tolist())), positions(face[ring], bary[ring]).mean(axis=0)))
        centre_like.append(int(ring[0]))
        for k in range(n // 2):
            new_quads.append([c, int(ring[(2 * k + 2) % n]), int(ring[2 * k + 1]), int(ring[2 * k])])
        report["holes_filled"] += 1
    if centres:
        add_vertices(np.array(centres), centre_like)
    if new_quads:
        report["filled_quads"] += len(new_quads)
        Q = np.concatenate([Q, np.array(new_quads, np.int64)])
    report["holes_left"] += len(given_up)
    # vertices of dropped fragments go too
    used = np.zeros(face.size, bool)
    used[Q.reshape(-1)] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        Q, face, bary = remap[Q], face[used], bary[used]
    return Q, face, bary, report


#: a quad boundary vertex within this many quad edges of an input boundary lies on it
ON_BOUNDARY_QUAD_EDGES = 0.35


def _arc_points(
    V_ref: np.ndarray, loop: np.ndarray, pa: np.ndarray, pb: np.ndarray, spacing: float, parity: int
) -> np.ndarray:
    """Points (k, 3) along the input boundary ``loop`` between the points nearest to
    ``pa`` and ``pb`` (the shorter way round, from ``pa`` towards ``pb``, ends
    excluded), about a quad edge apart, their count of the given parity (0 even, 1 odd)."""
    P = V_ref[loop]
    seg = np.roll(P, -1, axis=0) - P
    L = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(L)])
    total = float(cum[-1])

    def param(x):
        # closest point on the polyline, as arc length
        t = np.clip(((x - P) * seg).sum(1) / np.maximum(L * L, 1e-300), 0.0, 1.0)
        d = np.linalg.norm(P + t[:, None] * seg - x, axis=1)
        i = int(np.argmin(d))
        return float(cum[i] + t[i] * L[i])

    sa, sb = param(pa), param(pb)
    fwd = (sb - sa) % total
    length, direction = (fwd, 1.0) if fwd <= total - fwd else (total - fwd, -1.0)
    k = max(0, int(round(length / spacing)) - 1)
    if k % 2 != parity:
        k += 1
    s = (sa + direction * length * np.arange(1, k + 1) / (k + 1)) % total
    i = np.minimum(np.searchsorted(cum, s, side="right") - 1, loop.size - 1)
    t = (s - cum[i]) / np.maximum(L[i], 1e-300)
    return P[i] + t[:, None] * seg[i]


def close_boundary_detours(
    V_ref: np.ndarray, F_ref: np.ndarray, Q: np.ndarray, face: np.ndarray, bary: np.ndarray, spacing: float, ref=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Close the notches and channels where a quad boundary loop leaves the input's
    boundary.

    Squares left out next to an open boundary make the quad loop that follows it turn
    inwards and come back (a notch); a strip of them from one input boundary to
    another makes the two boundaries' quad loops one loop (a channel: two input
    boundaries, one quad boundary). Each such region is closed with quads: its quad
    sides, joined by new vertices along the input boundary (about a quad edge apart,
    their number chosen so that the region has an even number of sides), are filled
    like a hole.

    Parameters
    ----------
    V_ref, F_ref, Q, face, bary, spacing, ref
        As for :func:`fill_holes`.

    Returns
    -------
    Q, face, bary
        The quad mesh with the regions closed (new vertices appended).
    closed : int
        Regions closed.
    """
    from scipy.spatial import cKDTree

    ref = ref or reference_topology(V_ref, F_ref)
    Q = np.asarray(Q, np.int64)
    face, bary = np.asarray(face, np.int64), np.asarray(bary, np.float64)
    if not ref.loops or Q.size == 0:
        return Q, face, bary, 0
    Pq = np.einsum("qi,qij->qj", bary, V_ref[F_ref[face]])
    pts, lab = boundary_samples(V_ref, ref.loops, 0.1 * spacing)
    tree = cKDTree(pts)
    polygons: list[list] = []  # items: a quad vertex id, or a (3,) point to add
    for lp in quad_boundary_loops(Q):
        d, idx = tree.query(Pq[lp])
        on = np.where(d <= ON_BOUNDARY_QUAD_EDGES * spacing, lab[idx], -1)
        if (on < 0).all() or ((on >= 0).all() and np.unique(on).size == 1):
            continue  # a hole (filled elsewhere), or a clean boundary loop
        # rotate so that the loop starts on the boundary, after a detour
        n = lp.size
        start = next(i for i in range(n) if on[i] >= 0 and (on[i - 1] < 0 or on[i - 1] != on[i]))
        lp, on = np.roll(lp, -start), np.roll(on, -start)
        # detours: (a, inner vertices, b) with a, b on boundaries, inner ones off them
        detours = []
        i = 0
        while i < n:
            j = i + 1
            while j < n and on[j % n] < 0:
                j += 1
            a, b = i, j % n
            if j - i > 1 or on[a] != on[b]:
                detours.append((int(lp[a]), [int(v) for v in lp[i + 1 : j]], int(lp[b]), int(on[a]), int(on[b])))
            i = j
        used = [False] * len(detours)
        for k, (a, inner, b, oa, ob) in enumerate(detours):
            if used[k]:
                continue
            used[k] = True
            if oa == ob:
                polygons.append([a, *inner, b, ("arc", ob, b, a)])
                continue
            # a channel: the detour that comes back from ob to oa closes it
            back = next(
                (m for m in range(k + 1, len(detours)) if not used[m] and detours[m][3] == ob and detours[m][4] == oa),
                None,
            )
            if back is None:
                continue
            used[back] = True
            a2, inner2, b2, _, _ = detours[back]
            polygons.append([a, *inner, b, ("arc", ob, b, a2), a2, *inner2, b2, ("arc", oa, b2, a)])
    if not polygons:
        return Q, face, bary, 0
    new_quads: list[list[int]] = []
    new_points: list[np.ndarray] = []
    n0 = face.size

    def pos(v):
        return Pq[v] if v < n0 else new_points[v - n0]

    def point_id(x):
        new_points.append(x)
        return n0 + len(new_points) - 1

    closed = 0
    for poly in polygons:
        ring: list[int] = []
        for x in poly:
            if not isinstance(x, tuple):
                ring.append(int(x))
                continue
            _, o, u, w = x
            # the last arc (the polygon's last item) makes the number of sides even
            parity = len(ring) % 2 if x is poly[-1] else 0
            ring.extend(point_id(p) for p in _arc_points(V_ref, ref.loops[o], pos(u), pos(w), spacing, parity))
        if len(ring) < 4 or len(ring) % 2 or len(set(ring)) != len(ring):
            continue
        if len(ring) == 4:
            new_quads.append(ring[::-1])
        else:
            c = point_id(np.array([pos(v) for v in ring]).mean(axis=0))
            m = len(ring)
            new_quads.extend([c, ring[(2 * k + 2) % m], ring[2 * k + 1], ring[2 * k]] for k in range(m // 2))
        closed += 1
    if not closed:
        return Q, face, bary, 0
    f_new, b_new, _ = embed_points(V_ref, F_ref, np.array(new_points).reshape(-1, 3))
    return (
        np.concatenate([Q, np.array(new_quads, np.int64).reshape(-1, 4)]),
        np.concatenate([face, f_new]),
        np.concatenate([bary, b_new]),
        closed,
    )


def _check(conn, Q, face, bary, spacing, flipped, ref) -> dict:
    V = np.einsum("qi,qij->qj", bary, conn.V[conn.F[face]])
    return check_quad_mesh(conn.V, conn.F, Q, V, face, spacing, flipped, ref)


def _rank(check: dict) -> tuple[int, int]:
    """Fewer problems first, then fewer of those that boundary detours cause."""
    detour = check["lost_boundaries"] + check["split_boundaries"] + int(check["uncovered_quads"] >= 1)
    return len(check["problems"]), detour


_FILL_COUNTS = (
    "holes_filled",
    "filled_quads",
    "chords_inserted",
    "fragments_dropped",
    "pinched_vertices_split",
    "handles_joined",
    "stumps_grown",
)


def fill_quad_mesh(
    conn, qm, spacing: float, ref=None, flipped: int = 0, tube_radius: float = MAX_PART_RADIUS_QUAD_EDGES
):
    """:func:`fill_holes` on an extracted :class:`~core.quads.extraction.QuadMesh`, then,
    where a boundary is lost or split or the input not covered,
    :func:`close_boundary_detours` (kept when it leaves fewer problems), and where the
    input is left uncovered only, tubes down parts up to ``tube_radius`` quad edges in
    radius (kept when they make the quads valid); returns a new
    QuadMesh whose report carries the fill figures, the updated topology and the
    ``validity`` (:func:`~core.quads.check.check_quad_mesh`, with ``flipped`` folded
    map triangles the quads were taken from)."""
    ref = ref or reference_topology(conn.V, conn.F, conn.topo)
    Q, face, bary, rep = fill_holes(conn.V, conn.F, qm.Q, qm.face, qm.bary, spacing, ref)
    rep["boundary_detours_closed"] = 0
    check = _check(conn, Q, face, bary, spacing, flipped, ref)
    if ref.loops and Q.size and _rank(check)[1]:
        Q2, f2, b2, closed = close_boundary_detours(conn.V, conn.F, Q, face, bary, spacing, ref)
        if closed:
            Q2, f2, b2, rep2 = fill_holes(conn.V, conn.F, Q2, f2, b2, spacing, ref)
            check2 = _check(conn, Q2, f2, b2, spacing, flipped, ref)
            if _rank(check2) < _rank(check):
                rep["filled_quads"] += Q2.shape[0] - Q.shape[0] - rep2["filled_quads"]
                for k in _FILL_COUNTS:
                    rep[k] += rep2[k]
                rep["holes_left"] = rep2["holes_left"]
                rep["boundary_detours_closed"] = closed
                Q, face, bary, check = Q2, f2, b2, check2
    if _coverage_only(check):
        # a thin part left uncovered past a hole: tubes grown down it instead of the
        # hole's fan, kept when that makes the quads valid
        Q3, f3, b3, rep3 = fill_holes(
            conn.V, conn.F, qm.Q, qm.face, qm.bary, spacing, ref, grow=True, tube_radius=tube_radius
        )
        rep3["boundary_detours_closed"] = 0
        bases = [(Q, face, bary, rep)]  # what the openings below start from
        if rep3["stumps_grown"]:
            check3 = _check(conn, Q3, f3, b3, spacing, flipped, ref)
            if check3["valid"]:
                Q, face, bary, rep, check = Q3, f3, b3, rep3, check3
            elif _coverage_only(check3):
                bases.insert(0, (Q3, f3, b3, rep3))  # with its tubes first
        for base in bases if _coverage_only(check) else []:
            opened = _with_stump_openings(conn, *base, spacing, ref, flipped, tube_radius)
            if opened is not None:
                Q, face, bary, rep, check = opened
                break
    if not (any(rep[k] for k in _FILL_COUNTS if k != "holes_filled") or rep["boundary_detours_closed"]):
        return replace(qm, report=dict(qm.report, validity=check, **rep))
    return _refilled(conn, qm, Q, face, bary, rep, check)


def _refilled(conn, qm, Q, face, bary, rep: dict, check: dict):
    """``qm`` with the quads (Q, face, bary) of a fill, its report carrying the fill
    report ``rep``, the quads' topology and ``check`` as the validity."""
    from .extraction import quad_mesh_report

    report = {**qm.report, "validity": check, **quad_mesh_report(Q, face.size), **rep}
    return replace(qm, V=carry(conn.V, conn.F, face, bary), Q=Q, face=face, bary=bary, report=report)


def _with_stump_openings(conn, Q, face, bary, rep, spacing, ref, flipped, tube_radius):
    """A thin part the quads pass by (no hole at its base, so no tube grows): the fan
    of quads at its base taken out (:func:`~core.quads.stumps.stump_openings`) and
    the mesh filled again, growing a tube from each such hole. Returns (Q, face, bary,
    fill report, check) when that makes the quads valid, else None."""
    opened = _stumps_opened(conn, Q, face, bary, rep, spacing, ref, flipped, tube_radius)
    return opened if opened is not None and opened[4]["valid"] else None


def _stumps_opened(conn, Q, face, bary, rep, spacing, ref, flipped, tube_radius):
    """:func:`_with_stump_openings`' quads whether valid or not (None where no tube
    grew)."""
    P = np.einsum("qi,qij->qj", bary, conn.V[conn.F[face]])
    far = farther_than(conn.V, P, Q, spacing)
    opening, aims = stump_openings(conn.V, conn.F, ref.labels, Q, P, face, far, spacing)
    if not opening.any():
        return None
    Q4, f4, b4, rep4 = fill_holes(
        conn.V, conn.F, Q[~opening], face, bary, spacing, ref, grow=True, tube_radius=tube_radius, aims=aims
    )
    if not rep4["stumps_grown"]:
        return None
    check4 = _check(conn, Q4, f4, b4, spacing, flipped, ref)
    # the counts of both fills, the quads taken out told apart
    both = {k: rep[k] + rep4[k] for k in _FILL_COUNTS}
    both["boundary_detours_closed"] = rep["boundary_detours_closed"]
    both["quads_opened_for_stumps"] = int(opening.sum())
    return Q4, f4, b4, dict(rep4, **both), check4


def quad_mesh_from_map(conn, pr, tube_radius: float = MAX_PART_RADIUS_QUAD_EDGES):
    """The quad mesh of an integer-grid map: extraction, then :func:`fill_quad_mesh`
    (``tube_radius``: the widest part its tubes may grow down, in quad edges).

    Where the map still folds, the folded triangles and a margin around them
    (:func:`~core.param.untangle.fold_region`) are left out of the extraction, and the
    hole is closed by the filling like any other: the quads never come from a folded
    part of the map. The validity's ``fold_region_triangles`` tells how many
    triangles were left out, ``map_flipped`` how many of the map's folded, and
    ``flipped`` counts the folded triangles the quads were taken from (0).

    Parameters
    ----------
    conn : FaceConnection
        Of the reference mesh.
    pr : ParamResult
        The map (its ``uv`` and grid scale ``h``).
    """
    from .extraction import extract_quads

    ref = reference_topology(conn.V, conn.F, conn.topo)
    spacing = 1.0 / pr.h
    _, region = fold_region(conn, pr.uv, spacing)
    pp = pr.params
    asked = pp.target_quads if pp.edge_length <= 0 else float(conn.area.sum()) / pp.edge_length**2
    exploded = _grid_cells(pr.uv, region) > MAX_GRID_CELLS_PER_QUAD * max(asked, conn.n_faces)
    if exploded:
        # a map whose triangles span far more grid cells than quads were asked: no
        # square is taken (the extraction would enumerate them all), so the search
        # moves on
        region = np.ones(conn.n_faces, bool)
    qm = fill_quad_mesh(conn, extract_quads(conn, pr.uv, exclude=region), spacing, ref, tube_radius=tube_radius)
    if exploded:
        qm = replace(qm, report=dict(qm.report, map_exploded=True))
    # (a map with no quads at all is left to the search: other maps, then the fallback)
    if qm.Q.size and qm.report["validity"]["large_components_dropped"]:
        # a component the map gave up (or collapsed) that should have quads gets the
        # fallback's
        covered = np.zeros(ref.euler.size, bool)
        covered[ref.labels[qm.face[np.unique(qm.Q)]]] = True
        need = np.nonzero(~covered & (ref.area >= MIN_COMPONENT_QUADS * spacing**2))[0]
        qm = with_fallback_components(conn, qm, spacing, need, ref)
    check = dict(qm.report["validity"], map_flipped=int(pr.report.flipped), fold_region_triangles=int(region.sum()))
    return replace(qm, report=dict(qm.report, validity=check, fold_region_triangles=check["fold_region_triangles"]))


#: a map whose triangles' UV bounding boxes hold more grid cells than this many per
#: quad asked (or per triangle) is not extracted (a collapsed relaxed map scaled up:
#: 5e13 cells for 1,512 quads on slivers)
MAX_GRID_CELLS_PER_QUAD = 1000.0


def _grid_cells(uv: np.ndarray, exclude: np.ndarray) -> float:
    """Grid cells the extraction would visit: over the triangles not in ``exclude``,
    the cells of each one's UV bounding box (uv (m, 3, 2))."""
    keep = ~np.asarray(exclude, bool)
    ext = np.ptp(uv[keep], axis=1) + 1.0
    return float(np.prod(ext, axis=1).sum())


def _fallback_for(conn, spacing: float, qm, ref, bad=None, widen: bool = False, keep=None):
    """``qm`` with the fallback's quads on the components ``bad`` (default: those
    whose quads are not valid on their own), when that makes it valid; else None.

    With ``widen``, when it does not: also on those leaving any input uncovered
    (components each within the coverage tolerance can leave too much together),
    then on every component; never on a set that holds ``keep`` (the largest, when a
    finer map would serve it better)."""
    bad = invalid_components(conn, qm, spacing, ref) if bad is None else bad
    tried: list[set] = []
    for step in range(3 if widen else 1):
        if step == 0:
            comps = list(bad)
        elif step == 1:
            comps = invalid_components(conn, qm, spacing, ref, any_uncovered=True)
        else:
            comps = list(range(ref.euler.size))
        if not comps or keep in comps or set(comps) in tried:
            continue
        tried.append(set(comps))
        fixed = with_fallback_components(conn, qm, spacing, comps, ref)
        if fixed.report["validity"]["valid"]:
            return fixed
    return None


#: when the quads at the target fail a validity check, the map is made again with
#: these many times more quads, in turn, until one is valid (which map folds where
#: changes with the size: the smallest raise first)
FINER_FACTORS = (1.25, 1.5, 2.25, 3.375)

#: minimum singularity distance (quad edges) of the one map tried at the target,
#: before any finer one, when the quads at the default distance are not valid:
#: cancelling the pairs up to four quad edges apart gives a smoother field that a
#: coarse grid holds more often, with quads less square than the default's where
#: that holds
ALTERNATE_DISTANCE = 4.0
#: frames a pipeline measures the last resort's tips on
COVERAGE_FRAMES = 8
#: before any finer map, and before the fallback, the tries at the target whose only
#: problem is input left uncovered get tubes down parts up to this many quad edges
#: in radius (the first fills grow them down parts up to MAX_PART_RADIUS_QUAD_EDGES
#: only: a refined map covers wider ones better where it holds)
WIDE_TUBE_RADIUS_QUAD_EDGES = 4.0


def _covered_by_tips(conn, qm, spacing: float, frames=None):
    """``qm`` with vertices put on the tips its quads cut across, when the quads are
    valid but for the input they leave uncovered and the tips close it; else None.

    An ear a grid line passes just short of leaves a patch farther than a quad edge
    from the quads, which snapping a vertex onto its tip may cover: the last resort
    when no map made is valid (measured worse than another map where one is). The
    tips go on down to input vertices ``TIPS_COVER_QUAD_EDGES`` from the quads. When
    they do not cover it, the quads with the stump openings' tubes
    (:func:`_stumps_opened`, when they leave only input uncovered) get the tips
    instead (a cow at 40,000 quads: two teats the quads pass by and two horns'
    needles). The snapped vertices are returned as ``pinned`` so that the
    optimisation keeps them there.
    """
    v = qm.report["validity"]
    if not _coverage_only(v):
        return None
    frames = conn.V[None] if frames is None else frames
    ref = reference_topology(conn.V, conn.F, conn.topo)
    covered = _snapped_to_tips(conn, qm, spacing, frames, ref)
    if covered is not None:
        return covered
    # a thin part the quads pass by and a needle beyond a tube: the openings' tubes
    # (kept for this when they leave only input uncovered), then the tips
    rep = {k: qm.report.get(k, 0) for k in (*_FILL_COUNTS, "boundary_detours_closed")}
    opened = _stumps_opened(conn, qm.Q, qm.face, qm.bary, rep, spacing, ref, v["flipped"], MAX_PART_RADIUS_QUAD_EDGES)
    if opened is None or not _coverage_only(opened[4]):
        return None
    Q4, f4, b4, rep4, check4 = opened
    check4.update({k: v[k] for k in ("map_flipped", "fold_region_triangles") if k in v})
    return _snapped_to_tips(conn, _refilled(conn, qm, Q4, f4, b4, rep4, check4), spacing, frames, ref)


#: the tips that cover the input go on down to input vertices farther than this many
#: quad edges from the quads (a margin below the coverage's quad edge)
TIPS_COVER_QUAD_EDGES = 0.75


def _snapped_to_tips(conn, qm, spacing: float, frames, ref):
    """:func:`_covered_by_tips` without the openings."""
    from .tips import snap_to_tips

    v = qm.report["validity"]
    face, bary, snapped, tips = snap_to_tips(
        conn.V, conn.F, frames, qm.Q, qm.face, qm.bary, spacing, topo=conn.topo, cover=TIPS_COVER_QUAD_EDGES
    )
    if not tips["snapped"]:
        return None
    check = _check(conn, qm.Q, face, bary, spacing, v["flipped"], ref)
    if not check["valid"]:
        return None
    check.update({k: v[k] for k in ("map_flipped", "fold_region_triangles") if k in v})
    report = dict(qm.report, validity=check, tips_for_coverage=dict(tips, uncovered_quads_before=v["uncovered_quads"]))
    return replace(qm, V=carry(conn.V, conn.F, face, bary), face=face, bary=bary, report=report, pinned=snapped)


#: when the quads at the target are not valid, the map is made again at the target
#: with these many times more quad edges per unit length where the quads left the
#: input uncovered or the map folded (fewer elsewhere: the same count), before any
#: finer map
REFINE_RATIOS = (2.0, 4.0, 8.0)


def _coverage_only(validity: dict) -> bool:
    """Whether a quad mesh's only problem is input left uncovered."""
    return (
        not validity["valid"]
        and validity.get("uncovered_quads", 0.0) >= UNCOVERED_QUADS
        and len(validity["problems"]) == 1
    )


#: a retry's quads are used only when they are at least this fraction of its target
MIN_RETRY_COUNT = 0.5


#: on meshes with more triangles than this, at most LARGE_MESH_RETRIES maps are made
#: after the first (the alternate and the refinements come first) before the last
#: resort: counted rather than timed, so that a run gives the same quads anywhere
LARGE_MESH_FACES = 40000
LARGE_MESH_RETRIES = 3


def _with_wide_tubes(conn, pr, qm):
    """The quads of the map ``pr`` filled again with tubes down parts up to
    ``WIDE_TUBE_RADIUS_QUAD_EDGES`` in radius, when ``qm`` (its quads) fails only by
    input left uncovered and they make it valid (``report["wide_tubes_because"]``);
    else None."""
    if not _coverage_only(qm.report["validity"]):
        return None
    wide = quad_mesh_from_map(conn, pr, tube_radius=WIDE_TUBE_RADIUS_QUAD_EDGES)
    if not wide.report["validity"]["valid"]:
        return None
    return replace(wide, report=dict(wide.report, wide_tubes_because="; ".join(qm.report["validity"]["problems"])))


def _coarse_faces(conn, pr, qm) -> np.ndarray:
    """(m,) bool: the triangles where the grid was too coarse: farther than half a quad
    edge from the quads, or in the region left out around the map's folds."""

    spacing = 1.0 / pr.h
    _, region = fold_region(conn, pr.uv, spacing)
    if qm.Q.size == 0:
        return np.ones(conn.F.shape[0], bool)
    return region | farther_than(conn.V[conn.F].mean(axis=1), qm.V, qm.Q, 0.5 * spacing)


def map_and_quads(
    conn,
    theta,
    period_jumps,
    singular,
    params,
    progress=None,
    hard_faces=None,
    hard_angle=None,
    density=None,
    frames=None,
    alternative=None,
    max_maps: int | None = None,
):
    """The integer-grid map and its quad mesh, made again where the quads are not valid.

    A surface with parts thinner than the grid (a horse's legs at a few hundred
    quads, an elephant's tail) cannot always be mapped without folds, and what the
    extraction leaves out there may be more than the filling can close well (a leg
    capped off). When the quads at the target are not valid:

    - if only components other than the largest fail, they get the fallback's quads
      (:func:`~core.quads.components.with_fallback_components`) and that is all;
    - else the map is made again at the target with close singularity pairs
      cancelled up to ``ALTERNATE_DISTANCE`` quad edges (unless the map's own variants
      already tried other distances), then at the target with ``REFINE_RATIOS`` times
      the quad density where the grid was too coarse (:func:`_coarse_faces`,
      :func:`~core.layout.sizing.refined_density`), then with ``FINER_FACTORS`` times
      more quads in turn (on meshes over ``LARGE_MESH_FACES`` triangles, the first
      ``LARGE_MESH_RETRIES`` of these only; a retry with fewer than ``MIN_RETRY_COUNT``
      times its target's quads is not used; with an edge length instead of a target,
      the finer maps shorten it by the square root of those factors, and the first
      map's quad count stands for the target). Each component keeps the quads of the
      first map valid on it (the target's where it is), and the search stops when
      every one has some.
    - Before the first finer map (right after the first map, made without variants,
      when this field's maps cost more than :data:`COSTLY_MAP`), ``alternative`` (when
      given) is asked for its map and quads: they are returned when valid at the
      target (:func:`degradation` all 0), else kept for the end, where the less
      degraded of them and the search's own result is returned.
    - Before each finer map (on a single component) and as the last resort, the
      tries so far whose only problem is input left uncovered, least of it first, get
      vertices snapped onto the tips the quads cut across until it is covered
      (``report["tips_for_coverage"]``), else are filled again with tubes down parts up
      to ``WIDE_TUBE_RADIUS_QUAD_EDGES`` in radius (``report["wide_tubes_because"]``);
      at the end the components still invalid get the fallback's quads; else the try
      with the fewest problems is returned.

    The report tells the distance used (``singularity_distance_raised_to``), the
    refinement (``refined_where_coarse``) or the target the largest component was
    made at (``target_raised_to``), and why (``..._because``); the other components
    made finer in ``components_made_finer``.

    Parameters
    ----------
    conn : FaceConnection
    theta, period_jumps, singular, hard_faces, hard_angle
        The field, as for :func:`~core.parametrization.parametrize`.
    density : (m,) float, optional
        Sizing field, as for :func:`~core.parametrization.parametrize`.
    params : ParamParams
    progress : Progress, optional
    frames : callable, optional
        Returns the frames (k, n, 3) the last resort's tips are measured on (the
        reference first; the reference alone when not given); called only when the
        last resort is reached.
    alternative : callable, optional
        ``alternative(because, max_maps)`` returns another (ParamResult, QuadMesh) for
        the same target (the pipeline's: the field without its hard constraints),
        ``because`` telling what failed at the target, making at most ``max_maps``
        maps; called at most once.
    max_maps : int, optional
        Most maps made (the map's variants and the alternative's counted, though the
        alternative may make ``MIN_MAPS`` in any case): the retries beyond it are
        skipped for the last resort (``report["map_budget_spent"]``). Default
        :func:`map_budget` of the mesh and the field.

    Returns
    -------
    (ParamResult, QuadMesh)
        The quad mesh's ``report["maps_made"]`` counts the maps solved.
    """
    from ..param import parametrize

    maps_made = [0]  # maps solved, the map's own variants included
    n_singular = 0 if singular is None else len(singular)
    budget = max_maps if max_maps is not None else map_budget(conn.n_faces, n_singular)
    crowded = grid_too_small(conn, params, n_singular)
    if crowded:
        budget = 1  # the first map (without variants), then the last resort
    spent = [False]

    def made_at(p, rho=None):
        left = budget - maps_made[0]
        if maps_made[0] and left <= 0:
            spent[0] = True
            raise StageError("parametrization", f"{maps_made[0]} maps made, the most a run makes")
        # the map's own variants count: no more of them than the budget leaves
        p = p.replace(retries=min(p.retries, max(left - 1, 0)))
        try:
            pr = parametrize(
                conn,
                theta,
                period_jumps,
                singular,
                p,
                progress,
                hard_faces=hard_faces,
                hard_angle=hard_angle,
                density=density if rho is None else rho,
            )
        except StageError:
            maps_made[0] += 1
            raise
        maps_made[0] += 1 + int(pr.timings.get("variants tried", 0))
        return pr, quad_mesh_from_map(conn, pr)

    other = None
    if alternative is not None:

        def other(because):
            # what the budget leaves, and at least a search's least: the cow with hard
            # constraints at 0.51 at 4,591 quads spent 8 maps of its own, and the field
            # without them, given the one map left, got the fallback's quads where 5
            # maps of its own held
            pr2, qm2 = alternative(because, max(budget - maps_made[0], MIN_MAPS))
            maps_made[0] += int(qm2.report.get("maps_made", 1))
            spent[0] = spent[0] or bool(qm2.report.get("map_budget_spent"))
            return pr2, qm2

    costly = map_cost(conn.n_faces, n_singular) > COSTLY_MAP
    pr, qm = _search(conn, params, density, frames, made_at, other, alternative_first=costly)
    report = dict(qm.report, maps_made=maps_made[0])
    if crowded:
        report["grid_too_small"] = crowded
    if spent[0]:
        report["map_budget_spent"] = True
    return pr, replace(qm, report=report)


#: a search makes at most this many maps times triangles (the map's own variants and
#: the alternative's maps counted: a map's time grows with the triangles), and at
#: least MIN_MAPS, then goes to the last resort: a coarse target on a 23K-face cow
#: with hard constraints made 32 maps in two minutes and got the fallback's quads
#: all the same; a 1,664-face genus 3 needed 35 to find its map. At least the first
#: map and the large meshes' retries, each with a variant (elephant-poses at 200
#: quads found its map with the eighth)
MAP_BUDGET_FACES = 250_000
MIN_MAPS = 2 * (1 + LARGE_MESH_RETRIES)
#: ... where a map costs as many triangles as it has plus this many times the square of
#: its singular vertices: the rounding's work grows with the integer variables (about
#: five per singular vertex) squared, whatever the triangles. A 1,700-face genus-48
#: lattice (376 singular vertices) at 200 quads took 8 s a map and was given 147 maps
#: by its triangles alone (34 made, 632 s, before the fallback's quads)
SINGULAR_COST_FACES = 0.7


def map_cost(n_faces: int, n_singular: int = 0) -> float:
    """What a map of a mesh of ``n_faces`` triangles with a field of ``n_singular``
    singular vertices costs, in triangles (see :data:`SINGULAR_COST_FACES`)."""
    return max(int(n_faces), 1) + SINGULAR_COST_FACES * float(n_singular) ** 2


def map_budget(n_faces: int, n_singular: int = 0) -> int:
    """Most maps a search on a mesh of ``n_faces`` triangles with a field of
    ``n_singular`` singular vertices makes."""
    return max(MIN_MAPS, int(MAP_BUDGET_FACES // map_cost(n_faces, n_singular)))


#: a field whose maps cost more than this (:func:`map_cost`, in triangles: half a
#: minute a map here) has the alternative asked right after its first map fails,
#: before maps of its own again: elephant-gallop (85K faces) with hard constraints
#: at 0.42 (683 singular vertices, 114 without them) made 8 maps of its own (30-85 s
#: each), every one leaving a tenth of the surface uncovered, before the field
#: without them held with its first map in 13 s
COSTLY_MAP = 250_000


#: a quad mesh has at most as many interior vertices as quads plus twice its
#: components (Euler's formula), and a map at a target has about that many quads:
#: where the field has more singular vertices than this many times the target (plus
#: the components' two), no map at the target can put them on distinct grid points
CROWDED_GRID_FACTOR = 1.5


def quads_asked(conn, params) -> float:
    """The quad count ``params`` ask of the mesh of ``conn``: the target, or the area
    over the edge length squared."""
    return params.target_quads if params.edge_length <= 0 else float(conn.area.sum()) / params.edge_length**2


def grid_too_small(conn, params, n_singular: int) -> str:
    """Why a map at ``params``' target cannot hold the field's ``n_singular`` singular
    vertices (see :data:`CROWDED_GRID_FACTOR`), else ''. Such a search makes its first
    map only (its quads are kept if valid), then goes to the last resort: a 1,700-face
    genus-48 lattice (376 singular vertices) at 200 quads made 8 maps in 96 s before
    the fallback's quads."""
    quads = quads_asked(conn, params)
    n_comp = face_components(conn.F, conn.topo)[0]
    if n_singular <= CROWDED_GRID_FACTOR * quads + 2 * n_comp:
        return ""
    return (
        f"{n_singular} singular vertices for at most {quads + 2 * n_comp:.0f} interior grid vertices "
        f"at {quads:.0f} quads: one map made"
    )


#: quads more than this many times the target (or fewer than its inverse) are degraded
COUNT_RATIO_DEGRADED = 1.5


def degradation(qm, target: int = 0) -> tuple[int, int, float]:
    """How far a QuadMesh is from what was asked, for ranking (smaller is better):
    (invalid, components given the fallback's quads, how far its count is beyond
    :data:`COUNT_RATIO_DEGRADED` times the ``target`` or below its inverse, as
    |log(quads / target)| less log(ratio); 0 within it or without a target)."""
    r = qm.report
    invalid = int(not (r.get("validity") or {}).get("valid", False))
    fallback = len(r.get("fallback_components") or [])
    off = 0.0
    if target > 0 and qm.Q.shape[0]:
        off = max(0.0, abs(float(np.log(qm.Q.shape[0] / target))) - float(np.log(COUNT_RATIO_DEGRADED)))
    return invalid, fallback, off


def _search(conn, params, density, frames, made_at, alternative=None, alternative_first: bool = False):
    """:func:`map_and_quads`' search; ``made_at(params, rho=None)`` makes one map and
    its quads (``rho``: a density in place of ``density``, the caller's);
    ``alternative``: see :func:`map_and_quads`; ``alternative_first``: it is asked
    right after the first map fails (see :data:`COSTLY_MAP`)."""
    held: list = []

    def ask(because):  # the alternative, made once
        if not held:
            held.append(alternative(because))
        return held[0]

    pr, qm = _search_own(
        conn, params, density, frames, made_at, ask if alternative is not None else None, alternative_first
    )
    target = params.target_quads if params.edge_length <= 0 else 0
    if held and degradation(held[0][1], target) < degradation(qm, target):
        return held[0]
    return pr, qm


def _search_own(conn, params, density, frames, made_at, alternative=None, alternative_first: bool = False):
    """:func:`_search` but for the final choice against the alternative."""

    def maybe_made_at(p, rho=None):  # a retry that fails is one fewer to choose from
        try:
            return made_at(p, rho)
        except StageError:
            return None, None

    # a costly field's first map makes no variant when the alternative is asked next:
    # a variant costs a whole map (a minute on 85K faces with 700 singular vertices)
    # and the retries below include the alternate distance if the alternative fails
    cheap_first = alternative_first and alternative is not None
    pr, qm = made_at(params.replace(retries=0) if cheap_first else params)
    first = qm.report["validity"]
    if first["valid"]:
        return pr, qm
    # with an edge length the count the first map aims at stands for the target; the
    # finer maps shorten the edge length instead of raising the count
    count = params.target_quads if params.edge_length <= 0 else max(1, int(round(pr.report.quads_estimate)))

    def finer(f):
        if params.edge_length > 0:
            return params.replace(edge_length=params.edge_length / float(np.sqrt(f)))
        return params.replace(target_quads=int(round(params.target_quads * f)))

    def expected(p2):
        return count * (params.edge_length / p2.edge_length) ** 2 if params.edge_length > 0 else p2.target_quads

    ref = reference_topology(conn.V, conn.F, conn.topo)
    spacing = 1.0 / pr.h
    largest = int(np.argmax(ref.area))
    bad_first = invalid_components(conn, qm, spacing, ref)
    # where only components other than the largest fail (a bird's eyes, beak parts),
    # they get the fallback's quads rather than every component a finer map
    if largest not in bad_first:
        fixed = _fallback_for(conn, spacing, qm, ref, bad_first, widen=True, keep=largest)
        if fixed is not None:
            return pr, fixed
    because = "; ".join(first["problems"])
    # the maps made again untangle every fold: leaving small ones out saves time on
    # the first map, which holds in most cases
    params = params.replace(untangle_small_folds=True)

    def at_alternate(pr2, qm2):
        rep = dict(qm2.report, singularity_distance_raised_to=ALTERNATE_DISTANCE)
        return pr2, replace(qm2, report=dict(rep, singularity_distance_raised_because=because))

    def at_refined(pr2, qm2):
        rep = dict(qm2.report, refined_where_coarse=True)
        return pr2, replace(qm2, report=dict(rep, refined_because=because))

    def at_finer(pr2, qm2):
        rep = dict(qm2.report, target_raised_to=int(round(pr2.report.quads_estimate)))
        return pr2, replace(qm2, report=dict(rep, target_raised_because=because))

    # each component keeps the quads of the first map valid on it: the target's, else
    # the first retry's where it is valid (a bird's body at the target, an eye finer)
    pending = set(bad_first)
    picks: dict[int, tuple] = {}  # component -> (ParamResult, QuadMesh, how its report tells it)

    def merged():
        """The quads of each component from its pick, the others' from the target's
        map; told as the largest component's source tells it."""
        base_pr, base_qm, told = picks.get(largest, (pr, qm, lambda a, b: (a, b)))
        src = {c: p[1] for c, p in picks.items() if p[1] is not base_qm}
        if base_qm is not qm:
            src.update({c: qm for c in np.unique(quad_components(qm, ref)).tolist() if c not in picks})
        finer = [
            {"component": c, "made_at": int(round(p[0].report.quads_estimate))}
            for c, p in sorted(picks.items())
            if c != largest
        ]
        # checked at the target's spacing: the coarsest of the maps its parts come from
        rep = {"components_made_finer": finer} if finer else None
        out = with_components_from(conn, base_qm, spacing, src, ref, rep)
        return told(base_pr, out)

    tried = [(pr, qm, lambda a, b: (a, b))]  # each try and how its report tells what was done
    retries: list[tuple] = []  # (params, how its report tells it[, density])
    if params.min_singularity_distance < ALTERNATE_DISTANCE and not pr.timings.get("variants tried"):
        retries.append((params.replace(min_singularity_distance=ALTERNATE_DISTANCE), at_alternate))
    coarse = _coarse_faces(conn, pr, qm)
    if coarse.any():
        retries += [
            (params, at_refined, refined_density(conn.V, conn.F, coarse, spacing, r, density)) for r in REFINE_RATIOS
        ]
    retries += [(finer(f), at_finer) for f in FINER_FACTORS]
    if conn.n_faces > LARGE_MESH_FACES:  # a map costs half a minute there
        retries = retries[:LARGE_MESH_RETRIES]
    best_pr, best_qm = pr, qm
    tip_frames: list = []  # loaded once, when first needed
    tips_failed: set[int] = set()  # the quad meshes tips did not make valid
    wide_failed: set[int] = set()  # ... and wide tubes

    def alternative_at_target():
        """The alternative's map and quads when they hold at the target, else None."""
        if alternative is None:
            return None
        alt = alternative(because)
        return None if any(degradation(alt[1], count)) else alt

    def first_repaired(candidates, failed, repair):
        """The first of ``candidates``, least uncovered first, that ``repair(pr, qm)``
        makes valid (a QuadMesh, else None), told; each tried once."""
        for pr2, qm2, told in sorted(candidates, key=lambda t: t[1].report["validity"].get("uncovered_quads", np.inf)):
            if id(qm2) in failed:
                continue
            failed.add(id(qm2))
            repaired = repair(pr2, qm2)
            if repaired is not None:
                return told(pr2, repaired)
        return None

    def by_tips(candidates):
        """The first of ``candidates`` made valid by snapping its tips, told; else None."""
        if not tip_frames:
            tip_frames.append(None if frames is None else frames())
        return first_repaired(
            candidates, tips_failed, lambda pr2, qm2: _covered_by_tips(conn, qm2, 1.0 / pr2.h, tip_frames[0])
        )

    def by_wide_tubes(candidates):
        """The first of ``candidates`` made valid by :func:`_with_wide_tubes`, told; else None."""
        return first_repaired(candidates, wide_failed, lambda pr2, qm2: _with_wide_tubes(conn, pr2, qm2))

    if alternative_first:
        alt = alternative_at_target()
        if alt is not None:
            return alt
    for p2, told, *rho in retries:
        if told is at_finer and not picks and len(ref.euler) == 1:
            # before each finer map, the tries so far with their tips snapped, least
            # uncovered first (the nearer the target, the better), then with wide tubes
            at_target = by_tips(tried) or by_wide_tubes(tried)
            if at_target is not None:
                return at_target
        if told is at_finer:
            alt = alternative_at_target()  # before a finer map
            if alt is not None:
                return alt
        pr2, qm2 = maybe_made_at(p2, *rho)
        if qm2 is None or qm2.Q.shape[0] < MIN_RETRY_COUNT * expected(p2):
            # a retry with far fewer quads than asked (a strongly refined map can leave
            # most of its grid unextracted) is no answer, even when it covers the input
            continue
        tried.append((pr2, qm2, told))
        v = qm2.report["validity"]
        if len(v["problems"]) < len(best_qm.report["validity"]["problems"]):
            best_pr, best_qm = pr2, qm2
        if v["valid"] and len(ref.euler) == 1:
            return told(pr2, qm2)
        has = set(np.unique(quad_components(qm2, ref)).tolist())
        for c in pending & has - set(invalid_components(conn, qm2, 1.0 / pr2.h, ref)):
            picks[c] = (pr2, qm2, told)
        pending -= set(picks)
        if not pending:
            mpr, mqm = merged()
            if mqm.report["validity"]["valid"]:
                return mpr, mqm
            break
    # the last resort: the try nearest to valid by coverage alone, its tips snapped
    mpr, mqm = merged()
    if picks:
        covered = by_tips([(mpr, mqm, lambda a, b: (a, b))])
        if covered is not None:
            return covered
    covered = by_tips(tried) or (by_wide_tubes(tried) if len(ref.euler) == 1 else None)
    if covered is not None:
        return covered
    alt = alternative_at_target()
    if alt is not None:
        return alt
    # else the components whose quads are still not valid get the fallback's: on the
    # merged choice first (it keeps the count), then on the try with the fewest problems
    fixed = _fallback_for(conn, spacing, mqm, ref)
    if fixed is not None:
        return mpr, fixed
    final = (pr, qm) if best_qm is qm else at_finer(best_pr, best_qm)
    fixed = _fallback_for(conn, 1.0 / final[0].h, final[1], ref, widen=True)
    return final if fixed is None else (final[0], fixed)
