"""The contents of the window's docks, one widget per dock.

Each widget builds its controls and exposes them; the window connects them to what
they drive (the widgets know nothing of the pipeline or the view).
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QHBoxLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QSlider,
    QSpinBox,
    QStatusBar,
    QVBoxLayout,
    QWidget,
)

from .session import LAYERS

LAYER_TIPS = {
    "stretch": "Colour the input by how much the animation stretches it (dark red: most)",
    "field": "Shown while the quads are computed; turned off when they arrive (tick it to keep it)",
    "quality": "Colour each quad by its quality on this frame (Q); the status bar gives the frame's mean and worst",
    "baseline": "Plain MIQ on the reference pose, at our quad count, drawn in red over ours "
    "(View ▸ Side by side shows it in its own pane)",
}


class LayersPanel(QWidget):
    """A check box per layer, and under some of them the layer's own settings."""

    def __init__(self) -> None:
        super().__init__()
        self._lay = QVBoxLayout(self)
        self._lay.setSpacing(4)
        self.boxes: dict[str, QCheckBox] = {}
        for key, title, on in LAYERS:
            cb = QCheckBox(title)
            cb.setChecked(on)
            cb.setToolTip(LAYER_TIPS.get(key, ""))
            self._lay.addWidget(cb)
            self.boxes[key] = cb
            if key == "mesh":
                self.wireframe = QCheckBox("wireframe")
                self._indented(self.wireframe)
            elif key == "stretch":
                self.stretch_mode = QComboBox()
                self.stretch_mode.addItems(["average over the frames s_t", "this frame's stretch"])
                self._indented(self.stretch_mode, stretch_last=True)
            elif key == "field":
                self.density = QSpinBox()
                self.density.setRange(0, 200000)
                self.density.setSingleStep(100)
                self.density.setSpecialValueText("auto")
                self.density.setValue(0)
                self.density.setToolTip(
                    "Crosses drawn, evenly spread over the surface; auto: a few hundred, from the view's size"
                )
                self._indented(QLabel("crosses"), self.density, stretch_last=True)
            elif key == "sing":
                self.sing_label = QLabel("")
                self.sing_label.setStyleSheet("color: #555")
                self._indented(self.sing_label)
            elif key == "quads":
                self.quad_style = QComboBox()
                self.quad_style.addItems(["edges over the input", "shaded on its own"])
                self._indented(self.quad_style, stretch_last=True)
            elif key == "quality":
                self.quality_measure = QComboBox()
                self.quality_measure.addItems(["corner-angle deviation", "scaled Jacobian"])
                self.quality_measure.setToolTip(
                    "Corner-angle deviation: the mean |angle - 90°| of the quad's "
                    "corners. Scaled Jacobian: 1 for a square, 0 or less for a fold"
                )
                self._indented(self.quality_measure, stretch_last=True)
                self.worst_frame_button = QPushButton("Worst frame")
                self.worst_frame_button.setToolTip("Go to the frame with the largest mean corner-angle deviation (W)")
                self.worst_quads_button = QPushButton("Worst quads")
                self.worst_quads_button.setCheckable(True)
                self.worst_quads_button.setToolTip(
                    "Outline the worst quads of the frame and turn to the worst one (Shift+W)"
                )
                self._indented(self.worst_frame_button, self.worst_quads_button)
        self._lay.addStretch(1)

    def _indented(self, *widgets: QWidget, stretch_last: bool = False) -> None:
        row = QHBoxLayout()
        row.setContentsMargins(0, 0, 0, 0)
        row.addSpacing(22)
        for i, w in enumerate(widgets):
            row.addWidget(w, 1 if (stretch_last and i == len(widgets) - 1) else 0)
        if not stretch_last:
            row.addStretch(1)
        self._lay.addLayout(row)


class InspectPanel(QWidget):
    """What the run found (``info``) and what is under the last click (``pick_info``)."""

    def __init__(self) -> None:
        super().__init__()
        self.info = QLabel("")
        self.info.setWordWrap(True)
        self.info.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.pick_info = QLabel("Click on the surface to inspect a quad, a face or a singularity.")
        self.pick_info.setWordWrap(True)
        self.pick_info.setTextInteractionFlags(Qt.TextSelectableByMouse)
        il = QVBoxLayout(self)
        il.addWidget(self.info)
        il.addWidget(self.pick_info)
        il.addStretch(1)


class TimelinePanel(QWidget):
    """Play, the frame slider, loop and the playback rate asked for and reached."""

    def __init__(self, n_frames: int, fps: float | None) -> None:
        super().__init__()
        row = QHBoxLayout(self)
        row.setContentsMargins(6, 2, 6, 2)
        self.play = QPushButton("Play")
        self.play.setCheckable(True)
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setRange(0, n_frames - 1)
        self.frame_label = QLabel()
        self.frame_label.setMinimumWidth(220)
        self.loop = QCheckBox("loop")
        self.loop.setChecked(True)
        self.fps = QSpinBox()
        self.fps.setRange(1, 120)
        self.fps.setValue(int(round(fps)) if fps else 24)
        self.fps.setSuffix(" fps")
        self.fps.setToolTip("Playback rate asked for; the status bar shows the rate reached")
        self.fps_reached = QLabel("")
        self.fps_reached.setMinimumWidth(90)
        self.fps_reached.setToolTip(
            "The rate playback reaches (every frame is shown; the view renders at a lower resolution while playing)"
        )
        for w in (self.play, self.slider, self.frame_label, self.loop, self.fps, self.fps_reached):
            row.addWidget(w, 1 if w is self.slider else 0)


class StatusWidgets:
    """The status bar's widgets: the pipeline (left), the frame's quality, background tasks (right)."""

    def __init__(self, bar: QStatusBar) -> None:
        self.status = QLabel("")
        self.quality_label = QLabel("")
        self.quality_label.setTextFormat(Qt.RichText)
        self.progress = QProgressBar()
        self.progress.setMaximumWidth(180)
        self.task_label = QLabel("")
        self.task_progress = QProgressBar()
        self.task_progress.setMaximumWidth(140)
        self.task_progress.setVisible(False)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop every computation running (the pipeline, the baseline, the evaluation)")
        bar.addWidget(self.status, 1)
        bar.addWidget(self.quality_label, 2)
        for w in (self.task_label, self.task_progress, self.progress, self.cancel_button):
            bar.addPermanentWidget(w)

    def task(self, text: str, fraction: float | None = None) -> None:
        """A background task's state, with its progress when it runs."""
        self.task_label.setText(text)
        self.task_progress.setVisible(fraction is not None)
        if fraction is not None:
            self.task_progress.setValue(int(100 * fraction))


def scrolling(widget: QWidget, fit_width: bool = False) -> QScrollArea:
    """``widget`` in a scroll area (small screens: the dock scrolls instead of forcing the window's size)."""
    area = QScrollArea()
    area.setWidgetResizable(True)
    if fit_width:
        area.setFrameShape(QScrollArea.NoFrame)
        area.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
    area.setWidget(widget)
    if fit_width:
        area.setMinimumWidth(widget.sizeHint().width() + area.verticalScrollBar().sizeHint().width())
    return area
