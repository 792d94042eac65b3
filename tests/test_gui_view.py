"""The 3D view on its own: it fills its widget at any size and follows resizes, honours
the device pixel ratio, fits the model to ~85 %, lowers its resolution while playing,
and draws the two panes of the split view with one camera (pytest-qt, offscreen)."""

import os

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
pytest.importorskip("PySide6")
pytest.importorskip("open3d")

from core.io import demo  # noqa: E402


@pytest.fixture(scope="module")
def tube():
    seq = demo.bending_tube(n_around=16, n_along=20, n_frames=2)
    return seq.frame(1), seq.faces


@pytest.fixture
def view(qapp, qtbot, tube):
    from aaquad_gui.view import RenderView

    v = RenderView(live=False)
    qtbot.addWidget(v)
    v.resize(400, 300)
    v.show()
    qtbot.waitExposed(v)
    V, F = tube
    v.set_mesh("mesh", V, F)
    v.fit(V)
    yield v
    v.shutdown()


def _array(img):
    return (
        np.frombuffer(img.constBits(), np.uint8, img.sizeInBytes())
        .reshape(img.height(), -1)[:, : img.width() * 3]
        .reshape(img.height(), img.width(), 3)
    )


def _foreground(img):
    from aaquad_gui.view import BACKGROUND

    a = _array(img).astype(float)
    return np.abs(a - np.array(BACKGROUND) * 255).sum(2) > 25


def test_the_image_fills_the_widget_after_a_resize(view, qtbot):
    view.render_now()
    assert (view.rendered_image().width(), view.rendered_image().height()) == view.device_size() == (400, 300)
    created = view.renderers_created
    for w, h in ((640, 260), (300, 520)):
        view.resize(w, h)
        qtbot.waitUntil(lambda w=w, h=h: view.width() == w and view.height() == h)
        view.render_now()
        img = view.rendered_image()
        assert (img.width(), img.height()) == (w, h) == view.device_size()
        assert (view.grab_image().width(), view.grab_image().height()) == (w, h)
    assert view.renderers_created == created + 2  # re-created for each new size, not at every render
    view.render_now()
    assert view.renderers_created == created + 2


def test_resizes_are_debounced(view, qtbot):
    view.live = True
    view.render_now()
    created = view.renderers_created
    for w in range(420, 520, 20):  # a drag of the window's edge
        view.resize(w, 300)
        qtbot.wait(10)
    qtbot.waitUntil(lambda: view.rendered_image().width() == 500, timeout=3000)
    assert view.renderers_created == created + 1
    view.live = False


def test_device_pixel_ratio_is_honoured(view, monkeypatch):
    monkeypatch.setattr(view, "device_pixel_ratio", lambda: 2.0)
    view.render_now()
    img = view.rendered_image()
    assert (img.width(), img.height()) == (800, 600)  # device pixels, not logical ones
    assert view.grab_image().width() == 800


@pytest.mark.parametrize("size", [(400, 300), (300, 500), (700, 250)])
def test_fit_frames_the_model_to_85_percent(view, tube, qtbot, size):
    V, _ = tube
    view.resize(*size)
    qtbot.waitUntil(lambda: (view.width(), view.height()) == size)
    view.fit(V)
    ex, ey = view.fit_extent(V)
    assert max(ex, ey) == pytest.approx(0.85, abs=0.01)  # the tighter direction
    q = view.project(V)
    assert q.min(0) + q.max(0) == pytest.approx([1.0, 1.0], abs=0.02)  # centred
    view.render_now()
    fg = _foreground(view.rendered_image())
    ys, xs = np.nonzero(fg)
    share = max((xs.max() - xs.min() + 1) / fg.shape[1], (ys.max() - ys.min() + 1) / fg.shape[0])
    assert share == pytest.approx(0.85, abs=0.03)  # what is drawn, not only the arithmetic


def test_fit_follows_resizes_until_the_camera_moves(view, tube, qtbot):
    V, _ = tube
    view.fit(V)
    view.resize(600, 300)
    qtbot.waitUntil(lambda: view.width() == 600)
    view._resized()
    assert max(view.fit_extent(V)) == pytest.approx(0.85, abs=0.01)
    view.wheelEvent(_Wheel(120))  # the user zooms: the camera is theirs now
    d = view.distance
    view.resize(400, 400)
    qtbot.waitUntil(lambda: view.width() == 400)
    view._resized()
    assert view.distance == d


class _Wheel:
    def __init__(self, dy):
        from PySide6.QtCore import QPoint

        self._d = QPoint(0, dy)

    def angleDelta(self):  # noqa: N802
        return self._d


def test_playing_lowers_the_resolution_and_stopping_restores_it(view):
    view.resize(900, 600)
    view.interactive_pixels = 100_000
    view.set_playing(True)
    w, h = view.render_size()
    assert w * h <= 100_000 * 1.05 and w / h == pytest.approx(1.5, abs=0.02)
    view.render_now()
    assert view.rendered_image().width() == w
    assert view.grab_image().width() == view.device_size()[0]  # drawn over the whole widget
    view.set_playing(False)
    assert view.render_size() == view.device_size()


def test_split_panes_share_one_camera(view, tube):
    from aaquad_gui.view import LEFT, RIGHT

    V, F = tube
    view.remove("mesh")
    view.set_mesh("a", V, F, panes={LEFT})
    view.set_mesh("b", V + [0.0, 0.0, 0.0], F, base_color=(0.9, 0.2, 0.2), panes={RIGHT})
    view.set_split(True)
    rects = view.pane_rects()
    assert rects[LEFT].size() == rects[RIGHT].size()
    assert rects[LEFT].width() * 2 <= view.device_size()[0]
    view.render_now()
    left, right = _array(view.rendered_image(LEFT)), _array(view.rendered_image(RIGHT))
    assert left.shape == right.shape
    fl, fr = _foreground(view.rendered_image(LEFT)), _foreground(view.rendered_image(RIGHT))
    assert (fl == fr).mean() > 0.99  # the same geometry seen by the same camera covers the same pixels
    redness = lambda a, m: (a[m][:, 0].astype(int) - a[m][:, 2]).mean()  # noqa: E731
    assert redness(right, fr) > redness(left, fl) + 40  # each pane shows its own geometry
    before = fl.copy()
    view.azimuth += 40
    view.render_now()
    fl2, fr2 = _foreground(view.rendered_image(LEFT)), _foreground(view.rendered_image(RIGHT))
    assert (fl2 != before).mean() > 0.01 and (fl2 == fr2).mean() > 0.99  # both turned together


def test_clicks_pick_in_their_pane_and_double_click_asks_for_a_fit(view, qtbot):
    from PySide6.QtCore import QPoint, Qt

    from aaquad_gui.view import RIGHT

    view.set_split(True)
    got = []
    view.picked.connect(lambda x, y, pane: got.append((x, y, pane)))
    r = view.pane_rects()[RIGHT]
    qtbot.mouseClick(view, Qt.LeftButton, pos=QPoint(r.x() + r.width() // 4, r.height() // 2))
    assert got and got[0][2] == RIGHT and got[0][0] == pytest.approx(0.25, abs=0.02)
    with qtbot.waitSignal(view.fit_requested, timeout=1000):
        qtbot.mouseDClick(view, Qt.LeftButton, pos=QPoint(20, 20))


def test_meshes_are_reshaded_when_the_camera_turns(view, tube):
    from aaquad_gui.view import AMBIENT, DIFFUSE

    view.render_now()
    g = view._geoms["mesh"]
    c0 = g.geom.vertex.colors.numpy().copy()
    base = view.base_colors("mesh")
    k = c0 / np.maximum(base, 1e-9)
    assert np.allclose(k, k[:, :1], atol=2e-3)  # a grey level times the base colour
    assert k.min() >= AMBIENT - 1e-3 and k.max() <= AMBIENT + DIFFUSE + 1e-3
    view.azimuth += 90
    view.render_now()
    assert np.abs(g.geom.vertex.colors.numpy() - c0).max() > 0.05  # the headlight moved with the camera
