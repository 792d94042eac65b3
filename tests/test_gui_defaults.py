"""Readable defaults, files dropped on the window, the layout remembered, failures shown
on screen with the stages that succeeded, and playback (pytest-qt, offscreen)."""

import os

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
pytest.importorskip("PySide6")
pytest.importorskip("open3d")

from conftest import write_frames  # noqa: E402

from core.io import demo  # noqa: E402


@pytest.fixture
def settings_path(tmp_path):
    return str(tmp_path / "aaquad.ini")


def _make(settings_path, **kw):
    from PySide6.QtCore import QSettings

    from aaquad_gui.window import MainWindow
    from core.pipeline import PipelineParams

    seq = kw.pop("seq", None) or demo.bending_tube(n_around=16, n_along=20, n_frames=6)
    p = PipelineParams()
    return MainWindow(
        seq,
        PipelineParams(p.analysis, p.field, p.param.replace(target_quads=150)),
        live_view=False,
        source={"demo": "bending-tube", "path": None},
        settings=QSettings(settings_path, QSettings.IniFormat),
        **kw,
    )


@pytest.fixture
def window(qapp, settings_path):
    win = _make(settings_path)
    win.show()
    yield win
    win.close()


def _wait(qtbot, win, timeout=120000):
    qtbot.waitUntil(lambda: win.status.text() == "ready" or win.status.text().startswith("failed"), timeout=timeout)
    qtbot.waitUntil(lambda: not win._frame_pending, timeout=5000)


def _ready(qtbot, win):
    _wait(qtbot, win)
    assert win.status.text() == "ready", win.last_error


def test_defaults_light_surface_dark_edges_no_stretch_and_crosses_off_once_quads_exist(qtbot, window):
    from aaquad_gui.layers import EDGE, SURFACE

    assert window.layer_boxes["field"].isChecked()  # while computing: the field says what is coming
    _ready(qtbot, window)
    assert not window.layer_boxes["field"].isChecked()  # the quads say it now
    assert not window.layer_boxes["stretch"].isChecked()
    view = window.view
    assert np.allclose(view.base_colors("mesh"), SURFACE)  # a light, plain surface
    assert min(SURFACE) > 0.7 and max(EDGE) < 0.15
    lines = view.geometry("quads")
    assert np.allclose(lines.line.colors.numpy(), EDGE)  # dark edges
    # a user's choice sticks: ticked again, the crosses stay on through a recomputation
    window.layer_boxes["field"].setChecked(True)
    p = window.current_params()
    window.recompute(p.__class__(p.analysis, p.field.replace(alpha=0.35), p.param))
    _ready(qtbot, window)
    assert window.layer_boxes["field"].isChecked() and view.has_geometry("field")
    window.layer_boxes["field"].setChecked(False)


def test_crosses_are_a_few_hundred_and_evenly_spread(qtbot, window):
    _ready(qtbot, window)
    window.layer_boxes["field"].setChecked(True)
    window.resize(1000, 700)
    qtbot.waitUntil(lambda: window.view.width() > 300)
    window._restyle()
    _wait(qtbot, window)
    k = window.cross_count()
    w, h = window.view.width(), window.view.height()
    assert k == int(np.clip(w * h / 48.0**2, 120, 900))  # from the view's size: the screen's
    faces = window.drawing.crosses.faces
    F = window.seq.faces
    assert faces.size == min(k, F.shape[0])
    # evenly spread: farthest-point sampling keeps a spacing a random choice does not
    from aaquad_gui import scene

    V = window.frames[0]
    few = scene.subsample_faces(V, F, 60)
    c = V[F[few]].mean(1)
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(few)) * 1e9
    rng = np.random.default_rng(0)
    r = rng.choice(F.shape[0], 60, replace=False)
    cr = V[F[r]].mean(1)
    dr = np.linalg.norm(cr[:, None] - cr[None], axis=2) + np.eye(60) * 1e9
    assert d.min(1).min() > 2 * dr.min(1).min()
    assert d.min(1).std() / d.min(1).mean() < 0.35
    # the cross arms fit their spacing (no overlap)
    seg = window.view.geometry("field").point.positions.numpy().reshape(-1, 2, 3)
    arm = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).mean() / 2
    spacing = np.sqrt(scene.surface_area(V, F) / faces.size)
    assert arm < 0.5 * spacing
    window.layer_boxes["field"].setChecked(False)


def _drop(qtbot, win, path):
    from PySide6.QtCore import QMimeData, QPoint, QPointF, Qt, QUrl
    from PySide6.QtGui import QDragEnterEvent, QDropEvent
    from PySide6.QtWidgets import QApplication

    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(path))])
    enter = QDragEnterEvent(QPoint(50, 50), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier)
    QApplication.sendEvent(win, enter)
    accepted = enter.isAccepted()
    drop = QDropEvent(QPointF(50, 50), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier)
    QApplication.sendEvent(win, drop)
    return accepted


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # QDragEnterEvent has no other constructor
def test_a_folder_or_a_frame_dropped_on_the_window_opens(qtbot, window, tmp_path):
    _ready(qtbot, window)
    seq = demo.bending_tube(n_around=10, n_along=12, n_frames=4)
    files = write_frames(tmp_path / "drop", seq.load_all(), seq.faces)
    assert _drop(qtbot, window, tmp_path / "drop")
    qtbot.waitUntil(lambda: window.seq.n_frames == 4, timeout=60000)
    _ready(qtbot, window)
    assert window.source["path"] == str((tmp_path / "drop").resolve())
    # one frame of the folder: the folder is opened
    files2 = write_frames(tmp_path / "drop2", seq.load_all()[:3], seq.faces)
    assert _drop(qtbot, window, files2[1])
    qtbot.waitUntil(lambda: window.seq.n_frames == 3, timeout=60000)
    _ready(qtbot, window)
    assert len(files) == 4
    # something that is not a local file is refused
    from PySide6.QtCore import QMimeData, QPoint, Qt
    from PySide6.QtGui import QDragEnterEvent
    from PySide6.QtWidgets import QApplication

    mime = QMimeData()
    mime.setText("hello")
    enter = QDragEnterEvent(QPoint(5, 5), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier)
    enter.ignore()
    QApplication.sendEvent(window, enter)
    assert not enter.isAccepted()


def test_the_window_layout_is_remembered(qtbot, qapp, settings_path):
    from PySide6.QtWidgets import QDockWidget

    a = _make(settings_path, auto_evaluate=False)
    a.show()
    a.resize(730, 530)
    qtbot.waitUntil(lambda: a.width() == 730)
    plots = a.findChild(QDockWidget, "Per-frame plots")
    plots.hide()
    _wait(qtbot, a)
    size = (a.width(), a.height())
    a.close()  # saves the layout
    b = _make(settings_path, auto_evaluate=False)
    b.show()
    try:
        assert (b.width(), b.height()) == size == (730, 530)
        assert b.findChild(QDockWidget, "Per-frame plots").isHidden()
        _wait(qtbot, b)
    finally:
        b.findChild(QDockWidget, "Per-frame plots").show()
        b.close()


def test_a_failing_later_stage_keeps_the_earlier_layers_and_says_what_to_try(qtbot, qapp, settings_path, monkeypatch):
    from core.errors import StageError

    win = _make(settings_path)

    def fails(*args, **kwargs):
        raise StageError("parametrization", "no map found; every variant folded")

    monkeypatch.setattr(win.pipe, "parametrization", fails)
    win.layer_boxes["stretch"].setChecked(True)
    win.show()
    try:
        _wait(qtbot, win)
        assert win.status.text().startswith("failed: parametrization: no map found")
        view = win.view
        # the input with its stretch map, the field and the singularities stay on screen
        assert win.stages["analysis"] is not None and win.stages["field"] is not None
        assert win.stages["param"] is None and win.stages["quads"] is None and win.results is None
        assert view.is_visible("mesh", "single") and view.is_visible("sing", "single")
        assert [lg["title"] for lg in view.legends] == ["s_t"]
        win.layer_boxes["field"].setChecked(True)
        qtbot.waitUntil(lambda: not win._frame_pending, timeout=5000)
        assert view.is_visible("field", "single")
        # a message in the view's corner: what failed, what to try
        msg = view.message
        assert msg["kind"] == "error" and "integer-grid map" in msg["title"]
        assert "no map found" in msg["text"] and "target quad count" in msg["text"] and "alpha" in msg["text"]
        assert "stretch map" in msg["text"]  # it says what is still shown
        assert not hasattr(win, "error_box") or not win.error_box.isVisible()  # no dialog in the way
        # a click on the message folds it to its title (it may cover the model), another unfolds it
        from PySide6.QtCore import QPoint, Qt

        box = view._message_rect(msg)[0]
        qtbot.mouseClick(view, Qt.LeftButton, pos=QPoint(int(box.x()) + 20, int(box.y()) + 8))
        assert msg["collapsed"] and view._message_rect(msg)[0].height() < box.height()
        qtbot.mouseClick(view, Qt.LeftButton, pos=QPoint(int(box.x()) + 20, int(view._message_rect(msg)[0].y()) + 8))
        assert not msg["collapsed"]
        view.render_now()
        img = view.grab_image()
        a = np.frombuffer(img.constBits(), np.uint8, img.sizeInBytes())
        assert a.std() > 5  # not a blank view
        # the plots say why they are empty; export says there is nothing to export
        assert "failed" in win.plots.placeholder
        from core.errors import OutputError

        with pytest.raises(OutputError, match="no quad mesh"):
            win.export_to(str(settings_path) + "-out", ("obj",))
        # fixed: a new run clears the message
        monkeypatch.undo()
        win.recompute()
        _ready(qtbot, win)
        assert view.message is None and win.results is not None
    finally:
        win.close()


def test_playback_lowers_the_resolution_and_advances(qtbot, window):
    _ready(qtbot, window)
    window.slider.setValue(0)
    window.fps.setValue(60)
    shown = []
    window.slider.valueChanged.connect(shown.append)
    window.play.setChecked(True)
    try:
        assert window.view.interacting and window.plots.paused
        qtbot.waitUntil(lambda: len(shown) >= 2 * window.seq.n_frames, timeout=10000)  # it loops
    finally:
        window.play.setChecked(False)
        window.slider.valueChanged.disconnect(shown.append)
    n = window.seq.n_frames
    assert shown[:n] == [(i + 1) % n for i in range(n)]  # every frame, in order
    assert not window.view.interacting and not window.plots.paused
    assert window.view.render_size() == window.view.device_size()


def test_open_and_f_frame_the_current_frame_shift_f_the_whole_animation(qtbot, qapp, settings_path):
    from PySide6.QtCore import Qt

    win = _make(settings_path, auto_evaluate=False)
    win.show()
    try:
        qtbot.waitUntil(lambda: win.view.width() > 100)
        win.view._resized()  # what the debounced resize does
        assert max(win.view.fit_extent(win.frames[0])) == pytest.approx(0.85, abs=0.01)  # on open
        n = win.seq.n_frames
        win.slider.setValue(n - 1)
        from PySide6.QtGui import QAction, QKeySequence

        actions = {a.text(): a for a in win.findChildren(QAction)}
        assert actions["Fit the whole animation"].shortcut() == QKeySequence("Shift+F")
        assert actions["Fit the frame"].shortcut() == QKeySequence(Qt.Key_F)
        actions["Fit the whole animation"].trigger()
        allV = win.frames.reshape(-1, 3)
        assert max(win.view.fit_extent(allV)) == pytest.approx(0.85, abs=0.02)  # it stays in view while playing
        actions["Fit the frame"].trigger()
        assert max(win.view.fit_extent(win.frames[n - 1])) == pytest.approx(0.85, abs=0.01)
        _wait(qtbot, win)
    finally:
        win.close()


def test_an_open_surface_is_first_seen_from_the_side_it_faces():
    from aaquad_gui import scene

    V, F = demo.grid(8, 8)
    V = np.asarray(V, float)
    d = scene.facing_direction(V, F)
    n = np.cross(V[F[0, 1]] - V[F[0, 0]], V[F[0, 2]] - V[F[0, 0]])
    assert d is not None and abs(abs(d @ (n / np.linalg.norm(n))) - 1) < 1e-9
    tube = demo.bending_tube(n_around=12, n_along=8, n_frames=1)
    T = tube.frame(0)
    assert scene.facing_direction(T, tube.faces) is None  # a tube faces no side: the default view
