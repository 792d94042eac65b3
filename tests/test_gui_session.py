"""The window's session model without Qt: its state transitions and events."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from aaquad_gui.session import STAGES, BaselineResult, Session, baseline_key
from core.params import PipelineParams


class Recorder:
    """Every event of a session, in order, as (name, args)."""

    def __init__(self, session: Session) -> None:
        self.calls: list[tuple] = []
        for name in session.events.NAMES:
            getattr(session.events, name).connect(lambda *a, n=name: self.calls.append((n, a)))

    def names(self) -> list[str]:
        return [n for n, _ in self.calls]


@pytest.fixture
def session(tube):
    s = Session()
    rec = Recorder(s)
    s.open(tube, PipelineParams(), {"demo": "tube", "path": None})
    s.rec = rec
    return s


def test_the_session_imports_no_qt():
    code = "import sys, aaquad_gui.session; print(sorted(m for m in sys.modules if m.startswith('PySide6')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_open_resets_the_results_and_keeps_the_frame_stretch(session, tube):
    assert session.rec.names() == ["opened"]
    assert session.stages == dict.fromkeys(STAGES) and session.results is None
    assert session.frame == 0 and session.frames.shape == (tube.n_frames, tube.n_vertices, 3)
    assert session.params.analysis.keep_frame_stretch
    np.testing.assert_array_equal(session.reference, session.frames[session.params.analysis.reference])
    session.stages["analysis"] = object()
    session.failure = {"stage": "field", "message": "x"}
    session.open(tube, PipelineParams(), {"demo": "tube"})
    assert session.stages["analysis"] is None and session.failure is None


def test_frame_layers_measure_and_split(session):
    session.pick_point = np.zeros(3)
    session.set_frame(3)
    assert session.frame == 3 and session.pick_point is None  # no quad picked: the point goes
    session.pick_quad, session.pick_point = ("ours", 1), np.zeros(3)
    session.set_frame(2)
    assert session.pick_point is not None  # a picked quad follows the frames
    assert session.field_auto
    session.set_layer("field", False, by_user=False)  # the program's choice: still automatic
    assert session.field_auto and not session.layers["field"]
    session.set_layer("field", True)
    assert not session.field_auto and session.layers["field"]
    assert not session.wants_baseline()
    session.set_split(True)
    assert session.wants_baseline()
    session.set_measure("jacobian")
    assert session.measure == "jacobian"
    assert session.rec.calls[1:] == [
        ("frame", (3,)),
        ("frame", (2,)),
        ("layer", ("field", False)),
        ("layer", ("field", True)),
        ("split", (True,)),
        ("measure", ("jacobian",)),
    ]


def test_stages_arrive_and_the_run_finishes(session):
    an, field, pr, qm = (object() for _ in range(4))
    params = session.params
    session.set_params(params)
    assert session.job_stage is None
    assert session.stage_arrived("analysis", an)
    assert not session.stage_arrived("analysis", an)  # the one shown already
    assert session.stage_arrived("field", field) and session.field_updates == 1
    assert session.results is None and session.job_stage == "field"
    session.quality_series = {"ours": {}, "baseline": {}}
    session.evaluation = {"ours": {0: {}}, "baseline": {0: {}}}
    session.baseline = BaselineResult(baseline_key(params), object())
    session.run_finished(params, an, field, pr, qm)
    assert session.results is not None and session.results.quads is qm and session.failure is None
    # our curves are stale, the baseline (same parameters) and its curves are kept
    assert "ours" not in session.quality_series and "ours" not in session.evaluation
    assert "baseline" in session.quality_series and session.baseline is not None
    other = params.__class__(params.analysis, params.field, params.param.replace(target_quads=123))
    session.run_finished(other, an, field, pr, object())
    assert session.baseline is None and "baseline" not in session.evaluation  # other parameters: stale
    assert session.rec.names() == ["opened", "params", "stage", "stage", "finished", "finished"]


@pytest.mark.parametrize(
    "handed, failed, kept",
    [(None, "analysis", []), ("analysis", "field", ["analysis"]), ("field", "param", ["analysis", "field"])],
)
def test_a_failure_drops_the_failed_stage_and_later_ones(session, handed, failed, kept):
    for stage in STAGES:
        session.stages[stage] = SimpleNamespace(n_singularities=0, constrained_faces=np.zeros(0, int))
    session.job_stage = handed
    assert session.run_failed("it broke\nthe details") == failed
    assert [k for k, v in session.stages.items() if v is not None] == kept
    assert session.results is None and session.last_error == "it broke\nthe details"
    assert session.failure == {"stage": failed, "message": "it broke\nthe details"}
    assert session.rec.calls[-1] == ("failed", (failed, "it broke\nthe details"))
    title, text = session.failure_text()
    assert "failed" in title and text.startswith("it broke\n\nTry: ")
    assert ("Kept from this run" in text) == bool(kept)
    assert "failed" in session.info_lines()[-1]


def test_evaluation_of_a_stale_mesh_is_dropped(session):
    qm = object()
    session.stages["quads"] = qm
    assert not session.evaluation_arrived("quality", "ours", object(), {"mean": []})
    assert session.evaluation_arrived("quality", "ours", qm, {"mean": []})
    assert session.evaluation_arrived("frame", "ours", qm, {"frame": 2})
    assert not session.evaluation_arrived("frame", "baseline", qm, {"frame": 2})  # no baseline
    assert session.quality_series == {"ours": {"mean": []}} and session.evaluation == {"ours": {2: {"frame": 2}}}
    assert session.series() == {"ours": [{"frame": 2}]}
    assert session.rec.names().count("evaluation") == 2


def test_a_real_run_gives_the_frame_its_quads_and_quality(session):
    params = session.params
    params = params.__class__(params.analysis, params.field, params.param.replace(target_quads=150))
    pipe = session.pipe
    an, field, pr = pipe.analysis(params), pipe.field(params), pipe.parametrization(params)
    qm = pipe.run(params)
    session.run_finished(params, an, field, pr, qm)
    session.set_frame(3)
    session.worst_on = True
    session.update_pose()
    np.testing.assert_allclose(session.quad_positions, pipe.quad_frame(3))
    assert session.quality_values["ours"].shape == (qm.Q.shape[0],)
    assert session.worst.size >= 5 and session.baseline_positions is None
    assert session.quality_text().startswith("frame 3: <b>ours</b> angle dev. mean")
    assert session.worst_frame() == int(np.argmax(session.quality_series["ours"]["mean"]))
    job = session.evaluation_job()
    assert job is not None  # every frame still to evaluate


def test_deferred_readers_never_see_positions_of_an_older_mesh(session):
    # the histograms run on a timer after a redraw; a run finishing in between used to pair the
    # old positions with the new quads (an IndexError in the Qt event loop)
    params = session.params
    pipe = session.pipe
    runs = []
    for target in (150, 60):
        p = params.__class__(params.analysis, params.field, params.param.replace(target_quads=target))
        runs.append((p, pipe.analysis(p), pipe.field(p), pipe.parametrization(p), pipe.run(p)))
    assert runs[0][4].V.shape[0] != runs[1][4].V.shape[0]
    session.run_finished(*runs[0])
    session.set_frame(2)
    session.worst_on = True
    session.update_pose()
    session.run_finished(*runs[1])  # no redraw between
    qm = runs[1][4]
    hist = session.histograms(12)
    assert hist["ours"].sum() == 4 * qm.Q.shape[0]
    np.testing.assert_allclose(session.quad_positions, pipe.quad_frame(2))
    assert all(int(q) < qm.Q.shape[0] for q in session.worst)
    assert session.worst_lines()[0].startswith(f"<b>the {session.worst.size} worst quads on frame 2</b>")


@pytest.mark.filterwarnings("ignore:.*non-manifold vertex")
def test_the_inspect_lines_tell_what_was_repaired_on_reading():
    from core.io.sequence import MeshSequence

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    bow_tie = MeshSequence.from_arrays(np.stack([V, 1.1 * V]), [[0, 1, 2], [0, 3, 4]])
    s = Session()
    s.open(bow_tie, PipelineParams(), {"demo": None, "path": None})
    lines = s.info_lines()
    assert "repaired on reading" in lines[1] and "non-manifold" in lines[1]


def test_the_inspect_lines_tell_folded_quads_and_tubes(session):
    session.stages["field"] = SimpleNamespace(n_singularities=4, constrained_faces=np.zeros(0, int))
    session.stages["param"] = SimpleNamespace(report=SimpleNamespace(flipped=0), timings={})
    report = dict(quads=120, irregular_vertices=8, squares_missing=0, stumps_grown=2)
    report["unfold"] = dict(bent_before=5, bent_after=1)
    session.stages["quads"] = SimpleNamespace(report=report)
    lines = session.info_lines()
    assert "5 quads bent over on some frame, 1 left bent" in lines
    assert "tubes of quads grown down 2 thin part(s)" in lines
    assert not any("tips to cover" in line for line in lines)
    report["tips_for_coverage"] = dict(snapped=3, uncovered_quads_before=2.0)
    assert "3 quad vertices put on tips to cover the input" in session.info_lines()
    del report["tips_for_coverage"]
    # a reverted unfolding leaves them all
    report["unfold"] = dict(bent_before=5, bent_after=0, reverted_because="a hole")
    assert "5 quads bent over on some frame, 5 left bent" in session.info_lines()
