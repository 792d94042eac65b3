"""The desktop application, driven with pytest-qt on the offscreen platform."""
import os

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
pytest.importorskip("PySide6")
pytest.importorskip("open3d")

from core import demo  # noqa: E402


@pytest.fixture(scope="module")
def window(qapp):
    from aaquad_gui.window import MainWindow
    from core.pipeline import PipelineParams

    seq = demo.bending_tube(n_around=16, n_along=20, n_frames=6)
    p = PipelineParams()
    # the view keeps its Open3D scene up to date but renders only when a test asks
    # (software rendering next to the engine's kernels on 2 cores made runs slow)
    win = MainWindow(seq, PipelineParams(p.analysis, p.field, p.param.replace(target_quads=150)), render_size=(320, 240),
                     live_view=False)
    win.show()
    yield win
    win.close()


def _wait_ready(qtbot, win, timeout=120000):
    qtbot.waitUntil(lambda: win.status.text() == "ready" or win.status.text().startswith("failed"), timeout=timeout)
    assert win.status.text() == "ready", win.last_error


def test_starts_computes_and_renders(qtbot, window):
    _wait_ready(qtbot, window)
    window.view.render_now()
    img = window.view.grab_image()
    assert img.width() == 320 and img.height() == 240
    # something was drawn: not a blank background
    arr = np.frombuffer(img.constBits(), np.uint8, img.sizeInBytes()).reshape(240, -1)[:, : 320 * 3]
    assert arr.std() > 5
    assert "quads" in window.info.text()


def test_alpha_change_reruns_only_smoothing_onward(qtbot, window):
    _wait_ready(qtbot, window)
    runs = dict(window.pipe.runs)
    old = window.results[1].theta.copy()
    window.alpha.setValue(90)
    window.recompute()
    qtbot.waitUntil(lambda: window.pipe.runs["field"] == runs["field"] + 1, timeout=120000)
    _wait_ready(qtbot, window)
    assert window.pipe.runs["analysis"] == runs["analysis"] and window.pipe.runs["curvature"] == runs["curvature"]
    assert window.pipe.params.field.alpha == 0.9
    assert not np.allclose(window.results[1].theta, old)


def test_layers_toggle_and_frames_scrub(qtbot, window):
    _wait_ready(qtbot, window)
    scene = window.view.renderer.scene
    for key, box in window.layer_boxes.items():
        box.setChecked(False)
        box.setChecked(True)
        assert scene.has_geometry(key) or key == "sing"
    P0 = window.quad_positions.copy()
    window.slider.setValue(3)
    assert window.frame == 3
    assert np.abs(window.quad_positions - P0).max() > 1e-3
    np.testing.assert_allclose(window.quad_positions, window.pipe.quad_frame(3))


def test_a_newer_request_cancels_the_stale_one(qtbot, window):
    _wait_ready(qtbot, window)
    cancelled = []
    window.runner.cancelled.connect(cancelled.append)
    window.quads.setValue(400)
    window.recompute()
    first = window.runner.current
    window.quads.setValue(160)
    window.recompute()
    _wait_ready(qtbot, window)
    assert window.runner.current == first + 1
    assert window.pipe.params.param.target_quads == 160


def test_export_writes_readable_files(qtbot, window, tmp_path):
    _wait_ready(qtbot, window)
    files = window.export_to(tmp_path, ("obj", "pc2"))
    from core.caches import read_pc2
    from core.meshio import read_mesh

    objs = sorted((tmp_path / "quads").glob("*.obj"))
    assert len(objs) == window.seq.n_frames
    assert read_pc2(tmp_path / "quads.pc2").positions.shape[0] == window.seq.n_frames
    assert read_mesh(objs[0]).n_polygons == window.results[3].Q.shape[0]
    assert all(f.exists() for f in files)


@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="needs an X server (packaging/test.sh starts Xvfb)")
def test_real_window_screenshot_under_xvfb(tmp_path):
    import subprocess
    import sys

    png = tmp_path / "window.png"
    env = dict(os.environ)
    env.pop("QT_QPA_PLATFORM", None)  # the real xcb platform
    r = subprocess.run([sys.executable, "-m", "aaquad_gui.app", "--quads", "300", "--frame", "12",
                        "--screenshot", str(png)], env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    from PySide6.QtGui import QImage

    img = QImage(str(png))
    assert img.width() >= 800 and img.height() >= 500
