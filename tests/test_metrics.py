import numpy as np

from core.evaluation.metrics import corner_angles, evaluate_frames, scaled_jacobians, summarize, surface_distance
from core.io import demo
from core.io.sequence import MeshSequence


def _quad_grid(n, size=1.0):
    u = np.linspace(0, size, n + 1)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    V = np.stack([uu.ravel(), vv.ravel(), np.zeros(uu.size)], 1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    Q = np.stack([a, a + n + 1, a + n + 2, a + 1], 1)
    return V, Q


def test_hausdorff_of_an_offset_plane_is_the_offset():
    V, F = demo.grid(10, 10)
    W, Q = _quad_grid(7)
    from core.evaluation.metrics import quads_to_triangles

    h, md = surface_distance(V, F, W + [0, 0, 0.01], quads_to_triangles(Q), samples=5000)
    assert abs(h - 0.01) < 1e-9 and abs(md - 0.01) < 1e-9
    # a bump: the one-sided distances are exact at the moved vertex
    W2 = W.copy()
    W2[24, 2] = 0.2
    h2, _ = surface_distance(V, F, W2, quads_to_triangles(Q), samples=5000)
    assert abs(h2 - 0.2) < 1e-9


def test_angles_and_scaled_jacobian():
    V, Q = _quad_grid(4)
    assert np.allclose(corner_angles(V, Q), 90.0) and np.allclose(scaled_jacobians(V, Q), 1.0)
    S = V.copy()
    S[:, 0] += 0.5 * S[:, 1]  # shear: corners of arctan(2) and 180 - arctan(2) degrees
    ang = corner_angles(S, Q)
    expect = np.degrees(np.arctan2(1.0, 0.5))
    assert np.allclose(np.sort(ang[0]), np.sort([expect, 180 - expect, expect, 180 - expect]))
    assert np.allclose(scaled_jacobians(S, Q), np.sin(np.radians(expect)))


def test_evaluate_frames_on_a_quad_grid_embedded_in_the_input():
    V, F = demo.grid(8, 8)
    frames = np.stack([V, V * [2.0, 1.0, 1.0]])
    seq = MeshSequence.from_arrays(frames, F)
    from core.quads.animation import embed_points

    W, Q = _quad_grid(4)
    face, bary, dist = embed_points(V, F, W)
    res = evaluate_frames(seq, Q, face, bary, samples=2000)
    assert len(res) == 2 and res[0].hausdorff_rel < 1e-9 and res[0].angle_dev_deg < 1e-9
    # stretched x2: the quads are 2:1 rectangles, still 90 degrees, still on the surface
    assert res[1].hausdorff_rel < 1e-9 and res[1].angle_dev_deg < 1e-9
    s = summarize(res)
    assert s["angle_dev_growth_deg"] < 1e-9 and s["min_scaled_jacobian"] > 0.999
