"""A handle the extraction left out is joined by a tube, not pinched off by two fans."""

import numpy as np

from core.quads.check import check_quad_mesh, quad_boundary_loops, reference_topology
from core.quads.fill import fill_holes
from core.quads.tubes import tube_quads


def _torus_grid(nu=16, nv=8, R=2.0, r=0.7):
    """A torus as a quad grid and the same grid split into triangles."""
    u = 2 * np.pi * np.arange(nu) / nu
    v = 2 * np.pi * np.arange(nv) / nv
    uu, vv = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(R + r * np.cos(vv)) * np.cos(uu), (R + r * np.cos(vv)) * np.sin(uu), r * np.sin(vv)], -1)
    V = V.reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    Q = []
    for i in range(nu):
        for j in range(nv):
            a, b = idx[i, j], idx[(i + 1) % nu, j]
            c, d = idx[(i + 1) % nu, (j + 1) % nv], idx[i, (j + 1) % nv]
            Q.append([a, b, c, d])
    Q = np.array(Q, np.int64)
    F = np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])
    # each quad vertex on the triangle where it is a corner
    face = np.empty(V.shape[0], np.int64)
    bary = np.zeros((V.shape[0], 3))
    for t, tri in enumerate(F.tolist()):
        for k, x in enumerate(tri):
            face[x], bary[x] = t, np.eye(3)[k]
    return V, F, Q, face, bary, 2 * np.pi * R / nu


def _euler(Q):
    e = np.unique(np.sort(np.concatenate([Q[:, [0, 1]], Q[:, [1, 2]], Q[:, [2, 3]], Q[:, [3, 0]]]), 1), axis=0)
    return np.unique(Q).size - len(e) + len(Q)


def test_a_band_left_out_of_a_torus_comes_back_as_a_tube():
    V, F, Q, face, bary, spacing = _torus_grid()
    # the quads of one meridian band left out, as extraction does where a thin handle folds
    band = np.arange(Q.shape[0]) // 8 == 0
    Qh = Q[~band]
    assert len(quad_boundary_loops(Qh)) == 2 and _euler(Qh) == 0
    ref = reference_topology(V, F)
    Q2, f2, b2, rep = fill_holes(V, F, Qh, face, bary, spacing, ref)
    assert rep["handles_joined"] == 1
    assert rep["filled_quads"] == Q2.shape[0] - Qh.shape[0] > 0
    assert _euler(Q2) == 0 and not quad_boundary_loops(Q2)
    P = np.einsum("qi,qij->qj", b2, V[F[f2]])
    check = check_quad_mesh(V, F, Q2, P, f2, spacing, 0, ref)
    assert check["valid"], check["problems"]


def test_a_sphere_like_band_is_still_closed_by_fans():
    # a hole pair on a torus whose quads keep the handle elsewhere: nothing to join
    V, F, Q, face, bary, spacing = _torus_grid()
    one = np.zeros(Q.shape[0], bool)
    one[[3, 40]] = True  # two single quads, far apart
    Q2, _, _, rep = fill_holes(V, F, Q[~one], face, bary, spacing, reference_topology(V, F))
    assert rep["handles_joined"] == 0 and rep["holes_filled"] == 2 and _euler(Q2) == 0


def test_tube_between_loops_of_different_lengths_is_manifold_and_oriented():
    # loop A (6 vertices) around loop B (4) in the plane, both as quads would run them
    # (A counter-clockwise outside, B clockwise inside: the annulus between them is the tube)
    t6 = 2 * np.pi * np.arange(6) / 6
    t4 = -2 * np.pi * np.arange(4) / 4
    P = np.concatenate(
        [np.stack([2 * np.cos(t6), 2 * np.sin(t6), 0 * t6], 1), np.stack([np.cos(t4), np.sin(t4), 0 * t4], 1)]
    )
    A, B = np.arange(6), 6 + np.arange(4)
    # the existing quads traverse A's edges A[i] -> A[i+1] and B's B[j] -> B[j+1]
    existing = {(int(A[i]), int(A[(i + 1) % 6])) for i in range(6)} | {
        (int(B[j]), int(B[(j + 1) % 4])) for j in range(4)
    }
    quads = tube_quads(A, B, P, {tuple(sorted(e)) for e in existing})
    assert quads is not None and len(quads) == 5  # b + (a - b) / 2
    directed = [(q[k], q[(k + 1) % 4]) for q in quads for k in range(4)]
    assert len(set(directed)) == len(directed)  # no edge twice the same way
    for e in existing:  # each loop edge once, the other way round
        assert directed.count((e[1], e[0])) == 1 and e not in directed
    rungs = [e for e in directed if (e[0] < 6) != (e[1] < 6)]
    for x, y in rungs:  # every rung shared by two tube quads, once each way
        assert (y, x) in rungs
    assert all(len(set(q)) == 4 for q in quads)
