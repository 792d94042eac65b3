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

Holes are the quad mesh's boundary loops that do not follow an input boundary
(:func:`~core.quads.check.classify_quad_loops`), or follow one smaller than a few quads.
Before, vertices where quads touch at a corner only are split, and pieces cut off
from the rest of their component are dropped.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .animation import embed_points
from .check import SMALL_LOOP_QUAD_EDGES, classify_quad_loops, quad_boundary_loops, reference_topology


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
    todo = deque()
    for k, lp in loop_of.items():
        if lp == h:
            (q, j), = emap[k]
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
                    path, exit_j = [], j
                    while q is not None:
                        path.append((q, entry[q], exit_j))
                        prev = parent[q]
                        q, exit_j = (prev if prev is not None else (None, None))
                    return path[::-1]
                continue
            q2, j2 = others[0]
            if q2 not in parent:
                parent[q2], entry[q2] = (q, j), j2
                todo.append(q2)
    return None


def _split_along(Q: np.ndarray, path: list[tuple[int, int, int]], mid: dict[tuple[int, int], int],
                 centre: dict[int, int]) -> np.ndarray:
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
    inc = sp.coo_matrix((np.ones(Q.size), (np.repeat(np.arange(Q.shape[0]), 4), Q.reshape(-1))),
                        shape=(Q.shape[0], n)).tocsr()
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


def fill_holes(V_ref: np.ndarray, F_ref: np.ndarray, Q: np.ndarray, face: np.ndarray, bary: np.ndarray,
               spacing: float, ref=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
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

    Returns
    -------
    Q : (f', 4) int64
    face : (q', ) int64
    bary : (q', 3) float64
        The quad mesh with the holes closed (new vertices appended).
    report : dict
        ``holes_filled``, ``filled_quads``, ``chords_inserted``, ``holes_left`` (holes
        that could not be closed: an odd hole whose every strip returns to it, or a
        hole whose boundary touches itself where a fan would need it twice).
    """
    V_ref = np.asarray(V_ref, np.float64)
    F_ref = np.asarray(F_ref, np.int64)
    Q = np.asarray(Q, np.int64).reshape(-1, 4).copy()
    face = np.asarray(face, np.int64).copy()
    bary = np.asarray(bary, np.float64).copy()
    ref = ref or reference_topology(V_ref, F_ref)
    report = dict(holes_filled=0, filled_quads=0, chords_inserted=0, holes_left=0, fragments_dropped=0,
                  pinched_vertices_split=0)
    if Q.size == 0:
        return Q, face, bary, report

    def positions(fc, bc):
        return np.einsum("qi,qij->qj", bc, V_ref[F_ref[fc]])

    def add_vertices(points):
        nonlocal face, bary
        f_new, b_new, _ = embed_points(V_ref, F_ref, points)
        start = face.size
        face = np.concatenate([face, f_new])
        bary = np.concatenate([bary, b_new])
        return np.arange(start, start + len(points))

    def holes_now():
        loops = quad_boundary_loops(Q)
        owner, _, per = classify_quad_loops(V_ref, F_ref, positions(face, bary), loops, spacing, ref)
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
        return loops, (owner < 0) | (small & even) | extra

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
    # odd holes first: one poly-chord each, towards another odd hole or the input's boundary
    given_up: set[tuple[int, ...]] = set()
    for _ in range(4 * len(quad_boundary_loops(Q)) + 4):
        loops, hole = holes_now()
        odd = [i for i, lp in enumerate(loops) if hole[i] and lp.size % 2 == 1
               and tuple(sorted(lp.tolist())) not in given_up]
        if not odd:
            break
        h = odd[0]
        loop_of = {}
        for i, lp in enumerate(loops):
            for a, b in zip(lp.tolist(), np.roll(lp, -1).tolist()):
                loop_of[(a, b) if a < b else (b, a)] = i
        emap = _edge_map(Q)

        def accept(lp, strict=True):
            # another odd hole or an input boundary takes the extra edge; an even
            # hole would only pass the problem on
            return not hole[lp] or loops[lp].size % 2 == 1 or not strict

        path = _chord_path(Q, emap, loop_of, h, accept) or _chord_path(
            Q, emap, loop_of, h, lambda lp: accept(lp, strict=False))
        if path is None:
            given_up.add(tuple(sorted(loops[h].tolist())))
            continue
        P = positions(face, bary)
        keys = set()
        for q, ji, jo in path:
            for j in (ji, jo):
                a, b = int(Q[q, j]), int(Q[q, (j + 1) % 4])
                keys.add((a, b) if a < b else (b, a))
        keys = sorted(keys)
        ids = add_vertices(np.array([0.5 * (P[a] + P[b]) for a, b in keys]))
        mid = dict(zip(keys, ids.tolist()))
        turns = [q for q, ji, jo in path if (jo - ji) % 2]
        centre = {}
        if turns:
            centre = dict(zip(turns, add_vertices(P[Q[turns]].mean(axis=1)).tolist()))
        Q = _split_along(Q, path, mid, centre)
        report["chords_inserted"] += 1

    # then every even hole: one quad, or a fan around a centre vertex
    loops, hole = holes_now()
    new_quads = []
    centres = []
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
        centres.append(positions(face[ring], bary[ring]).mean(axis=0))
        for k in range(n // 2):
            new_quads.append([c, int(ring[(2 * k + 2) % n]), int(ring[2 * k + 1]), int(ring[2 * k])])
        report["holes_filled"] += 1
    if centres:
        add_vertices(np.array(centres))
    if new_quads:
        report["filled_quads"] = len(new_quads)
        Q = np.concatenate([Q, np.array(new_quads, np.int64)])
    report["holes_left"] += len(given_up)
    # vertices of dropped fragments go too
    used = np.zeros(face.size, bool)
    used[Q.reshape(-1)] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        Q, face, bary = remap[Q], face[used], bary[used]
    return Q, face, bary, report


def fill_quad_mesh(conn, qm, spacing: float, ref=None):
    """:func:`fill_holes` on an extracted :class:`~core.quads.extraction.QuadMesh`; returns a
    new QuadMesh whose report carries the fill figures and the updated topology."""
    from .extraction import quad_mesh_report

    Q, face, bary, rep = fill_holes(conn.V, conn.F, qm.Q, qm.face, qm.bary, spacing, ref)
    if not (rep["filled_quads"] or rep["chords_inserted"] or rep["fragments_dropped"] or rep["pinched_vertices_split"]):
        report = dict(qm.report, **rep)
        return replace(qm, report=report)
    V = np.einsum("qi,qij->qj", bary, conn.V[conn.F[face]])
    report = dict(qm.report)
    report.update(quad_mesh_report(Q, face.size))
    report.update(rep)
    return replace(qm, V=V, Q=Q, face=face, bary=bary, report=report)


def quad_mesh_from_map(conn, pr):
    """The quad mesh of an integer-grid map: extraction, then :func:`fill_quad_mesh`.

    Parameters
    ----------
    conn : FaceConnection
        Of the reference mesh.
    pr : ParamResult
        The map (its ``uv`` and grid scale ``h``).
    """
    from .check import check_quad_mesh
    from .extraction import extract_quads

    ref = reference_topology(conn.V, conn.F, conn.topo)
    qm = fill_quad_mesh(conn, extract_quads(conn, pr.uv), 1.0 / pr.h, ref)
    check = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h, pr.report.flipped, ref)
    return replace(qm, report=dict(qm.report, validity=check))
