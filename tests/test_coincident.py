"""Vertices at one point joined by an edge (a scan's duplicate vertex, an edge
collapsed in one pose): the field and the map work on the reference frame with them
moved apart a little, and the quads are valid."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from core import Pipeline
from core.errors import InputWarning
from core.geometry import SEPARATION, edge_topology, separate_coincident_vertices
from core.io import demo
from core.io.corpus import animate
from core.io.sequence import MeshSequence


def _collapsed_pairs(F: np.ndarray, k: int, seed: int = 5) -> list[tuple[int, int]]:
    """``k`` edges of F with no vertex in common."""
    E = edge_topology(F).edges
    used: set[int] = set()
    pairs = []
    for a, b in E[np.random.default_rng(seed).permutation(len(E))].tolist():
        if a in used or b in used:
            continue
        used.update((a, b))
        pairs.append((a, b))
        if len(pairs) == k:
            break
    return pairs


def _run(frames: np.ndarray, F: np.ndarray, target: int) -> tuple[Pipeline, object, list[str]]:
    """The pipeline on ``frames`` at ``target`` quads: (pipeline, quads, input warnings)."""
    s = MeshSequence.from_arrays(frames, F, source="defects", validate=False)
    pipe = Pipeline(s)
    pipe = Pipeline(s, replace(pipe.params, param=pipe.params.param.replace(target_quads=target)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        qm = pipe.run()
    return pipe, qm, [str(w.message) for w in caught if issubclass(w.category, InputWarning)]


def test_separation_moves_only_the_ends_of_zero_length_edges_apart():
    V, F = demo.icosphere(2)
    pairs = _collapsed_pairs(F, 6)
    V[[a for a, _ in pairs]] = V[[b for _, b in pairs]]
    # three vertices at one point: two edges of zero length around one vertex
    ring = edge_topology(F).edges
    c = next(v for v in range(V.shape[0]) if all(v not in p for p in pairs))
    nb = [int(w) for w in ring[(ring == c).any(1)].reshape(-1) if w != c and all(w not in p for p in pairs)][:2]
    V[nb] = V[c]
    before = V.copy()
    V2, moved = separate_coincident_vertices(V, F)
    np.testing.assert_array_equal(V, before)  # the input is not changed
    E = edge_topology(F).edges
    length = np.linalg.norm(V2[E[:, 0]] - V2[E[:, 1]], axis=1)
    assert length.min() > 1e-6 * length.mean()
    expected = sorted({v for p in pairs for v in p} | {c, *nb})
    assert moved.tolist() == expected
    rest = np.setdiff1d(np.arange(V.shape[0]), moved)
    np.testing.assert_array_equal(V2[rest], V[rest])
    step = np.linalg.norm(V2[moved] - V[moved], axis=1)
    assert step.max() < 4 * SEPARATION * length.mean()
    # a mesh without zero-length edges is returned as it is
    V0, F0 = demo.icosphere(2)
    V3, none = separate_coincident_vertices(V0, F0)
    assert none.size == 0
    np.testing.assert_array_equal(V3, V0)


def test_edges_collapsed_on_the_reference_frame_give_valid_quads():
    """Forty edges collapsed on frame 0 only: the map raised 'the rotation of a seam
    changes along one arc' after its variants before."""
    V, F = demo.icosphere(4)
    seq = animate(V, F, "sphere", n_frames=4)
    frames = np.stack([seq.frame(i) for i in range(seq.n_frames)])
    for a, b in _collapsed_pairs(F, 40):
        frames[0, a] = frames[0, b]
    pipe, qm, said = _run(frames, F, 300)
    assert any("80 vertex(es) at the end of a zero-length edge moved apart" in m for m in said), said
    v = qm.report["validity"]
    assert v["valid"], v["problems"]
    assert 200 <= qm.Q.shape[0] <= 450
    # the quads are carried onto the frames as given: on frame 0 they lie on its geometry
    Vq = pipe.quad_frame(0)
    assert np.isfinite(Vq).all()


def _capped(F: np.ndarray, frames: np.ndarray, k: int, seed: int = 1) -> np.ndarray:
    """``frames`` with ``k`` faces made caps on every frame: one vertex of each (no two
    sharing a vertex) moved onto the midpoint of its opposite edge."""
    out = frames.copy()
    used: set[int] = set()
    for t in np.random.default_rng(seed).permutation(F.shape[0]).tolist():
        a, b, c = (int(v) for v in F[t])
        if {a, b, c} & used:
            continue
        used.update((a, b, c))
        out[:, a] = 0.5 * (out[:, b] + out[:, c])
        if len(used) >= 3 * k:
            break
    return out


def test_lifting_moves_each_cap_apex_off_its_edge_to_the_side_its_neighbours_face():
    from core.geometry import degenerate_faces, face_normals, lift_flat_faces, vertex_normals

    V, F = demo.icosphere(3)
    Vc = _capped(F, V[None], 12)[0]
    flat = degenerate_faces(Vc, F)
    assert flat.sum() == 12
    V2, lifted = lift_flat_faces(Vc, F)
    assert lifted.size == 12 and not degenerate_faces(V2, F).any()
    # the caps now face outwards, as the rest of the sphere
    n = face_normals(V2, F)[flat]
    outward = vertex_normals(V2, F)[F[flat]].mean(axis=1)
    assert ((n * outward).sum(1) > 0).all()
    rest = np.setdiff1d(np.arange(V.shape[0]), lifted)
    np.testing.assert_array_equal(V2[rest], Vc[rest])
    assert np.linalg.norm(V2 - Vc, axis=1).max() < 2 * SEPARATION * 0.3


def test_caps_on_every_frame_give_the_map_quads_not_the_fallback():
    """Thirty caps on the corpus' palm with fingers: their images, free of the map's
    energy, folded it (178 folded map triangles, 40 maps and the fallback's 1,328
    quads for 500 before; on horse-gallop with 40 caps: 12 maps and the fallback's
    2,251 quads for 4,000, 3,893 from one map now)."""
    from core.io.corpus import corpus_sequence

    seq = corpus_sequence("fingers")
    F = seq.faces
    frames = _capped(F, np.stack([seq.frame(i) for i in range(seq.n_frames)]), 30)
    _, qm, said = _run(frames, F, 500)
    # the caps' apexes, and those of faces the moves left flat around them
    lifted = [int(m.split(": ")[1].split(" ")[0]) for m in said if "flat face's opposite edge lifted off it" in m]
    assert lifted and lifted[0] >= 30, said
    r = qm.report
    assert r["validity"]["valid"], r["validity"]["problems"]
    assert r["maps_made"] == 1 and not r.get("fallback_components")
    assert r["validity"]["map_flipped"] == 0
    assert 400 <= qm.Q.shape[0] <= 650


def test_boundary_samples_are_bounded_per_edge():
    from core.quads.check import MAX_EDGE_SAMPLES, boundary_samples

    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    pts, lab = boundary_samples(V, [np.array([0, 1, 2])], 1e-15)
    assert pts.shape[0] == 3 * MAX_EDGE_SAMPLES and (lab == 0).all()
    pts, _ = boundary_samples(V, [np.array([0, 1, 2])], 0.5)
    assert pts.shape[0] == 2 + 2 + 3  # at most 0.5 apart on each edge
