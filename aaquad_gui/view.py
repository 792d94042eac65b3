"""The 3D view: one Open3D offscreen renderer, drawn into a Qt widget.

Open3D has no supported Qt embedding; an ``OffscreenRenderer`` created once and
reused renders the scene to an image that the widget paints. The camera is ours
(orbit with the left button, pan with the middle button or shift, zoom with the
wheel, fit on double-click). Rendering happens on the GUI thread only, coalesced:
``request_render`` schedules one render for the next event-loop turn.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt, QTimer
from PySide6.QtGui import QImage, QPainter
from PySide6.QtWidgets import QWidget


class RenderView(QWidget):
    """A widget showing an Open3D scene with an orbit camera."""

    def __init__(self, parent=None, size=(1280, 800), live: bool = True):
        super().__init__(parent)
        self.live = live  # False: keep the scene up to date but render only on render_now()
        import open3d as o3d

        self._o3d = o3d
        self.renderer = o3d.visualization.rendering.OffscreenRenderer(*size)
        self.renderer.scene.set_background([0.93, 0.93, 0.92, 1.0])
        self.renderer.scene.scene.set_sun_light([0.3, -1.0, -0.6], [1, 1, 1], 60000)
        self.renderer.scene.scene.enable_sun_light(True)
        self._image: QImage | None = None
        self._pending = False
        self._closed = False
        self.center = np.zeros(3)
        self.radius = 1.0
        self.azimuth, self.elevation, self.distance = 30.0, 15.0, 3.0
        self._pan = np.zeros(3)
        self._last: QPointF | None = None
        self.render_count = 0
        self.setMinimumSize(320, 240)
        self.setMouseTracking(False)

    # ------------------------------------------------------------------ scene
    def set_mesh(self, name: str, V, F, colors=None, visible=True):
        o3d = self._o3d
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(V, float)),
                                         o3d.utility.Vector3iVector(np.asarray(F, np.int32)))
        mesh.compute_vertex_normals()
        if colors is not None:
            mesh.vertex_colors = o3d.utility.Vector3dVector(np.asarray(colors, float))
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultLit"
        mat.base_color = [0.8, 0.8, 0.78, 1.0] if colors is None else [1, 1, 1, 1]
        self._replace(name, mesh, mat, visible)

    def set_lines(self, name: str, points, segments, color, width=1.5, visible=True):
        o3d = self._o3d
        ls = o3d.geometry.LineSet(o3d.utility.Vector3dVector(np.asarray(points, float)),
                                  o3d.utility.Vector2iVector(np.asarray(segments, np.int32)))
        ls.paint_uniform_color(color)
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "unlitLine"
        mat.line_width = width
        self._replace(name, ls, mat, visible)

    def set_points(self, name: str, points, colors, size=9.0, visible=True):
        o3d = self._o3d
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float).reshape(-1, 3)))
        pc.colors = o3d.utility.Vector3dVector(np.asarray(colors, float).reshape(-1, 3))
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.point_size = size
        self._replace(name, pc, mat, visible)

    def _replace(self, name, geom, mat, visible):
        scene = self.renderer.scene
        if scene.has_geometry(name):
            scene.remove_geometry(name)
        scene.add_geometry(name, geom, mat)
        scene.show_geometry(name, visible)
        self.request_render()

    def show(self, name: str, visible: bool):  # noqa: A003 - a layer's visibility
        if self.renderer.scene.has_geometry(name):
            self.renderer.scene.show_geometry(name, visible)
            self.request_render()

    def fit(self, V):
        V = np.asarray(V, float)
        lo, hi = V.min(0), V.max(0)
        self.center = 0.5 * (lo + hi)
        self.radius = max(float(np.linalg.norm(hi - lo)) * 0.5, 1e-9)
        self.distance = 2.6 * self.radius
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
        self._pending = False
        if self._closed:
            return
        target = self.center + self._pan
        self.renderer.setup_camera(40.0, target, self.eye(), [0.0, 1.0, 0.0])
        img = np.asarray(self.renderer.render_to_image())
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
            p.drawImage((self.width() - img.width()) // 2, (self.height() - img.height()) // 2, img)
        p.end()

    def closeEvent(self, event):  # noqa: N802
        self._closed = True
        super().closeEvent(event)

    # ------------------------------------------------------------------ camera
    def mousePressEvent(self, e):  # noqa: N802
        self._last = e.position()

    def mouseMoveEvent(self, e):  # noqa: N802
        if self._last is None:
            return
        d = e.position() - self._last
        self._last = e.position()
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
        self._last = None

    def mouseDoubleClickEvent(self, e):  # noqa: N802
        self._pan = np.zeros(3)
        self.distance = 2.6 * self.radius
        self.request_render()

    def wheelEvent(self, e):  # noqa: N802
        self.distance *= 0.9 ** (e.angleDelta().y() / 120.0)
        self.request_render()
