"""Distances from the quads around each input vertex, over frames."""

import numpy as np

from core.geometry import point_mesh_distances, quads_to_triangles
from core.quads.nearby import distances_to_quads, farthest_over_frames


def _grid(n, x0=0.0, y0=0.0, z=0.0, size=1.0):
    """An n x n grid of quads on the square [x0, x0 + size] x [y0, y0 + size] at height z."""
    t = np.linspace(0.0, size, n + 1)
    xx, yy = np.meshgrid(t + x0, t + y0, indexing="ij")
    P = np.stack([xx, yy, np.full_like(xx, z)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).reshape(-1)
    Q = np.stack([a, a + n + 1, a + n + 2, a + 1], 1)
    return P, Q


def test_equals_the_distance_to_all_quads_under_a_rigid_motion():
    rng = np.random.default_rng(3)
    P0, Q = _grid(8)
    P0 = P0 + np.c_[np.zeros((len(P0), 2)), 0.05 * rng.normal(size=len(P0))]  # not flat
    X0 = np.c_[rng.uniform(-0.2, 1.2, (300, 2)), rng.normal(scale=0.3, size=300)]
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    frames = np.stack([X0, X0 @ R.T + 2.0])
    P = np.stack([P0, P0 @ R.T + 2.0])
    d = farthest_over_frames(frames, P, Q)
    exact = point_mesh_distances(X0, P0, quads_to_triangles(Q))
    assert np.allclose(d, exact, atol=1e-12)


def test_a_vertex_whose_reference_neighbours_are_another_part_is_measured_against_all():
    # part A's quads at z = 0; part B's further along x. The input vertex lies over A
    # on the reference (a contact: its closest quads are A's) and rises with B on
    # frame 1, where B's quads are nearer to it than A's
    A, QA = _grid(4)
    B, QB = _grid(4, x0=1.2, z=0.05)
    P0 = np.concatenate([A, B])
    Q = np.concatenate([QA, QB + len(A)])
    P1 = P0.copy()
    P1[len(A) :, 2] = 1.0
    v0 = np.array([[0.5, 0.5, 0.05]])
    v1 = np.array([[0.5, 0.5, 1.0]])
    d = farthest_over_frames(np.stack([v0, v1]), np.stack([P0, P1]), Q)
    T = quads_to_triangles(Q)
    exact = max(point_mesh_distances(v0, P0, T)[0], point_mesh_distances(v1, P1, T)[0])
    assert np.isclose(exact, 0.7)  # to B's edge at x = 1.2 on frame 1 (A's quads are 1.0 away)
    assert np.isclose(d[0], exact)


def test_farther_than_matches_the_distance_to_the_quads():
    from core.quads.check import farther_than

    # a 6 x 6 grid of unit quads in z = 0 with one unused vertex far away
    n = 6
    Vq, Q = _grid(n, size=float(n))
    Vq = np.concatenate([Vq, [[50.0, 50.0, 0.0]]])
    rng = np.random.default_rng(1)
    P = rng.uniform([-3, -3, -2], [n + 3, n + 3, 2], size=(2000, 3))
    P[0] = [50.0, 50.0, 0.0]  # on the unused vertex: far from every quad
    d = point_mesh_distances(P, Vq, quads_to_triangles(Q))
    for distance in (0.3, 1.0, 2.5):
        far = farther_than(P, Vq, Q, distance)
        np.testing.assert_array_equal(far, d > distance)
        assert far[0] and 0 < far.sum() < P.shape[0]


def test_distances_to_a_few_quads_are_the_largest_over_the_frames():
    rng = np.random.default_rng(5)
    P0, Q = _grid(3)
    P0 = P0 + np.c_[np.zeros((len(P0), 2)), 0.1 * rng.normal(size=len(P0))]
    frames_P = np.stack([P0, P0 * np.array([1.0, 1.0, -2.0]), P0 + 0.3 * rng.normal(size=P0.shape)])
    X = rng.uniform(-0.5, 1.5, (3, 40, 3))
    d = distances_to_quads(X, frames_P, Q)
    exact = np.max([point_mesh_distances(X[k], frames_P[k], quads_to_triangles(Q)) for k in range(3)], axis=0)
    assert np.allclose(d, exact, rtol=1e-9, atol=1e-12)
    assert np.isinf(distances_to_quads(X, frames_P, Q[:0])).all()
