"""The main window: 3D view, layers, parameters, timeline, export."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (QCheckBox, QDockWidget, QFileDialog, QFormLayout, QGroupBox, QHBoxLayout, QLabel,
                               QMainWindow, QMessageBox, QProgressBar, QPushButton, QSlider, QSpinBox, QVBoxLayout,
                               QWidget)

from core.pipeline import Pipeline, PipelineParams

from . import scene
from .view import RenderView
from .worker import JobRunner

LAYERS = [("mesh", "Input mesh (stretch map)", True), ("field0", "Initial cross field", False),
          ("field", "Smoothed cross field", True), ("sing", "Singularities", True), ("quads", "Quad mesh", True)]


class MainWindow(QMainWindow):
    """aaquad's window over one sequence's :class:`~core.pipeline.Pipeline`."""

    def __init__(self, seq, params: PipelineParams | None = None, render_size=(1280, 800), live_view: bool = True):
        super().__init__()
        self.setWindowTitle(f"aaquad — {seq.source}")
        self.seq = seq
        self.pipe = Pipeline(seq, params)
        self.frames = seq.load_all()
        self.frame = 0
        self.results = None
        self.last_error = None
        self.view = RenderView(self, render_size, live=live_view)
        self.setCentralWidget(self.view)
        self.runner = JobRunner(self)
        self.runner.progress.connect(self._on_progress)
        self.runner.finished.connect(self._on_finished)
        self.runner.failed.connect(self._on_failed)
        self.runner.cancelled.connect(lambda job: self.status.setText("cancelled"))
        self._build_panel()
        self.play_timer = QTimer(self)
        self.play_timer.timeout.connect(self._advance)
        self.view.fit(self.frames[0])
        self.resize(1500, 900)
        self.recompute()

    # ------------------------------------------------------------------ widgets
    def _build_panel(self):
        panel = QWidget()
        lay = QVBoxLayout(panel)
        g = QGroupBox("Layers")
        gl = QVBoxLayout(g)
        self.layer_boxes = {}
        for key, title, on in LAYERS:
            cb = QCheckBox(title)
            cb.setChecked(on)
            cb.toggled.connect(lambda state, k=key: self.view.show(k, state))
            gl.addWidget(cb)
            self.layer_boxes[key] = cb
        lay.addWidget(g)
        g = QGroupBox("Parameters")
        form = QFormLayout(g)
        fp = self.pipe.params.field
        self.alpha = QSlider(Qt.Horizontal)
        self.alpha.setRange(0, 100)
        self.alpha.setValue(int(round(fp.alpha * 100)))
        self.alpha.setToolTip("0: smoothest field (plain MIQ), 1: the deformation field. The paper suggests 0.3-0.5.")
        self.alpha_label = QLabel(f"{fp.alpha:.2f}")
        self.alpha.valueChanged.connect(lambda v: self.alpha_label.setText(f"{v / 100:.2f}"))
        self.alpha.sliderReleased.connect(self.recompute)
        row = QHBoxLayout()
        row.addWidget(self.alpha)
        row.addWidget(self.alpha_label)
        form.addRow("Alpha", row)
        self.hard = QCheckBox("hard curvature constraints")
        self.hard.setChecked(fp.hard_constraints)
        self.hard.toggled.connect(self.recompute)
        form.addRow(self.hard)
        self.aniso = QSlider(Qt.Horizontal)
        self.aniso.setRange(0, 100)
        self.aniso.setValue(int(round(fp.anisotropy_threshold * 100)))
        self.aniso.setToolTip("Curvature anisotropy above which, in every pose, a face's direction is fixed.")
        self.aniso.sliderReleased.connect(self.recompute)
        form.addRow("Anisotropy", self.aniso)
        self.quads = QSpinBox()
        self.quads.setRange(8, 1_000_000)
        self.quads.setSingleStep(100)
        self.quads.setValue(self.pipe.params.param.target_quads)
        self.quads.editingFinished.connect(self.recompute)
        form.addRow("Target quads", self.quads)
        lay.addWidget(g)
        g = QGroupBox("Timeline")
        tl = QVBoxLayout(g)
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setRange(0, self.seq.n_frames - 1)
        self.slider.valueChanged.connect(self.set_frame)
        self.frame_label = QLabel()
        self.play = QPushButton("Play")
        self.play.setCheckable(True)
        self.play.toggled.connect(lambda on: self.play_timer.start(80) if on else self.play_timer.stop())
        tl.addWidget(self.slider)
        tl.addWidget(self.frame_label)
        tl.addWidget(self.play)
        lay.addWidget(g)
        self.info = QLabel()
        self.info.setWordWrap(True)
        lay.addWidget(self.info)
        exp = QPushButton("Export…")
        exp.clicked.connect(self.export_dialog)
        lay.addWidget(exp)
        lay.addStretch(1)
        dock = QDockWidget("aaquad", self)
        dock.setWidget(panel)
        dock.setFeatures(QDockWidget.NoDockWidgetFeatures)
        self.addDockWidget(Qt.RightDockWidgetArea, dock)
        self.progress = QProgressBar()
        self.progress.setMaximumWidth(240)
        self.status = QLabel("")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.clicked.connect(self.runner.cancel)
        self.statusBar().addWidget(self.status, 1)
        self.statusBar().addPermanentWidget(self.progress)
        self.statusBar().addPermanentWidget(self.cancel_button)
        self._update_frame_label()

    # ------------------------------------------------------------------ parameters -> engine
    def current_params(self) -> PipelineParams:
        p = self.pipe.params
        f = p.field.replace(alpha=self.alpha.value() / 100.0, hard_constraints=self.hard.isChecked(),
                            anisotropy_threshold=self.aniso.value() / 100.0)
        return PipelineParams(p.analysis, f, p.param.replace(target_quads=int(self.quads.value())))

    def recompute(self):
        params = self.current_params()
        pipe = self.pipe

        def job(progress):
            qm = pipe.run(params, progress)
            return params, pipe.analysis(params), pipe.field(params), pipe.parametrization(params), qm

        self.status.setText("computing…")
        self.runner.submit(job)

    def _on_progress(self, job, stage, fraction):
        if job == self.runner.current:
            self.status.setText(stage)
            self.progress.setValue(int(100 * fraction))

    def _on_failed(self, job, message):
        if job == self.runner.current:
            self.status.setText("failed: " + message.splitlines()[0])
            # not modal: the window stays usable (and a test never blocks on it)
            box = QMessageBox(QMessageBox.Warning, "aaquad", message, QMessageBox.Ok, self)
            box.open()
            self.last_error = message

    def _on_finished(self, job, result):
        if job != self.runner.current:
            return  # a stale job's result
        params, an, field, pr, qm = result
        self.pipe.set_params(params)
        self.results = (an, field, pr, qm)
        self.progress.setValue(100)
        r = qm.report
        self.status.setText("ready")
        self.info.setText(f"{field.n_singularities} singularities ({int((field.singular_index > 0).sum())} "
                          f"valence 3, {int((field.singular_index < 0).sum())} valence 5)\n"
                          f"{r['quads']} quads, {r['irregular_vertices']} irregular vertices, "
                          f"{pr.report.flipped} folded triangles, {r['squares_missing']} squares not extracted")
        self._draw_static()
        self._draw_frame()

    # ------------------------------------------------------------------ drawing
    def _draw_static(self):
        an, field, pr, qm = self.results
        self._colors, _ = scene.stretch_colors(an.stretch)
        self._cross_faces = scene.subsample_faces(self.frames[0], self.seq.faces, 4000)
        V0 = self.frames[0]
        F = self.seq.faces
        el = float(np.sqrt(np.median(an.basis.n[:, 0] * 0 + 1) * self.seq.info().bbox_diagonal ** 2 / F.shape[0]))
        self._cross_scale = 0.35 * el
        self._quad_edges = scene.quad_edges(qm.Q)
        sv = field.singular_vertices
        self._sing = (sv, np.where(field.singular_index[:, None] > 0, [[0.1, 0.7, 0.2]], [[0.85, 0.1, 0.1]]))
        del V0

    def _draw_frame(self):
        if self.results is None:
            return
        an, field, pr, qm = self.results
        V = self.frames[self.frame]
        F = self.seq.faces
        # per-face colours need split vertices
        Vs = V[F].reshape(-1, 3)
        Fs = np.arange(Vs.shape[0]).reshape(-1, 3)
        self.view.set_mesh("mesh", Vs, Fs, np.repeat(self._colors, 3, axis=0), self.layer_boxes["mesh"].isChecked())
        faces = self._cross_faces
        V0 = self.frames[0]
        for key, d1, d2, color in (("field0", an.direction, None, [0.1, 0.3, 0.9]),
                                   ("field", field.direction, field.direction2, [0.05, 0.05, 0.05])):
            d1t = scene.transport_directions(V0, V, F, d1)
            d2t = scene.transport_directions(V0, V, F, d2 if d2 is not None else
                                             np.cross(an.basis.n, d1))
            seg = scene.cross_segments(V, F, d1t, d2t, faces, self._cross_scale)
            pts = seg.reshape(-1, 3)
            self.view.set_lines(key, pts, np.arange(pts.shape[0]).reshape(-1, 2), color, 1.0,
                                self.layer_boxes[key].isChecked())
        sv, sc = self._sing
        if sv.size:
            self.view.set_points("sing", V[sv], sc, 10.0, self.layer_boxes["sing"].isChecked())
        P = self.pipe.quad_frame(self.frame)
        self.view.set_lines("quads", P, self._quad_edges, [0.1, 0.15, 0.45], 1.5, self.layer_boxes["quads"].isChecked())
        self.quad_positions = P

    def set_frame(self, i: int):
        self.frame = int(i)
        self._update_frame_label()
        self._draw_frame()

    def _advance(self):
        self.slider.setValue((self.slider.value() + 1) % self.seq.n_frames)

    def _update_frame_label(self):
        self.frame_label.setText(f"frame {self.frame + 1} / {self.seq.n_frames}: {self.seq.frame_names[self.frame]}")

    def keyPressEvent(self, e):  # noqa: N802
        k = e.key()
        if k == Qt.Key_Space:
            self.play.toggle()
        elif k == Qt.Key_Right:
            self.slider.setValue(min(self.slider.value() + 1, self.seq.n_frames - 1))
        elif k == Qt.Key_Left:
            self.slider.setValue(max(self.slider.value() - 1, 0))
        elif k == Qt.Key_Home:
            self.slider.setValue(0)
        elif k == Qt.Key_End:
            self.slider.setValue(self.seq.n_frames - 1)
        else:
            super().keyPressEvent(e)

    # ------------------------------------------------------------------ export
    def export_to(self, folder, formats=("obj", "usd", "pc2", "mdd")) -> list:
        from core.export import export_animation

        _, _, _, qm = self.results
        return export_animation(Path(folder), self.seq, qm, formats)

    def export_dialog(self):
        if self.results is None:
            return
        folder = QFileDialog.getExistingDirectory(self, "Export the quad mesh to")
        if folder:
            files = self.export_to(folder)
            self.status.setText(f"exported {len(files)} files to {folder}")

    def closeEvent(self, e):  # noqa: N802
        self.runner.cancel()
        self.play_timer.stop()
        self.view._closed = True
        super().closeEvent(e)
