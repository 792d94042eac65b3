import numpy as np

from core.geometry import boundary_loops, edge_topology, face_components
from core.io import demo
from core.io.validation import check_mesh


def test_topology_of_generated_meshes():
    cases = {
        "sphere": (demo.icosphere(2), 2, (0,), 0),
        "torus": (demo.torus(), 0, (1,), 0),
        "tube": (demo.cylinder(), 0, (0,), 2),
        "disk": (demo.grid(5, 7), 1, (0,), 1),
        "box": (demo.box(), 2, (0,), 0),
    }
    for name, ((V, F), chi, genus, loops) in cases.items():
        info = check_mesh(V, F)
        assert info.euler_characteristic == chi, name
        assert info.genus == genus, name
        assert len(info.boundary_loop_lengths) == loops, name


def test_components_and_boundary_loop_order():
    V1, F1 = demo.grid(3, 3)
    V2, F2 = demo.torus(12, 8)
    V = np.vstack([V1, V2 + 5])
    F = np.vstack([F1, F2 + len(V1)])
    info = check_mesh(V, F)
    assert info.n_components == 2 and info.genus == (0, 1)
    n, labels = face_components(F)
    assert n == 2 and len(set(labels[: len(F1)])) == 1 and set(labels[: len(F1)]) != set(labels[len(F1) :])
    (loop,) = boundary_loops(F1)
    assert len(loop) == 12
    # consecutive loop vertices are joined by boundary edges oriented as their face
    topo = edge_topology(F1)
    bnd = {tuple(e) for e in topo.edges[topo.edge_count == 1].tolist()}
    for a, b in zip(loop, np.roll(loop, -1)):
        assert (min(a, b), max(a, b)) in bnd
