"""The fallback quads of a component no map serves are valid by construction."""

import numpy as np

from core.field.connection import face_connection
from core.quads.check import check_quad_mesh, quad_boundary_loops, reference_topology
from core.quads.extraction import QuadMesh
from core.quads.fallback import component_quads, decimated, split_quads
from core.quads.fill import invalid_components, with_fallback_components


def _uv_sphere(nu=12, nv=6, centre=(0.0, 0.0, 0.0), radius=1.0, open_caps=False):
    u = 2 * np.pi * np.arange(nu) / nu
    v = np.linspace(0, np.pi, nv + 1)[1:-1]
    uu, vv = np.meshgrid(u, v)
    V = radius * np.stack([np.sin(vv) * np.cos(uu), np.sin(vv) * np.sin(uu), np.cos(vv)], -1).reshape(-1, 3)
    F = []
    for i in range(nv - 2):
        for j in range(nu):
            a, b = i * nu + j, i * nu + (j + 1) % nu
            c, d = (i + 1) * nu + (j + 1) % nu, (i + 1) * nu + j
            F += [[a, d, c], [a, c, b]]
    if not open_caps:
        top, bottom = len(V), len(V) + 1
        V = np.concatenate([V, [[0, 0, radius], [0, 0, -radius]]])
        last = (nv - 2) * nu
        F += [[top, j, (j + 1) % nu] for j in range(nu)]
        F += [[bottom, last + (j + 1) % nu, last + j] for j in range(nu)]
    return V + np.asarray(centre), np.array(F, np.int64)


def _euler(Q):
    e = np.unique(np.sort(np.concatenate([Q[:, [0, 1]], Q[:, [1, 2]], Q[:, [2, 3]], Q[:, [3, 0]]]), 1), axis=0)
    return np.unique(Q).size - len(e) + len(Q)


def test_split_quads_keep_topology_and_orientation():
    V, F = _uv_sphere()
    P, Q = split_quads(V, F)
    assert Q.shape == (3 * len(F), 4) and _euler(Q) == 2 and not quad_boundary_loops(Q)
    directed = {(q[k], q[(k + 1) % 4]) for q in Q.tolist() for k in range(4)}
    assert len(directed) == 4 * len(Q)  # consistently oriented: no edge twice the same way


def test_decimation_keeps_topology_or_backs_off():
    V, F = _uv_sphere(open_caps=True)  # an open tube: two boundary loops
    U, G = decimated(V, F, 10)
    assert len(G) < len(F)
    P, Q = split_quads(U, G)
    assert _euler(Q) == 0 and len(quad_boundary_loops(Q)) == 2


def test_fallback_component_is_valid_and_replaces_an_invalid_one():
    # two balls; the quads of the second are garbage (one loose quad)
    V1, F1 = _uv_sphere()
    V2, F2 = _uv_sphere(centre=(3.0, 0.0, 0.0), radius=0.5)
    V = np.concatenate([V1, V2])
    F = np.concatenate([F1, F2 + len(V1)])
    conn = face_connection(V, F)
    ref = reference_topology(V, F)
    spacing = 0.3
    Q1, f1, b1 = component_quads(V, F, np.nonzero(ref.labels == ref.labels[0])[0], ref.area[ref.labels[0]] / spacing**2)
    other = np.nonzero(ref.labels != ref.labels[0])[0]
    # a single quad on the second ball: an open patch where the input is closed
    f2 = other[[0, 0, 0, 0]]
    b2 = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]], float)
    Q = np.concatenate([Q1, np.arange(4)[None] + len(f1)])
    face, bary = np.concatenate([f1, f2]), np.concatenate([b1, b2])
    P = np.einsum("qi,qij->qj", bary, V[F[face]])
    qm = QuadMesh(P, Q, face, bary, dict(validity=check_quad_mesh(V, F, Q, P, face, spacing, 0, ref)))
    assert not qm.report["validity"]["valid"]
    assert invalid_components(conn, qm, spacing, ref) == [int(ref.labels[other[0]])]
    fixed = with_fallback_components(conn, qm, spacing, invalid_components(conn, qm, spacing, ref), ref)
    v = fixed.report["validity"]
    assert v["valid"], v["problems"]
    assert v["euler_characteristic"] == 4
    assert fixed.report["fallback_components"] == [int(ref.labels[other[0]])]
    # the first ball's quads are untouched
    assert np.array_equal(fixed.Q[: len(Q1)], Q1)


def test_run_summary_names_the_fallback_and_the_tubes(capsys):
    from core.cli import _print_validity

    _print_validity("ours", dict(validity=dict(valid=True), fallback_components=[3, 5], handles_joined=1))
    out = capsys.readouterr().out
    assert "2 component(s) the map could not serve" in out
    assert "1 thin handle(s) left out by the map joined by a tube" in out
