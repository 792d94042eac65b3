"""Quad quality in the application: per-quad colours from core's metrics, the frame's
mean and worst in the status bar, a click telling a quad's angles, the worst frame and
the worst quads, ours beside the baseline in the split view, and the per-frame plots
that fill themselves (pytest-qt, offscreen)."""

import os

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
pytest.importorskip("PySide6")
pytest.importorskip("open3d")

from core.evaluation.metrics import corner_angles, evaluate_frames, scaled_jacobians  # noqa: E402
from core.geometry import carry  # noqa: E402
from core.io import demo  # noqa: E402


@pytest.fixture
def window(qapp, tmp_path):
    from PySide6.QtCore import QSettings

    from aaquad_gui.window import MainWindow
    from core.pipeline import PipelineParams

    settings = QSettings(str(tmp_path / "aaquad.ini"), QSettings.IniFormat)
    seq = demo.bending_tube(n_around=16, n_along=20, n_frames=6)
    p = PipelineParams()
    win = MainWindow(
        seq,
        PipelineParams(p.analysis, p.field, p.param.replace(target_quads=150)),
        live_view=False,
        source={"demo": "bending-tube", "path": None},
        settings=settings,
    )
    win.show()
    yield win
    win.close()


def _ready(qtbot, win):
    qtbot.waitUntil(lambda: win.status.text() == "ready" or win.status.text().startswith("failed"), timeout=120000)
    assert win.status.text() == "ready", win.last_error
    qtbot.waitUntil(lambda: not win._frame_pending, timeout=5000)


def _drawn(qtbot, win):
    qtbot.waitUntil(lambda: not win._frame_pending, timeout=5000)


def _evaluated(win):
    return not win.eval_runner.busy and (id(win.eval_runner), win.eval_runner.current) not in win._jobs


def test_plots_fill_themselves_once_the_quads_are_ready(qtbot, window):
    _ready(qtbot, window)
    n = window.seq.n_frames
    # no button pressed: the evaluation runs in the background, its progress in the status bar
    qtbot.waitUntil(lambda: len(window.plots.series.get("ours", [])) == n, timeout=120000)
    qtbot.waitUntil(lambda: _evaluated(window), timeout=30000)
    assert "evaluated" in window.task_label.text()
    qm = window.results.quads
    # the figures are the engine's
    ref = evaluate_frames(window.seq, qm.Q, qm.face, qm.bary, 5000, frames=[2])[0]
    got = next(f for f in window.plots.series["ours"] if f["frame"] == 2)
    assert got["hausdorff_rel"] == pytest.approx(ref.hausdorff_rel)
    # the angle curve: the engine's per-frame mean deviation
    q = window.plots.quality["ours"]
    assert q["mean"][2] == pytest.approx(ref.angle_dev_deg)
    # the histogram of the current frame's corner angles
    qtbot.waitUntil(lambda: "ours" in window.plots.histograms, timeout=5000)
    P = window.pipe.quad_frame(window.frame)
    assert window.plots.histograms["ours"].sum() == 4 * qm.Q.shape[0]
    ang = corner_angles(P, qm.Q).ravel()
    from aaquad_gui.plots import HIST_BINS

    np.testing.assert_array_equal(window.plots.histograms["ours"], np.histogram(ang, HIST_BINS)[0])
    assert "Hausdorff" in window.plots.summary.text() and "angle dev." in window.plots.summary.text()


def test_the_evaluation_can_be_cancelled_and_resumed(qtbot, window):
    _ready(qtbot, window)
    qtbot.waitUntil(lambda: _evaluated(window), timeout=60000)
    seen = []
    window.eval_runner.partial.connect(lambda job, r: seen.append(r[0]))
    window.evaluate(samples=20000, again=True)
    window.cancel_button.click()
    qtbot.waitUntil(lambda: not window.eval_runner.busy, timeout=60000)
    qtbot.wait(50)
    n = window.seq.n_frames
    done = len(window.evaluation.get("ours", {}))
    if done < n:  # stopped before the end (the usual case)
        assert window.task_label.text() == "cancelled" and "Resume" in window.plots.button.text()
        window.plots.button.click()  # "Resume": only the frames missing are computed
    qtbot.waitUntil(lambda: len(window.evaluation.get("ours", {})) == n and _evaluated(window), timeout=120000)
    assert sorted(window.evaluation["ours"]) == list(range(n))


def test_quality_colours_match_the_metrics(qtbot, window):
    from aaquad_gui import scene

    _ready(qtbot, window)
    window.slider.setValue(3)
    window.layer_boxes["quality"].setChecked(True)
    _drawn(qtbot, window)
    qm = window.results.quads
    P = window.pipe.quad_frame(3)
    dev = np.abs(corner_angles(P, qm.Q) - 90).mean(1)  # core's corner angles, per quad
    cols = window.view.base_colors("quads_fill").reshape(-1, 4, 3)
    assert cols.shape[0] == qm.Q.shape[0]
    np.testing.assert_allclose(cols[:, 0], scene.quality_colors(dev, "angle"), atol=1e-6)
    assert np.ptp(cols[:, 0], axis=0).max() > 0.02  # not one colour for all
    # worse quads are further along the colour bar
    worst, best = int(np.argmax(dev)), int(np.argmin(dev))
    assert scene.quality_badness(dev[worst]) > scene.quality_badness(dev[best])
    # a colour bar, the frame's mean and worst in the status bar
    assert [lg["title"] for lg in window.view.legends] == ["angle dev."]
    text = window.quality_label.text()
    assert f"mean {dev.mean():.2f}°" in text and f"worst {dev.max():.2f}°" in text and f"quad {worst}" in text
    assert not window.view.is_visible("mesh", "single")  # the coloured quads are the surface
    # the scaled Jacobian
    window.quality_measure.setCurrentIndex(1)
    _drawn(qtbot, window)
    sj = scaled_jacobians(P, qm.Q)
    cols = window.view.base_colors("quads_fill").reshape(-1, 4, 3)
    np.testing.assert_allclose(cols[:, 0], scene.quality_colors(sj, "jacobian"), atol=1e-6)
    assert f"worst {sj.min():.2f}" in window.quality_label.text()
    window.quality_measure.setCurrentIndex(0)
    window.layer_boxes["quality"].setChecked(False)
    _drawn(qtbot, window)
    assert not window.view.has_geometry("quads_fill") and window.view.legends == []


def test_a_click_on_a_quad_tells_its_angles(qtbot, window):
    _ready(qtbot, window)
    window.slider.setValue(2)
    _drawn(qtbot, window)
    qm = window.results.quads
    P = window.quad_positions
    eye = window.view.eye()
    c = P[qm.Q].mean(1)
    from aaquad_gui import scene

    n = scene.quad_normals(P, qm.Q)
    facing = np.einsum("ij,ij->i", n, eye - c) > 0
    q = int(np.nonzero(facing)[0][np.argmin(np.linalg.norm(c[facing] - eye, axis=1))])
    x, y = window.view.project(c[q])[0]
    info = window.pick(float(x), float(y))
    assert info["quad"]["index"] == q
    np.testing.assert_allclose(info["quad"]["angles"], corner_angles(P, qm.Q[q : q + 1])[0])
    assert f"quad {q}" in window.pick_info.text() and "corners" in window.pick_info.text()
    assert window.view.has_geometry("pick_quad")


def test_worst_frame_and_worst_quads(qtbot, window):
    _ready(qtbot, window)
    qm = window.results.quads
    means = [np.abs(corner_angles(window.pipe.quad_frame(i), qm.Q) - 90).mean() for i in range(window.seq.n_frames)]
    f = window.go_to_worst_frame()
    assert f == int(np.argmax(means)) == window.frame
    _drawn(qtbot, window)
    worst = window.show_worst_quads(True)
    dev = np.abs(corner_angles(window.quad_positions, qm.Q) - 90).mean(1)
    assert worst[0] == int(np.argmax(dev)) and len(worst) >= 5
    assert all(dev[a] >= dev[b] for a, b in zip(worst, worst[1:]))
    assert window.view.has_geometry("worst") and window.worst_action.isChecked()
    # the camera turned to the worst quad: it is in the middle of the view, facing it
    c = window.quad_positions[qm.Q[worst[0]]].mean(0)
    assert window.view.project(c)[0] == pytest.approx([0.5, 0.5], abs=0.02)
    assert "worst" in window.pick_info.text()
    window.show_worst_quads(False)
    _drawn(qtbot, window)
    assert not window.view.has_geometry("worst") and not window.worst_quads_button.isChecked()


def test_split_view_shares_the_camera_and_the_frame(qtbot, window):
    from aaquad_gui import scene
    from aaquad_gui.view import LEFT, RIGHT

    _ready(qtbot, window)
    window.split_action.setChecked(True)
    assert window.view.split and window.layer_boxes["quality"].isChecked()
    qtbot.waitUntil(lambda: window.baseline is not None, timeout=120000)
    _drawn(qtbot, window)
    view = window.view
    for i in (1, 4):
        window.slider.setValue(i)
        _drawn(qtbot, window)
        V = window.frames[i]
        bq = window.baseline.quads
        # one frame: both panes show frame i
        np.testing.assert_allclose(window.quad_positions, window.pipe.quad_frame(i))
        np.testing.assert_allclose(window.baseline_positions, carry(V, window.seq.faces, bq.face, bq.bary))
        # each pane its own quads, coloured by its own quality
        assert view.is_visible("quads_fill", LEFT) and not view.is_visible("quads_fill", RIGHT)
        assert view.is_visible("baseline_fill", RIGHT) and not view.is_visible("baseline_fill", LEFT)
        dev_b = np.abs(corner_angles(window.baseline_positions, bq.Q) - 90).mean(1)
        cols = view.base_colors("baseline_fill").reshape(-1, 4, 3)[:, 0]
        np.testing.assert_allclose(cols, scene.quality_colors(dev_b, "angle"), atol=1e-6)
        assert f"{dev_b.mean():.2f}°" in view.pane_titles[RIGHT]
    # one camera: both panes are rendered from it, same size, both non-empty
    view.render_now()
    a, b = view.rendered_image(LEFT), view.rendered_image(RIGHT)
    assert (a.width(), a.height()) == (b.width(), b.height())
    assert a.width() * 2 <= view.device_size()[0] <= a.width() * 2 + 8
    # a pick in the right pane inspects the baseline
    P = window.baseline_positions
    c = P[bq.Q].mean(1)
    n = scene.quad_normals(P, bq.Q)
    eye = view.eye()
    facing = np.einsum("ij,ij->i", n, eye - c) > 0
    q = int(np.nonzero(facing)[0][np.argmin(np.linalg.norm(c[facing] - eye, axis=1))])
    x, y = view.project(c[q])[0]
    info = window.pick(float(x), float(y), RIGHT)
    assert info["quad"]["index"] == q and "plain MIQ" in window.pick_info.text()
    # the status bar has both
    assert "plain MIQ" in window.quality_label.text() and "ours" in window.quality_label.text()
    window.split_action.setChecked(False)
    window.layer_boxes["quality"].setChecked(False)
    _drawn(qtbot, window)
    assert not view.split and not view.has_geometry("baseline_fill")
