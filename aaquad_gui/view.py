"""The 3D view: an Open3D offscreen renderer drawn into a Qt widget.

Open3D has no supported Qt embedding: an ``OffscreenRenderer`` renders the scene to
an image that the widget paints. The camera is ours (orbit with the left button, pan
with the middle button or shift, zoom with the wheel, fit on double-click or F; a
click without a drag picks). Rendering happens on the GUI thread only, coalesced:
``request_render`` schedules one render for the next event-loop turn.

Size. An offscreen renderer keeps the image size it was created with
(``Open3DScene.set_view_size`` changes neither the image nor the cost, measured), so
the view re-creates it whenever the size it needs changes: the widget's size in
device pixels (the device pixel ratio honoured), half of it per pane in the split
view, a lower resolution while the animation plays. Re-creating costs 0.2-0.6 s
with its first image (lavapipe, horse-gallop); a resize is debounced (the last image
is stretched over the widget meanwhile), and two
renderers are never alive at once: destroying one while another held the same
materials aborted the process (Filament's "MaterialInstance still in use"). Every
geometry is kept here so that a new renderer gets the scene back.

Cost. On lavapipe (2 cores, one of them busy) Filament's lit shader with its
image-based light and its post-processing pass (tone mapping, sRGB encoding) made
most of a frame: horse-gallop at 911x619 rendered in ~210 ms lit, ~63 ms unlit
without post-processing. So every layer is unlit: meshes are shaded here by a
headlight (re-shaded, ~3 ms, when the camera turns) and the image is sRGB-encoded
through a table. While the animation plays the view renders at most
``interactive_pixels`` pixels and scales the image up (full resolution again when
playback stops). The camera moves at full resolution: an orbit step costs about a
render (~60 ms), less than the 0.6 s a switch of renderer would stall the start and
the end of every drag; dense line layers (``heavy``) are left out while dragging.
No reference to a renderer's scene may
outlive the renderer: a scene kept alive while its renderer was destroyed aborted
the process the same way.

Split view. The two panes share one renderer, one camera and one frame: each render
draws the scene twice, once per pane, with each geometry shown in the panes it is
assigned to (``panes``). A pass has a fixed cost besides its pixels: the split view
plays horse-gallop at ~8 fps where the single view plays at ~12 (bench_gui).
"""

from __future__ import annotations

import gc
import time

import numpy as np
from PySide6.QtCore import QPointF, QRect, QRectF, QSize, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QFont, QFontMetrics, QImage, QLinearGradient, QPainter, QPen
from PySide6.QtWidgets import QWidget

FOV = 40.0  # vertical field of view, degrees
#: the first guess of a fit: the bounding sphere inside the view's height
FIT_DISTANCE = 1.1 / float(np.sin(np.radians(FOV / 2)))
#: a fit frames the model to this share of the view along its tighter direction
FIT_FILL = 0.85
BACKGROUND = (0.36, 0.37, 0.39)
UP = np.array([0.0, 1.0, 0.0])
#: panes of the single view and of the split view
SINGLE, LEFT, RIGHT = "single", "left", "right"
ALL_PANES = frozenset({SINGLE, LEFT, RIGHT})


def _srgb_lut() -> np.ndarray:
    """Linear 8-bit values -> sRGB-encoded ones (the step Filament's post-processing
    pass did, which the view turns off: see ``_make_renderer``)."""
    x = np.arange(256) / 255.0
    y = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    return np.round(255 * y).astype(np.uint8)


SRGB = _srgb_lut()


#: the headlight's shading: ambient + diffuse * |n . l| (two-sided), on the base colour
AMBIENT, DIFFUSE = 0.34, 0.66


class _Geom:
    __slots__ = ("geom", "mat", "visible", "panes", "kind", "count", "shade")

    def __init__(self, geom, mat, visible, panes, kind, count=0, shade=None):
        self.geom, self.mat, self.visible, self.panes, self.kind, self.count = geom, mat, visible, panes, kind, count
        self.shade = shade  # meshes: {"normals", "base", "light"}, re-lit when the camera turns


def shade(base: np.ndarray, normals: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Vertex colours (n, 3): base colours lit by a directional light (unit vector towards it)."""
    lam = np.abs(normals @ light)
    return np.clip(base * (AMBIENT + DIFFUSE * lam)[:, None], 0.0, 1.0)


class RenderView(QWidget):
    """A widget showing an Open3D scene with an orbit camera.

    Parameters
    ----------
    size : (int, int)
        The widget's size hint (the renderer follows the widget's actual size).
    live : bool
        False: keep the scene up to date but render only on :meth:`render_now` (tests).

    Signals
    -------
    picked(x, y, pane) : float, float, str
        A click without a drag, in the pane's image coordinates in [0, 1] (y down);
        pane is ``"single"``, ``"left"`` or ``"right"``.
    fit_requested()
        A double-click: the owner fits the view to what it shows.
    rendered()
        A new image is ready (playback paces itself on it).
    """

    picked = Signal(float, float, str)
    fit_requested = Signal()
    rendered = Signal()

    def __init__(self, parent=None, size=(1280, 800), live: bool = True):
        super().__init__(parent)
        import open3d as o3d

        self._o3d = o3d
        self._hint = QSize(*size)
        self.live = live
        self.renderer = None
        self._renderer_size: tuple[int, int] | None = None
        self.renderers_created = 0
        self._geoms: dict[str, _Geom] = {}
        self._shown: dict[str, bool] = {}  # what the renderer shows now
        self.heavy: set[str] = set()  # left out while dragging
        self.split = False
        self.interactive_pixels = 280_000
        self._pending = False
        self._closed = False
        self._pane_images: dict[str, QImage] = {}
        self._last_scale = 1.0
        # camera
        self.center = np.zeros(3)
        self.radius = 1.0
        self.azimuth, self.elevation, self.distance = 30.0, 15.0, 3.0
        self._pan = np.zeros(3)
        self._fit_points: np.ndarray | None = None
        self.auto_fit = False  # refit on resize until the user moves the camera
        # interaction
        self._last: QPointF | None = None
        self._press: QPointF | None = None
        self._dragging = False
        self._playing = False
        self._resize_timer = QTimer(self)
        self._resize_timer.setSingleShot(True)
        self._resize_timer.setInterval(120)
        self._resize_timer.timeout.connect(self._resized)
        # overlays
        self.legends: list[dict] = []  # {title, top, bottom, stops, pane}
        self.message: dict | None = None  # {title, text, kind}: painted in the lower-left corner
        self.pane_titles: dict[str, str] = {}
        self.pane_messages: dict[str, str] = {}
        self.render_count = 0
        self.last_render_seconds = 0.0
        self.setMinimumSize(240, 180)
        self.setAttribute(Qt.WA_OpaquePaintEvent)

    def sizeHint(self):  # noqa: N802
        return self._hint

    # ------------------------------------------------------------------ scene
    def set_mesh(
        self, name: str, V, F, colors=None, visible=True, panes=ALL_PANES, normals=None, base_color=(0.8, 0.8, 0.78)
    ):
        """A shaded triangle mesh V (n, 3), F (m, 3), optional vertex colours (n, 3) in [0, 1]
        (default: ``base_color``); ``normals`` (n, 3) are computed when not given.

        The mesh is drawn unlit with colours shaded here by a headlight (the light follows
        the camera: what the user looks at is lit). Filament's lit shader with its
        image-based light cost 2.5x the unlit one on lavapipe (129 vs 53 ms at 642x436,
        horse-gallop); the view re-shades (~3 ms for 17K vertices) when the camera turns."""
        if self._closed:
            return
        o3d = self._o3d
        V = np.asarray(V, np.float32)
        if normals is None:
            from core.geometry import vertex_normals

            normals = vertex_normals(V, np.asarray(F))
        base = np.broadcast_to(np.asarray(base_color, float), V.shape) if colors is None else np.asarray(colors, float)
        light = self._light()
        mesh = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(V), o3d.core.Tensor(np.asarray(F, np.int32)))
        # a tensor mesh, not the legacy o3d.geometry.TriangleMesh: on lavapipe, scenes
        # holding a re-added legacy mesh rendered in 6-90 s instead of 0.05-0.3 s, at
        # random (1 run in 2 within a few re-adds, busy CPU); tensor meshes never did in
        # 80-frame stress runs (the same mesh, layers and camera moves)
        mesh.vertex.colors = o3d.core.Tensor(shade(base, normals, light).astype(np.float32))
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.base_color = [1, 1, 1, 1]
        self._replace(
            name,
            _Geom(
                mesh,
                mat,
                visible,
                frozenset(panes),
                "mesh",
                shade={"normals": np.asarray(normals, float), "base": base, "light": light},
            ),
        )

    def base_colors(self, name: str) -> np.ndarray | None:
        """A mesh's vertex colours before shading (None when absent or not a mesh)."""
        g = self._geoms.get(name)
        return None if g is None or g.shade is None else np.asarray(g.shade["base"])

    def _light(self) -> np.ndarray:
        """Unit vector towards the headlight: from the camera, a little up and to the left."""
        r, u, f = self._basis()
        d = -(f - 0.45 * u + 0.3 * r)
        return d / np.linalg.norm(d)

    def _reshade(self) -> None:
        """Re-light the meshes whose shading is from another camera direction."""
        light = self._light()
        o3d = self._o3d
        for name, g in self._geoms.items():
            if g.shade is None or float(g.shade["light"] @ light) > 0.99995:
                continue
            g.shade["light"] = light
            g.geom.vertex.colors = o3d.core.Tensor(shade(g.shade["base"], g.shade["normals"], light).astype(np.float32))
            if self.renderer is not None:
                scene = self.renderer.scene
                if scene.has_geometry(name):
                    scene.remove_geometry(name)
                scene.add_geometry(name, g.geom, g.mat)
                self._shown[name] = True

    def set_lines(self, name: str, points, segments, color, width=1.5, visible=True, panes=ALL_PANES):
        if self._closed:
            return
        o3d = self._o3d
        # a tensor line set: half the memory the legacy one left behind per re-add (18 vs
        # 35 KB per frame for 25K segments, measured standalone)
        seg = np.asarray(segments, np.int32).reshape(-1, 2)
        ls = o3d.t.geometry.LineSet(
            o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3)), o3d.core.Tensor(seg)
        )
        ls.line.colors = o3d.core.Tensor(np.tile(np.asarray(color, np.float32), (seg.shape[0], 1)))
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "unlitLine"
        mat.line_width = width
        self._replace(name, _Geom(ls, mat, visible, frozenset(panes), "lines"))

    def set_points(self, name: str, points, colors, size=9.0, visible=True, panes=ALL_PANES):
        """Point markers; updated in place when only their positions change."""
        if self._closed:
            return
        o3d = self._o3d
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        cols = np.asarray(colors, np.float32).reshape(-1, 3)
        old = self._geoms.get(name)
        scene = self.renderer.scene if self.renderer is not None else None
        if (
            old is not None
            and old.kind == "points"
            and old.count == pts.shape[0]
            and old.mat.point_size == size
            and scene is not None
            and scene.has_geometry(name)
        ):
            pc = old.geom
            pc.point.positions = o3d.core.Tensor(pts)
            pc.point.colors = o3d.core.Tensor(cols)
            flags = (
                o3d.visualization.rendering.Scene.UPDATE_POINTS_FLAG
                | o3d.visualization.rendering.Scene.UPDATE_COLORS_FLAG
            )
            scene.scene.update_geometry(name, pc, flags)
            old.visible, old.panes = bool(visible), frozenset(panes)
            self.request_render()
            return
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts))
        pc.point.colors = o3d.core.Tensor(cols)
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.point_size = size
        self._replace(name, _Geom(pc, mat, visible, frozenset(panes), "points", pts.shape[0]))

    def remove(self, name: str) -> None:
        if self._geoms.pop(name, None) is None:
            return
        self._shown.pop(name, None)
        if self.renderer is not None and self.renderer.scene.has_geometry(name):
            self.renderer.scene.remove_geometry(name)
        self.request_render()

    def _replace(self, name: str, g: _Geom) -> None:
        g.visible = bool(g.visible)
        self._geoms[name] = g
        if self.renderer is not None:
            scene = self.renderer.scene
            if scene.has_geometry(name):
                scene.remove_geometry(name)
            scene.add_geometry(name, g.geom, g.mat)
            self._shown[name] = True
        self.request_render()

    def show_layer(self, name: str, visible: bool) -> None:
        g = self._geoms.get(name)
        if g is not None and g.visible != bool(visible):
            g.visible = bool(visible)
            self.request_render()

    def set_panes(self, name: str, panes) -> None:
        g = self._geoms.get(name)
        if g is not None and g.panes != frozenset(panes):
            g.panes = frozenset(panes)
            self.request_render()

    def has_geometry(self, name: str) -> bool:
        return name in self._geoms

    def geometry(self, name: str):
        """The Open3D geometry of a layer (None when absent)."""
        g = self._geoms.get(name)
        return None if g is None else g.geom

    def is_visible(self, name: str, pane: str | None = None) -> bool:
        g = self._geoms.get(name)
        if g is None or not g.visible:
            return False
        return pane is None or pane in g.panes

    def names(self) -> list[str]:
        return list(self._geoms)

    # ------------------------------------------------------------------ panes and sizes
    def set_split(self, on: bool) -> None:
        if self.split != bool(on):
            self.split = bool(on)
            self._pane_images = {}
            self.request_render()

    def panes(self) -> list[str]:
        return [LEFT, RIGHT] if self.split else [SINGLE]

    def device_pixel_ratio(self) -> float:
        return float(self.devicePixelRatioF()) or 1.0

    def device_size(self) -> tuple[int, int]:
        dpr = self.device_pixel_ratio()
        return max(int(round(self.width() * dpr)), 1), max(int(round(self.height() * dpr)), 1)

    def pane_rects(self) -> dict[str, QRect]:
        """Each pane's rectangle in device pixels (the panes of a split view have one size)."""
        W, H = self.device_size()
        if not self.split:
            return {SINGLE: QRect(0, 0, W, H)}
        gap = max(int(round(3 * self.device_pixel_ratio())), 2)
        pw = max((W - gap) // 2, 1)
        return {LEFT: QRect(0, 0, pw, H), RIGHT: QRect(W - pw, 0, pw, H)}

    def render_scale(self) -> float:
        """1 at rest and while the camera moves; lower while the animation plays."""
        if not self._playing:
            return 1.0
        W, H = self.device_size()
        return float(min(1.0, max(0.2, np.sqrt(self.interactive_pixels / max(W * H, 1)))))

    def render_size(self) -> tuple[int, int]:
        """The size (w, h) of one pane's rendered image."""
        r = next(iter(self.pane_rects().values()))
        s = self.render_scale()
        return max(int(round(r.width() * s)), 16), max(int(round(r.height() * s)), 16)

    def aspect(self) -> float:
        r = next(iter(self.pane_rects().values()))
        return r.width() / max(r.height(), 1)

    def rendered_image(self, pane: str | None = None) -> QImage | None:
        """The image last rendered for a pane (default: the first), at its own resolution."""
        return self._pane_images.get(pane or self.panes()[0])

    def resizeEvent(self, e):  # noqa: N802
        super().resizeEvent(e)
        self._resize_timer.start()  # debounced: a drag of the window's edge re-creates the renderer once

    def _resized(self):
        if self.auto_fit and self._fit_points is not None:
            self._fit(self._fit_points)
        self.request_render()

    # ------------------------------------------------------------------ camera state
    def camera_state(self) -> dict:
        return {
            "azimuth": self.azimuth,
            "elevation": self.elevation,
            "distance": self.distance,
            "pan": [float(x) for x in self._pan],
        }

    def set_camera_state(self, st: dict) -> None:
        self.azimuth = float(st.get("azimuth", self.azimuth))
        self.elevation = float(st.get("elevation", self.elevation))
        self.distance = float(st.get("distance", self.distance))
        self._pan = np.array(st.get("pan", [0, 0, 0]), float)
        self.auto_fit = False
        self.request_render()

    def target(self) -> np.ndarray:
        return self.center + self._pan

    def eye(self):
        az, el = np.radians(self.azimuth), np.radians(self.elevation)
        d = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
        return self.target() + self.distance * d

    def _basis(self):
        f = self.target() - self.eye()
        f /= np.linalg.norm(f)
        r = np.cross(f, UP)
        r /= np.linalg.norm(r)
        return r, np.cross(r, f), f

    def ray(self, x: float, y: float):
        """World ray through a pane's image point (x, y) in [0, 1]^2 (every pane has the same camera)."""
        from .scene import camera_ray

        return camera_ray(self.eye(), self.target(), UP, FOV, self.aspect(), x, y)

    def _ndc(self, P: np.ndarray) -> np.ndarray:
        eye = self.eye()
        r, u, f = self._basis()
        d = np.atleast_2d(P) - eye
        z = np.maximum(d @ f, 1e-12)
        t = np.tan(np.radians(FOV) / 2)
        return np.stack([(d @ r) / (z * t * self.aspect()), (d @ u) / (z * t)], 1)

    def project(self, P: np.ndarray) -> np.ndarray:
        """Pane image coordinates (k, 2) in [0, 1]^2 of world points (k, 3)."""
        q = self._ndc(P)
        return np.stack([(q[:, 0] + 1) / 2, (1 - q[:, 1]) / 2], 1)

    def fit(self, V) -> None:
        """Frame points V (k, 3): their projection fills FIT_FILL of the view along its
        tighter direction, centred; the view keeps refitting on resizes until the camera
        is moved."""
        V = np.asarray(V, float).reshape(-1, 3)
        if V.shape[0] > 6000:
            V = V[:: V.shape[0] // 6000 + 1]
        self._fit_points = V
        self.auto_fit = True
        self._fit(V)

    def _fit(self, V: np.ndarray) -> None:
        lo, hi = V.min(0), V.max(0)
        self.center = 0.5 * (lo + hi)
        self.radius = max(float(np.linalg.norm(hi - lo)) * 0.5, 1e-9)
        self._pan = np.zeros(3)
        self.distance = FIT_DISTANCE * self.radius
        t = np.tan(np.radians(FOV) / 2)
        for _ in range(8):  # perspective: centre, then scale the distance, a few times
            q = self._ndc(V)
            (x0, y0), (x1, y1) = q.min(0), q.max(0)
            r, u, _ = self._basis()
            self._pan += (r * 0.5 * (x0 + x1) * self.aspect() + u * 0.5 * (y0 + y1)) * t * self.distance
            q = self._ndc(V)
            ext = max(float(np.ptp(q[:, 0])), float(np.ptp(q[:, 1]))) / 2
            if abs(ext - FIT_FILL) < 0.003:
                break
            self.distance = max(self.distance * ext / FIT_FILL, 1e-6 * self.radius)
        self.request_render()

    def fit_extent(self, V) -> tuple[float, float]:
        """The share (x, y) of the view that points V span (1 = the whole width or height)."""
        q = self._ndc(np.asarray(V, float))
        return float(np.ptp(q[:, 0])) / 2, float(np.ptp(q[:, 1])) / 2

    def look_at(self, point: np.ndarray, normal: np.ndarray, distance: float | None = None) -> None:
        """Turn the camera so that it looks at ``point`` along -``normal`` (from ``distance``,
        default the current one)."""
        n = np.asarray(normal, float)
        n /= max(np.linalg.norm(n), 1e-30)
        self.elevation = float(np.degrees(np.arcsin(np.clip(n[1], -0.98, 0.98))))
        self.azimuth = float(np.degrees(np.arctan2(n[0], n[2])))
        self._pan = np.asarray(point, float) - self.center
        if distance is not None:
            self.distance = float(distance)
        self.auto_fit = False
        self.request_render()

    # ------------------------------------------------------------------ interaction state
    def set_playing(self, on: bool) -> None:
        """Playback renders at the interactive resolution until it stops."""
        if self._playing != bool(on):
            self._playing = bool(on)
            self.request_render()

    def _interact(self) -> None:
        self.auto_fit = False  # the camera is the user's now: resizes keep it

    @property
    def interacting(self) -> bool:
        """Rendering at the lower resolution (playback)."""
        return self._playing

    # ------------------------------------------------------------------ rendering
    def request_render(self):
        if self.live and not self._pending and not self._closed:
            self._pending = True
            QTimer.singleShot(0, self._render)

    def render_now(self):
        """Render immediately (on the GUI thread)."""
        self._render()

    def _make_renderer(self, w: int, h: int) -> None:
        o3d = self._o3d
        rendering = o3d.visualization.rendering
        if self.renderer is not None:
            # removed first: left to the interpreter, Filament destroyed materials
            # still in use and aborted
            self.renderer.scene.clear_geometry()
            self.renderer = None
            gc.collect()
        r = rendering.OffscreenRenderer(w, h)
        r.scene.set_background([*BACKGROUND, 1.0])
        # every layer is unlit (meshes are shaded here): no sun, no image-based light
        r.scene.scene.enable_sun_light(False)
        r.scene.scene.enable_indirect_light(False)
        # shadows, ambient occlusion and FXAA cost 0.6 of the 0.76 s a horse-gallop frame
        # took on lavapipe at 1280x800 (0.17 s without them)
        view = r.scene.view
        view.set_shadowing(False, rendering.View.ShadowType.PCF)
        view.set_ambient_occlusion(False)
        view.set_antialiasing(False)
        # Filament's post-processing pass (tone mapping, colour grading, sRGB encoding)
        # cost two thirds of a frame on lavapipe: 153 -> 53 ms at 911x619, 64 -> 22 ms
        # at 640x436 for horse-gallop's mesh and quad edges (measured). Without it the
        # image holds linear values: they are sRGB-encoded here through a table (~2 ms)
        view.set_post_processing(False)
        self._shown = {}
        for name, g in self._geoms.items():
            r.scene.add_geometry(name, g.geom, g.mat)
            self._shown[name] = True
        self.renderer = r
        self._renderer_size = (w, h)
        self.renderers_created += 1

    def _show_for(self, pane: str) -> None:
        scene = self.renderer.scene
        for name, g in self._geoms.items():
            on = g.visible and pane in g.panes and not (self._dragging and name in self.heavy)
            if self._shown.get(name) != on:
                scene.show_geometry(name, on)
                self._shown[name] = on

    def _render(self):
        self._pending = False
        if self._closed:
            return
        t0 = time.perf_counter()
        w, h = self.render_size()
        if self.renderer is None or self._renderer_size != (w, h):
            self._make_renderer(w, h)
        self._reshade()
        self.renderer.setup_camera(FOV, self.target(), self.eye(), UP)
        images = {}
        for pane in self.panes():
            self._show_for(pane)
            img = SRGB[np.asarray(self.renderer.render_to_image())]
            ih, iw = img.shape[:2]
            images[pane] = QImage(img.data, iw, ih, 3 * iw, QImage.Format_RGB888).copy()
        self._pane_images = images
        self._last_scale = self.render_scale()
        self.last_render_seconds = time.perf_counter() - t0
        self.render_count += 1
        self.update()
        self.rendered.emit()

    def grab_image(self) -> QImage | None:
        """The view as drawn (every pane, at the widget's size in device pixels)."""
        if not self._pane_images:
            return None
        W, H = self.device_size()
        if not self.split:
            img = self._pane_images.get(SINGLE)
            if img is not None and img.width() == W and img.height() == H:
                return img
        out = QImage(W, H, QImage.Format_RGB888)
        out.fill(QColor.fromRgbF(*BACKGROUND))
        p = QPainter(out)
        p.setRenderHint(QPainter.SmoothPixmapTransform)
        for pane, rect in self.pane_rects().items():
            img = self._pane_images.get(pane)
            if img is not None:
                p.drawImage(rect, img)
        p.end()
        return out

    # ------------------------------------------------------------------ painting
    def paintEvent(self, event):  # noqa: N802 - Qt's name
        p = QPainter(self)
        p.fillRect(self.rect(), QColor.fromRgbF(*BACKGROUND))
        dpr = self.device_pixel_ratio()
        rects = self.pane_rects()
        p.setRenderHint(QPainter.SmoothPixmapTransform, True)
        for pane, r in rects.items():
            img = self._pane_images.get(pane)
            if img is not None:  # exact after a render at rest; scaled at low resolution or mid-resize
                p.drawImage(QRectF(r.x() / dpr, r.y() / dpr, r.width() / dpr, r.height() / dpr), img)
        if self.split:
            left = rects[LEFT]
            p.fillRect(
                QRectF(left.right() / dpr + 0.5, 0, (rects[RIGHT].x() - left.right()) / dpr, self.height()),
                QColor(20, 20, 22),
            )
        p.setRenderHint(QPainter.Antialiasing, True)
        for pane, r in rects.items():
            lr = QRectF(r.x() / dpr, r.y() / dpr, r.width() / dpr, r.height() / dpr)
            if self.pane_titles.get(pane):
                self._paint_title(p, lr, self.pane_titles[pane])
            if self.pane_messages.get(pane):
                self._paint_centre_message(p, lr, self.pane_messages[pane])
        legend_x = self.width() - 12
        for lg in self.legends:  # lower right: the titles are upper left, messages lower left
            legend_x = self._paint_legend(p, lg, legend_x) - 10
        if self.message:
            self._paint_message(p, self.message)
        p.end()

    def _paint_title(self, p: QPainter, r: QRectF, text: str) -> None:
        f = QFont()
        f.setPointSizeF(9.5)
        p.setFont(f)
        fm = QFontMetrics(f)
        lines = text.split("\n")
        w = max(fm.horizontalAdvance(s) for s in lines) + 16
        h = fm.height() * len(lines) + 8
        _paint_text_box(p, QRectF(r.x() + 8, r.y() + 8, w, h), text, Qt.AlignLeft | Qt.AlignTop, 4, 170, (8, 4))

    def _paint_centre_message(self, p: QPainter, r: QRectF, text: str) -> None:
        f = QFont()
        f.setPointSizeF(10)
        p.setFont(f)
        _paint_text_box(
            p,
            QRectF(r.center().x() - 170, r.center().y() - 30, 340, 60),
            text,
            Qt.AlignCenter | Qt.TextWordWrap,
            6,
            180,
            (10, 6),
        )

    def _paint_legend(self, p: QPainter, lg: dict, right: float) -> float:
        """A vertical colour bar ending at x = ``right``; returns its left edge."""
        f = QFont()
        f.setPointSizeF(8.5)
        p.setFont(f)
        fm = QFontMetrics(f)
        labw = max(fm.horizontalAdvance(lg["top"]), fm.horizontalAdvance(lg["bottom"]))
        titw = fm.horizontalAdvance(lg["title"])
        bar_w = 14
        w = max(bar_w + 6 + labw, titw) + 12
        h = int(min(200, max(self.height() * 0.3, 60)))
        x0 = right - w
        y0 = self.height() - 12 - (h + fm.height() + 20)
        p.setPen(Qt.NoPen)
        p.setBrush(QColor(20, 20, 24, 150))
        p.drawRoundedRect(QRectF(x0, y0, w, h + fm.height() + 20), 4, 4)
        p.setPen(QColor(240, 240, 240))
        p.drawText(QRectF(x0, y0 + 4, w, fm.height()), Qt.AlignHCenter, lg["title"])
        by = y0 + fm.height() + 10
        bx = x0 + 6
        grad = QLinearGradient(0, by + h, 0, by)
        for t, rgb in lg["stops"]:
            grad.setColorAt(t, QColor.fromRgbF(*rgb))
        p.setPen(Qt.NoPen)
        p.setBrush(grad)
        p.drawRect(QRectF(bx, by, bar_w, h))
        p.setPen(QColor(240, 240, 240))
        p.drawText(QPointF(bx + bar_w + 5, by + fm.ascent()), lg["top"])
        p.drawText(QPointF(bx + bar_w + 5, by + h), lg["bottom"])
        return x0

    def _message_rect(self, msg: dict) -> tuple[QRectF, QRect, QRect]:
        f, bold = self._message_fonts()
        maxw = int(min(max(self.width() * 0.45, 260), 600))
        fm, fmb = QFontMetrics(f), QFontMetrics(bold)
        title = msg.get("title", "") + ("  (click for details)" if msg.get("collapsed") else "")
        tr = fmb.boundingRect(QRect(0, 0, maxw - 20, 400), Qt.TextWordWrap, title)
        br = (
            QRect(0, 0, 0, 0)
            if msg.get("collapsed")
            else fm.boundingRect(QRect(0, 0, maxw - 20, 800), Qt.TextWordWrap, msg.get("text", ""))
        )
        h = tr.height() + br.height() + (22 if br.height() else 16)
        return QRectF(12, self.height() - h - 12, maxw, h), tr, br

    @staticmethod
    def _message_fonts():
        f = QFont()
        f.setPointSizeF(9)
        bold = QFont(f)
        bold.setBold(True)
        return f, bold

    def _paint_message(self, p: QPainter, msg: dict) -> None:
        """A message box in the lower-left corner (a failure and what to try); a click on
        it folds it to its title and back."""
        f, bold = self._message_fonts()
        box, tr, br = self._message_rect(msg)
        maxw = int(box.width())
        err = msg.get("kind", "error") == "error"
        p.setPen(QPen(QColor(230, 80, 70) if err else QColor(120, 160, 220), 2))
        p.setBrush(QColor(30, 22, 22, 225) if err else QColor(22, 26, 34, 225))
        p.drawRoundedRect(box, 6, 6)
        p.setPen(QColor(255, 200, 190) if err else QColor(210, 225, 255))
        p.setFont(bold)
        title = msg.get("title", "") + ("  (click for details)" if msg.get("collapsed") else "")
        p.drawText(QRectF(box.x() + 10, box.y() + 8, maxw - 20, tr.height()), Qt.TextWordWrap, title)
        if not msg.get("collapsed"):
            p.setPen(QColor(235, 235, 235))
            p.setFont(f)
            p.drawText(
                QRectF(box.x() + 10, box.y() + 12 + tr.height(), maxw - 20, br.height()),
                Qt.TextWordWrap,
                msg.get("text", ""),
            )

    def closeEvent(self, event):  # noqa: N802
        self._closed = True
        super().closeEvent(event)

    # ------------------------------------------------------------------ mouse
    def pane_at(self, pos: QPointF) -> tuple[str, float, float] | None:
        """The pane under a widget position and the position in it, in [0, 1]^2."""
        dpr = self.device_pixel_ratio()
        x, y = pos.x() * dpr, pos.y() * dpr
        for pane, r in self.pane_rects().items():
            if r.x() <= x < r.x() + r.width() and r.y() <= y < r.y() + r.height():
                return pane, (x - r.x()) / r.width(), (y - r.y()) / r.height()
        return None

    def _begin_drag(self) -> None:
        if not self._dragging:
            self._dragging = True
        self._interact()

    def _end_drag(self) -> None:
        if self._dragging:
            self._dragging = False
            self.request_render()

    def mousePressEvent(self, e):  # noqa: N802
        if self.message and self._message_rect(self.message)[0].contains(e.position()):
            self.message["collapsed"] = not self.message.get("collapsed", False)
            self.update()
            return
        self._last = e.position()
        self._press = e.position()

    def mouseMoveEvent(self, e):  # noqa: N802
        if self._last is None:
            return
        d = e.position() - self._last
        self._last = e.position()
        if self._press is not None and (e.position() - self._press).manhattanLength() > 3:
            self._begin_drag()
        if not self._dragging:
            return
        self._interact()
        if e.buttons() & Qt.MiddleButton or (e.buttons() & Qt.LeftButton and e.modifiers() & Qt.ShiftModifier):
            r, u, _ = self._basis()
            s = 2 * self.distance * np.tan(np.radians(FOV) / 2) / max(self.height(), 1)
            self._pan += (-d.x() * r + d.y() * u) * s
        elif e.buttons() & Qt.LeftButton:
            self.azimuth -= 0.4 * d.x()
            self.elevation = float(np.clip(self.elevation + 0.4 * d.y(), -89, 89))
        self.request_render()

    def mouseReleaseEvent(self, e):  # noqa: N802
        if self._press is None:
            return
        was_drag = self._dragging
        self._press = None
        self._last = None
        self._end_drag()
        if not was_drag and e.button() == Qt.LeftButton:
            hit = self.pane_at(e.position())
            if hit is not None:
                self.picked.emit(float(hit[1]), float(hit[2]), hit[0])

    def mouseDoubleClickEvent(self, e):  # noqa: N802
        self.fit_requested.emit()

    def wheelEvent(self, e):  # noqa: N802
        self._interact()
        self.distance *= 0.9 ** (e.angleDelta().y() / 120.0)
        self.request_render()

    def shutdown(self) -> None:
        """Stop rendering for good (the window is closing) and release the renderer.

        The scene's geometry is removed first: left to the interpreter's teardown,
        Filament destroyed materials still in use and aborted the process at exit."""
        self._closed = True
        self._pending = False
        self._resize_timer.stop()
        if self.renderer is not None:
            self.renderer.scene.clear_geometry()
            self.renderer = None
        self._geoms.clear()
        gc.collect()


def _paint_text_box(
    p: QPainter, box: QRectF, text: str, flags, radius: float, alpha: int, pad: tuple[int, int]
) -> None:
    """Light text on a dark translucent rounded box (the view's captions and messages)."""
    p.setPen(Qt.NoPen)
    p.setBrush(QColor(20, 20, 24, alpha))
    p.drawRoundedRect(box, radius, radius)
    p.setPen(QColor(240, 240, 240))
    p.drawText(box.adjusted(pad[0], pad[1], -pad[0], -pad[1]), flags, text)
