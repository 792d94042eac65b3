"""The 3D view: one Open3D offscreen renderer, drawn into a Qt widget.

Open3D has no supported Qt embedding; an ``OffscreenRenderer`` created once and
reused renders the scene to an image that the widget paints. The camera is ours
(orbit with the left button, pan with the middle button or shift, zoom with the
wheel, fit on double-click; a click without a drag picks). Rendering happens on the
GUI thread only, coalesced: ``request_render`` schedules one render for the next
event-loop turn.

Measured here (lavapipe, 2 cores, horse-gallop): a render takes 200-270 ms at
1280x800 and still ~150 ms at 640x400, because the cost is mostly per primitive,
not per pixel; a second, smaller renderer for dragging made the full-size render
3x slower and aborted at exit, and ``set_view_size`` does not change the image
size. So while dragging the view renders the layers marked ``light`` only (the
dense cross-field lines are left out), at full resolution, and everything on
release. Re-adding a 17K-face mesh costs ~1 ms against the render, so meshes and
lines are replaced when a frame changes; point layers are updated in place
(``Scene.update_geometry``, which Open3D offers for point clouds only).
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, QRect, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QFont, QImage, QLinearGradient, QPainter
from PySide6.QtWidgets import QWidget

FOV = 40.0  # vertical field of view, degrees
# the bounding sphere fits the height with a margin: 1.1 / sin(FOV / 2)
FIT_DISTANCE = 1.1 / float(np.sin(np.radians(FOV / 2)))


class RenderView(QWidget):
    """A widget showing an Open3D scene with an orbit camera.

    Signals
    -------
    picked(x, y) : float, float
        A click without a drag, in image coordinates in [0, 1] (y down).
    """

    picked = Signal(float, float)

    def __init__(self, parent=None, size=(1280, 800), live: bool = True):
        super().__init__(parent)
        self.size_px = size
        self.live = live  # False: keep the scene up to date but render only on render_now()
        import open3d as o3d

        self._o3d = o3d
        self.renderer = o3d.visualization.rendering.OffscreenRenderer(*size)
        self.renderer.scene.set_background([0.93, 0.93, 0.92, 1.0])
        self.renderer.scene.scene.set_sun_light([0.3, -1.0, -0.6], [1, 1, 1], 60000)
        self.renderer.scene.scene.enable_sun_light(True)
        # shadows, ambient occlusion and FXAA cost 0.6 of the 0.76 s a horse-gallop frame
        # took on lavapipe at 1280x800 (0.17 s without them); flat-lit layers need none
        view = self.renderer.scene.view
        view.set_shadowing(False, o3d.visualization.rendering.View.ShadowType.PCF)
        view.set_ambient_occlusion(False)
        view.set_antialiasing(False)
        self._image: QImage | None = None
        self._pending = False
        self._closed = False
        self.center = np.zeros(3)
        self.radius = 1.0
        self.azimuth, self.elevation, self.distance = 30.0, 15.0, 3.0
        self._pan = np.zeros(3)
        self._last: QPointF | None = None
        self._press: QPointF | None = None
        self._dragging = False
        self._visible: dict[str, bool] = {}
        self.heavy: set[str] = set()  # layers left out while dragging
        self._points: dict[str, object] = {}
        self._draw_rect = QRect()
        self.legend: tuple[str, float, list] | None = None  # (title, max value, colour stops)
        self.render_count = 0
        self.last_render_seconds = 0.0
        self.setMinimumSize(320, 240)
        self.setMouseTracking(False)

    # ------------------------------------------------------------------ scene
    def set_mesh(self, name: str, V, F, colors=None, visible=True):
        """A triangle mesh V (n, 3), F (m, 3), optional vertex colours (n, 3) in [0, 1]."""
        if self.renderer is None:  # shut down
            return
        o3d = self._o3d
        # a tensor mesh, not the legacy o3d.geometry.TriangleMesh: on lavapipe, scenes
        # holding a re-added legacy mesh rendered in 6-90 s instead of 0.05-0.3 s, at
        # random (1 run in 2 within a few re-adds, busy CPU); tensor meshes never did in
        # 80-frame stress runs (the same mesh, layers and camera moves)
        mesh = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(np.asarray(V, np.float32)),
                                           o3d.core.Tensor(np.asarray(F, np.int32)))
        mesh.compute_vertex_normals()
        if colors is not None:
            mesh.vertex.colors = o3d.core.Tensor(np.asarray(colors, np.float32))
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultLit"
        mat.base_color = [0.8, 0.8, 0.78, 1.0] if colors is None else [1, 1, 1, 1]
        self._replace(name, mesh, mat, visible)

    def set_lines(self, name: str, points, segments, color, width=1.5, visible=True):
        if self.renderer is None:  # shut down
            return
        o3d = self._o3d
        # a tensor line set: half the memory the legacy one left behind per re-add (18 vs
        # 35 KB per frame for 25K segments, measured standalone)
        seg = np.asarray(segments, np.int32).reshape(-1, 2)
        ls = o3d.t.geometry.LineSet(o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3)),
                                    o3d.core.Tensor(seg))
        ls.line.colors = o3d.core.Tensor(np.tile(np.asarray(color, np.float32), (seg.shape[0], 1)))
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "unlitLine"
        mat.line_width = width
        self._replace(name, ls, mat, visible)

    def set_points(self, name: str, points, colors, size=9.0, visible=True):
        """Point markers; updated in place when only their positions change."""
        if self.renderer is None:  # shut down
            return
        o3d = self._o3d
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        cols = np.asarray(colors, np.float32).reshape(-1, 3)
        scene = self.renderer.scene
        old = self._points.get(name)
        if old is not None and scene.has_geometry(name) and old[0] == pts.shape[0] and old[1] == size:
            pc = old[2]
            pc.point.positions = o3d.core.Tensor(pts)
            pc.point.colors = o3d.core.Tensor(cols)
            flags = (o3d.visualization.rendering.Scene.UPDATE_POINTS_FLAG
                     | o3d.visualization.rendering.Scene.UPDATE_COLORS_FLAG)
            scene.scene.update_geometry(name, pc, flags)
            self._set_visible(name, visible)
            self.request_render()
            return
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts))
        pc.point.colors = o3d.core.Tensor(cols)
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.point_size = size
        self._points[name] = (pts.shape[0], size, pc)
        self._replace(name, pc, mat, visible)

    def remove(self, name: str) -> None:
        if self.renderer is None:  # shut down
            return
        if self.renderer.scene.has_geometry(name):
            self.renderer.scene.remove_geometry(name)
            self._points.pop(name, None)
            self._visible.pop(name, None)
            self.request_render()

    def _replace(self, name, geom, mat, visible):
        scene = self.renderer.scene
        if scene.has_geometry(name):
            scene.remove_geometry(name)
        scene.add_geometry(name, geom, mat)
        self._set_visible(name, visible)
        self.request_render()

    def _set_visible(self, name: str, visible: bool) -> None:
        self._visible[name] = bool(visible)
        self.renderer.scene.show_geometry(name, bool(visible) and not (self._dragging and name in self.heavy))

    def show(self, name: str, visible: bool):  # noqa: A003 - a layer's visibility
        if self.renderer is None:  # shut down
            return
        if self.renderer.scene.has_geometry(name):
            self._set_visible(name, visible)
            self.request_render()

    def is_visible(self, name: str) -> bool:
        return self.renderer is not None and self.renderer.scene.has_geometry(name) and self._visible.get(name, False)

    # ------------------------------------------------------------------ camera state
    def camera_state(self) -> dict:
        return {"azimuth": self.azimuth, "elevation": self.elevation, "distance": self.distance,
                "pan": [float(x) for x in self._pan]}

    def set_camera_state(self, st: dict) -> None:
        self.azimuth = float(st.get("azimuth", self.azimuth))
        self.elevation = float(st.get("elevation", self.elevation))
        self.distance = float(st.get("distance", self.distance))
        self._pan = np.array(st.get("pan", [0, 0, 0]), float)
        self.request_render()

    def ray(self, x: float, y: float):
        """World ray through image point (x, y) in [0, 1]^2."""
        from .scene import camera_ray

        w, h = self.size_px
        return camera_ray(self.eye(), self.center + self._pan, np.array([0.0, 1.0, 0.0]), FOV, w / h, x, y)

    def project(self, P: np.ndarray) -> np.ndarray:
        """Image coordinates (k, 2) in [0, 1]^2 of world points (k, 3)."""
        eye = self.eye()
        f = self.center + self._pan - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, [0.0, 1.0, 0.0])
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        d = np.atleast_2d(P) - eye
        z = d @ f
        t = np.tan(np.radians(FOV) / 2)
        w, h = self.size_px
        x = (d @ r) / (z * t * (w / h))
        y = (d @ u) / (z * t)
        return np.stack([(x + 1) / 2, (1 - y) / 2], 1)

    def fit(self, V):
        V = np.asarray(V, float)
        lo, hi = V.min(0), V.max(0)
        self.center = 0.5 * (lo + hi)
        self.radius = max(float(np.linalg.norm(hi - lo)) * 0.5, 1e-9)
        self.distance = FIT_DISTANCE * self.radius
        self._pan = np.zeros(3)
        self.request_render()

    # ------------------------------------------------------------------ rendering
    def request_render(self):
        if self.live and not self._pending and not self._closed:
            self._pending = True
            QTimer.singleShot(0, self._render)

    def render_now(self):
        """Render immediately (on the GUI thread)."""
        self._render()

    def eye(self):
        az, el = np.radians(self.azimuth), np.radians(self.elevation)
        d = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
        return self.center + self._pan + self.distance * d

    def _render(self):
        import time

        self._pending = False
        if self._closed or self.renderer is None:
            return
        t = time.perf_counter()
        target = self.center + self._pan
        self.renderer.setup_camera(FOV, target, self.eye(), [0.0, 1.0, 0.0])
        img = np.asarray(self.renderer.render_to_image())
        self.last_render_seconds = time.perf_counter() - t
        h, w, _ = img.shape
        self._image = QImage(np.ascontiguousarray(img).data, w, h, 3 * w, QImage.Format_RGB888).copy()
        self.render_count += 1
        self.update()

    def grab_image(self) -> QImage | None:
        """The last rendered image (full resolution)."""
        return self._image

    def paintEvent(self, event):  # noqa: N802 - Qt's name
        p = QPainter(self)
        p.fillRect(self.rect(), Qt.lightGray)
        if self._image is not None:
            img = self._image.scaled(self.size(), Qt.KeepAspectRatio, Qt.SmoothTransformation)
            x0, y0 = (self.width() - img.width()) // 2, (self.height() - img.height()) // 2
            self._draw_rect = QRect(x0, y0, img.width(), img.height())
            p.drawImage(x0, y0, img)
        if self.legend is not None:
            self._paint_legend(p)
        p.end()

    def _paint_legend(self, p: QPainter) -> None:
        title, vmax, stops = self.legend
        r = self._draw_rect if self._draw_rect.width() > 0 else self.rect()
        x, y, w, h = r.right() - 60, r.top() + 40, 16, min(180, max(r.height() - 80, 40))
        grad = QLinearGradient(0, y + h, 0, y)
        for t, rgb in stops:
            grad.setColorAt(t, QColor.fromRgbF(*rgb))
        p.fillRect(x, y, w, h, grad)
        p.setPen(Qt.black)
        p.drawRect(x, y, w, h)
        p.setFont(QFont("Sans", 8))
        p.drawText(x - 40, y - 22, 110, 16, Qt.AlignHCenter, title)
        p.drawText(x + w + 3, y + 8, f"{vmax:.2g}")
        p.drawText(x + w + 3, y + h, "0")

    def closeEvent(self, event):  # noqa: N802
        self._closed = True
        super().closeEvent(event)

    # ------------------------------------------------------------------ camera
    def _begin_drag(self) -> None:
        if not self._dragging and self.renderer is not None:
            self._dragging = True
            for name in self.heavy:
                if self.renderer.scene.has_geometry(name):
                    self.renderer.scene.show_geometry(name, False)

    def _end_drag(self) -> None:
        if self._dragging and self.renderer is not None:
            self._dragging = False
            for name in self.heavy:
                if self.renderer.scene.has_geometry(name):
                    self.renderer.scene.show_geometry(name, self._visible.get(name, False))
            self.request_render()

    def mousePressEvent(self, e):  # noqa: N802
        self._last = e.position()
        self._press = e.position()

    def mouseMoveEvent(self, e):  # noqa: N802
        if self._last is None:
            return
        d = e.position() - self._last
        self._last = e.position()
        if (e.position() - self._press).manhattanLength() > 3:
            self._begin_drag()
        if e.buttons() & Qt.MiddleButton or (e.buttons() & Qt.LeftButton and e.modifiers() & Qt.ShiftModifier):
            az = np.radians(self.azimuth)
            right = np.array([np.cos(az), 0.0, -np.sin(az)])
            s = self.distance / max(self.height(), 1)
            self._pan += (-d.x() * right + d.y() * np.array([0.0, 1.0, 0.0])) * s
        elif e.buttons() & Qt.LeftButton:
            self.azimuth -= 0.4 * d.x()
            self.elevation = float(np.clip(self.elevation + 0.4 * d.y(), -89, 89))
        self.request_render()

    def mouseReleaseEvent(self, e):  # noqa: N802
        was_drag = self._dragging
        self._last = None
        self._end_drag()
        if not was_drag and e.button() == Qt.LeftButton and self._draw_rect.width() > 0:
            r = self._draw_rect
            x = (e.position().x() - r.x()) / r.width()
            y = (e.position().y() - r.y()) / r.height()
            if 0 <= x <= 1 and 0 <= y <= 1:
                self.picked.emit(float(x), float(y))

    def mouseDoubleClickEvent(self, e):  # noqa: N802
        self._pan = np.zeros(3)
        self.distance = FIT_DISTANCE * self.radius
        self.request_render()

    def wheelEvent(self, e):  # noqa: N802
        self.distance *= 0.9 ** (e.angleDelta().y() / 120.0)
        self.request_render()

    def shutdown(self) -> None:
        """Stop rendering for good (the window is closing) and release the renderer.

        The scene's geometry is removed first: left to the interpreter's teardown,
        Filament destroyed materials still in use and aborted the process at exit."""
        self._closed = True
        self._pending = False
        if self.renderer is not None:
            self.renderer.scene.clear_geometry()
            self._points.clear()
            self.renderer = None
            import gc

            gc.collect()
