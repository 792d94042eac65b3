"""Points sliding along the open boundary (core/quads/rim.py)."""

from __future__ import annotations

import numpy as np

from core.geometry import edge_topology
from core.io import demo
from core.quads.rim import at_corner, mesh_rim, on_rim, rim_points, slide


def _plate(n: int = 4):
    V, F = demo.grid(n, n)  # the unit square, edges 1 / n long
    return V, F, edge_topology(F)


def _position(V, rim, k, t):
    return (1.0 - t)[:, None] * V[rim.a[k]] + t[:, None] * V[rim.b[k]]


def test_the_rim_of_a_plate_is_one_closed_loop_with_four_corners():
    V, F, topo = _plate()
    rim = mesh_rim(V, F, topo, window=0.25)
    assert rim.a.size == 16 and np.allclose(rim.length, 0.25)
    assert (rim.next >= 0).all() and (rim.prev >= 0).all()
    assert np.array_equal(rim.a[rim.next], rim.b)  # each edge ends where the next starts
    corners = V[rim.a[rim.corner]]
    assert corners.shape[0] == 4
    assert np.allclose(np.sort(corners[:, :2].sum(1)), [0.0, 1.0, 1.0, 2.0])
    assert mesh_rim(*demo.icosphere(1), edge_topology(demo.icosphere(1)[1])) is None


def test_a_point_slides_across_vertices_but_stops_at_a_corner():
    V, F, topo = _plate()
    rim = mesh_rim(V, F, topo, window=0.25)
    # mid-way along the edge after a corner's
    k0 = int(np.nonzero(rim.corner)[0][0])
    k = np.array([rim.next[k0]])
    p0 = _position(V, rim, k, np.array([0.5]))
    k1, t1 = slide(rim, k, np.array([0.5]), np.array([0.25]))  # one edge along
    assert np.isclose(np.linalg.norm(_position(V, rim, k1, t1) - p0), 0.25)
    # far backwards: stops on the corner at the start of the side, not past it
    k2, t2 = slide(rim, k, np.array([0.5]), np.array([-5.0]))
    assert np.allclose(_position(V, rim, k2, t2), V[rim.a[k0]])
    assert at_corner(rim, k2, t2).all()
    # far forwards: stops at the side's far corner
    k3, t3 = slide(rim, k, np.array([0.5]), np.array([5.0]))
    end = _position(V, rim, k3, t3)[0]
    assert np.isclose(np.abs(end[:2] - 0.5).min(), 0.5) and np.isclose(np.abs(end[:2] - 0.5).max(), 0.5)


def test_boundary_points_round_trip_through_faces_and_barycentric_coordinates():
    V, F, topo = _plate()
    rim = mesh_rim(V, F, topo)
    rng = np.random.default_rng(2)
    k = rng.integers(0, rim.a.size, 20)
    t = rng.random(20)
    face, bary = rim_points(rim, k, t)
    on, k2, t2 = on_rim(rim, topo, face, bary)
    assert on.all()
    np.testing.assert_allclose(_position(V, rim, k2, t2), _position(V, rim, k, t), atol=1e-12)
    # a point inside is not on the rim
    on, k3, _ = on_rim(rim, topo, np.array([0]), np.array([[0.3, 0.3, 0.4]]))
    assert not on[0] and k3[0] == -1
