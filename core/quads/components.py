"""Quad meshes assembled component by component.

The input's connected components are quadrangulated together by one map, but they
succeed or fail apart: a bird's body may be valid at the target while an eye needs a
finer grid and a beak part defeats every map. A quad never spans two components
(the hole filling keeps its vertices on their own component), so a quad mesh can take
each component's quads from a different source: the map at the target, a finer try,
or the fallback (:func:`~core.quads.fallback.component_quads`). This module checks the
components one by one and swaps their quads.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..geometry import carry
from .check import UNCOVERED_QUADS, check_quad_mesh, reference_topology


def quad_components(qm, ref) -> np.ndarray:
    """(f,) int64: the input component of each quad of ``qm`` (that of its first
    corner's triangle)."""
    if qm.Q.size == 0:
        return np.zeros(0, np.int64)
    return ref.labels[qm.face[qm.Q[:, 0]]]


def invalid_components(conn, qm, spacing: float, ref=None, any_uncovered: bool = False) -> list[int]:
    """The input components whose quads, checked on their own, are not valid.

    Parameters
    ----------
    conn : FaceConnection
        Of the reference mesh.
    qm : QuadMesh
    spacing : float
        Quad edge length.
    ref : ReferenceTopology, optional
    any_uncovered : bool
        Also those leaving any of their input uncovered, within the tolerance or not
        (components each within it can add up past it).

    Returns
    -------
    list of int
        Component labels (``ref.labels``) having quads, in increasing order; a
        component with quads reaching into another is invalid.
    """
    out = []
    for c, chk in component_checks(conn, qm, spacing, ref).items():
        if chk is None or not chk["valid"] or (any_uncovered and chk["uncovered_quads"] > 0):
            out.append(c)
    return out


def component_checks(conn, qm, spacing: float, ref=None) -> dict[int, dict | None]:
    """:func:`~core.quads.check.check_quad_mesh` of each input component's quads on
    their own, by component label (``ref.labels``), for the components having quads
    in increasing order; None for one whose quads reach into another."""
    ref = ref or reference_topology(conn.V, conn.F, conn.topo)
    if qm.Q.size == 0:
        return {}
    lab_q = quad_components(qm, ref)
    out: dict[int, dict | None] = {}
    for c in np.unique(lab_q).tolist():
        tri = np.nonzero(ref.labels == c)[0]
        verts, Ql = np.unique(qm.Q[lab_q == c], return_inverse=True)
        local = np.full(conn.F.shape[0], -1, np.int64)
        local[tri] = np.arange(tri.size)
        F_c = conn.F[tri]
        face_c = local[qm.face[verts]]
        if (face_c < 0).any():
            out[int(c)] = None
            continue
        ref_c = reference_topology(conn.V, F_c)
        out[int(c)] = check_quad_mesh(conn.V, F_c, Ql.reshape(-1, 4), qm.V[verts], face_c, spacing, 0, ref_c)
    return out


def _parts_of(qm, ref, comps: list[int]):
    """(Q, face, bary, pinned) of the quads of ``comps`` in ``qm``, vertices
    renumbered from 0."""
    keep = np.isin(quad_components(qm, ref), comps)
    verts, Ql = np.unique(qm.Q[keep], return_inverse=True)
    pinned = np.zeros(verts.size, bool) if qm.pinned is None else qm.pinned[verts]
    return Ql.reshape(-1, 4), qm.face[verts], qm.bary[verts], pinned


def replace_components(conn, qm, spacing: float, parts: list, ref=None, report: dict | None = None):
    """``qm`` with the quads of some components replaced, re-checked.

    Parameters
    ----------
    conn : FaceConnection
    qm : QuadMesh
        The quad mesh whose other components are kept.
    spacing : float
    parts : list of (comps, Q, face, bary, pinned)
        Each: the component labels it replaces (their quads in ``qm`` are dropped),
        and its quads ``Q (f, 4) int`` on its own vertices ``face (q,) int``,
        ``bary (q, 3) float``, ``pinned (q,) bool``.
    ref : ReferenceTopology, optional
    report : dict, optional
        Entries added to the report.

    Returns
    -------
    QuadMesh
        A new quad mesh; its ``validity`` is the whole mesh's check, with the map's
        fold figures kept.
    """
    from .extraction import quad_mesh_report

    ref = ref or reference_topology(conn.V, conn.F, conn.topo)
    gone = [int(c) for p in parts for c in p[0]]
    keep = ~np.isin(quad_components(qm, ref), gone)
    old_pinned = np.zeros(qm.face.size, bool) if qm.pinned is None else qm.pinned
    Qs, faces, barys, pins = [qm.Q[keep]], [qm.face], [qm.bary], [old_pinned]
    n = qm.face.size
    for _, Qp, fp, bp, pp in parts:
        Qs.append(np.asarray(Qp, np.int64).reshape(-1, 4) + n)
        faces.append(fp)
        barys.append(bp)
        pins.append(pp)
        n += len(fp)
    Q, face, bary, pinned = (np.concatenate(a) for a in (Qs, faces, barys, pins))
    used = np.zeros(face.size, bool)
    used[Q.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    Q, face, bary, pinned = remap[Q], face[used], bary[used], pinned[used]
    v = qm.report["validity"]
    V = carry(conn.V, conn.F, face, bary)
    check = check_quad_mesh(conn.V, conn.F, Q, V, face, spacing, v.get("flipped", 0), ref)
    check.update({k: v[k] for k in ("map_flipped", "fold_region_triangles") if k in v})
    out = dict(qm.report, **quad_mesh_report(Q, face.size), validity=check)
    out.update(report or {})
    return replace(qm, V=V, Q=Q, face=face, bary=bary, report=out, pinned=pinned if pinned.any() else None)


def with_fallback_components(conn, qm, spacing: float, comps, ref=None):
    """``qm`` with the quads of the input components ``comps`` replaced by the
    fallback's (:func:`~core.quads.fallback.component_quads`: their triangles,
    decimated as far as the coverage check allows, made into quads), re-checked;
    the report's ``fallback_components`` lists them. Where that leaves the quads
    invalid and these components leave some input uncovered, the fewest of them
    that can bring it within the tolerance (most uncovered first), then all of
    them, are decimated again until every vertex is within the tolerance; the
    first of those that is valid is kept, else the one leaving the least
    uncovered."""
    from .fallback import component_quads

    comps = [int(c) for c in comps]
    if not comps:
        return qm
    ref = ref or reference_topology(conn.V, conn.F, conn.topo)
    listed = sorted(set(qm.report.get("fallback_components", [])) | set(comps))

    def made(strict: set):
        parts = []
        for c in comps:
            faces = np.nonzero(ref.labels == c)[0]
            Qc, fc, bc = component_quads(conn.V, conn.F, faces, float(ref.area[c]) / spacing**2, c not in strict)
            parts.append(([c], Qc, fc, bc, np.zeros(fc.size, bool)))
        return replace_components(conn, qm, spacing, parts, ref, {"fallback_components": listed})

    # decimated as far as the coverage check allows
    out = made(set())
    if out.report["validity"]["valid"]:
        return out
    # then, where these components leave input uncovered (each within the tolerance,
    # many can add up past it: a bird's eighteen beak and eye parts), the fewest of
    # them, most uncovered first, decimated until every vertex is within the
    # tolerance, as far as that leaves less than the tolerance uncovered in all;
    # then all of them
    checks = component_checks(conn, out, spacing, ref)
    left = {c: float(np.inf) for c in comps}
    for c in comps:
        chk = checks.get(c)
        if chk is not None:
            left[c] = chk["uncovered_quads"]
    uncovered = sorted((c for c in comps if left[c] > 0), key=lambda c: -left[c])
    if not uncovered:
        return out
    total = out.report["validity"]["uncovered_quads"]
    strict: set = set()
    for c in uncovered:
        if total < UNCOVERED_QUADS and strict:
            break
        strict.add(c)
        total -= left[c]
    tries = [strict] + ([set(uncovered)] if strict != set(uncovered) else [])
    best = out
    for chosen in tries:
        out2 = made(chosen)
        if out2.report["validity"]["valid"]:
            return out2
        if out2.report["validity"]["uncovered_quads"] < best.report["validity"]["uncovered_quads"]:
            best = out2
    return best


def with_components_from(conn, qm, spacing: float, picks: dict, ref=None, report: dict | None = None):
    """``qm`` with the quads of each component ``c`` in ``picks`` taken from the quad
    mesh ``picks[c]`` (another map of the same input), re-checked.

    ``report`` entries are added to the result's report (what each component's
    source was).
    """
    if not picks:
        return qm
    ref = ref or reference_topology(conn.V, conn.F, conn.topo)
    by_source: dict[int, tuple] = {}
    for c, src in picks.items():
        by_source.setdefault(id(src), (src, []))[1].append(int(c))
    parts = [(comps, *_parts_of(src, ref, comps)) for src, comps in by_source.values()]
    return replace_components(conn, qm, spacing, parts, ref, report)
