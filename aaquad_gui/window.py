"""The main window: 3D view, layers, parameters, timeline, plots, files, export.

Everything that computes runs on a :class:`~aaquad_gui.worker.JobRunner` thread: the
pipeline (a newer parameter change cancels the stale job), opening sequences and
projects, the baseline and the per-frame evaluation. Results come back as Qt
signals on the GUI thread, which alone touches widgets and the renderer.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence, QUndoCommand, QUndoStack
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDialog, QDialogButtonBox, QDockWidget, QFileDialog,
                               QFormLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit, QMainWindow, QMessageBox,
                               QProgressBar, QPushButton, QScrollArea, QSlider, QSpinBox, QVBoxLayout, QWidget)

from core.pipeline import Pipeline, PipelineParams

from . import scene
from .params_panel import ParamPanel
from .plots import PlotsPanel
from .view import RenderView
from .worker import JobRunner

LAYERS = [("mesh", "Input mesh", True), ("field0", "Initial cross field (from the deformation)", False),
          ("field", "Smoothed cross field", True), ("sing", "Singularities", True),
          ("hard", "Hard-constraint faces", False), ("quads", "Quad mesh", True),
          ("baseline", "Baseline quad mesh (plain MIQ)", False)]
STRETCH_STOPS = [(0.0, (0.92, 0.92, 0.9)), (0.5, (0.98, 0.6, 0.2)), (1.0, (0.6, 0.05, 0.05))]
EXPORT_FORMATS = ("obj", "usd", "pc2", "mdd")
MAX_RECENT = 8


def _export(folder: Path, seq, qm, formats, progress=None) -> list:
    """export_animation with an OS error (disk full, folder removed) as a message naming the file."""
    from core.errors import OutputError
    from core.export import export_animation

    try:
        return export_animation(folder, seq, qm, formats, progress)
    except OSError as exc:
        raise OutputError(f"cannot be written ({exc.strerror or exc})", exc.filename or folder) from None


class ParamCommand(QUndoCommand):
    """An undoable parameter change."""

    def __init__(self, window: "MainWindow", old: PipelineParams, new: PipelineParams):
        super().__init__("parameter change")
        self.window, self.old, self.new = window, old, new

    def redo(self):
        self.window.apply_params(self.new)

    def undo(self):
        self.window.apply_params(self.old)


class ExportDialog(QDialog):
    """Formats, frames and folder of an export."""

    def __init__(self, parent, n_frames: int, folder: str = ""):
        super().__init__(parent)
        self.setWindowTitle("Export the quad mesh")
        form = QFormLayout(self)
        self.boxes = {}
        row = QHBoxLayout()
        for f in EXPORT_FORMATS:
            cb = QCheckBox(f.upper())
            cb.setChecked(True)
            self.boxes[f] = cb
            row.addWidget(cb)
        form.addRow("Formats", row)
        self.start, self.stop, self.step = QSpinBox(), QSpinBox(), QSpinBox()
        self.start.setRange(0, n_frames - 1)
        self.stop.setRange(1, n_frames)
        self.stop.setValue(n_frames)
        self.step.setRange(1, max(n_frames, 1))
        fr = QHBoxLayout()
        for lab, w in (("from", self.start), ("to (excl.)", self.stop), ("every", self.step)):
            fr.addWidget(QLabel(lab))
            fr.addWidget(w)
        form.addRow("Frames", fr)
        self.folder = QLineEdit(folder)
        browse = QPushButton("…")
        browse.clicked.connect(self._browse)
        fo = QHBoxLayout()
        fo.addWidget(self.folder)
        fo.addWidget(browse)
        form.addRow("Folder", fo)
        bb = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        bb.accepted.connect(self.accept)
        bb.rejected.connect(self.reject)
        form.addRow(bb)

    def _browse(self):
        d = QFileDialog.getExistingDirectory(self, "Export to", self.folder.text())
        if d:
            self.folder.setText(d)

    def choice(self):
        formats = tuple(f for f, cb in self.boxes.items() if cb.isChecked())
        return self.folder.text(), formats, slice(self.start.value(), self.stop.value(), self.step.value())


class MainWindow(QMainWindow):
    """aaquad's window over one sequence's :class:`~core.pipeline.Pipeline`.

    Parameters
    ----------
    seq : MeshSequence
    params : PipelineParams, optional
    render_size : (int, int)
    live_view : bool
        False: keep the scene up to date but render only on ``view.render_now()``.
    source : dict, optional
        How ``seq`` was opened (path, base, demo), kept in projects and recent files.
    settings : QSettings, optional
        Where recent files and window state live (tests pass their own).
    """

    def __init__(self, seq, params: PipelineParams | None = None, render_size=(1280, 800), live_view: bool = True,
                 source: dict | None = None, settings: QSettings | None = None):
        super().__init__()
        self.settings = settings if settings is not None else QSettings("aaquad", "aaquad")
        self.results = None
        self.field_updates = 0  # fields shown ahead of their quads (partial results)
        self.baseline = None
        self.last_error = None
        self.quad_positions = None
        self._frame_pending = False
        self._jobs: dict[tuple[int, int], object] = {}
        self.view = RenderView(self, render_size, live=live_view)
        self.view.heavy = {"field", "field0", "hard"}
        self.view.setFocusPolicy(Qt.StrongFocus)
        self.view.picked.connect(self.pick)
        self.setCentralWidget(self.view)
        self.runner = JobRunner(self)
        self.side_runner = JobRunner(self)  # baseline and evaluation: they do not cancel the pipeline
        for r in (self.runner, self.side_runner):
            r.progress.connect(self._on_progress)
            r.partial.connect(self._on_partial)
            r.finished.connect(self._on_finished)
            r.failed.connect(self._on_failed)
            r.cancelled.connect(self._on_cancelled)
        self.undo_stack = QUndoStack(self)
        self.play_timer = QTimer(self)
        self.play_timer.timeout.connect(self._advance)
        self._install(seq, params or PipelineParams(), source or {"demo": None, "path": None}, first=True)
        self._build_menus()
        self.resize(1500, 900)
        self.recompute()

    # ------------------------------------------------------------------ set-up
    def _install(self, seq, params: PipelineParams, source: dict, frames=None, view: dict | None = None,
                 first: bool = False) -> None:
        """Show another sequence (built once, re-filled on every open)."""
        params = replace(params, analysis=params.analysis.replace(keep_frame_stretch=True))
        self.seq = seq
        self.source = source
        self.pipe = Pipeline(seq, params)
        self.frames = frames if frames is not None else seq.load_all()
        self.frame = 0
        self.results = None
        self.baseline = None
        self.setWindowTitle(f"aaquad — {seq.source}")
        for name, _, _ in LAYERS:
            self.view.remove(name)
        self.view.remove("quads_fill")
        self.view.remove("pick")
        if first:
            self._build_docks(params)
        else:
            self.panel_scroll.takeWidget().deleteLater()
            self.panel = ParamPanel(params, seq.n_frames)
            self.panel.committed.connect(self._param_committed)
            self.panel_scroll.setWidget(self.panel)
            self.undo_stack.clear()
            self.plots.clear()
            self.slider.blockSignals(True)
            self.slider.setRange(0, seq.n_frames - 1)
            self.slider.setValue(0)
            self.slider.blockSignals(False)
        self.view.fit(self.frames[0])
        if view:
            self._apply_view(view)
        self._update_frame_label()

    def _build_docks(self, params: PipelineParams) -> None:
        # layers
        lay_w = QWidget()
        lay = QVBoxLayout(lay_w)
        self.layer_boxes: dict[str, QCheckBox] = {}
        for key, title, on in LAYERS:
            cb = QCheckBox(title)
            cb.setChecked(on)
            cb.toggled.connect(lambda state, k=key: self._layer_toggled(k, state))
            lay.addWidget(cb)
            self.layer_boxes[key] = cb
            if key == "mesh":
                self.mesh_colour = QComboBox()
                self.mesh_colour.addItems(["average stretch s_t", "this frame's stretch", "plain"])
                self.mesh_colour.currentIndexChanged.connect(lambda _: self.request_frame())
                self.wireframe = QCheckBox("wireframe")
                self.wireframe.toggled.connect(lambda _: self.request_frame())
                row = QHBoxLayout()
                row.addWidget(self.mesh_colour)
                row.addWidget(self.wireframe)
                lay.addLayout(row)
            elif key == "field":
                self.density = QSpinBox()
                self.density.setRange(100, 200000)
                self.density.setSingleStep(500)
                self.density.setValue(4000)
                self.density.setToolTip("At most this many crosses are drawn (faces sampled over the surface)")
                self.density.editingFinished.connect(self._restyle)
                row = QHBoxLayout()
                row.addWidget(QLabel("crosses shown"))
                row.addWidget(self.density)
                lay.addLayout(row)
            elif key == "sing":
                self.sing_label = QLabel("")
                self.sing_label.setStyleSheet("color: #555; margin-left: 18px")
                lay.addWidget(self.sing_label)
            elif key == "quads":
                self.quad_style = QComboBox()
                self.quad_style.addItems(["wireframe over the input", "shaded on its own"])
                self.quad_style.currentIndexChanged.connect(lambda _: self.request_frame())
                lay.addWidget(self.quad_style)
        lay.addStretch(1)
        self._add_dock("Layers", lay_w, Qt.LeftDockWidgetArea)
        # info (picking, results)
        self.info = QLabel("")
        self.info.setWordWrap(True)
        self.info.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.pick_info = QLabel("Click on the surface to inspect a face or a singularity.")
        self.pick_info.setWordWrap(True)
        info_w = QWidget()
        il = QVBoxLayout(info_w)
        il.addWidget(self.info)
        il.addWidget(self.pick_info)
        il.addStretch(1)
        self._add_dock("Inspect", info_w, Qt.LeftDockWidgetArea)
        # parameters
        self.panel = ParamPanel(params, self.seq.n_frames)
        self.panel.committed.connect(self._param_committed)
        self.panel_scroll = QScrollArea()
        self.panel_scroll.setWidgetResizable(True)
        self.panel_scroll.setWidget(self.panel)
        self._add_dock("Parameters", self.panel_scroll, Qt.RightDockWidgetArea)
        # plots
        self.plots = PlotsPanel()
        self.plots.frame_clicked.connect(lambda f: self.slider.setValue(f))
        self.plots.evaluate_requested.connect(self.evaluate)
        self._add_dock("Per-frame plots", self.plots, Qt.RightDockWidgetArea)
        # timeline
        tl = QWidget()
        row = QHBoxLayout(tl)
        self.play = QPushButton("Play")
        self.play.setCheckable(True)
        self.play.toggled.connect(self._play_toggled)
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setRange(0, self.seq.n_frames - 1)
        self.slider.valueChanged.connect(self.set_frame)
        self.frame_label = QLabel()
        self.frame_label.setMinimumWidth(220)
        self.loop = QCheckBox("loop")
        self.loop.setChecked(True)
        self.fps = QSpinBox()
        self.fps.setRange(1, 120)
        self.fps.setValue(int(round(self.seq.fps)) if getattr(self.seq, "fps", None) else 24)
        self.fps.setSuffix(" fps")
        self.fps.valueChanged.connect(lambda _: self._play_toggled(self.play.isChecked()))
        for w in (self.play, self.slider, self.frame_label, self.loop, self.fps):
            row.addWidget(w, 1 if w is self.slider else 0)
        self._add_dock("Timeline", tl, Qt.BottomDockWidgetArea)
        # status bar
        self.progress = QProgressBar()
        self.progress.setMaximumWidth(240)
        self.status = QLabel("")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.clicked.connect(self.cancel)
        self.statusBar().addWidget(self.status, 1)
        self.statusBar().addPermanentWidget(self.progress)
        self.statusBar().addPermanentWidget(self.cancel_button)

    def _add_dock(self, title: str, widget: QWidget, area) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(title)
        dock.setWidget(widget)
        dock.setFeatures(QDockWidget.DockWidgetMovable | QDockWidget.DockWidgetFloatable)
        self.addDockWidget(area, dock)
        return dock

    def _build_menus(self) -> None:
        m = self.menuBar().addMenu("&File")
        for text, key, fn in (("Open sequence folder…", QKeySequence.Open, self.open_folder_dialog),
                              ("Open sequence file (npz, USD, PC2/MDD)…", None, self.open_file_dialog),
                              ("Open project…", None, self.open_project_dialog),
                              ("Save project…", QKeySequence.Save, self.save_project_dialog)):
            a = QAction(text, self)
            if key is not None:
                a.setShortcut(key)
            a.triggered.connect(fn)
            m.addAction(a)
        self.recent_menu = m.addMenu("Recent")
        m.addSeparator()
        for text, fn in (("Export quad mesh…", self.export_dialog), ("Save view as PNG…", self.screenshot_dialog)):
            a = QAction(text, self)
            a.triggered.connect(fn)
            m.addAction(a)
        m.addSeparator()
        q = QAction("Quit", self)
        q.setShortcut(QKeySequence.Quit)
        q.triggered.connect(self.close)
        m.addAction(q)
        e = self.menuBar().addMenu("&Edit")
        undo = self.undo_stack.createUndoAction(self, "Undo")
        undo.setShortcut(QKeySequence.Undo)
        redo = self.undo_stack.createRedoAction(self, "Redo")
        redo.setShortcut(QKeySequence.Redo)
        e.addAction(undo)
        e.addAction(redo)
        v = self.menuBar().addMenu("&View")
        fit = QAction("Fit view", self)
        fit.setShortcut("F")
        fit.triggered.connect(lambda: self.view.fit(self.frames[self.frame]))
        v.addAction(fit)
        self._rebuild_recent()

    # ------------------------------------------------------------------ parameters -> engine
    def _param_committed(self, old: PipelineParams, new: PipelineParams) -> None:
        self.undo_stack.push(ParamCommand(self, old, new))

    def apply_params(self, params: PipelineParams) -> None:
        """Show ``params`` in the panel and compute them (undo/redo land here)."""
        self.panel.set_params(params)
        self.recompute(params)

    def current_params(self) -> PipelineParams:
        return self.panel.params

    def recompute(self, params: PipelineParams | None = None) -> int:
        """Run the stages ``params`` need (cached ones are reused) in the background."""
        params = params or self.current_params()
        pipe = self.pipe

        def job(progress):
            field = pipe.field(params, progress)
            progress.partial((params, pipe.analysis(params), field))  # the field reaches the screen first
            qm = pipe.run(params, progress)
            return params, pipe.analysis(params), field, pipe.parametrization(params), qm

        self.status.setText("computing…")
        return self._submit(self.runner, job, self._pipeline_done)

    def _submit(self, runner: JobRunner, fn, done) -> int:
        job = runner.submit(fn)
        self._jobs[(id(runner), job)] = done
        return job

    def cancel(self) -> None:
        self.runner.cancel()
        self.side_runner.cancel()

    def _runner_of(self):
        return self.sender() if isinstance(self.sender(), JobRunner) else self.runner

    def _on_progress(self, job, stage, fraction):
        r = self._runner_of()
        if job == r.current:
            self.status.setText(stage)
            self.progress.setValue(int(100 * fraction))

    def _on_failed(self, job, message):
        r = self._runner_of()
        self._jobs.pop((id(r), job), None)
        if job == r.current:
            self.status.setText("failed: " + message.splitlines()[0])
            self.show_error(message)

    def _on_cancelled(self, job):
        r = self._runner_of()
        self._jobs.pop((id(r), job), None)
        if job == r.current:
            self.status.setText("cancelled")

    def _on_partial(self, job, result):
        r = self._runner_of()
        if r is self.runner and job == r.current and self.results is not None:
            params, an, field = result
            if field is not self.results[1]:
                _, _, pr, qm = self.results
                self.results = (an, field, pr, qm)  # new field, previous quads until they come
                self.field_updates += 1
                self._restyle()

    def _on_finished(self, job, result):
        r = self._runner_of()
        done = self._jobs.pop((id(r), job), None)
        if job != r.current or done is None:
            return  # a stale job's result
        done(result)

    def show_error(self, message: str) -> None:
        """A non-modal error box: the window stays usable (and a test never blocks)."""
        self.last_error = message
        box = QMessageBox(QMessageBox.Warning, "aaquad", message, QMessageBox.Ok, self)
        box.setAttribute(Qt.WA_DeleteOnClose)
        box.open()
        self.error_box = box

    def _pipeline_done(self, result) -> None:
        params, an, field, pr, qm = result
        self.pipe.set_params(params)
        self.results = (an, field, pr, qm)
        self.progress.setValue(100)
        r = qm.report
        self.status.setText("ready")
        v3 = int((field.singular_index > 0).sum())
        v5 = int((field.singular_index < 0).sum())
        self.sing_label.setText(f"{v3} valence 3 (green), {v5} valence 5 (red)")
        self.info.setText(f"<b>{self.seq.n_frames} frames, {self.seq.n_faces} faces</b><br>"
                          f"{field.n_singularities} singularities, {field.constrained_faces.size} hard-constraint "
                          f"faces<br>{r['quads']} quads, {r['irregular_vertices']} irregular vertices, "
                          f"{pr.report.flipped} folded UV triangles, {r['squares_missing']} squares not extracted")
        if self.baseline is not None and self.baseline[0] != self._baseline_key(params):
            self.baseline = None
            self.view.remove("baseline")
        self.plots.clear()
        self._restyle()
        if self.layer_boxes["baseline"].isChecked() and self.baseline is None:
            self.compute_baseline()

    # ------------------------------------------------------------------ baseline and evaluation
    def _baseline_key(self, params: PipelineParams):
        return (params.analysis.reference, params.field.anisotropy_threshold, params.field.boundary_alignment,
                params.param.target_quads)

    def compute_baseline(self) -> int | None:
        """Plain MIQ on the reference pose at our quad count (background job)."""
        if self.results is None:
            return None
        from core.baseline import baseline_quads

        params = self.pipe.params
        seq = self.seq
        n_ours = self.results[3].Q.shape[0]
        key = self._baseline_key(params)

        def job(progress):
            _, _, qm = baseline_quads(seq, params, params.param.target_quads, progress, match=n_ours)
            return key, qm

        self.status.setText("computing the baseline…")
        return self._submit(self.side_runner, job, self._baseline_done)

    def _baseline_done(self, result) -> None:
        self.baseline = result
        self.status.setText("ready")
        self._baseline_edges = scene.quad_edges(result[1].Q)
        self.request_frame()

    def evaluate(self, samples: int = 5000) -> int | None:
        """Per-frame Hausdorff and angle deviation of ours (and the baseline when computed)."""
        if self.results is None:
            return None
        from core.metrics import evaluate_frames

        seq = self.seq
        meshes = {"ours": self.results[3]}
        if self.baseline is not None:
            meshes["baseline"] = self.baseline[1]

        def job(progress):
            return {k: [f.to_dict() for f in evaluate_frames(seq, qm.Q, qm.face, qm.bary, samples, progress=progress)]
                    for k, qm in meshes.items()}

        self.status.setText("evaluating…")
        return self._submit(self.side_runner, job, self._evaluation_done)

    def _evaluation_done(self, series) -> None:
        self.status.setText("ready")
        self.plots.set_series(series)
        self.plots.set_frame(self.frame)

    # ------------------------------------------------------------------ drawing
    def _layer_toggled(self, key: str, on: bool) -> None:
        if key == "baseline" and on and self.baseline is None:
            self.compute_baseline()
        self.view.show(key, on)
        if on and key in ("field0", "field", "hard", "baseline"):
            self.request_frame()  # not kept up to date while hidden
        if key == "quads":
            self.view.show("quads_fill", on and self.quad_style.currentIndex() == 1)

    def _restyle(self) -> None:
        """Per-result drawing data (colours, sampled faces, edges), then the frame."""
        if self.results is None:
            return
        an, field, pr, qm = self.results
        F = self.seq.faces
        self._colors, self._vmax = scene.stretch_colors(an.stretch)
        self._vertex_colors = scene.face_to_vertex(F, self.frames[0].shape[0], self._colors)
        self._cross_faces = scene.subsample_faces(self.frames[0], F, int(self.density.value()))
        self._cross_scale = 0.35 * self.seq.info().bbox_diagonal / np.sqrt(F.shape[0]) * 1.4
        self._quad_edges = scene.quad_edges(qm.Q)
        sv = field.singular_vertices
        self._sing = (sv, np.where(field.singular_index[:, None] > 0, [[0.1, 0.7, 0.2]], [[0.85, 0.1, 0.1]]))
        hf = field.constrained_faces
        ang = field.constrained_angle
        self._hard = (hf, np.cos(ang)[:, None] * an.basis.x[hf] + np.sin(ang)[:, None] * an.basis.y[hf])
        self.request_frame()

    def request_frame(self) -> None:
        """Redraw the current frame on the next event-loop turn (coalesced while scrubbing)."""
        if not self._frame_pending:
            self._frame_pending = True
            QTimer.singleShot(0, self._draw_frame)

    def _draw_frame(self) -> None:
        self._frame_pending = False
        if self.results is None:
            return
        an, field, pr, qm = self.results
        V = self.frames[self.frame]
        F = self.seq.faces
        V0 = self.frames[self.pipe.params.analysis.reference]
        mode = self.mesh_colour.currentIndex()
        if mode == 0:
            cols, vmax = self._vertex_colors, self._vmax
        elif mode == 1 and an.frame_stretch is not None:
            fc, vmax = scene.stretch_colors(an.frame_stretch[self.frame], self._vmax)
            cols = scene.face_to_vertex(F, V.shape[0], fc)
        else:
            cols, vmax = None, None
        self.view.set_mesh("mesh", V, F, cols, self.layer_boxes["mesh"].isChecked())
        self.view.legend = (("s_t" if mode == 0 else "stretch"), vmax, STRETCH_STOPS) if cols is not None else None
        if self.wireframe.isChecked():
            if getattr(self, "_tri_edges", None) is None or self._tri_edges[0] is not F:
                self._tri_edges = (F, scene.quad_edges(F))  # the same for any polygon size
            self.view.set_lines("wire", V, self._tri_edges[1], [0.3, 0.3, 0.3], 1.0, self.layer_boxes["mesh"].isChecked())
        else:
            self.view.remove("wire")
        faces = self._cross_faces
        Vn = scene.vertex_normals(V, F)
        lift = 0.25 * self._cross_scale  # a quarter of a cross arm off the surface
        for key, d1, d2, color in (("field0", an.direction, None, [0.1, 0.3, 0.9]),
                                   ("field", field.direction, field.direction2, [0.05, 0.05, 0.05])):
            if not self.layer_boxes[key].isChecked():
                self.view.remove(key)  # rebuilt when shown: uploads cost the renderer, hidden or not
                continue
            d1t = scene.transport_directions(V0, V, F, d1)
            d2t = scene.transport_directions(V0, V, F, d2 if d2 is not None else np.cross(an.basis.n, d1))
            seg = scene.cross_segments(V, F, d1t, d2t, faces, self._cross_scale)
            fn = scene.surface_normals(Vn, F, faces)
            pts = scene.lift(seg, np.tile(fn, (2, 1)), lift).reshape(-1, 3)
            self.view.set_lines(key, pts, np.arange(pts.shape[0]).reshape(-1, 2), color, 1.0, True)
        hf, hd = self._hard
        if hf.size and self.layer_boxes["hard"].isChecked():
            dt = scene.transport_directions(V0, V, F[hf], hd)
            seg = scene.lift(scene.constraint_segments(V, F, hf, dt, 1.6 * self._cross_scale),
                             scene.surface_normals(Vn, F, hf), lift).reshape(-1, 3)
            self.view.set_lines("hard", seg, np.arange(seg.shape[0]).reshape(-1, 2), [0.55, 0.0, 0.75], 2.0, True)
        else:
            self.view.remove("hard")
        sv, sc = self._sing
        if sv.size:
            self.view.set_points("sing", V[sv], sc, 10.0, self.layer_boxes["sing"].isChecked())
        from core.animation import carry

        # from the result on screen, not the pipeline's current parameters: while a new
        # field is shown early the pipeline's cache already holds the new stages
        P = carry(V, F, qm.face, qm.bary)
        show_q = self.layer_boxes["quads"].isChecked()
        Pn = scene.surface_normals(Vn, F, qm.face, qm.bary)
        self.view.set_lines("quads", scene.lift(P, Pn, lift), self._quad_edges, [0.1, 0.15, 0.45], 1.5, show_q)
        if self.quad_style.currentIndex() == 1:
            self.view.set_mesh("quads_fill", P, scene.quad_triangles(qm.Q), None, show_q)
        else:
            self.view.remove("quads_fill")
        self.quad_positions = P
        if self.baseline is not None and self.layer_boxes["baseline"].isChecked():
            bq = self.baseline[1]
            Pb = carry(V, F, bq.face, bq.bary)
            self.view.set_lines("baseline", scene.lift(Pb, scene.surface_normals(Vn, F, bq.face, bq.bary), lift),
                                self._baseline_edges, [0.8, 0.1, 0.1], 1.2, True)
        self.view.update()

    # ------------------------------------------------------------------ picking
    def pick(self, x: float, y: float) -> dict | None:
        """Inspect what is under image point (x, y) in [0, 1]^2 on the current frame."""
        if self.results is None:
            return None
        an, field, pr, qm = self.results
        V = self.frames[self.frame]
        o, d = self.view.ray(x, y)
        f, hit = scene.pick_face(V, self.seq.faces, o, d)
        if f < 0:
            self.pick_info.setText("Nothing under the cursor.")
            self.view.remove("pick")
            return {"face": -1}
        info = {"face": f, "stretch": float(an.stretch[f]), "theta_bar_deg": float(np.degrees(an.theta_bar[f])),
                "theta_deg": float(np.degrees(field.theta[f]))}
        if an.frame_stretch is not None:
            info["frame_stretch"] = float(an.frame_stretch[self.frame, f])
        pos = np.nonzero(field.constrained_faces == f)[0]
        info["constraint"] = (("boundary" if field.constraint_source[pos[0]] == 1 else "curvature")
                              if pos.size else "none")
        lines = [f"<b>face {f}</b>", f"average stretch s_t {info['stretch']:.3f}"
                 + (f", this frame {info['frame_stretch']:.3f}" if "frame_stretch" in info else ""),
                 f"θ̄ {info['theta_bar_deg']:.1f}°, smoothed θ {info['theta_deg']:.1f}° (tangent basis)",
                 f"hard constraint: {info['constraint']}"]
        sv = field.singular_vertices
        if sv.size:
            scr = self.view.project(V[sv])
            w, h = self.view.size_px
            dist = np.hypot((scr[:, 0] - x) * w, (scr[:, 1] - y) * h)
            j = int(np.argmin(dist))
            if dist[j] < 14:
                idx = int(field.singular_index[j])
                info["singularity"] = {"vertex": int(sv[j]), "index": idx}
                val = "valence 3" if idx == 1 else "valence 5" if idx == -1 else f"{idx}/4 turn"
                lines.append(f"<b>singularity</b> at vertex {int(sv[j])}: index {idx:+d}/4 ({val})")
        self.pick_info.setText("<br>".join(lines))
        self.view.set_points("pick", hit[None], [[1.0, 0.85, 0.0]], 12.0, True)
        self.last_pick = info
        return info

    # ------------------------------------------------------------------ timeline
    def set_frame(self, i: int) -> None:
        self.frame = int(i)
        self._update_frame_label()
        self.plots.set_frame(self.frame)
        self.request_frame()

    def _play_toggled(self, on: bool) -> None:
        if on:
            self.play.setText("Pause")
            self.play_timer.start(int(1000 / max(self.fps.value(), 1)))
        else:
            self.play.setText("Play")
            self.play_timer.stop()

    def _advance(self) -> None:
        nxt = self.slider.value() + 1
        if nxt >= self.seq.n_frames:
            if not self.loop.isChecked():
                self.play.setChecked(False)
                return
            nxt = 0
        self.slider.setValue(nxt)

    def _update_frame_label(self) -> None:
        self.frame_label.setText(f"frame {self.frame} / {self.seq.n_frames - 1}: {self.seq.frame_names[self.frame]}")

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

    # ------------------------------------------------------------------ files
    def open_path(self, path: str, base: str | None = None, params: PipelineParams | None = None,
                  view: dict | None = None, project: str | None = None) -> int:
        """Open a sequence in the background; the current one stays until it has loaded."""
        from core.sequence import open_sequence

        keep = params or self.current_params()

        def job(progress):
            progress.update(f"reading {Path(path).name}", 0.0)
            seq = open_sequence(path, base=base)
            frames = seq.load_all()
            return seq, frames

        def done(result):
            seq, frames = result
            self._install(seq, keep, {"path": str(Path(path).resolve()), "base": base, "demo": None}, frames, view)
            self._add_recent({"kind": "project", "path": project} if project else
                             {"kind": "sequence", "path": str(Path(path).resolve()), "base": base})
            self.recompute()

        self.status.setText(f"opening {path}…")
        return self._submit(self.runner, job, done)

    def open_project(self, path: str) -> int | None:
        from core.errors import AaquadError
        from core.project import load_project

        try:
            proj = load_project(path)
        except AaquadError as exc:
            self.show_error(str(exc))
            return None
        if proj.demo:
            try:
                seq = proj.open_sequence()
            except AaquadError as exc:  # an unknown demo name: the session stays
                self.show_error(str(exc))
                return None
            self._install(seq, proj.params, {"demo": proj.demo, "path": None}, view=proj.view)
            self._add_recent({"kind": "project", "path": str(Path(path).resolve())})
            return self.recompute()
        return self.open_path(proj.path, proj.base, proj.params, proj.view, project=str(Path(path).resolve()))

    def save_project(self, path: str) -> None:
        from core.errors import AaquadError
        from core.export import check_output_file
        from core.project import Project, save_project

        src = self.source
        proj = Project(path=src.get("path"), demo=src.get("demo"), base=src.get("base"), params=self.current_params(),
                       view=self.view_settings())
        try:
            check_output_file(path, self.seq.input_paths)
            save_project(path, proj)
        except (AaquadError, OSError) as exc:  # a message, not a traceback; the session stays
            self.show_error(str(exc) if isinstance(exc, AaquadError) else f"{path}: cannot be written ({exc.strerror})")
            return
        self._add_recent({"kind": "project", "path": str(Path(path).resolve())})
        self.status.setText(f"saved {path}")

    def view_settings(self) -> dict:
        return {"frame": self.frame, "camera": self.view.camera_state(),
                "layers": {k: cb.isChecked() for k, cb in self.layer_boxes.items()},
                "mesh_colour": self.mesh_colour.currentIndex(), "wireframe": self.wireframe.isChecked(),
                "crosses": self.density.value(), "quad_style": self.quad_style.currentIndex()}

    def _apply_view(self, v: dict) -> None:
        for k, on in (v.get("layers") or {}).items():
            if k in self.layer_boxes:
                self.layer_boxes[k].setChecked(bool(on))
        self.mesh_colour.setCurrentIndex(int(v.get("mesh_colour", 0)))
        self.wireframe.setChecked(bool(v.get("wireframe", False)))
        self.density.setValue(int(v.get("crosses", self.density.value())))
        self.quad_style.setCurrentIndex(int(v.get("quad_style", 0)))
        if "camera" in v:
            self.view.set_camera_state(v["camera"])
        f = int(v.get("frame", 0))
        if 0 <= f < self.seq.n_frames:
            self.slider.setValue(f)

    def recent_files(self) -> list[dict]:
        raw = self.settings.value("recent", "[]")
        try:
            items = json.loads(raw) if isinstance(raw, str) else []
        except json.JSONDecodeError:
            items = []
        return [r for r in items if isinstance(r, dict) and r.get("path")]

    def _add_recent(self, item: dict) -> None:
        items = [r for r in self.recent_files() if r.get("path") != item.get("path")]
        self.settings.setValue("recent", json.dumps([item] + items[: MAX_RECENT - 1]))
        self._rebuild_recent()

    def _rebuild_recent(self) -> None:
        if not hasattr(self, "recent_menu"):
            return
        self.recent_menu.clear()
        for r in self.recent_files():
            a = QAction(("project: " if r["kind"] == "project" else "") + r["path"], self)
            if r["kind"] == "project":
                a.triggered.connect(lambda _=False, p=r["path"]: self.open_project(p))
            else:
                a.triggered.connect(lambda _=False, p=r["path"], b=r.get("base"): self.open_path(p, b))
            self.recent_menu.addAction(a)
        self.recent_menu.setEnabled(bool(self.recent_files()))

    def open_folder_dialog(self):
        d = QFileDialog.getExistingDirectory(self, "Open a folder of frames (OBJ, PLY, OFF, STL)")
        if d:
            self.open_path(d)

    def open_file_dialog(self):
        f, _ = QFileDialog.getOpenFileName(self, "Open a sequence", "",
                                           "Sequences (*.npz *.usd *.usda *.usdc *.pc2 *.mdd);;All files (*)")
        if not f:
            return
        base = None
        if Path(f).suffix.lower() in (".pc2", ".mdd") and not Path(f).with_suffix(".obj").exists():
            base, _ = QFileDialog.getOpenFileName(self, "Base mesh of the point cache", str(Path(f).parent),
                                                  "Meshes (*.obj *.ply *.off *.stl)")
            if not base:
                return
        self.open_path(f, base or None)

    def open_project_dialog(self):
        f, _ = QFileDialog.getOpenFileName(self, "Open a project", "", "aaquad projects (*.json);;All files (*)")
        if f:
            self.open_project(f)

    def save_project_dialog(self):
        f, _ = QFileDialog.getSaveFileName(self, "Save project", "shot.aaquad.json", "aaquad projects (*.json)")
        if f:
            self.save_project(f)

    # ------------------------------------------------------------------ export
    def export_to(self, folder, formats=EXPORT_FORMATS, frames: slice | None = None) -> list:
        from core.export import check_output_folder

        _, _, _, qm = self.results
        check_output_folder(folder, self.seq.input_paths, replace=False)
        return _export(Path(folder), self.seq.select(frames), qm, formats)

    def export_dialog(self):
        if self.results is None:
            return
        dlg = ExportDialog(self, self.seq.n_frames, self.settings.value("export_folder", ""))

        def accepted():
            folder, formats, frames = dlg.choice()
            if not folder or not formats:
                return
            self.settings.setValue("export_folder", folder)
            seq, qm = self.seq.select(frames), self.results[3]
            from core.errors import AaquadError
            from core.export import check_output_folder

            try:  # checked before writing: not into (or over) the input, a folder that can be written
                check_output_folder(folder, self.seq.input_paths, replace=False)
            except AaquadError as exc:
                self.show_error(str(exc))
                return
            self._submit(self.side_runner, lambda progress: _export(Path(folder), seq, qm, formats, progress),
                         lambda files: self.status.setText(f"exported {len(files)} files to {folder}"))

        dlg.accepted.connect(accepted)
        dlg.open()

    def screenshot(self, path: str) -> bool:
        self.view.render_now()
        img = self.view.grab_image()
        return bool(img is not None and img.save(str(path)))

    def screenshot_dialog(self):
        f, _ = QFileDialog.getSaveFileName(self, "Save the view", "aaquad.png", "PNG (*.png)")
        if f and not self.screenshot(f):
            self.show_error(f"{f}: the view could not be saved as PNG")

    def closeEvent(self, e):  # noqa: N802
        self.cancel()
        self.play_timer.stop()
        self.view.shutdown()
        super().closeEvent(e)
