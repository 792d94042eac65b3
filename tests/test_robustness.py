"""The pipeline gives a valid quad mesh on awkward inputs at several sizes, and the
hole filling closes what extraction leaves open."""

from __future__ import annotations

import numpy as np
import pytest

from core.geometry import edge_topology
from core.io.corpus import corpus_names, corpus_sequence
from core.io.demo import icosphere
from core.pipeline import Pipeline, PipelineParams
from core.quads.check import check_quad_mesh, non_manifold_vertices, quad_boundary_loops
from core.quads.fill import fill_holes

TARGETS = (150, 600, 2500)
# maps that still fold (the quad mesh is valid, the map is not fold-free; the folded
# triangles are left out and filled): at the coarsest target, thin tubes about a quad
# edge across and the small components' patch of a few quads; at every target, the
# tusks (tubes a third of a quad edge across at 150 quads, 1.5 at 2,500)
KNOWN_FOLDS = {("fingers", 150), ("components", 150)} | {("tusks", t) for t in TARGETS}
# targets too coarse for valid quads, made finer: at a higher target, or at the target
# with smaller quads where the grid was too coarse. The fingers at 150 quads are on a
# knife edge: 268 quads in 25 maps, then with tubes grown where the quads pass by a
# finger's base 265 quads in 5 maps at the target; since the linear solves stop
# refining at round-off (the row floor), its first map leaves 49 quads' area by the
# fingers uncovered and the map refined where coarse holds: 314 quads in 10 maps
KNOWN_FINER: set[tuple[str, int]] = {("fingers", 150)}
# tubes grown down thin parts: the fingers at a hole, the tusks where the quads
# pass by their bases (a fan of quads taken out there, then grown from)
KNOWN_STUMPS = {("fingers", 150)} | {("tusks", t) for t in TARGETS}

_pipes: dict[str, Pipeline] = {}


def _run(name: str, target: int):
    pipe = _pipes.get(name)
    if pipe is None:
        pipe = _pipes[name] = Pipeline(corpus_sequence(name))
    p = pipe.params
    p = PipelineParams(p.analysis, p.field, p.param.replace(target_quads=target))
    return pipe.parametrization(p), pipe.quads(p), pipe.connection(p)


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("name", corpus_names())
def test_corpus_quad_mesh_is_valid(name, target):
    pr, qm, conn = _run(name, target)
    chk = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h)
    assert chk["valid"], f"{name} at {target} quads: {chk['problems']}"
    # the pipeline's own verdict is the same independent check; where the map folds,
    # the quads were not taken from the fold
    assert qm.report["validity"]["problems"] == []
    assert qm.report["validity"]["map_flipped"] == pr.report.flipped
    # (a region is also left out round triangles of tiny negative area, which the
    # map's report counts as degenerate rather than flipped)
    in_fold = qm.report["validity"]["fold_region_triangles"] > 0
    assert in_fold >= (pr.report.flipped > 0)
    assert in_fold <= (pr.report.flipped + pr.report.degenerate > 0)
    # every component large enough for a few quads got quads
    assert chk["large_components_dropped"] == 0
    # the map is made finer only where the target cannot give valid quads
    raised = qm.report.get("target_raised_to")
    refined = bool(qm.report.get("refined_where_coarse"))
    finer = qm.report.get("target_raised_because") or qm.report.get("refined_because")
    assert (raised is not None or refined) == ((name, target) in KNOWN_FINER), finer
    assert (qm.report.get("stumps_grown", 0) > 0) == ((name, target) in KNOWN_STUMPS)
    made_at = raised or target
    # tubes add a ring of quads per quad edge down each part they cover
    most = 2.5 if (name, target) in KNOWN_STUMPS else 1.6
    assert 0.5 * made_at <= chk["quads"] <= most * made_at


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("name", corpus_names())
def test_corpus_map_is_fold_free(name, target, request):
    if (name, target) in KNOWN_FOLDS:
        request.applymarker(pytest.mark.xfail(strict=True, reason="known fold (KNOWN_FOLDS)"))
    pr, _, _ = _run(name, target)
    assert pr.report.flipped == 0


def test_a_fold_in_the_map_is_left_out_and_its_hole_closed():
    """Folding the map by hand (one interior vertex's coordinates moved by two quad
    edges): the quads around it come from the fill, never from the folded triangles,
    and the quad mesh stays closed with the sphere's Euler characteristic."""
    from dataclasses import replace

    from core.geometry import uv_signed_area
    from core.param import fold_region
    from core.quads import quad_mesh_from_map
    from core.quads.extraction import extract_quads

    pr, _, conn = _run("sphere", 600)
    assert pr.report.flipped == 0
    uvv = pr.uv_vertices.copy()
    Fc = pr.cut.Fc
    # a cut vertex whose copy is used once (off the seams), far from the singularities
    counts = np.bincount(Fc.reshape(-1), minlength=uvv.shape[0])
    c = int(np.nonzero(counts == np.median(counts[counts > 0]))[0][len(counts) // 3])
    uvv[c] += 2.0
    uv = uvv[Fc]
    flipped = uv_signed_area(uv) < 0
    assert flipped.sum() >= 2
    bad = replace(pr, uv=uv, report=replace(pr.report, flipped=int(flipped.sum())))
    qm = quad_mesh_from_map(conn, bad)
    v = qm.report["validity"]
    assert v["valid"], v["problems"]
    assert v["map_flipped"] == int(flipped.sum()) and v["flipped"] == 0
    _, region = fold_region(conn, uv, 1.0 / pr.h)
    assert v["fold_region_triangles"] == int(region.sum()) > int(flipped.sum())
    assert qm.report["filled_quads"] > 0 and v["euler_characteristic"] == 2
    # no extracted corner lies in the left-out triangles
    raw = extract_quads(conn, uv, exclude=region)
    assert not region[raw.face].any()


def _sphere_of_quads():
    """Each icosphere triangle split into three quads (centre, edge midpoints), with
    every quad vertex's triangle and barycentric coordinates."""
    V, F = icosphere(2)
    topo = edge_topology(F)
    n, m = V.shape[0], F.shape[0]
    mid = n + topo.face_edges  # (m, 3): midpoint of edge k (F[k] -> F[k + 1])
    cen = n + topo.edges.shape[0] + np.arange(m)
    Q = []
    for k in range(3):
        Q.append(np.stack([F[:, k], mid[:, k], cen, mid[:, (k + 2) % 3]], 1))
    Q = np.concatenate(Q)
    nq = n + topo.edges.shape[0] + m
    face = np.zeros(nq, np.int64)
    bary = np.zeros((nq, 3))
    for k in range(3):
        face[F[:, k]] = np.arange(m)
        bary[F[:, k]] = np.eye(3)[k]
        face[mid[:, k]] = np.arange(m)
        b = np.zeros((m, 3))
        b[:, k] = b[:, (k + 1) % 3] = 0.5
        bary[mid[:, k]] = b
    face[cen] = np.arange(m)
    bary[cen] = 1.0 / 3.0
    Vq = np.einsum("qi,qij->qj", bary, V[F[face]])
    return V, F, Q, face, bary, Vq


def test_fill_closes_even_holes():
    V, F, Q, face, bary, Vq = _sphere_of_quads()
    spacing = float(np.linalg.norm(Vq[Q[:, 0]] - Vq[Q[:, 1]], axis=1).mean())
    holed = np.delete(Q, [0, 1, 2, 50, 51, 200], axis=0)
    before = check_quad_mesh(V, F, holed, Vq, face, spacing)
    assert before["new_holes"] >= 2 and not before["valid"]
    Q2, f2, b2, rep = fill_holes(V, F, holed, face, bary, spacing)
    V2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
    after = check_quad_mesh(V, F, Q2, V2, f2, spacing)
    assert after["valid"], after["problems"]
    assert after["euler_characteristic"] == 2
    assert rep["holes_filled"] == before["new_holes"] and rep["filled_quads"] >= 3


def test_pinched_odd_holes_are_opened_into_one_and_filled():
    V, F, Q, face, bary, Vq = _sphere_of_quads()
    spacing = float(np.linalg.norm(Vq[Q[:, 0]] - Vq[Q[:, 1]], axis=1).mean())
    # collapse one quad edge: its two quads become triangles (dropped), which leaves
    # two three-edge holes meeting at the merged vertex
    a, b = int(Q[0, 0]), int(Q[0, 1])
    Qc = np.where(Q == b, a, Q)
    Qc = Qc[np.array([len(set(q)) == 4 for q in Qc.tolist()])]
    assert non_manifold_vertices(Qc).tolist() == [a]
    assert sorted(len(lp) for lp in quad_boundary_loops(Qc)) == [3, 3]
    Q2, f2, b2, rep = fill_holes(V, F, Qc, face, bary, spacing)
    V2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
    after = check_quad_mesh(V, F, Q2, V2, f2, spacing)
    assert after["valid"], after["problems"]
    assert after["euler_characteristic"] == 2
    # the split vertex joins the two holes into one of six edges: three quads close it
    assert rep["pinched_vertices_split"] == 1 and rep["holes_filled"] == 1 and rep["filled_quads"] == 3


def _torus_of_quads(nu: int, nv: int):
    """A quad grid on a torus (nu x nv quads), its triangulation, and the quad vertices'
    triangles and barycentric coordinates."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = 2 * np.pi * i.ravel() / nu, 2 * np.pi * j.ravel() / nv
    V = np.stack([(1 + 0.4 * np.cos(b)) * np.cos(a), (1 + 0.4 * np.cos(b)) * np.sin(a), 0.4 * np.sin(b)], 1)
    idx = lambda ii, jj: (ii % nu) * nv + (jj % nv)  # noqa: E731
    Q = np.stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)], -1).reshape(-1, 4)
    F = np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])
    face = np.zeros(V.shape[0], np.int64)
    bary = np.zeros((V.shape[0], 3))
    face[Q[:, 0]] = np.arange(Q.shape[0])
    bary[Q[:, 0], 0] = 1.0
    return V, F, Q, face, bary


def test_odd_holes_at_the_ends_of_a_lost_handle_are_joined_by_a_tube():
    # a band of quads around the tube removed, 9 quads round: two odd holes
    V, F, Q, face, bary = _torus_of_quads(20, 9)
    spacing = float(np.linalg.norm(V[Q[:, 0]] - V[Q[:, 1]], axis=1).mean())
    cut = np.delete(Q, np.arange(9), axis=0)  # the quads with i == 0
    assert sorted(len(lp) for lp in quad_boundary_loops(cut)) == [9, 9]
    Q2, f2, b2, rep = fill_holes(V, F, cut, face, bary, spacing)
    assert rep["handles_joined"] == 1 and rep["chords_inserted"] == 0 and rep["holes_filled"] == 0
    after = check_quad_mesh(V, F, Q2, np.einsum("qi,qij->qj", b2, V[F[f2]]), f2, spacing)
    assert after["euler_characteristic"] == 0 and after["valid"], after["problems"]


def test_odd_holes_are_joined_by_a_chord_first(monkeypatch):
    # the same holes when no tube may join them (too far apart for one)
    import core.quads.tubes as tubes

    monkeypatch.setattr(tubes, "TUBE_MAX_QUAD_EDGES", 0.0)
    V, F, Q, face, bary = _torus_of_quads(20, 9)
    spacing = float(np.linalg.norm(V[Q[:, 0]] - V[Q[:, 1]], axis=1).mean())
    band = np.arange(9)  # the quads with i == 0
    cut = np.delete(Q, band, axis=0)
    Q2, f2, b2, rep = fill_holes(V, F, cut, face, bary, spacing)
    assert rep["chords_inserted"] == 1 and rep["holes_filled"] == 2 and rep["holes_left"] == 0
    assert rep["handles_joined"] == 0
    V2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
    after = check_quad_mesh(V, F, Q2, V2, f2, spacing)
    for k in ("non_quads", "non_manifold_edges", "inconsistent_edges", "non_manifold_vertices", "new_holes"):
        assert after[k] == 0, k
    # the chord crosses the 19 quads between the holes once each (two quads for one)
    assert Q2.shape[0] == cut.shape[0] + 19 + rep["filled_quads"]
    # closing both ends of a tube changes the genus: the check says so
    assert after["euler_characteristic"] == 2 and not after["valid"]


def test_fragment_cut_off_is_dropped_and_its_hole_filled():
    V, F, Q, face, bary, Vq = _sphere_of_quads()
    spacing = float(np.linalg.norm(Vq[Q[:, 0]] - Vq[Q[:, 1]], axis=1).mean())
    # remove the ring of quads around one vertex's star: the star is cut off
    v = int(Q[0, 0])
    star = np.nonzero((Q == v).any(axis=1))[0]
    ring_v = np.setdiff1d(np.unique(Q[star]), [v])
    ring = np.setdiff1d(np.nonzero(np.isin(Q, ring_v).any(axis=1))[0], star)
    cut = np.delete(Q, ring, axis=0)
    assert check_quad_mesh(V, F, cut, Vq, face, spacing)["quad_components"] == 2
    Q2, f2, b2, rep = fill_holes(V, F, cut, face, bary, spacing)
    V2 = np.einsum("qi,qij->qj", b2, V[F[f2]])
    after = check_quad_mesh(V, F, Q2, V2, f2, spacing)
    assert rep["fragments_dropped"] == 1
    assert after["valid"], after["problems"]


def _bent_capsule(n_frames: int = 8):
    """A closed capsule (fans of 20 triangles at its poles) bent by a skinned joint."""
    import math

    from core.io.corpus import capsule
    from core.io.meshio import triangulate_polygons
    from core.io.sequence import MeshSequence

    V, P = capsule()
    F, _ = triangulate_polygons(P)
    w = np.clip((V[:, 2] - 0.7) / 0.6, 0, 1)[:, None]
    frames = []
    for f in range(n_frames):
        t = math.radians(80 * f / (n_frames - 1))
        R = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
        frames.append((1 - w) * V + w * ((V - [0, 0, 1]) @ R.T + [0, 0, 1]))
    return MeshSequence.from_arrays(np.stack(frames), F, source="bent capsule")


@pytest.mark.parametrize("alpha", [0.4, 0.5])
def test_a_field_turning_once_around_a_pole_is_split_into_quarter_turns(alpha):
    # the field can turn once around each pole (index +1): the map would collapse there
    # and give no quads at all (seen at alpha 0.5)
    from dataclasses import replace

    from core.field.connection import vertex_indices

    p = PipelineParams()
    p = replace(p, field=p.field.replace(alpha=alpha), param=p.param.replace(target_quads=200))
    pipe = Pipeline(_bent_capsule(), p)
    qm, pr, conn = pipe.quads(), pipe.parametrization(), pipe.connection()
    idx = vertex_indices(conn, pr.theta, pr.period_jumps)
    assert np.abs(idx).max() == 1 and idx.sum() == 8  # eight +1/4 cones on a sphere
    assert qm.report["validity"]["valid"], qm.report["validity"]["problems"]
    assert 150 <= qm.Q.shape[0] <= 260


def test_a_channel_joining_two_boundaries_is_closed():
    """Quads left out in a strip from one end of an open tube to the other make its
    two boundaries one quad loop; the fill closes the strip with quads along the
    input boundaries, and the tube gets back its two loops."""
    from dataclasses import replace

    from core.quads.check import check_quad_mesh
    from core.quads.fill import fill_quad_mesh

    pr, qm, conn = _run("open_cylinder", 600)
    spacing = 1.0 / pr.h
    c = qm.V[qm.Q].mean(axis=1)
    angle = np.arctan2(c[:, 1], c[:, 0])
    strip = np.abs(angle) < 1.2 * spacing / 0.3  # about two quads wide, end to end
    cut = replace(qm, Q=qm.Q[~strip])
    broken = check_quad_mesh(conn.V, conn.F, cut.Q, cut.V, cut.face, spacing)
    assert broken["boundary_loops"] == 1 and broken["lost_boundaries"] + broken["split_boundaries"] >= 1
    fixed = fill_quad_mesh(conn, cut, spacing)
    chk = check_quad_mesh(conn.V, conn.F, fixed.Q, fixed.V, fixed.face, spacing)
    assert chk["valid"], chk["problems"]
    assert chk["boundary_loops"] == 2 and chk["euler_characteristic"] == 0
    assert fixed.report["boundary_detours_closed"] >= 1
    assert fixed.Q.shape[0] >= cut.Q.shape[0] + strip.sum() // 2


def test_uncovered_area_sees_squares_left_out():
    """The coverage measure is ~0 on the sphere's quads and grows by about the area
    of a patch of quads taken away (less the margin of a quad edge around it)."""
    from core.quads.check import uncovered_area

    pr, qm, conn = _run("sphere", 600)
    spacing = 1.0 / pr.h
    assert uncovered_area(conn.V, conn.F, qm.Q, qm.V, spacing) < 0.05 * spacing**2
    c = qm.V[qm.Q].mean(axis=1)
    patch = np.linalg.norm(c - c[0], axis=1) < 3.0 * spacing
    gone = uncovered_area(conn.V, conn.F, qm.Q[~patch], qm.V, spacing)
    # a disk of radius ~3 quad edges, minus a quad edge all round: ~pi * 2^2 quads
    assert 6.0 * spacing**2 < gone < 20.0 * spacing**2
    chk = check_quad_mesh(conn.V, conn.F, qm.Q[~patch], qm.V, qm.face, spacing)
    assert not chk["valid"] and chk["uncovered_quads"] > 6


def test_quads_that_fail_at_the_default_distance_are_made_again_with_pairs_cancelled(monkeypatch):
    """When the quads fail the validity check, the map is made again at the target with
    close singularity pairs cancelled up to ``ALTERNATE_DISTANCE`` quad edges, before any
    finer map; the report says so and why. Here every map at the default distance is
    declared invalid by hand (no mesh at hand fails it at a CI size)."""
    import core.quads.fill as fill

    real = fill.quad_mesh_from_map
    distances = []

    def failing_at_default(conn, pr):
        qm = real(conn, pr)
        distances.append(pr.params.min_singularity_distance)
        if pr.params.min_singularity_distance < fill.ALTERNATE_DISTANCE:
            v = dict(qm.report["validity"], valid=False, problems=["declared invalid by the test"])
            qm = type(qm)(qm.V, qm.Q, qm.face, qm.bary, dict(qm.report, validity=v))
        return qm

    monkeypatch.setattr(fill, "quad_mesh_from_map", failing_at_default)
    pipe = Pipeline(corpus_sequence("sphere"))
    p = PipelineParams(pipe.params.analysis, pipe.params.field, pipe.params.param.replace(target_quads=600))
    assert p.param.min_singularity_distance < fill.ALTERNATE_DISTANCE
    qm = pipe.extraction(p)
    assert distances == [p.param.min_singularity_distance, fill.ALTERNATE_DISTANCE]
    assert qm.report["validity"]["valid"]
    assert qm.report["singularity_distance_raised_to"] == fill.ALTERNATE_DISTANCE
    assert qm.report["singularity_distance_raised_because"] == "declared invalid by the test"
    assert "target_raised_to" not in qm.report
    assert pipe.parametrization(p).params.min_singularity_distance == fill.ALTERNATE_DISTANCE


@pytest.mark.parametrize("untangle_small", [False, True])
def test_small_folds_on_large_meshes_are_left_out_instead_of_untangled(monkeypatch, untangle_small):
    """Over RETRY_SMALL_FACES triangles (lowered here so that the corpus' components,
    whose map keeps a fold at 150 quads, count as large), folds covering under 1 % of the
    surface skip the global untangling unless ``untangle_small_folds``; the quads stay
    valid either way."""
    import core.param.parametrization as pz

    calls = []
    real = pz._untangle
    monkeypatch.setattr(pz, "RETRY_SMALL_FACES", 0)
    monkeypatch.setattr(pz, "_untangle", lambda *a, **k: calls.append(1) or real(*a, **k))
    pipe = Pipeline(corpus_sequence("components"))
    pp = pipe.params.param.replace(target_quads=150, untangle_small_folds=untangle_small, retries=0)
    p = PipelineParams(pipe.params.analysis, pipe.params.field, pp)
    pr, qm = pipe.parametrization(p), pipe.quads(p)
    assert pr.report.flipped > 0  # the case needs a fold left after the local repairs
    assert bool(calls) == untangle_small
    assert qm.report["validity"]["valid"], qm.report["validity"]["problems"]


@pytest.mark.parametrize("target", (300, 1500))
@pytest.mark.filterwarnings("ignore:.*(re-oriented|unreferenced)")
def test_two_spheres_touching_at_a_vertex_with_reversed_faces_get_valid_quads(target):
    from core.io.corpus import animate

    V, F = icosphere(3)
    n = V.shape[0]
    top, bottom = int(np.argmax(V[:, 2])), int(np.argmin(V[:, 2]))
    V2 = V + (V[top] - V[bottom])  # the second sphere stands on the first's top
    F2 = F + n
    F2[F2 == bottom + n] = top  # ... sharing that one vertex: a bow tie
    keep = np.ones(2 * n, bool)
    keep[bottom + n] = False
    remap = np.cumsum(keep) - 1
    Fall = remap[np.vstack([F, F2])]
    Fall[::97] = Fall[::97, ::-1]  # some faces reversed
    seq = animate(np.vstack([V, V2])[keep], Fall, "bow tie")
    assert "re-oriented" in seq.repair and "non-manifold" in seq.repair
    pipe = Pipeline(seq)
    p = pipe.params
    p = PipelineParams(p.analysis, p.field, p.param.replace(target_quads=target))
    pr, qm, conn = pipe.parametrization(p), pipe.quads(p), pipe.connection(p)
    chk = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h)
    assert chk["valid"], chk["problems"]
    assert chk["euler_characteristic"] == 4 and chk["quad_components"] == 2  # two closed spheres


@pytest.mark.filterwarnings("ignore:.*parted")
def test_two_spheres_sharing_an_edge_with_a_fin_get_valid_quads():
    seq = corpus_sequence("shared_edge")
    assert "parted" in seq.repair and seq.info().n_components == 3
    pipe = Pipeline(seq)
    p = pipe.params
    p = PipelineParams(p.analysis, p.field, p.param.replace(target_quads=600))
    pr, qm, conn = pipe.parametrization(p), pipe.quads(p), pipe.connection(p)
    chk = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h)
    assert chk["valid"], chk["problems"]
    assert chk["euler_characteristic"] == 4 and chk["quad_components"] == 2  # two closed spheres
    assert chk["components_dropped"] == 1 and chk["large_components_dropped"] == 0  # the fin, reported
    # the fin is not a tip of the spheres' quads (a snap onto it was undone by the checks)
    assert "reverted_because" not in qm.report["tips"]


def test_rounded_integers_that_contradict_the_seams_are_released_not_raised():
    # slivers under a field that follows the deformation closely (random parameters
    # of a sweep): the rounding's Schur pivots miss that some fixed integers
    # determine others (near-zero areas make the system ill-conditioned), and every
    # variant's integers contradicted a seam: a StageError before
    from core.params import AnalysisParams, FieldParams, ParamParams

    seq = corpus_sequence("slivers")
    fp = FieldParams(
        alpha=0.89, solver="miq", hard_constraints=True, anisotropy_threshold=0.28, boundary_alignment=False
    )
    pp = ParamParams(target_quads=3000, sizing=1.0, boundary_alignment=False)
    pipe = Pipeline(seq, PipelineParams(AnalysisParams(reference=1), fp, pp))
    pr, qm, conn = pipe.parametrization(), pipe.quads(), pipe.connection()
    assert pr.timings.get("integers released", 0) > 0
    chk = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h)
    assert chk["valid"], chk["problems"]
    assert 0.5 * 3000 <= chk["quads"] <= 1.5 * 3000


@pytest.mark.parametrize(("name", "about"), [("holey_plate", 30), ("genus2", 30), ("fingers", 60)])
def test_an_edge_length_too_long_for_valid_quads_is_shortened(name, about):
    # with an edge length (no quad count) the search makes the map again as at a
    # target: these first maps' quads leave the input uncovered or lose a handle
    from core.geometry import face_areas

    seq = corpus_sequence(name)
    length = float(np.sqrt(face_areas(seq.frame(0), seq.faces).sum() / about))
    p0 = PipelineParams()
    pipe = Pipeline(seq, PipelineParams(p0.analysis, p0.field, p0.param.replace(edge_length=length)))
    pr, qm, conn = pipe.parametrization(), pipe.extraction(), pipe.connection()
    assert qm.report["maps_made"] > 1
    chk = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h)
    assert chk["valid"] and qm.report["validity"]["valid"], chk["problems"]


@pytest.mark.parametrize(("name", "scale"), (("fingers", 2.0**-24), ("holey_plate", 2.0**-24), ("fingers", 2.0**24)))
def test_the_quads_do_not_depend_on_the_units(name, scale):
    # a power of two scales every length exactly: a difference can only come from a
    # threshold in absolute units (a curvature ridge of 1e-12 outweighed the edges of
    # a mesh in millimetres' thousandths; the optimisation held every vertex there)
    from core.io.sequence import MeshSequence

    seq = corpus_sequence(name)
    scaled = MeshSequence.from_arrays(seq.load_all() * scale, seq.faces, list(seq.frame_names), source="scaled")

    def quads(s):
        pipe = Pipeline(s)
        p = pipe.params
        return pipe.quads(PipelineParams(p.analysis, p.field, p.param.replace(target_quads=400)))

    a, b = quads(seq), quads(scaled)
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.face, b.face)
    np.testing.assert_array_equal(a.bary, b.bary)
    assert b.report["optimization"]["moved"] > 0
