"""The desktop application, driven with pytest-qt on the offscreen platform."""

import json
import os

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
pytest.importorskip("PySide6")
pytest.importorskip("open3d")

from core.io import demo  # noqa: E402


@pytest.fixture
def settings(tmp_path):
    from PySide6.QtCore import QSettings

    return QSettings(str(tmp_path / "aaquad.ini"), QSettings.IniFormat)


def _make_window(settings):
    from aaquad_gui.window import MainWindow
    from core.pipeline import PipelineParams

    seq = demo.bending_tube(n_around=16, n_along=20, n_frames=6)
    p = PipelineParams()
    # the view keeps its Open3D scene up to date but renders only when a test asks
    # (software rendering next to the engine's kernels on 2 cores made runs slow)
    win = MainWindow(
        seq,
        PipelineParams(p.analysis, p.field, p.param.replace(target_quads=150)),
        render_size=(320, 240),
        live_view=False,
        source={"demo": "bending-tube", "path": None},
        settings=settings,
    )
    win.show()
    return win


@pytest.fixture
def window(qapp, settings):
    win = _make_window(settings)
    yield win
    win.close()


def _wait_ready(qtbot, win, timeout=120000):
    qtbot.waitUntil(lambda: win.status.text() == "ready" or win.status.text().startswith("failed"), timeout=timeout)
    assert win.status.text() == "ready", win.last_error
    qtbot.waitUntil(lambda: not win._frame_pending, timeout=5000)


def _drawn(qtbot, win):
    qtbot.waitUntil(lambda: not win._frame_pending, timeout=5000)


def _image_array(img):
    return np.frombuffer(img.constBits(), np.uint8, img.sizeInBytes()).reshape(img.height(), -1)[:, : img.width() * 3]


def _control(win, stage, name):
    return win.panel.controls[(stage, name)]


def test_starts_computes_and_renders(qtbot, window):
    _wait_ready(qtbot, window)
    window.view.render_now()
    img = window.view.grab_image()
    assert (img.width(), img.height()) == window.view.device_size()  # the view fills its widget
    assert _image_array(img).std() > 5  # something was drawn: not a blank background
    assert "quads" in window.info.text()
    assert "valence 3" in window.sing_label.text()


def test_panel_is_built_from_the_parameter_definitions(window):
    from core.params import FieldParams, describe

    alpha = next(s for s in describe(FieldParams) if s.name == "alpha")
    c = _control(window, "field", "alpha")
    assert c.label.text() == alpha.title and alpha.doc in c.widget.toolTip()
    assert c.slider.suggested == (30, 50)  # the paper's range is shaded
    ref = _control(window, "analysis", "reference")
    assert ref.widget.maximum() == window.seq.n_frames - 1


def test_alpha_change_reruns_only_smoothing_onward_and_undoes(qtbot, window):
    _wait_ready(qtbot, window)
    runs = dict(window.pipe.runs)
    old_theta = window.results.field.theta.copy()
    window.layer_boxes["field"].setChecked(True)  # off by default once the quads exist
    _drawn(qtbot, window)
    old_lines = window.view.has_geometry("field")
    window.view.render_now()
    before = _image_array(window.view.grab_image()).copy()
    _control(window, "field", "alpha").slider.setValue(90)  # a keyboard-like step commits at once
    qtbot.waitUntil(lambda: window.pipe.runs["field"] == runs["field"] + 1, timeout=120000)
    _wait_ready(qtbot, window)
    assert window.pipe.runs["analysis"] == runs["analysis"] and window.pipe.runs["curvature"] == runs["curvature"]
    assert window.pipe.params.field.alpha == 0.9
    assert not np.allclose(window.results.field.theta, old_theta)
    window.view.render_now()
    assert old_lines and np.abs(_image_array(window.view.grab_image()).astype(int) - before).sum() > 0
    # undo restores the parameter, the control and the result (served from the pipeline's cache? no: recomputed)
    window.undo_stack.undo()
    _wait_ready(qtbot, window)
    assert window.pipe.params.field.alpha == pytest.approx(0.4)
    assert _control(window, "field", "alpha").slider.value() == 40
    np.testing.assert_allclose(window.results.field.theta, old_theta)
    window.undo_stack.redo()
    _wait_ready(qtbot, window)
    assert window.pipe.params.field.alpha == 0.9


def test_layers_toggle_and_frames_scrub(qtbot, window):
    _wait_ready(qtbot, window)
    view = window.view
    geometry = {
        "mesh": "mesh",
        "field0": "field0",
        "field": "field",
        "sing": "sing",
        "hard": "hard",
        "quads": "quads",
        "quality": "quads_fill",
    }
    for key, name in geometry.items():
        box = window.layer_boxes[key]
        on = box.isChecked()
        box.setChecked(False)
        _drawn(qtbot, window)
        assert not view.is_visible(name)
        box.setChecked(True)
        _drawn(qtbot, window)
        assert view.is_visible(name) or (key == "hard" and not window.results.field.constrained_faces.size)
        box.setChecked(on)
    _drawn(qtbot, window)
    P0 = window.quad_positions.copy()
    window.slider.setValue(3)
    _drawn(qtbot, window)
    assert window.frame == 3
    assert np.abs(window.quad_positions - P0).max() > 1e-3
    np.testing.assert_allclose(window.quad_positions, window.pipe.quad_frame(3))
    # keyboard: End / Home
    from PySide6.QtCore import Qt

    qtbot.keyClick(window, Qt.Key_End)
    assert window.frame == window.seq.n_frames - 1
    qtbot.keyClick(window, Qt.Key_Home)
    assert window.frame == 0
    # styles: this frame's stretch (a colour bar), quads shaded
    window.layer_boxes["stretch"].setChecked(True)
    window.stretch_mode.setCurrentIndex(1)
    window.quad_style.setCurrentIndex(1)
    _drawn(qtbot, window)
    assert view.has_geometry("quads_fill") and [lg["title"] for lg in view.legends] == ["stretch"]
    assert not view.is_visible("mesh", "single")  # the shaded quads cover the input
    window.quad_style.setCurrentIndex(0)
    window.stretch_mode.setCurrentIndex(0)
    window.layer_boxes["stretch"].setChecked(False)
    _drawn(qtbot, window)
    assert view.legends == [] and view.is_visible("mesh", "single")


def test_picking_reports_the_face_under_the_cursor(qtbot, window):
    _wait_ready(qtbot, window)
    qtbot.waitUntil(lambda: not window._frame_pending, timeout=5000)
    an, field = window.results.analysis, window.results.field
    V = window.frames[window.frame]
    F = window.seq.faces
    # a face facing the camera, through its centroid
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    eye = window.view.eye()
    c = V[F].mean(1)
    facing = np.einsum("ij,ij->i", n, eye - c) > 0
    f = int(np.nonzero(facing)[0][np.argmin(np.linalg.norm(c[facing] - eye, axis=1))])
    x, y = window.view.project(c[f])[0]
    info = window.pick(float(x), float(y))
    assert info["face"] == f
    assert info["stretch"] == pytest.approx(float(an.stretch[f]))
    assert f"face {f}" in window.pick_info.text()
    # the smoothed angle is the first arm's, in the reference basis shown with theta_bar
    d = np.cos(np.radians(info["theta_deg"])) * an.basis.x[f] + np.sin(np.radians(info["theta_deg"])) * an.basis.y[f]
    np.testing.assert_allclose(d, field.direction[f], atol=1e-9)
    # near a singularity: its index
    sv = field.singular_vertices
    eye_d = np.einsum("ij,j->i", V[sv] - window.view.center, eye - window.view.center)
    j = int(np.argmax(eye_d))
    x, y = window.view.project(V[sv[j]])[0]
    info = window.pick(float(x), float(y))
    if info["face"] >= 0 and "singularity" in info:
        assert info["singularity"]["index"] in (-1, 1)
        assert "valence" in window.pick_info.text()
    # the projection matches what Open3D draws: the picked face's pixel is not background
    from aaquad_gui.view import BACKGROUND

    window.view.render_now()
    img = window.view.rendered_image()
    H, W = img.height(), img.width()
    arr = _image_array(img).reshape(H, W, 3)
    px, py = window.view.project(c[f])[0]
    bg = np.array(BACKGROUND) * 255
    assert np.abs(arr[int(py * H), int(px * W)].astype(float) - bg).sum() > 20
    assert np.abs(arr[2, 2].astype(float) - bg).sum() < 15  # a corner is background (tone-mapped a little)


def test_a_newer_request_cancels_the_stale_one(qtbot, window):
    _wait_ready(qtbot, window)
    cancelled = []
    window.runner.cancelled.connect(cancelled.append)
    first = window.recompute(
        window.current_params().__class__(
            window.current_params().analysis,
            window.current_params().field,
            window.current_params().param.replace(target_quads=400),
        )
    )
    second = window.recompute(window.current_params())
    _wait_ready(qtbot, window)
    assert second == first + 1
    assert window.pipe.params.param.target_quads == window.current_params().param.target_quads
    assert first in cancelled or window.pipe.runs["param"] >= 1  # the stale job stopped or finished unseen


def test_cancel_button_stops_a_job(qtbot, window):
    _wait_ready(qtbot, window)
    cancelled = []
    window.runner.cancelled.connect(cancelled.append)
    p = window.current_params()
    job = window.recompute(p.__class__(p.analysis, p.field.replace(alpha=0.31), p.param))
    window.cancel_button.click()
    qtbot.waitUntil(lambda: job in cancelled or window.status.text() == "ready", timeout=120000)
    if job in cancelled:
        assert window.status.text() == "cancelled"
    window.recompute()
    _wait_ready(qtbot, window)


def test_closing_the_window_ends_the_running_jobs_first(qtbot, qapp, settings):
    """A job still running when the window closes is cancelled and joined, not left on a
    daemon thread that the interpreter's exit would stop inside compiled code."""
    import time

    win = _make_window(settings)
    _wait_ready(qtbot, win)
    seen = []

    def slow(progress):
        for _ in range(600):  # a minute, unless cancelled
            progress.check()
            time.sleep(0.1)
        seen.append("ran to the end")

    win.side_runner.submit(slow)
    assert win.side_runner.busy
    t = time.perf_counter()
    win.close()
    assert not any(r.busy for r in (win.runner, win.baseline_runner, win.eval_runner, win.side_runner))
    assert time.perf_counter() - t < 10 and not seen


def test_baseline_and_plots(qtbot, window):
    _wait_ready(qtbot, window)
    window.layer_boxes["baseline"].setChecked(True)
    qtbot.waitUntil(lambda: window.baseline is not None, timeout=120000)
    _drawn(qtbot, window)
    assert window.view.has_geometry("baseline")
    ours_q = window.results.quads.Q.shape[0]
    assert abs(window.baseline.quads.Q.shape[0] / ours_q - 1) <= 0.05
    # the evaluation runs by itself for the baseline too, no button pressed
    n = window.seq.n_frames
    qtbot.waitUntil(lambda: len(window.plots.series.get("baseline", [])) == n, timeout=120000)
    assert set(window.plots.series) == {"ours", "baseline"}
    assert len(window.plots.series["ours"]) == n
    assert "Hausdorff" in window.plots.summary.text()
    # clicking a point of the curves jumps to that frame
    from matplotlib.backend_bases import MouseEvent

    ax = window.plots.ax_h
    window.plots.canvas.draw()
    x, y = ax.transData.transform((4, ax.get_ylim()[0]))
    window.plots._clicked(MouseEvent("button_press_event", window.plots.canvas, x, y + 1, button=1))
    assert window.frame == 4
    window.layer_boxes["baseline"].setChecked(False)


def test_export_writes_readable_files(qtbot, window, tmp_path):
    _wait_ready(qtbot, window)
    files = window.export_to(tmp_path, ("obj", "pc2"), slice(0, 6, 2))
    from core.io.caches import read_pc2
    from core.io.meshio import read_mesh

    objs = sorted((tmp_path / "quads").glob("*.obj"))
    assert len(objs) == 3
    assert read_pc2(tmp_path / "quads.pc2").positions.shape[0] == 3
    assert read_mesh(objs[0]).n_polygons == window.results.quads.Q.shape[0]
    assert all(f.exists() for f in files)
    png = tmp_path / "view.png"
    assert window.screenshot(png) and png.stat().st_size > 1000


def test_project_save_and_open_with_recent_files(qtbot, window, tmp_path):
    _wait_ready(qtbot, window)
    window.layer_boxes["field0"].setChecked(True)
    window.slider.setValue(2)
    path = tmp_path / "shot.aaquad.json"
    window.save_project(str(path))
    data = json.loads(path.read_text())
    assert data["input"]["demo"] == "bending-tube" and data["view"]["frame"] == 2
    assert window.recent_files()[0]["path"] == str(path.resolve())
    assert window.recent_menu.actions()[0].text().endswith(str(path.resolve()))
    window.layer_boxes["field0"].setChecked(False)
    window.open_project(str(path))
    _wait_ready(qtbot, window)
    assert window.layer_boxes["field0"].isChecked() and window.frame == 2
    window.layer_boxes["field0"].setChecked(False)


def test_bad_input_shows_a_dialog_and_keeps_the_session(qtbot, window, tmp_path):
    _wait_ready(qtbot, window)
    seq_before = window.seq
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "0.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (bad / "1.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 2\n")
    window.open_path(str(bad))
    qtbot.waitUntil(lambda: window.status.text().startswith("failed"), timeout=60000)
    assert window.error_box.isVisible() and "1.obj" in window.error_box.text()
    assert window.seq is seq_before and window.results is not None
    window.error_box.close()
    # a broken project file: a clear message, nothing changes
    p = tmp_path / "broken.json"
    p.write_text("{")
    assert window.open_project(str(p)) is None
    assert "invalid JSON" in window.error_box.text()
    window.error_box.close()
    window.status.setText("ready")


@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="needs an X server (packaging/test.sh starts Xvfb)")
def test_real_window_screenshot_under_xvfb(tmp_path):
    import subprocess
    import sys

    png = tmp_path / "window.png"
    env = dict(os.environ)
    env.pop("QT_QPA_PLATFORM", None)  # the real xcb platform
    r = subprocess.run(
        [sys.executable, "-m", "aaquad_gui.app", "--quads", "300", "--frame", "12", "--screenshot", str(png)],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    from PySide6.QtGui import QImage

    img = QImage(str(png))
    assert img.width() >= 800 and img.height() >= 500


@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="needs an X server (packaging/test.sh starts Xvfb)")
def test_smoke_test_flag(tmp_path):
    import subprocess
    import sys

    png = tmp_path / "smoke.png"
    env = dict(os.environ)
    env.pop("QT_QPA_PLATFORM", None)
    r = subprocess.run(
        [sys.executable, "-m", "aaquad_gui.app", "--smoke-test", str(png)],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "smoke test:" in r.stdout and png.stat().st_size > 5000
