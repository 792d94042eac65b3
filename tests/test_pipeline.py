import json

import numpy as np
import pytest
from conftest import tree_digest

from core.cli import main
from core.io import demo
from core.io.caches import read_mdd, read_pc2
from core.io.meshio import read_mesh
from core.io.sequence import open_sequence
from core.params import FieldParams
from core.pipeline import Pipeline, PipelineParams


@pytest.fixture(scope="module")
def pipe():
    seq = demo.bending_tube(n_around=20, n_along=28, n_frames=6)
    return Pipeline(seq, PipelineParams(param=PipelineParams().param.replace(target_quads=300)))


def test_changing_alpha_reruns_only_the_field_onward(pipe):
    q1 = pipe.run()
    before = dict(pipe.runs)
    p2 = PipelineParams(pipe.params.analysis, pipe.params.field.replace(alpha=0.2), pipe.params.param)
    q2 = pipe.run(p2)
    after = dict(pipe.runs)
    assert after["analysis"] == before["analysis"] and after["connection"] == before["connection"]
    assert after["curvature"] == before["curvature"]
    assert after["field"] == before["field"] + 1 and after["param"] == before["param"] + 1
    assert after["quads"] == before["quads"] + 1
    # the same parameters again: nothing re-runs, the frame positions follow
    pipe.run(p2)
    assert dict(pipe.runs) == after
    P0 = pipe.quad_frame(0, p2)
    P5 = pipe.quad_frame(3, p2)  # the bend peaks mid-sequence
    assert dict(pipe.runs) == after
    assert P0.shape == P5.shape == q2.V.shape and np.abs(P5 - P0).max() > 1e-3
    assert q1.Q.shape[1] == 4


def test_params_round_trip_through_dicts():
    p = PipelineParams(field=FieldParams(alpha=0.33, hard_constraints=True))
    assert PipelineParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p


def test_run_writes_every_output_and_they_read_back(tmp_path, tube_folder, capsys):
    before = tree_digest(tube_folder)
    out = tmp_path / "run"
    assert main(["run", str(tube_folder), "--quads", "200", "--out", str(out)]) == 0
    assert tree_digest(tube_folder) == before
    assert "in the animation's averaged metric" in capsys.readouterr().out
    seq = open_sequence(tube_folder)
    report = json.loads((out / "report.json").read_text())
    q = report["quads"]["quads"]
    assert q > 0 and report["quads"]["non_manifold_edges"] == 0
    objs = sorted((out / "quads").glob("frame_*.obj"))
    assert len(objs) == seq.n_frames
    m0 = read_mesh(objs[0])
    assert m0.n_polygons == q and m0.F.shape[0] == 2 * q  # quads, read back as polygons
    pc2 = read_pc2(out / "quads.pc2")
    mdd = read_mdd(out / "quads.mdd")
    assert pc2.positions.shape == mdd.positions.shape == (seq.n_frames, m0.V.shape[0], 3)
    last = read_mesh(objs[-1])
    np.testing.assert_allclose(pc2.positions[-1], last.V, atol=1e-5)
    np.testing.assert_allclose(mdd.positions[-1], last.V, atol=1e-5)
    usd = open_sequence(out / "quads.usd")
    assert usd.n_frames == seq.n_frames and usd.n_polygons == q
    np.testing.assert_allclose(usd.frame(seq.n_frames - 1), last.V, atol=1e-5)
    base = read_mesh(out / "quads_base.obj")
    assert base.n_polygons == q
    # an existing folder is not clobbered without --overwrite
    assert main(["run", str(tube_folder), "--quads", "200", "--out", str(out)]) == 2
    assert main(["run", str(tube_folder), "--quads", "200", "--out", str(out), "--overwrite", "--formats", "obj"]) == 0


def test_compare_and_evaluate_commands(tmp_path, capsys):
    out = tmp_path / "cmp.json"
    assert main(["compare", "--demo", "twisting-bar", "--quads", "300", "--samples", "2000", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ours" in text and "plain MIQ" in text
    d = json.loads(out.read_text())
    qo, qb = d["ours"]["summary"]["quads"], d["baseline"]["summary"]["quads"]
    assert abs(qb / qo - 1) <= 0.05  # the baseline at the same quad count
    assert len(d["ours"]["frames"]) == 16 and {"hausdorff_rel", "angle_dev_deg"} <= set(d["ours"]["frames"][0])
    # evaluate a quad mesh written by run
    run_dir = tmp_path / "run"
    assert main(["run", "--demo", "twisting-bar", "--quads", "200", "--out", str(run_dir), "--formats", "obj"]) == 0
    ev = tmp_path / "ev.json"
    assert (
        main(
            [
                "evaluate",
                "--demo",
                "twisting-bar",
                str(run_dir / "quads" / "frame_0001.obj"),
                "--samples",
                "2000",
                "--out",
                str(ev),
            ]
        )
        == 0
    )
    e = json.loads(ev.read_text())
    assert e["summary"]["hausdorff_rel_mean"] < 0.05
    # a triangle mesh is refused with a clear message
    bad = tmp_path / "tri.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert main(["evaluate", "--demo", "twisting-bar", str(bad)]) == 2


def test_metric_beside_curvature_gives_the_stages_one_at_a_time():
    seq = demo.bending_tube(n_around=16, n_along=20, n_frames=5)
    side = Pipeline(seq)
    fr = side.field()
    alone = Pipeline(seq)
    cur = alone.curvature()
    conn = alone.field_connection()
    fr2 = alone.field()
    assert side.runs["metric"] == side.runs["curvature"] == 1
    np.testing.assert_array_equal(side.curvature().angle, cur.angle)
    np.testing.assert_array_equal(side.field_connection().basis.x, conn.basis.x)
    np.testing.assert_array_equal(fr.theta, fr2.theta)


def test_cancelling_the_metric_stops_the_curvature_beside_it():
    import threading

    from core.errors import Cancelled
    from core.progress import CancelToken, Progress

    seq = demo.bending_tube(n_around=16, n_along=20, n_frames=5)
    pipe = Pipeline(seq)
    pipe.connection()
    token = CancelToken()

    def on_progress(stage, fraction):
        if stage == "reading frames":  # the metric's first frame (the curvature reports nothing)
            token.cancel()

    with pytest.raises(Cancelled):
        pipe.field(progress=Progress(on_progress, token))
    assert not any(t.name.startswith("aaquad-curvature") for t in threading.enumerate())
    assert pipe.runs["field"] == 0 and pipe.runs["metric"] == 0


def test_hard_constraints_that_defeat_the_map_at_the_target_are_released():
    # genus 3 at 40 quads, curvature constraints at 0.5: with them every map at the
    # target fails and the search went to 58 quads; without them a refined map holds
    from core.io.corpus import corpus_sequence
    from core.quads.fill import degradation

    seq = corpus_sequence("genus3")
    p0 = PipelineParams()
    hard = p0.field.replace(hard_constraints=True, anisotropy_threshold=0.5)
    pipe = Pipeline(seq, PipelineParams(p0.analysis, hard, p0.param.replace(target_quads=40)))
    assert (pipe.field().constraint_source == 2).sum() > 100
    qm = pipe.extraction()
    assert qm.report["validity"]["valid"] and "euler characteristic" in qm.report["hard_constraints_released"]
    assert degradation(qm, 40) == (0, 0, 0.0) and not qm.report.get("target_raised_to")
    # the quads are those of the field without constraints, which field_used gives
    soft = Pipeline(seq, PipelineParams(p0.analysis, hard.replace(hard_constraints=False), pipe.params.param))
    np.testing.assert_array_equal(soft.extraction().Q, qm.Q)
    assert "hard_constraints_released" not in soft.extraction().report
    used = pipe.field_used()
    assert not (used.constraint_source == 2).any() and (pipe.field().constraint_source == 2).any()
    np.testing.assert_array_equal(used.singular_vertices, soft.field().singular_vertices)
    assert soft.field_used() is soft.field()


def _bumpy_sphere():
    """A sphere with radial noise: its curvature, noisy, gives the hard constraints
    a dozen times the singular vertices of the field without them."""
    from core.io.corpus import animate, corpus_sequence

    base = corpus_sequence("fine_sphere")
    V0 = base.frame(0)
    rng = np.random.default_rng(1)
    return animate(V0 * (1 + 0.03 * rng.normal(size=(len(V0), 1))), np.asarray(base.faces), "bumpy")


def _hard_at(seq, target):
    p0 = PipelineParams()
    hard = p0.field.replace(hard_constraints=True, anisotropy_threshold=0.2)
    return Pipeline(seq, PipelineParams(p0.analysis, hard, p0.param.replace(target_quads=target)))


def test_hard_constraints_with_too_many_singularities_for_the_grid_are_not_tried():
    seq = _bumpy_sphere()
    pipe = _hard_at(seq, 300)
    soft = Pipeline(seq, PipelineParams(param=pipe.params.param))
    n_hard, n_soft = pipe.field().singular_vertices.size, soft.field().singular_vertices.size
    assert n_hard > 0.25 * 300 and n_hard > 2 * n_soft
    qm = pipe.extraction()
    assert qm.report["validity"]["valid"] and qm.report["maps_made"] == 1
    assert qm.report["hard_constraints_released"].startswith(f"{n_hard} singular vertices for 300 quads")
    np.testing.assert_array_equal(qm.Q, soft.extraction().Q)
    # at a target whose grid holds them, they are tried
    assert not Pipeline._crowded_singularities(
        _hard_at(seq, 4 * n_hard).params, pipe.field(), pipe.field_connection(), soft.field
    )


def test_a_grid_too_small_for_the_singularities_makes_one_map_then_the_last_resort():
    """A genus-8 lattice needs at least 56 singular vertices (it has 72); at 30 quads a
    map has at most 32 interior grid vertices to put them on: one map is made, not the
    34 the budget allows (18.8 s before), and the quads are valid all the same."""
    from core.io.corpus import animate
    from core.quads.fill import map_budget

    V, F = demo.holed_plate(8, cells=2)
    seq = animate(V, F, "lattice", n_frames=3)
    pipe = Pipeline(seq, PipelineParams(param=Pipeline(seq).params.param.replace(target_quads=30)))
    qm = pipe.run()
    r = qm.report
    n_sing = pipe.field().singular_vertices.size
    assert n_sing >= 56
    assert r["grid_too_small"].startswith(f"{n_sing} singular vertices for at most 32 interior grid vertices")
    assert r["maps_made"] == 1 and map_budget(F.shape[0], n_sing) > 8
    assert r["validity"]["valid"], r["validity"]["problems"]
    assert qm.Q.shape[0] <= 60
    # at a target whose grid holds them, the search goes on as before
    assert (
        "grid_too_small"
        not in Pipeline(seq, PipelineParams(param=pipe.params.param.replace(target_quads=200))).run().report
    )


def test_the_budget_counts_the_singularities():
    from core.quads.fill import MIN_MAPS, map_budget

    assert map_budget(1700) == 147
    # the rounding's work grows with the integer variables squared: a 1,700-face
    # lattice with 376 singular vertices gets the large meshes' budget
    assert map_budget(1700, 376) == MIN_MAPS
    assert map_budget(17000, 68) == map_budget(17000) - 2


def test_the_search_stops_at_its_map_budget(monkeypatch):
    import core.pipeline as pipeline_module
    import core.quads.fill as fill

    # the same input, the hard constraints tried: without a budget their maps and the
    # search without them make 9 maps
    monkeypatch.setattr(pipeline_module, "CROWDED_SINGULARITIES_PER_QUAD", np.inf)
    monkeypatch.setattr(fill, "MAP_BUDGET_FACES", 0)
    monkeypatch.setattr(fill, "MIN_MAPS", 3)
    monkeypatch.setattr(fill, "COSTLY_MAP", np.inf)  # else the soft field comes second
    asked = []  # the most maps each search may make
    orig = pipeline_module.map_and_quads

    def recorded(*a, max_maps=None, **k):
        asked.append(max_maps)
        return orig(*a, max_maps=max_maps, **k)

    monkeypatch.setattr(pipeline_module, "map_and_quads", recorded)
    qm = _hard_at(_bumpy_sphere(), 300).extraction()
    r = qm.report
    assert r["validity"]["valid"], r["validity"]["problems"]
    assert r["map_budget_spent"] and r["maps_made"] <= 4
    # the field without the constraints may make a search's least, though the
    # constrained field's search spent the budget (here its one map: a crowded grid)
    assert asked == [None, 3], asked


def test_a_costly_field_asks_for_the_field_without_hard_constraints_after_its_first_map(monkeypatch):
    """Where the constrained field's maps are costly (fill.COSTLY_MAP, set to 0 here),
    its failed first map (made without variants) is followed by the field without
    constraints, not by more maps of its own (the bumpy sphere's constrained field fails at 300 quads)."""
    import core.param
    import core.pipeline as pipeline_module
    import core.quads.fill as fill

    monkeypatch.setattr(pipeline_module, "CROWDED_SINGULARITIES_PER_QUAD", np.inf)
    monkeypatch.setattr(fill, "CROWDED_GRID_FACTOR", np.inf)  # a search of several maps
    made = []
    orig = fill.quad_mesh_from_map

    def counted(conn, pr, *a, **k):
        qm = orig(conn, pr, *a, **k)
        made.append(qm.report["validity"]["valid"])
        return qm

    monkeypatch.setattr(fill, "quad_mesh_from_map", counted)
    retries = []  # the variants each map of the search may try
    orig_parametrize = core.param.parametrize

    def recorded(*a, **k):
        retries.append(a[4].retries)
        return orig_parametrize(*a, **k)

    monkeypatch.setattr(core.param, "parametrize", recorded)
    seq = _bumpy_sphere()
    monkeypatch.setattr(fill, "COSTLY_MAP", np.inf)
    qm = _hard_at(seq, 300).extraction()
    searched, retries_before = list(made), list(retries)
    retries.clear()
    assert qm.report["hard_constraints_released"] and len(searched) > 2 and not searched[0]
    made.clear()
    monkeypatch.setattr(fill, "COSTLY_MAP", 0)
    qm2 = _hard_at(seq, 300).extraction()
    assert made[:1] == [False] and len(made) == 2, made  # the first map, then the soft field's
    assert retries[0] == 0 < retries_before[0]  # its first map tries no variant of its own
    assert qm2.report["hard_constraints_released"] and qm2.report["validity"]["valid"]
    soft = Pipeline(seq, PipelineParams(param=_hard_at(seq, 300).params.param))
    np.testing.assert_array_equal(qm2.Q, soft.extraction().Q)
