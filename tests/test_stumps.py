"""Tubes grown down a thin part that a hole opens onto (core.quads.stumps)."""

from __future__ import annotations

import numpy as np

from core.geometry import point_mesh_distances, quads_to_triangles
from core.quads.animation import embed_points
from core.quads.check import check_quad_mesh
from core.quads.fill import fill_holes

RADIUS, LENGTH, TIP = 0.15, 2.0, 0.3


def _horn(around: int = 24, rows: int = 40):
    """A tube open at z = 0 and closed by a cone at its far end: (V, F), outward."""
    t = 2 * np.pi * np.arange(around) / around
    z = np.linspace(0.0, LENGTH, rows + 1)
    V = np.concatenate(
        [np.stack([RADIUS * np.cos(np.tile(t, z.size)), RADIUS * np.sin(np.tile(t, z.size)), np.repeat(z, around)], 1)]
        + [np.array([[0.0, 0.0, LENGTH + TIP]])]
    )
    F = []
    for j in range(rows):
        for i in range(around):
            a, b = j * around + i, j * around + (i + 1) % around
            F += [[a, b, b + around], [a, b + around, a + around]]
    tip, last = V.shape[0] - 1, rows * around
    F += [[last + i, last + (i + 1) % around, tip] for i in range(around)]
    return V, np.array(F, np.int64)


def _quads_on_base(V, F, around: int = 8, rows: int = 6):
    """Quads covering the tube from its open end to about a third of its length."""
    spacing = 2 * np.pi * RADIUS / around
    t = 2 * np.pi * np.arange(around) / around
    z = spacing * np.arange(rows + 1)
    P = np.stack([RADIUS * np.cos(np.tile(t, z.size)), RADIUS * np.sin(np.tile(t, z.size)), np.repeat(z, around)], 1)
    Q = [
        [j * around + i, j * around + (i + 1) % around, (j + 1) * around + (i + 1) % around, (j + 1) * around + i]
        for j in range(rows)
        for i in range(around)
    ]
    face, bary, _ = embed_points(V, F, P)
    return np.array(Q, np.int64), face, bary, spacing


def test_a_hole_onto_an_uncovered_part_grows_a_tube_to_its_tip():
    V, F = _horn()
    Q, face, bary, spacing = _quads_on_base(V, F)
    checks = {}
    for grow in (False, True):
        Q2, f2, b2, rep = fill_holes(V, F, Q, face, bary, spacing, grow=grow)
        P2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
        checks[grow] = (rep, check_quad_mesh(V, F, Q2, P2, f2, spacing), Q2, P2)
    # closed by a fan, the hole leaves most of the tube uncovered
    rep, before, _, _ = checks[False]
    assert rep["stumps_grown"] == 0 and not before["valid"] and before["uncovered_quads"] > 5
    rep, after, Q2, P2 = checks[True]
    assert rep["stumps_grown"] == 1
    assert after["valid"], after["problems"]
    # every input vertex, the cone's tip included, is within a quad edge of the quads
    d = point_mesh_distances(V, P2, quads_to_triangles(Q2))
    assert d.max() < spacing
    # no quad collapsed to a line or a point
    d1, d2 = P2[Q2[:, 2]] - P2[Q2[:, 0]], P2[Q2[:, 3]] - P2[Q2[:, 1]]
    assert (0.5 * np.linalg.norm(np.cross(d1, d2), axis=1)).min() > 1e-3 * spacing**2
    # the rings keep the loop's vertex count: the tube is strips of 8 quads
    assert (Q2.shape[0] - Q.shape[0] - 4) % 8 == 0
    # and run down the tube: the new vertices lie on it, spread along its length
    new = P2[face.size :]
    assert np.abs(np.hypot(new[:, 0], new[:, 1])[new[:, 2] < LENGTH] - RADIUS).max() < 0.02
    assert new[:, 2].max() > LENGTH


def test_a_flat_hole_grows_nothing():
    # a plate of quads with a square hole four quads wide: the input in the middle of
    # the hole is uncovered, but in the hole's plane, not beyond it
    n = 12
    x = np.linspace(0.0, 1.0, 4 * n + 1)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange(X.size).reshape(X.shape)
    F = np.concatenate(
        [
            np.stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()], 1),
            np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()], 1),
        ]
    )
    g = np.arange(X.size).reshape(X.shape)[::4, ::4]
    Q = np.array(
        [
            [g[i, j], g[i + 1, j], g[i + 1, j + 1], g[i, j + 1]]
            for i in range(n)
            for j in range(n)
            if not (4 <= i < 8 and 4 <= j < 8)
        ]
    )
    spacing = 1.0 / n
    used = np.unique(Q)
    remap = np.full(X.size, -1)
    remap[used] = np.arange(used.size)
    face, bary, _ = embed_points(V, F, V[used])
    _, _, _, rep = fill_holes(V, F, remap[Q], face, bary, spacing, grow=True)
    assert rep["stumps_grown"] == 0 and rep["holes_filled"] == 1


def test_a_part_wider_than_the_first_fills_allow_grows_with_wide_tubes():
    from core.quads.fill import WIDE_TUBE_RADIUS_QUAD_EDGES
    from core.quads.stumps import MAX_PART_RADIUS_QUAD_EDGES

    V, F = _horn()
    # quads of a twentieth of the tube's circumference: its radius is 3.2 quad edges
    Q, face, bary, spacing = _quads_on_base(V, F, around=20, rows=14)
    assert MAX_PART_RADIUS_QUAD_EDGES < RADIUS / spacing < WIDE_TUBE_RADIUS_QUAD_EDGES
    out = {}
    for radius in (MAX_PART_RADIUS_QUAD_EDGES, WIDE_TUBE_RADIUS_QUAD_EDGES):
        Q2, f2, b2, rep = fill_holes(V, F, Q, face, bary, spacing, grow=True, tube_radius=radius)
        P2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
        out[radius] = (rep["stumps_grown"], check_quad_mesh(V, F, Q2, P2, f2, spacing))
    grown, check = out[MAX_PART_RADIUS_QUAD_EDGES]
    assert grown == 0 and not check["valid"] and check["uncovered_quads"] > 5
    grown, check = out[WIDE_TUBE_RADIUS_QUAD_EDGES]
    assert grown == 1 and check["valid"], check["problems"]


def _plate_with_needle(cells: int = 48, length: float = 0.3, radius: float = 0.012):
    """A unit plate in z = 0 with a thin capped tube standing on a 2 x 2-cell hole
    centred at (25/48, 25/48): (V, F), outward +z."""
    from core.geometry import boundary_loops
    from core.io.corpus import _compact, _fan, _stitch

    x = np.linspace(0.0, 1.0, cells + 1)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange(X.size).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    keep = np.ones((cells, cells), bool)
    keep[24:26, 24:26] = False
    F = np.concatenate([np.stack([a[keep], b[keep], c[keep]], 1), np.stack([a[keep], c[keep], d[keep]], 1)])
    (loop,) = [lp for lp in boundary_loops(F) if lp.size == 8]
    centre = V[loop].mean(0)
    rel = V[loop] - centre
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    circle = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], 1)
    Vs, Fs, n, prev = [V], [F], V.shape[0], loop
    for k in range(1, 21):
        ring = n + np.arange(loop.size)
        Vs.append(centre + [0.0, 0.0, length * k / 20] + radius * circle)
        Fs.append(_stitch(prev, ring))
        prev, n = ring, n + loop.size
    Vs.append((centre + [0.0, 0.0, length + radius])[None])
    Fs.append(_fan(prev, n))
    return _compact(np.concatenate(Vs), np.concatenate(Fs))


def test_quads_that_pass_by_a_thin_part_are_opened_at_its_base_and_grow_down_it():
    from core.quads.check import farther_than
    from core.quads.stumps import stump_openings

    V, F = _plate_with_needle()
    n = 12
    g = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange(X.size).reshape(X.shape)
    Q = np.stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()], 1)
    face, bary, _ = embed_points(V, F, P)
    spacing = 1.0 / n
    far = farther_than(V, P, Q, spacing)
    assert far.sum() > 20  # the needle, 3.6 quad edges tall, is uncovered; there is no hole to grow from
    _, _, _, rep = fill_holes(V, F, Q, face, bary, spacing, grow=True)
    assert rep["stumps_grown"] == 0
    labels = np.zeros(F.shape[0], np.int64)
    opening, aims = stump_openings(V, F, labels, Q, P, face, far, spacing)
    # the fan round the quad vertex nearest the needle's base, (0.5, 0.5)
    centre = int(np.argmin(np.linalg.norm(P - [0.5, 0.5, 0.0], axis=1)))
    assert np.array_equal(np.nonzero(opening)[0], np.nonzero((Q == centre).any(axis=1))[0])
    assert len(aims) == 1 and far[next(iter(aims.values()))]
    Q2, f2, b2, rep = fill_holes(V, F, Q[~opening], face, bary, spacing, grow=True, aims=aims)
    P2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
    assert rep["stumps_grown"] == 1
    chk = check_quad_mesh(V, F, Q2, P2, f2, spacing)
    assert chk["valid"], chk["problems"]
    assert not farther_than(V, P2, Q2, spacing).any()


def test_a_sphere_with_tusks_holds_with_its_first_map():
    from core.io.corpus import corpus_sequence
    from core.pipeline import Pipeline, PipelineParams

    seq = corpus_sequence("tusks")
    pipe = Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=250)))
    qm = pipe.extraction()
    r = qm.report
    # (before the openings: refined where coarse, 4 maps)
    assert r["validity"]["valid"] and r["maps_made"] == 1 and not r.get("refined_where_coarse")
    assert r["quads_opened_for_stumps"] > 0 and r["stumps_grown"] == 2
