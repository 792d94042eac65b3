"""The app's File menu on bad input and bad output locations: the engine's readers and
checks, the message in a dialog, the session kept (pytest-qt, offscreen)."""

import os

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
pytest.importorskip("PySide6")
pytest.importorskip("open3d")

from conftest import tree_digest  # noqa: E402

from core.io import demo  # noqa: E402
from core.io.meshio import write_obj  # noqa: E402


@pytest.fixture
def window(qapp, tmp_path):
    from PySide6.QtCore import QSettings

    from aaquad_gui.window import MainWindow
    from core.pipeline import PipelineParams

    settings = QSettings(str(tmp_path / "aaquad.ini"), QSettings.IniFormat)
    seq = demo.bending_tube(n_around=8, n_along=10, n_frames=3)
    p = PipelineParams()
    win = MainWindow(
        seq,
        PipelineParams(p.analysis, p.field, p.param.replace(target_quads=100)),
        render_size=(160, 120),
        live_view=False,
        source={"demo": "bending-tube", "path": None},
        settings=settings,
    )
    win.show()
    yield win
    win.close()


def _wait(qtbot, win, timeout=120000):
    qtbot.waitUntil(lambda: win.status.text() == "ready" or win.status.text().startswith("failed"), timeout=timeout)


def _bad_npz(d):
    (d / "bad.npz").write_bytes(np.random.default_rng(0).bytes(200))
    return d / "bad.npz", "bad.npz", "not a zip archive"


def _usd_without_points(d):
    (d / "bad.usda").write_text(
        '#usda 1.0\ndef Mesh "m"\n{\n    int[] faceVertexCounts = [3]\n    int[] faceVertexIndices = [0, 1, 2]\n}\n'
    )
    return d / "bad.usda", "bad.usda", "has no points"


def _pc2_named_mdd(d):
    from core.io.caches import write_pc2

    V, F = demo.grid(2, 2)
    write_obj(d / "anim.obj", V, F)
    write_pc2(d / "anim.mdd", iter([V, V]), V.shape[0], 2)
    return d / "anim.mdd", "anim.mdd", "not an MDD file"


@pytest.mark.parametrize("make", [_bad_npz, _usd_without_points, _pc2_named_mdd], ids=["npz", "usd", "mdd"])
def test_open_bad_file_shows_the_message_and_keeps_the_session(make, qtbot, window, tmp_path):
    _wait(qtbot, window)
    window.status.setText("ready")
    path, name, problem = make(tmp_path)
    seq, results = window.seq, window.results
    before = tree_digest(tmp_path)
    window.open_path(str(path))
    qtbot.waitUntil(lambda: window.status.text().startswith("failed"), timeout=60000)
    text = window.error_box.text()
    assert name in text and problem in text and "Traceback" not in text
    assert window.seq is seq and window.results is results
    assert tree_digest(tmp_path) == before
    window.error_box.close()
    window.status.setText("ready")


def test_project_errors_and_output_locations_show_a_message(qtbot, window, tmp_path):
    _wait(qtbot, window)
    seq = window.seq
    # a project naming an unknown demo
    p = tmp_path / "demo.aaquad.json"
    p.write_text('{"aaquad_project": 1, "input": {"demo": "no-such-demo"}}')
    assert window.open_project(str(p)) is None
    assert "unknown demo" in window.error_box.text() and window.seq is seq
    window.error_box.close()
    # saving a project where nothing can be written
    window.save_project("/proc/p.aaquad.json")
    assert "/proc/p.aaquad.json" in window.error_box.text() and "cannot be written" in window.error_box.text()
    window.error_box.close()
    (tmp_path / "afile").write_text("x")
    window.save_project(str(tmp_path / "afile" / "p.json"))
    assert "is a file, not a folder" in window.error_box.text()
    window.error_box.close()


def test_export_refuses_the_input_folder_and_reports_write_errors(qtbot, window, tmp_path, monkeypatch):
    from core.errors import OutputError

    V, F = demo.grid(4, 4)
    frames = tmp_path / "frames"
    for i in range(3):
        write_obj(frames / f"{i}.obj", V + [0, 0, 0.1 * i] * V[:, :1], F)
    window.open_path(str(frames))
    _wait(qtbot, window)
    assert window.status.text() == "ready", window.last_error
    before = tree_digest(tmp_path)
    with pytest.raises(OutputError, match="input folder"):
        window.export_to(frames, ("obj",))
    with pytest.raises(OutputError, match="input folder"):
        window.export_to(frames / "sub", ("obj",))
    assert tree_digest(tmp_path) == before

    import aaquad_gui.window

    def disk_full(folder, *args, **kwargs):
        raise OSError(28, "No space left on device", str(folder / "quads.usd"))

    monkeypatch.setattr(aaquad_gui.window, "export_animation", disk_full)
    with pytest.raises(OutputError, match="quads.usd: cannot be written .No space left on device"):
        window.export_to(tmp_path / "out", ("usd",))
