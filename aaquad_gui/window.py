"""The main window: 3D view, layers, quad quality, ours beside the baseline, parameters,
timeline, plots, files, export.

Everything that computes runs on a :class:`~aaquad_gui.worker.JobRunner` thread: the
pipeline (a newer parameter change cancels the stale job), opening sequences and
projects, the baseline, the per-frame evaluation and exports. Results come back as
Qt signals on the GUI thread, which alone touches widgets and the renderer. Each
pipeline stage is shown as soon as it is computed (input, stretch map, field and
singularities, quads), so a later stage that fails leaves the earlier ones on
screen, with a message in the view's corner saying what to try. Once the quads are
ready the evaluation over the frames starts by itself. Per-quad quality comes from
:mod:`core.evaluation.quality`.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, QSize, Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence, QUndoCommand, QUndoStack
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QDockWidget,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMainWindow,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QSpinBox,
    QWidget,
)

from core.errors import AaquadError, OutputError
from core.evaluation import (
    baseline_quads,
    corner_angle_histogram,
    corner_angles,
    evaluate_frames,
    frame_series,
    quad_quality,
    scaled_jacobians,
    summarize_quality,
    worst_frame,
    worst_quads,
)
from core.geometry import carry, vertex_normals
from core.io import (
    EXPORT_FORMATS,
    MeshSequence,
    Project,
    check_output_file,
    check_output_folder,
    export_animation,
    load_project,
    open_sequence,
    save_project,
)
from core.params import PipelineParams
from core.pipeline import Pipeline

from . import scene
from .docks import InspectPanel, LayersPanel, TimelinePanel, scrolling
from .params_panel import ParamPanel
from .plots import PlotsPanel
from .session import STAGES, BaselineResult, Results
from .view import FIT_DISTANCE, LEFT, RIGHT, SINGLE, RenderView
from .worker import JobRunner

STAGE_TITLES = {
    "analysis": "deformation analysis",
    "field": "cross field",
    "param": "integer-grid map",
    "quads": "quad extraction",
}
STAGE_SHOWN = {
    "analysis": "the stretch map (Layers ▸ Stretch map)",
    "field": "the cross field and its singularities",
    "param": None,
}
FAILURE_HINTS = {
    "analysis": "another reference frame, or check that every frame has the same vertices and faces.",
    "field": "another alpha or solver, or turn hard constraints off (Parameters ▸ Cross field).",
    "param": "another target quad count (Parameters ▸ Quad mesh), a lower alpha for a smoother field with "
    "fewer singularities, or a larger minimum singularity distance (more…).",
    "quads": "another target quad count, or turn 'Optimise over the animation' off.",
}
SURFACE = (0.82, 0.82, 0.8)  # the light shaded surface under the quads
EDGE = [0.06, 0.07, 0.09]  # quad edges: crisp and dark
# highlights in cold colours: the quality scale is warm (light, yellow, red, purple)
WORST_COLOUR = [0.0, 0.9, 1.0]
PICK_COLOUR = [0.15, 0.4, 1.0]
MAX_RECENT = 8


def _mean_edge(V: np.ndarray, E: np.ndarray) -> float:
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()) if E.size else 0.0


def _export(folder: Path, seq, qm, formats, progress=None) -> list:
    """export_animation with an OS error (disk full, folder removed) as a message naming the file."""
    try:
        return export_animation(folder, seq, qm, formats, progress)
    except OSError as exc:
        raise OutputError(f"cannot be written ({exc.strerror or exc})", exc.filename or folder) from None


class ParamCommand(QUndoCommand):
    """An undoable parameter change."""

    def __init__(self, window: MainWindow, old: PipelineParams, new: PipelineParams):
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
        The view's size hint (its renderer follows the widget's size).
    live_view : bool
        False: keep the scene up to date but render only on ``view.render_now()``.
    source : dict, optional
        How ``seq`` was opened (path, base, demo), kept in projects and recent files.
    settings : QSettings, optional
        Where recent files and the window's layout live (tests pass their own).
    auto_evaluate : bool
        Evaluate over the frames in the background once the quads are ready.
    """

    def __init__(
        self,
        seq,
        params: PipelineParams | None = None,
        render_size=(1280, 800),
        live_view: bool = True,
        source: dict | None = None,
        settings: QSettings | None = None,
        auto_evaluate: bool = True,
    ):
        super().__init__()
        self.settings = settings if settings is not None else QSettings("aaquad", "aaquad")
        self.auto_evaluate = auto_evaluate
        self.stages: dict[str, object] = dict.fromkeys(STAGES)
        self.results: Results | None = None  # once all four stages are on screen
        self.field_updates = 0  # fields shown ahead of their quads (partial results)
        self.baseline: BaselineResult | None = None
        self.baseline_field = None
        self.baseline_error = None
        self.last_error = None
        self.failure: dict | None = None  # the pipeline's last failure: stage, message
        self.quad_positions = None
        self.quality_values: dict[str, np.ndarray] = {}  # key -> per-quad values on the current frame
        self.quality_summary: dict[str, object] = {}
        self.quality_series: dict[str, dict] = {}
        self.evaluation: dict[str, dict[int, dict]] = {}
        self.play_fps = 0.0
        self._frame_pending = False
        self._jobs: dict[tuple[int, int], tuple] = {}
        self._job_stage: str | None = None
        self._field_auto = True  # the crosses turn off when the first quads arrive, unless the user chose
        self._worst_on = False
        self._pick_quad: tuple[str, int] | None = None
        self.view = RenderView(self, render_size, live=live_view)
        self.view.heavy = {"field", "field0", "hard", "wire"}
        self.view.setFocusPolicy(Qt.StrongFocus)
        self.view.picked.connect(lambda x, y, pane: self.pick(x, y, pane))
        self.view.fit_requested.connect(lambda: self.fit_view())
        self.view.rendered.connect(self._on_rendered)
        self.setCentralWidget(self.view)
        self.runner = JobRunner(self)  # the pipeline and opening files: a newer request cancels the stale one
        self.baseline_runner = JobRunner(self)
        self.eval_runner = JobRunner(self, exclusive=False)  # numpy and libigl: runs beside the others
        self.side_runner = JobRunner(self)  # exports
        for r in (self.runner, self.baseline_runner, self.eval_runner, self.side_runner):
            r.progress.connect(self._on_progress)
            r.partial.connect(self._on_partial)
            r.finished.connect(self._on_finished)
            r.failed.connect(self._on_failed)
            r.cancelled.connect(self._on_cancelled)
        self.undo_stack = QUndoStack(self)
        self.play_timer = QTimer(self)
        self.play_timer.setSingleShot(True)
        self.play_timer.timeout.connect(self._advance)
        self._hist_timer = QTimer(self)
        self._hist_timer.setSingleShot(True)
        self._hist_timer.setInterval(150)
        self._hist_timer.timeout.connect(self._update_histograms)
        self._density_timer = QTimer(self)
        self._density_timer.setSingleShot(True)
        self._density_timer.setInterval(400)
        self._density_timer.timeout.connect(self._auto_density_check)
        self._install(seq, params or PipelineParams(), source or {"demo": None, "path": None}, first=True)
        self._build_menus()
        self.setAcceptDrops(True)
        self._restore_layout()
        self.recompute()

    # ------------------------------------------------------------------ set-up
    def _install(
        self, seq, params: PipelineParams, source: dict, frames=None, view: dict | None = None, first: bool = False
    ) -> None:
        """Show another sequence (built once, re-filled on every open)."""
        params = replace(params, analysis=params.analysis.replace(keep_frame_stretch=True))
        self.seq = seq
        self.source = source
        self.pipe = Pipeline(seq, params)
        self.frames = frames if frames is not None else seq.load_all()
        self.frame = 0
        self.stages = dict.fromkeys(STAGES)
        self.results = None
        self.baseline = self.baseline_field = self.baseline_error = None
        self.failure = None
        self.quality_series, self.evaluation, self.quality_values, self.quality_summary = {}, {}, {}, {}
        self._field_auto = True
        self._pick_quad = None
        self._tri_edges = None
        for r in (self.baseline_runner, self.eval_runner):
            r.cancel()
        self.setWindowTitle(f"aaquad — {seq.source}")
        for name in self.view.names():
            self.view.remove(name)
        self.view.message = None
        if first:
            self._build_docks(params)
        else:
            self.panel_scroll.takeWidget().deleteLater()
            self.panel = ParamPanel(params, seq.n_frames)
            self.panel.committed.connect(self._param_committed)
            self.panel_scroll.setWidget(self.panel)
            self.undo_stack.clear()
            self.slider.blockSignals(True)
            self.slider.setRange(0, seq.n_frames - 1)
            self.slider.setValue(0)
            self.slider.blockSignals(False)
            self._set_checked("field", True)
        self.plots.n_frames = seq.n_frames
        self.plots.clear("The curves fill in once the quad mesh is ready.")
        self.info.setText(f"<b>{seq.n_frames} frames, {seq.n_faces} faces</b>")
        self._initial_camera()
        self.fit_view()
        if view:
            self._apply_view(view)
        self._update_frame_label()
        self.request_frame()  # the input is on screen at once, before any stage

    def _set_checked(self, key: str, on: bool) -> None:
        """Tick a layer box from the program (not a user choice)."""
        box = self.layer_boxes[key]
        self._programmatic = True
        try:
            box.setChecked(on)
        finally:
            self._programmatic = False

    def _build_docks(self, params: PipelineParams) -> None:
        self._programmatic = False
        self.layers = LayersPanel()
        self.layer_boxes = self.layers.boxes
        for key, cb in self.layer_boxes.items():
            cb.toggled.connect(lambda state, k=key: self._layer_toggled(k, state))
        # the controls the window drives, by name
        lp = self.layers
        self.wireframe, self.stretch_mode, self.density = lp.wireframe, lp.stretch_mode, lp.density
        self.sing_label, self.quad_style, self.quality_measure = lp.sing_label, lp.quad_style, lp.quality_measure
        self.worst_frame_button, self.worst_quads_button = lp.worst_frame_button, lp.worst_quads_button
        self.wireframe.toggled.connect(lambda _: self.request_frame())
        self.stretch_mode.currentIndexChanged.connect(lambda _: self.request_frame())
        self.density.editingFinished.connect(self._restyle)
        self.quad_style.currentIndexChanged.connect(lambda _: self.request_frame())
        self.quality_measure.currentIndexChanged.connect(self._measure_changed)
        self.worst_frame_button.clicked.connect(self.go_to_worst_frame)
        self.worst_quads_button.toggled.connect(self.show_worst_quads)
        self._add_dock("Layers", scrolling(self.layers, fit_width=True), Qt.LeftDockWidgetArea)
        # info (picking, results)
        self.inspect = InspectPanel()
        self.info, self.pick_info = self.inspect.info, self.inspect.pick_info
        self._add_dock("Inspect", scrolling(self.inspect), Qt.LeftDockWidgetArea)
        # parameters: the full height of the right side
        self.setCorner(Qt.BottomRightCorner, Qt.RightDockWidgetArea)
        self.setCorner(Qt.TopRightCorner, Qt.RightDockWidgetArea)
        self.panel = ParamPanel(params, self.seq.n_frames)
        self.panel.committed.connect(self._param_committed)
        self.panel_scroll = QScrollArea()
        self.panel_scroll.setWidgetResizable(True)
        self.panel_scroll.setWidget(self.panel)
        self._add_dock("Parameters", self.panel_scroll, Qt.RightDockWidgetArea)
        # plots, under the view, above the timeline
        self.plots = PlotsPanel()
        self.plots.n_frames = self.seq.n_frames
        self.plots.frame_clicked.connect(lambda f: self.slider.setValue(f))
        self.plots.evaluate_requested.connect(lambda: self.evaluate(again=True))
        plots_dock = self._add_dock("Per-frame plots", self.plots, Qt.BottomDockWidgetArea)
        # timeline
        self.timeline = TimelinePanel(self.seq.n_frames, getattr(self.seq, "fps", None))
        tl = self.timeline
        self.play, self.slider, self.frame_label = tl.play, tl.slider, tl.frame_label
        self.loop, self.fps, self.fps_reached = tl.loop, tl.fps, tl.fps_reached
        self.play.toggled.connect(self._play_toggled)
        self.slider.valueChanged.connect(self.set_frame)
        tl_dock = self._add_dock("Timeline", tl, Qt.BottomDockWidgetArea)
        self.splitDockWidget(plots_dock, tl_dock, Qt.Vertical)  # the timeline under the plots
        # status bar: the pipeline (left), the frame's quality, background tasks (right)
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
        self.cancel_button.clicked.connect(self.cancel)
        self.statusBar().addWidget(self.status, 1)
        self.statusBar().addWidget(self.quality_label, 2)
        self.statusBar().addPermanentWidget(self.task_label)
        self.statusBar().addPermanentWidget(self.task_progress)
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
        for text, key, fn in (
            ("Open sequence folder…", QKeySequence.Open, self.open_folder_dialog),
            ("Open sequence file (npz, USD, PC2/MDD)…", None, self.open_file_dialog),
            ("Open project…", None, self.open_project_dialog),
            ("Save project…", QKeySequence.Save, self.save_project_dialog),
        ):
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
        fit = QAction("Fit the frame", self)
        fit.setShortcut("F")
        fit.triggered.connect(lambda: self.fit_view())
        v.addAction(fit)
        fit_all = QAction("Fit the whole animation", self)
        fit_all.setShortcut("Shift+F")
        fit_all.setToolTip("Frame every pose of the animation: the model stays in view while it plays")
        fit_all.triggered.connect(lambda: self.fit_view(animation=True))
        v.addAction(fit_all)
        self.split_action = QAction("Side by side: ours | plain MIQ", self)
        self.split_action.setCheckable(True)
        self.split_action.setShortcut("S")
        self.split_action.toggled.connect(self.set_split)
        v.addAction(self.split_action)
        v.addSeparator()
        for dock in self.findChildren(QDockWidget):
            v.addAction(dock.toggleViewAction())
        qm = self.menuBar().addMenu("&Quality")
        self.quality_action = QAction("Colour the quads by quality", self)
        self.quality_action.setCheckable(True)
        self.quality_action.setShortcut("Q")
        self.quality_action.toggled.connect(lambda on: self.layer_boxes["quality"].setChecked(on))
        self.layer_boxes["quality"].toggled.connect(self.quality_action.setChecked)
        qm.addAction(self.quality_action)
        a = QAction("Go to the worst frame", self)
        a.setShortcut("W")
        a.triggered.connect(self.go_to_worst_frame)
        qm.addAction(a)
        self.worst_action = QAction("Show the worst quads", self)
        self.worst_action.setCheckable(True)
        self.worst_action.setShortcut("Shift+W")
        self.worst_action.toggled.connect(self.worst_quads_button.setChecked)
        self.worst_quads_button.toggled.connect(self.worst_action.setChecked)
        qm.addAction(self.worst_action)
        self._rebuild_recent()

    def _default_size(self) -> QSize:
        scr = self.screen().availableGeometry() if self.screen() is not None else None
        if scr is None or scr.width() < 400:
            return QSize(1500, 900)
        return QSize(int(scr.width() * 0.96), int(scr.height() * 0.94))

    def _restore_layout(self) -> None:
        """The window's size, position and docks as the user left them (QSettings)."""
        geo = self.settings.value("window/geometry")
        state = self.settings.value("window/state")
        if geo is not None and self.restoreGeometry(geo):
            if state is not None:
                self.restoreState(state)
        else:
            self.resize(self._default_size())
            self.resizeDocks([self.findChild(QDockWidget, "Per-frame plots")], [220], Qt.Vertical)
            self.resizeDocks(
                [self.findChild(QDockWidget, "Layers"), self.findChild(QDockWidget, "Parameters")],
                [270, 330],
                Qt.Horizontal,
            )

    def save_layout(self) -> None:
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState())
        self.settings.sync()

    # ------------------------------------------------------------------ drag and drop
    def dragEnterEvent(self, e):  # noqa: N802
        if self._dropped_path(e.mimeData()) is not None:
            e.acceptProposedAction()

    def dragMoveEvent(self, e):  # noqa: N802
        if self._dropped_path(e.mimeData()) is not None:
            e.acceptProposedAction()

    def dropEvent(self, e):  # noqa: N802
        path = self._dropped_path(e.mimeData())
        if path is None:
            return
        e.acceptProposedAction()
        self.open_dropped(path)

    @staticmethod
    def _dropped_path(mime) -> str | None:
        if mime is None or not mime.hasUrls():
            return None
        urls = [u for u in mime.urls() if u.isLocalFile()]
        return urls[0].toLocalFile() if urls else None

    def open_dropped(self, path: str):
        """A folder or file dropped on the window: a project (.json), a folder of frames,
        a sequence file, or one frame of a folder of frames (its folder is opened)."""
        p = Path(path)
        if p.suffix.lower() == ".json":
            return self.open_project(str(p))
        if p.is_file() and p.suffix.lower() in (".obj", ".ply", ".off", ".stl"):
            base = p.with_suffix(".pc2") if p.with_suffix(".pc2").exists() else None
            if base is not None:  # a point cache's base mesh dropped: the cache with it
                return self.open_path(str(base), str(p))
            return self.open_path(str(p.parent))
        return self.open_path(str(p))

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
        """Run the stages ``params`` need (cached ones are reused) in the background.

        Each stage is handed to the GUI as soon as it is computed (stretch map, then
        field and singularities, then the quads), so that what succeeded stays on
        screen if a later stage fails."""
        params = params or self.current_params()
        pipe = self.pipe

        def job(progress):
            an = pipe.analysis(params, progress)
            progress.partial(("analysis", an))
            field = pipe.field(params, progress)
            progress.partial(("field", field))
            pr = pipe.parametrization(params, progress)
            progress.partial(("param", pr))
            qm = pipe.run(params, progress)
            return params, an, field, pr, qm

        self.status.setText("computing…")
        self.progress.setValue(0)
        self._job_stage = None
        self.eval_runner.cancel()  # stale: the quads are about to change
        return self._submit(
            self.runner, job, self._pipeline_done, failed=self._pipeline_failed, partial=self._pipeline_partial
        )

    def _submit(self, runner: JobRunner, fn, done, failed=None, partial=None) -> int:
        job = runner.submit(fn)
        self._jobs[(id(runner), job)] = (done, failed, partial)
        return job

    def cancel(self) -> None:
        for r in (self.runner, self.baseline_runner, self.eval_runner, self.side_runner):
            r.cancel()

    def _runner_of(self):
        return self.sender() if isinstance(self.sender(), JobRunner) else self.runner

    def _on_progress(self, job, stage, fraction):
        r = self._runner_of()
        if job != r.current:
            return
        if r is self.runner:
            self.status.setText(stage)
            self.progress.setValue(int(100 * fraction))
        else:
            what = {
                id(self.baseline_runner): "plain MIQ",
                id(self.eval_runner): "evaluation",
                id(self.side_runner): "export",
            }[id(r)]
            self._task(f"{what}: {stage}", fraction)
            if r is self.baseline_runner and self.view.split:
                self.view.pane_messages[RIGHT] = f"computing plain MIQ…\n{stage} {100 * fraction:.0f} %"
                self.view.update()

    def _task(self, text: str, fraction: float | None = None) -> None:
        self.task_label.setText(text)
        self.task_progress.setVisible(fraction is not None)
        if fraction is not None:
            self.task_progress.setValue(int(100 * fraction))

    def _on_failed(self, job, message):
        r = self._runner_of()
        done, failed, _ = self._jobs.pop((id(r), job), (None, None, None))
        if job != r.current:
            return
        if failed is not None:
            failed(message)
            return
        if r is self.runner:
            self.status.setText("failed: " + message.splitlines()[0])
        else:
            self._task("failed: " + message.splitlines()[0])
        self.show_error(message)

    def _on_cancelled(self, job):
        r = self._runner_of()
        self._jobs.pop((id(r), job), None)
        if job != r.current:
            return
        if r is self.runner:
            self.status.setText("cancelled")
        else:
            self._task("cancelled")
            if r is self.baseline_runner:
                self.view.pane_messages.pop(RIGHT, None)
                self.view.update()
            if r is self.eval_runner:
                self.plots.button.setText("Resume the evaluation")

    def _on_partial(self, job, result):
        r = self._runner_of()
        entry = self._jobs.get((id(r), job))
        if job == r.current and entry is not None and entry[2] is not None:
            entry[2](result)

    def _on_finished(self, job, result):
        r = self._runner_of()
        entry = self._jobs.pop((id(r), job), None)
        if job != r.current or entry is None:
            return  # a stale job's result
        entry[0](result)

    def show_error(self, message: str) -> None:
        """A non-modal error box: the window stays usable (and a test never blocks)."""
        self.last_error = message
        box = QMessageBox(QMessageBox.Warning, "aaquad", message, QMessageBox.Ok, self)
        box.setAttribute(Qt.WA_DeleteOnClose)
        box.open()
        self.error_box = box

    # ------------------------------------------------------------------ pipeline results
    def _set_stage(self, stage: str, value) -> bool:
        """Put one stage's result on screen; False when it is the one shown already."""
        if self.stages.get(stage) is value:
            return False
        self.stages[stage] = value
        self.results = Results.from_stages(self.stages)
        return True

    def _pipeline_partial(self, result) -> None:
        stage, value = result
        self._job_stage = stage
        if not self._set_stage(stage, value):
            return
        if stage == "analysis":
            self._restyle_analysis()
        elif stage == "field":
            self.field_updates += 1  # the new field, the previous quads until they come
            self._restyle_field()
            self._update_info()
        self.request_frame()

    def _pipeline_done(self, result) -> None:
        params, an, field, pr, qm = result
        self.pipe.set_params(params)
        self._job_stage = "quads"
        for stage, value in zip(STAGES, (an, field, pr, qm)):
            self._set_stage(stage, value)
        self.failure = None
        self.view.message = None
        self.progress.setValue(100)
        self.status.setText("ready")
        self._update_info()
        if self.baseline is not None and self.baseline.key != self._baseline_key(params):
            self.baseline = self.baseline_field = None
            self.quality_series.pop("baseline", None)
            self.evaluation.pop("baseline", None)
        if self._field_auto and self.layer_boxes["field"].isChecked():
            self._set_checked("field", False)  # the quads say it now; the crosses would clutter them
        self.quality_series.pop("ours", None)
        self.evaluation.pop("ours", None)
        self.plots.clear("Evaluating over the frames…")
        self._restyle()
        if self._wants_baseline() and self.baseline is None:
            self.compute_baseline()
        if self.auto_evaluate:
            self.evaluate()

    def _pipeline_failed(self, message: str) -> None:
        """Keep every stage that succeeded on screen; say what failed and what to try."""
        order = list(STAGES)
        failed = (
            order[order.index(self._job_stage) + 1]
            if self._job_stage in order[:-1]
            else ("analysis" if self._job_stage is None else "quads")
        )
        for stage in order[order.index(failed) :]:
            self._set_stage(stage, None)  # later stages are stale: they came from other parameters
        self.last_error = message
        first = message.splitlines()[0]
        self.failure = {"stage": failed, "message": message}
        self.status.setText("failed: " + first)
        self.progress.setValue(0)
        shown = [STAGE_SHOWN[s] for s in order[: order.index(failed)] if STAGE_SHOWN.get(s)]
        text = first + "\n\nTry: " + FAILURE_HINTS[failed]
        if shown:
            text += "\n\nKept from this run: " + ", ".join(shown) + "."
        self.view.message = {"title": f"The {STAGE_TITLES[failed]} failed", "text": text, "kind": "error"}
        import html

        self.pick_info.setText(
            f"<b>The {STAGE_TITLES[failed]} failed</b><br>" + html.escape(message).replace("\n", "<br>")
        )
        self.plots.button.setEnabled(False)
        self.plots.clear("No quad mesh: the " + STAGE_TITLES[failed] + " failed.")
        self.eval_runner.cancel()
        self._update_info()
        self._restyle()
        self.view.update()

    def _update_info(self) -> None:
        s = self.stages
        lines = [f"<b>{self.seq.n_frames} frames, {self.seq.n_faces} faces</b>"]
        field, pr, qm = s["field"], s["param"], s["quads"]
        if field is not None:
            v3 = int((field.singular_index > 0).sum())
            v5 = int((field.singular_index < 0).sum())
            self.sing_label.setText(f"{v3} valence 3 (green), {v5} valence 5 (red)")
            lines.append(f"{field.n_singularities} singularities, {field.constrained_faces.size} hard-constraint faces")
        if qm is not None and pr is not None:
            r = qm.report
            lines.append(
                f"{r['quads']} quads, {r['irregular_vertices']} irregular vertices, "
                f"{pr.report.flipped} folded UV triangles, {r['squares_missing']} squares not extracted"
            )
        if self.failure is not None:
            lines.append(f"<span style='color:#b00'>{STAGE_TITLES[self.failure['stage']]} failed</span>")
        self.info.setText("<br>".join(lines))

    # ------------------------------------------------------------------ baseline and evaluation
    def _baseline_key(self, params: PipelineParams):
        return (
            params.analysis.reference,
            params.field.anisotropy_threshold,
            params.field.boundary_alignment,
            params.param.target_quads,
        )

    def _wants_baseline(self) -> bool:
        return self.layer_boxes["baseline"].isChecked() or self.view.split

    def compute_baseline(self) -> int | None:
        """Plain MIQ on the reference pose at our quad count (background job)."""
        if self.stages["quads"] is None:
            return None
        if self.baseline_runner.busy and self._jobs.get((id(self.baseline_runner), self.baseline_runner.current)):
            return self.baseline_runner.current  # already on its way
        params = self.pipe.params
        seq = self.seq
        n_ours = self.stages["quads"].Q.shape[0]
        key = self._baseline_key(params)

        def job(progress):
            field, _, qm = baseline_quads(seq, params, params.param.target_quads, progress, match=n_ours)
            return key, field, qm

        self._task("plain MIQ: starting", 0.0)
        self.baseline_error = None
        if self.view.split:
            self.view.pane_messages[RIGHT] = "computing plain MIQ…"
        return self._submit(self.baseline_runner, job, self._baseline_done, failed=self._baseline_failed)

    def _baseline_done(self, result) -> None:
        key, field, qm = result
        self.baseline = BaselineResult(key, qm)
        self.baseline_field = field
        self._baseline_edges = scene.quad_edges(qm.Q)
        self._baseline_lift = 0.12 * _mean_edge(qm.V, self._baseline_edges)
        self.view.pane_messages.pop(RIGHT, None)
        self._task(f"plain MIQ: {qm.Q.shape[0]} quads")
        self.request_frame()
        if self.auto_evaluate and self.stages["quads"] is not None:
            self.evaluate()  # the baseline's curves beside ours (ours' frames are kept)

    def _baseline_failed(self, message: str) -> None:
        self.baseline_error = message
        first = message.splitlines()[0]
        self._task("plain MIQ failed")
        self.view.pane_messages[RIGHT] = f"plain MIQ failed:\n{first}"
        self.view.update()

    def _eval_meshes(self) -> dict:
        meshes = {}
        if self.stages["quads"] is not None:
            meshes["ours"] = self.stages["quads"]
        if self.baseline is not None:
            meshes["baseline"] = self.baseline.quads
        return meshes

    def evaluate(self, samples: int = 5000, again: bool = False) -> int | None:
        """Per-frame quality, Hausdorff distance and angle deviation of ours (and of the
        baseline when computed), in the background; frames already evaluated for the
        same meshes are kept (a cancelled evaluation resumes)."""
        meshes = self._eval_meshes()
        if not meshes:
            return None
        if again:
            self.quality_series, self.evaluation = {}, {}
        seq, frames, F = self.seq, self.frames, self.seq.faces
        n = seq.n_frames
        todo_q = [k for k in meshes if k not in self.quality_series]
        todo_h = {k: [i for i in range(n) if i not in self.evaluation.get(k, {})] for k in meshes}
        if not todo_q and not any(todo_h.values()):
            self._show_evaluation()
            return None
        total = len(todo_q) + sum(len(v) for v in todo_h.values())

        holder = self.__dict__.setdefault("_mem_seq", {})

        def job(progress):
            # the frames already in memory, not the files read again for every frame
            kept = holder.get("mem")
            if kept is not None and kept[0] is frames:
                mem = kept[1]
            else:
                mem = MeshSequence.from_arrays(frames, F, source=seq.source, validate=False)
                holder["mem"] = (frames, mem)
            done = 0
            for k in todo_q:
                qm = meshes[k]
                progress.partial(("quality", k, qm, frame_series(frames, F, qm.Q, qm.face, qm.bary, "angle")))
                done += 1
            for i in range(n):  # frame by frame, ours and the baseline together
                for k, idx in todo_h.items():
                    if i in idx:
                        qm = meshes[k]
                        progress.update(f"frame {i + 1} of {n}", done / total)
                        m = evaluate_frames(mem, qm.Q, qm.face, qm.bary, samples, frames=[i])[0]
                        progress.partial(("frame", k, qm, m.to_dict()))
                        done += 1
            progress.update("done", 1.0)
            return meshes

        self._task("evaluation: starting", 0.0)
        self.plots.button.setText("Evaluate again")
        self.plots.button.setEnabled(True)
        return self._submit(self.eval_runner, job, self._evaluation_done, partial=self._evaluation_partial)

    def _current_mesh(self, key: str):
        return self.stages["quads"] if key == "ours" else (self.baseline.quads if self.baseline else None)

    def _evaluation_partial(self, result) -> None:
        kind, key, qm, value = result
        if qm is not self._current_mesh(key):
            return  # a stale mesh's figures
        if kind == "quality":
            self.quality_series[key] = value
        else:
            self.evaluation.setdefault(key, {})[value["frame"]] = value
        self._show_evaluation(now=False)

    def _show_evaluation(self, now: bool = True) -> None:
        self.plots.set_quality(self.quality_series, now=False)
        self.plots.set_series({k: list(v.values()) for k, v in self.evaluation.items()}, now=now)
        self._update_histograms()

    def _evaluation_done(self, meshes) -> None:
        n = sum(len(v) for v in self.evaluation.values())
        self._task(f"evaluated {n} frame{'s' if n != 1 else ''}")
        self._show_evaluation(now=True)

    # ------------------------------------------------------------------ quality
    @property
    def measure(self) -> str:
        return ("angle", "jacobian")[self.quality_measure.currentIndex()]

    def _measure_changed(self) -> None:
        self.request_frame()

    def go_to_worst_frame(self) -> int | None:
        """The frame with the largest mean corner-angle deviation of our quads."""
        qm = self.stages["quads"]
        if qm is None:
            return None
        if "ours" not in self.quality_series:  # the evaluation has not got there yet: a second's work
            self.quality_series["ours"] = frame_series(self.frames, self.seq.faces, qm.Q, qm.face, qm.bary)
            self.plots.set_quality(self.quality_series)
        s = self.quality_series["ours"]
        f = worst_frame(s, "angle", "mean")
        self.slider.setValue(f)
        self.pick_info.setText(
            f"<b>frame {f}</b>: the largest mean corner-angle deviation of our quads, "
            f"{s['mean'][f]:.2f}° (its worst quad {s['worst'][f]:.1f}°)"
        )
        return f

    def show_worst_quads(self, on: bool = True) -> list[int]:
        """Outline the worst quads of the current frame (kept up to date while scrubbing)
        and turn the camera to the worst one."""
        self._worst_on = bool(on)
        if self.worst_quads_button.isChecked() != self._worst_on:
            self.worst_quads_button.setChecked(self._worst_on)
        if not on or self.stages["quads"] is None:
            self.view.remove("worst")
            return []
        self._draw_frame()
        worst = self._worst
        if worst.size:
            qm = self.stages["quads"]
            P = self.quad_positions
            c = P[qm.Q[worst[0]]].mean(0)
            self.view.look_at(
                c, scene.quad_normals(P, qm.Q[worst[:1]])[0], distance=0.5 * FIT_DISTANCE * self.view.radius
            )  # closer, the model around it
            vals = self.quality_values["ours"]
            unit = "°" if self.measure == "angle" else ""
            lines = [f"<b>the {worst.size} worst quads on frame {self.frame}</b> (outlined in cyan)"]
            for q in worst[:6]:
                ang = corner_angles(P, qm.Q[q : q + 1])[0]
                lines.append(f"quad {int(q)}: {vals[q]:.2f}{unit}; corners " + ", ".join(f"{a:.0f}°" for a in ang))
            self.pick_info.setText("<br>".join(lines))
        return [int(q) for q in worst]

    def _quality_text(self) -> str:
        unit = "°" if self.measure == "angle" else ""
        name = "angle dev." if self.measure == "angle" else "scaled Jacobian"
        parts = []
        for key in ("ours", "baseline"):
            sm = self.quality_summary.get(key)
            if sm is not None:
                parts.append(
                    f"<b>{'ours' if key == 'ours' else 'plain MIQ'}</b> {name} mean {sm.mean:.2f}{unit}, "
                    f"worst {sm.worst:.2f}{unit} (quad {sm.worst_quad})"
                )
        return f"frame {self.frame}: " + " · ".join(parts) if parts else ""

    # ------------------------------------------------------------------ split view
    def set_split(self, on: bool) -> None:
        """Ours (left) beside plain MIQ (right): one camera, one frame, each coloured by
        its quality."""
        on = bool(on)
        if self.split_action.isChecked() != on:
            self.split_action.setChecked(on)
            return
        self.view.set_split(on)
        if on:
            if not self.layer_boxes["quality"].isChecked():
                self.layer_boxes["quality"].setChecked(True)
            if self.baseline is None and self.stages["quads"] is not None:
                self.compute_baseline()
            elif self.baseline is None:
                self.view.pane_messages[RIGHT] = "plain MIQ is computed once our quad mesh is ready"
        else:
            self.view.pane_messages.pop(RIGHT, None)
            self.view.pane_titles.clear()
        if self.view.auto_fit:
            self.view.fit(self.view._fit_points)  # the same points, in the new panes
        self.request_frame()

    # ------------------------------------------------------------------ drawing
    def fit_view(self, animation: bool = False) -> None:
        """Frame the current frame (on open, F, double-click), or every pose of the
        animation (Shift+F: the model stays in view while it plays)."""
        if not animation:
            self.view.fit(self.frames[self.frame])
            return
        n = self.seq.n_frames
        pick = np.unique(np.linspace(0, n - 1, min(n, 16)).round().astype(int))
        V = self.frames[pick]
        step = max(1, V.shape[1] * len(pick) // 12000)
        self.view.fit(V[:, ::step].reshape(-1, 3))

    def set_layer(self, key: str, on: bool) -> None:
        """Tick or untick a layer as the user would (a ticked cross field then stays on)."""
        if key == "field":
            self._field_auto = False
        self.layer_boxes[key].setChecked(bool(on))

    def _initial_camera(self) -> None:
        """An open surface (a face, a cloth) is first seen from the side it faces, a little
        from above and to the side; a closed one from the default three-quarter view."""
        V, F = self.frames[self.pipe.params.analysis.reference], self.seq.faces
        d = scene.facing_direction(V, F)
        if d is None:
            self.view.azimuth, self.view.elevation = 30.0, 15.0
        else:
            self.view.azimuth = float(np.degrees(np.arctan2(d[0], d[2]))) + 25.0
            self.view.elevation = float(np.clip(np.degrees(np.arcsin(np.clip(d[1], -1, 1))) + 12.0, -80, 80))

    def _layer_toggled(self, key: str, on: bool) -> None:
        if key == "field" and not self._programmatic:
            self._field_auto = False  # the user's choice from now on
        if key == "baseline" and on and self.baseline is None:
            self.compute_baseline()
        self.request_frame()

    def _restyle_analysis(self) -> None:
        an = self.stages["analysis"]
        if an is None:
            return
        F = self.seq.faces
        self._colors, self._vmax = scene.stretch_colors(an.stretch)
        self._vertex_colors = scene.face_to_vertex(F, self.frames[0].shape[0], self._colors)

    def cross_count(self) -> int:
        """Crosses drawn: the density control, or (auto) one per ~48 x 48 pixels of the view."""
        v = int(self.density.value())
        if v > 0:
            return v
        w, h = max(self.view.width(), 200), max(self.view.height(), 150)
        return int(np.clip(w * h / 48.0**2, 120, 900))

    def _restyle_field(self) -> None:
        an, field = self.stages["analysis"], self.stages["field"]
        if field is None or an is None:
            return
        F = self.seq.faces
        V0 = self.frames[self.pipe.params.analysis.reference]
        k = self.cross_count()
        self._cross_count = k
        self._cross_faces = scene.subsample_faces(V0, F, k)
        spacing = np.sqrt(scene.surface_area(V0, F) / max(min(k, F.shape[0]), 1))
        self._cross_scale = 0.3 * spacing  # arm length: crosses a third of their spacing apart
        self._cross_lift = 0.25 * min(self._cross_scale, self.seq.info().bbox_diagonal / np.sqrt(F.shape[0]))
        sv = field.singular_vertices
        self._sing = (sv, np.where(field.singular_index[:, None] > 0, [[0.1, 0.75, 0.2]], [[0.9, 0.1, 0.1]]))
        hf = field.constrained_faces
        ang = field.constrained_angle
        self._hard = (hf, np.cos(ang)[:, None] * an.basis.x[hf] + np.sin(ang)[:, None] * an.basis.y[hf])

    def _restyle_quads(self) -> None:
        qm = self.stages["quads"]
        if qm is None:
            return
        self._quad_edges = scene.quad_edges(qm.Q)
        self._quad_lift = 0.12 * _mean_edge(qm.V, self._quad_edges)

    def _restyle(self) -> None:
        """Per-result drawing data (colours, sampled faces, edges), then the frame."""
        self._restyle_analysis()
        self._restyle_field()
        self._restyle_quads()
        self.request_frame()

    def _auto_density_check(self) -> None:
        if self.density.value() == 0 and self.stages["field"] is not None:
            k = self.cross_count()
            if abs(k - getattr(self, "_cross_count", k)) > 0.25 * k:
                self._restyle_field()
                self.request_frame()

    def resizeEvent(self, e):  # noqa: N802
        super().resizeEvent(e)
        self._density_timer.start()

    def request_frame(self) -> None:
        """Redraw the current frame on the next event-loop turn (coalesced while scrubbing)."""
        if not self._frame_pending:
            self._frame_pending = True
            QTimer.singleShot(0, self._draw_frame)

    def _draw_frame(self) -> None:
        self._frame_pending = False
        if self.view._closed:
            return
        an, field, qm = self.stages["analysis"], self.stages["field"], self.stages["quads"]
        view = self.view
        split = view.split
        ours = {LEFT} if split else {SINGLE}
        V = self.frames[self.frame]
        F = self.seq.faces
        V0 = self.frames[self.pipe.params.analysis.reference]
        Vn = vertex_normals(V, F)
        quality_on = self.layer_boxes["quality"].isChecked()
        show_q = self.layer_boxes["quads"].isChecked()
        measure = self.measure
        baseline = self.baseline.quads if self.baseline is not None else None
        # quad meshes on this frame, their quality
        P = Pb = None
        self.quality_values, self.quality_summary = {}, {}
        if qm is not None:
            P = carry(V, F, qm.face, qm.bary)
            self.quality_values["ours"] = quad_quality(P, qm.Q, measure)
            self.quality_summary["ours"] = summarize_quality(self.quality_values["ours"], measure)
        if baseline is not None and (split or self.layer_boxes["baseline"].isChecked()):
            Pb = carry(V, F, baseline.face, baseline.bary)
            self.quality_values["baseline"] = quad_quality(Pb, baseline.Q, measure)
            self.quality_summary["baseline"] = summarize_quality(self.quality_values["baseline"], measure)
        self.quad_positions = P
        self.baseline_positions = Pb
        # which panes the quads cover with a filled surface (the input is hidden there)
        fill_ours = P is not None and show_q and (quality_on or self.quad_style.currentIndex() == 1)
        fill_base = Pb is not None and split and show_q and quality_on
        # the input surface
        stretch_on = self.layer_boxes["stretch"].isChecked() and an is not None
        cols, legend = None, []
        if stretch_on and self.stretch_mode.currentIndex() == 1 and an.frame_stretch is not None:
            fc, vmax = scene.stretch_colors(an.frame_stretch[self.frame], self._vmax)
            cols = scene.face_to_vertex(F, V.shape[0], fc)
            legend.append({"title": "stretch", "top": f"{vmax:.2g}", "bottom": "0", "stops": scene.STRETCH_STOPS})
        elif stretch_on:
            cols, vmax = self._vertex_colors, self._vmax
            legend.append({"title": "s_t", "top": f"{vmax:.2g}", "bottom": "0", "stops": scene.STRETCH_STOPS})
        mesh_panes = set()
        if split:
            mesh_panes |= ({LEFT} if not fill_ours else set()) | ({RIGHT} if not fill_base else set())
        elif not fill_ours:
            mesh_panes.add(SINGLE)
        view.set_mesh(
            "mesh", V, F, cols, self.layer_boxes["mesh"].isChecked(), mesh_panes, normals=Vn, base_color=SURFACE
        )
        if self.wireframe.isChecked() and self.layer_boxes["mesh"].isChecked():
            if self._tri_edges is None or self._tri_edges[0] is not F:
                self._tri_edges = (F, scene.quad_edges(F))  # the same for any polygon size
            view.set_lines("wire", V, self._tri_edges[1], [0.45, 0.45, 0.45], 1.0, True, mesh_panes)
        else:
            view.remove("wire")
        # the field (ours only)
        if field is not None and an is not None and hasattr(self, "_cross_faces"):
            faces = self._cross_faces
            lift = self._cross_lift
            for key, d1, d2, color in (
                ("field0", an.direction, None, [0.15, 0.35, 0.95]),
                ("field", field.direction, field.direction2, [0.05, 0.2, 0.3]),
            ):
                if not self.layer_boxes[key].isChecked():
                    view.remove(key)  # rebuilt when shown: uploads cost the renderer, hidden or not
                    continue
                Fs = F[faces]  # only the faces that get a cross are carried
                d1t = scene.transport_directions(V0, V, Fs, d1[faces])
                d2t = scene.transport_directions(V0, V, Fs, (d2 if d2 is not None else np.cross(an.basis.n, d1))[faces])
                seg = scene.cross_segments(V, Fs, d1t, d2t, np.arange(faces.size), self._cross_scale)
                fn = scene.surface_normals(Vn, F, faces)
                pts = scene.lift(seg, np.tile(fn, (2, 1)), lift).reshape(-1, 3)
                view.set_lines(key, pts, np.arange(pts.shape[0]).reshape(-1, 2), color, 1.5, True, ours)
            hf, hd = self._hard
            if hf.size and self.layer_boxes["hard"].isChecked():
                dt = scene.transport_directions(V0, V, F[hf], hd)
                seg = scene.lift(
                    scene.constraint_segments(V, F, hf, dt, 1.6 * self._cross_scale),
                    scene.surface_normals(Vn, F, hf),
                    lift,
                ).reshape(-1, 3)
                view.set_lines("hard", seg, np.arange(seg.shape[0]).reshape(-1, 2), [0.55, 0.0, 0.75], 2.0, True, ours)
            else:
                view.remove("hard")
            sv, sc = self._sing
            if sv.size:
                view.set_points("sing", V[sv], sc, 11.0, self.layer_boxes["sing"].isChecked(), ours)
            else:
                view.remove("sing")
        else:
            for key in ("field0", "field", "hard", "sing"):
                view.remove(key)
        bf = self.baseline_field
        if split and bf is not None and bf.singular_vertices.size and self.layer_boxes["sing"].isChecked():
            bsc = np.where(bf.singular_index[:, None] > 0, [[0.1, 0.75, 0.2]], [[0.9, 0.1, 0.1]])
            view.set_points("baseline_sing", V[bf.singular_vertices], bsc, 11.0, True, {RIGHT})
        else:
            view.remove("baseline_sing")
        # our quads
        if P is not None:
            Pn = scene.surface_normals(Vn, F, qm.face, qm.bary)
            view.set_lines("quads", scene.lift(P, Pn, self._quad_lift), self._quad_edges, EDGE, 1.5, show_q, ours)
            if fill_ours:
                qcols = scene.quality_colors(self.quality_values["ours"], measure) if quality_on else None
                V4, T, C4 = scene.flat_quads(P, qm.Q, qcols)
                view.set_mesh("quads_fill", V4, T, C4, True, ours, normals=Pn[qm.Q].reshape(-1, 3), base_color=SURFACE)
            else:
                view.remove("quads_fill")
            if self._worst_on:
                k = max(5, min(50, int(np.ceil(0.01 * qm.Q.shape[0]))))
                self._worst = worst_quads(self.quality_values["ours"], measure, k)
                seg = scene.quad_outline_segments(scene.lift(P, Pn, 1.5 * self._quad_lift), qm.Q, self._worst)
                view.set_lines(
                    "worst",
                    seg.reshape(-1, 3),
                    np.arange(2 * seg.shape[0]).reshape(-1, 2),
                    WORST_COLOUR,
                    3.0,
                    True,
                    ours,
                )
            else:
                self._worst = np.zeros(0, int)
                view.remove("worst")
        else:
            for key in ("quads", "quads_fill", "worst"):
                view.remove(key)
        # the baseline's quads: red over ours in the single view, in their own pane in the split view
        if Pb is not None:
            Pbn = scene.surface_normals(Vn, F, baseline.face, baseline.bary)
            Lb = scene.lift(Pb, Pbn, self._baseline_lift)
            if split:
                view.remove("baseline")
                view.set_lines("baseline_quads", Lb, self._baseline_edges, EDGE, 1.5, show_q, {RIGHT})
                if fill_base:
                    bcols = scene.quality_colors(self.quality_values["baseline"], measure)
                    V4, T, C4 = scene.flat_quads(Pb, baseline.Q, bcols)
                    view.set_mesh("baseline_fill", V4, T, C4, True, {RIGHT}, normals=Pbn[baseline.Q].reshape(-1, 3))
                else:
                    view.remove("baseline_fill")
            else:
                view.set_lines("baseline", Lb, self._baseline_edges, [0.85, 0.1, 0.1], 1.2, True, {SINGLE})
                view.remove("baseline_quads")
                view.remove("baseline_fill")
        else:
            for key in ("baseline", "baseline_quads", "baseline_fill"):
                view.remove(key)
        self._draw_pick()
        # overlays: colour bars, pane titles, the status
        if quality_on and self.quality_values:
            good, bad = scene.QUALITY_RANGE[measure]
            legend.append(
                {
                    "title": "angle dev." if measure == "angle" else "scaled Jac.",
                    "top": f"{bad:g}°+" if measure == "angle" else f"≤{bad:g}",
                    "bottom": f"{good:g}°" if measure == "angle" else f"{good:g}",
                    "stops": scene.QUALITY_STOPS,
                }
            )
        view.legends = legend
        if split:
            unit = "°" if measure == "angle" else ""
            for pane, key, name, mesh in ((LEFT, "ours", "ours", qm), (RIGHT, "baseline", "plain MIQ", baseline)):
                sm = self.quality_summary.get(key)
                t = name + (f" · {mesh.Q.shape[0]} quads" if mesh is not None else "")
                if sm is not None:
                    t += (
                        f"\n{'angle dev.' if measure == 'angle' else 'scaled Jacobian'} mean {sm.mean:.2f}{unit}, "
                        f"worst {sm.worst:.1f}{unit}"
                    )
                view.pane_titles[pane] = t
        self.quality_label.setText(self._quality_text())
        if not self.play.isChecked():
            self._hist_timer.start()
        view.update()

    def _update_histograms(self) -> None:
        from .plots import HIST_BINS

        hist = {}
        if self.quad_positions is not None and self.stages["quads"] is not None:
            hist["ours"] = corner_angle_histogram(self.quad_positions, self.stages["quads"].Q, HIST_BINS)[0]
        if self.baseline is not None:
            Pb = getattr(self, "baseline_positions", None)
            if Pb is None:
                bq = self.baseline.quads
                Pb = carry(self.frames[self.frame], self.seq.faces, bq.face, bq.bary)
            hist["baseline"] = corner_angle_histogram(Pb, self.baseline.quads.Q, HIST_BINS)[0]
        self.plots.frame = self.frame
        self.plots.set_histograms(hist, now=False)

    # ------------------------------------------------------------------ picking
    def pick(self, x: float, y: float, pane: str = SINGLE) -> dict | None:
        """Inspect what is under pane image point (x, y) in [0, 1]^2 on the current frame:
        the quad (its corner angles), the input face, a singularity nearby."""
        an, field = self.stages["analysis"], self.stages["field"]
        key = "baseline" if pane == RIGHT else "ours"
        qm = self._current_mesh(key)
        V = self.frames[self.frame]
        F = self.seq.faces
        o, d = self.view.ray(x, y)
        f, hit = scene.pick_face(V, F, o, d)
        info: dict = {"face": f, "pane": pane}
        lines = []
        P = self.quad_positions if key == "ours" else getattr(self, "baseline_positions", None)
        if qm is not None and P is not None:
            t, qhit = scene.pick_face(P, scene.quad_triangles(qm.Q), o, d)
            if t >= 0:
                q = int(t % qm.Q.shape[0])
                ang = corner_angles(P, qm.Q[q : q + 1])[0]
                sj = float(scaled_jacobians(P, qm.Q[q : q + 1])[0])
                info["quad"] = {
                    "index": q,
                    "angles": [float(a) for a in ang],
                    "deviation": float(np.abs(ang - 90).mean()),
                    "scaled_jacobian": sj,
                }
                name = "ours" if key == "ours" else "plain MIQ"
                lines.append(
                    f"<b>quad {q}</b> ({name}, frame {self.frame}): corners " + ", ".join(f"{a:.1f}°" for a in ang)
                )
                lines.append(f"mean |angle − 90°| {info['quad']['deviation']:.2f}°, scaled Jacobian {sj:.3f}")
                self._pick_quad = (key, q)
                if f < 0:
                    hit = qhit
        if f < 0 and "quad" not in info:
            self.pick_info.setText("Nothing under the cursor.")
            self.view.remove("pick")
            self.view.remove("pick_quad")
            self._pick_quad = None
            return {"face": -1, "pane": pane}
        if "quad" not in info:
            self._pick_quad = None
        if f >= 0 and an is not None:
            info.update({"stretch": float(an.stretch[f])})
            stretch = f"average stretch s_t {info['stretch']:.3f}"
            if an.frame_stretch is not None:
                info["frame_stretch"] = float(an.frame_stretch[self.frame, f])
                stretch += f", this frame {info['frame_stretch']:.3f}"
            lines += [f"<b>face {f}</b>", stretch]
        elif f >= 0:
            lines.append(f"<b>face {f}</b>")
        if f >= 0 and field is not None and key == "ours":
            info["theta_bar_deg"] = float(np.degrees(an.theta_bar[f]))
            info["theta_deg"] = float(np.degrees(field.theta[f]))
            pos = np.nonzero(field.constrained_faces == f)[0]
            info["constraint"] = (
                ("boundary" if field.constraint_source[pos[0]] == 1 else "curvature") if pos.size else "none"
            )
            lines += [
                f"θ̄ {info['theta_bar_deg']:.1f}°, smoothed θ {info['theta_deg']:.1f}° (tangent basis)",
                f"hard constraint: {info['constraint']}",
            ]
        fld = field if key == "ours" else self.baseline_field
        if fld is not None and fld.singular_vertices.size:
            sv = fld.singular_vertices
            scr = self.view.project(V[sv])
            w, h = self.view.render_size()
            dist = np.hypot((scr[:, 0] - x) * w, (scr[:, 1] - y) * h) / self.view.render_scale()
            j = int(np.argmin(dist))
            if dist[j] < 14 * self.view.device_pixel_ratio():
                idx = int(fld.singular_index[j])
                info["singularity"] = {"vertex": int(sv[j]), "index": idx}
                val = "valence 3" if idx == 1 else "valence 5" if idx == -1 else f"{idx}/4 turn"
                lines.append(f"<b>singularity</b> at vertex {int(sv[j])}: index {idx:+d}/4 ({val})")
        self.pick_info.setText("<br>".join(lines))
        self._pick_point = hit
        self._pick_pane = pane
        self._draw_pick()
        self.view.request_render()
        self.last_pick = info
        return info

    def _draw_pick(self) -> None:
        pt = getattr(self, "_pick_point", None)
        pane = {getattr(self, "_pick_pane", SINGLE)}
        if pt is None:
            return
        if self._pick_quad is not None:
            key, q = self._pick_quad
            qm = self._current_mesh(key)
            P = self.quad_positions if key == "ours" else self.baseline_positions
            if qm is not None and P is not None and q < qm.Q.shape[0]:
                seg = scene.quad_outline_segments(P, qm.Q, [q]).reshape(-1, 3)
                n = scene.quad_normals(P, qm.Q[q : q + 1])
                seg = seg + 1.5 * self._quad_lift * n
                self.view.set_lines(
                    "pick_quad", seg, np.arange(seg.shape[0]).reshape(-1, 2), PICK_COLOUR, 3.0, True, pane
                )
                self.view.remove("pick")
                return
        self.view.remove("pick_quad")
        self.view.set_points("pick", np.asarray(pt)[None], [PICK_COLOUR], 12.0, True, pane)

    # ------------------------------------------------------------------ timeline
    def set_frame(self, i: int) -> None:
        self.frame = int(i)
        self._update_frame_label()
        self.plots.set_frame(self.frame)
        if self._pick_quad is None:
            self._pick_point = None
            self.view.remove("pick")
        self.request_frame()

    def _play_toggled(self, on: bool) -> None:
        self.view.set_playing(on)
        self.plots.set_paused(on)
        if on:
            self.play.setText("Pause")
            self._play_times = []
            self._advance()
        else:
            self.play.setText("Play")
            self.play_timer.stop()
            self._hist_timer.start()
            if self.play_fps:
                self.fps_reached.setText(f"played at {self.play_fps:.1f} fps")

    def _advance(self) -> None:
        if not self.play.isChecked():
            return
        nxt = self.slider.value() + 1
        if nxt >= self.seq.n_frames:
            if not self.loop.isChecked():
                self.play.setChecked(False)
                return
            nxt = 0
        import time

        self._play_times.append(time.perf_counter())
        self._play_times = self._play_times[-25:]
        if len(self._play_times) > 2:
            self.play_fps = (len(self._play_times) - 1) / (self._play_times[-1] - self._play_times[0])
            self.fps_reached.setText(f"{self.play_fps:.1f} fps")
        self.slider.setValue(nxt)
        if not self.view.live:
            self.play_timer.start(int(1000 / max(self.fps.value(), 1)))

    def _on_rendered(self) -> None:
        """Playback paces itself on the renders: the next frame is asked for once this
        one is on screen, no sooner than the fps asked for allows."""
        if not self.play.isChecked() or self.play_timer.isActive():
            return
        import time

        last = self._play_times[-1] if self._play_times else 0.0
        wait = 1.0 / max(self.fps.value(), 1) - (time.perf_counter() - last)
        self.play_timer.start(max(int(1000 * wait), 0))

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
        elif k == Qt.Key_Escape and self._worst_on:
            self.show_worst_quads(False)
        else:
            super().keyPressEvent(e)

    # ------------------------------------------------------------------ files
    def open_path(
        self,
        path: str,
        base: str | None = None,
        params: PipelineParams | None = None,
        view: dict | None = None,
        project: str | None = None,
    ) -> int:
        """Open a sequence in the background; the current one stays until it has loaded."""
        keep = params or self.current_params()

        def job(progress):
            progress.update(f"reading {Path(path).name}", 0.0)
            seq = open_sequence(path, base=base)
            frames = seq.load_all()
            return seq, frames

        def done(result):
            seq, frames = result
            self._install(seq, keep, {"path": str(Path(path).resolve()), "base": base, "demo": None}, frames, view)
            self._add_recent(
                {"kind": "project", "path": project}
                if project
                else {"kind": "sequence", "path": str(Path(path).resolve()), "base": base}
            )
            self.recompute()

        self.status.setText(f"opening {path}…")
        return self._submit(self.runner, job, done)

    def open_project(self, path: str) -> int | None:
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
        src = self.source
        proj = Project(
            path=src.get("path"),
            demo=src.get("demo"),
            base=src.get("base"),
            params=self.current_params(),
            view=self.view_settings(),
        )
        try:
            check_output_file(path, self.seq.input_paths)
            save_project(path, proj)
        except (AaquadError, OSError) as exc:  # a message, not a traceback; the session stays
            self.show_error(str(exc) if isinstance(exc, AaquadError) else f"{path}: cannot be written ({exc.strerror})")
            return
        self._add_recent({"kind": "project", "path": str(Path(path).resolve())})
        self._task(f"saved {Path(path).name}")

    def view_settings(self) -> dict:
        return {
            "frame": self.frame,
            "camera": self.view.camera_state(),
            "layers": {k: cb.isChecked() for k, cb in self.layer_boxes.items()},
            "stretch_mode": self.stretch_mode.currentIndex(),
            "wireframe": self.wireframe.isChecked(),
            "crosses": self.density.value(),
            "quad_style": self.quad_style.currentIndex(),
            "quality_measure": self.measure,
            "split": self.view.split,
        }

    def _apply_view(self, v: dict) -> None:
        layers = dict(v.get("layers") or {})
        if "mesh_colour" in v and "stretch" not in layers:  # projects saved before the stretch toggle
            layers["stretch"] = int(v["mesh_colour"]) in (0, 1)
            v = dict(v, stretch_mode=min(int(v["mesh_colour"]), 1))
        for k, on in layers.items():
            if k in self.layer_boxes:
                self.layer_boxes[k].setChecked(bool(on))
                if k == "field":
                    self._field_auto = False  # the project's choice
        self.stretch_mode.setCurrentIndex(int(v.get("stretch_mode", 0)))
        self.wireframe.setChecked(bool(v.get("wireframe", False)))
        self.density.setValue(int(v.get("crosses", self.density.value())))
        self.quad_style.setCurrentIndex(int(v.get("quad_style", 0)))
        self.quality_measure.setCurrentIndex(1 if v.get("quality_measure") == "jacobian" else 0)
        self.set_split(bool(v.get("split", False)))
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
                base = r.get("base")
                a.triggered.connect(lambda _=False, p=r["path"], b=base: self.open_path(p, b))
            self.recent_menu.addAction(a)
        self.recent_menu.setEnabled(bool(self.recent_files()))

    def open_folder_dialog(self):
        d = QFileDialog.getExistingDirectory(self, "Open a folder of frames (OBJ, PLY, OFF, STL)")
        if d:
            self.open_path(d)

    def open_file_dialog(self):
        f, _ = QFileDialog.getOpenFileName(
            self, "Open a sequence", "", "Sequences (*.npz *.usd *.usda *.usdc *.pc2 *.mdd);;All files (*)"
        )
        if not f:
            return
        base = None
        if Path(f).suffix.lower() in (".pc2", ".mdd") and not Path(f).with_suffix(".obj").exists():
            base, _ = QFileDialog.getOpenFileName(
                self, "Base mesh of the point cache", str(Path(f).parent), "Meshes (*.obj *.ply *.off *.stl)"
            )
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
        if self.results is None:
            raise OutputError("there is no quad mesh to export (its computation has not finished or failed)", folder)
        qm = self.results.quads
        check_output_folder(folder, self.seq.input_paths, replace=False)
        return _export(Path(folder), self.seq.select(frames), qm, formats)

    def export_dialog(self):
        if self.results is None:
            self.show_error("There is no quad mesh to export yet.")
            return
        dlg = ExportDialog(self, self.seq.n_frames, self.settings.value("export_folder", ""))

        def accepted():
            folder, formats, frames = dlg.choice()
            if not folder or not formats:
                return
            self.settings.setValue("export_folder", folder)
            seq, qm = self.seq.select(frames), self.results.quads
            try:  # checked before writing: not into (or over) the input, a folder that can be written
                check_output_folder(folder, self.seq.input_paths, replace=False)
            except AaquadError as exc:
                self.show_error(str(exc))
                return
            self._submit(
                self.side_runner,
                lambda progress: _export(Path(folder), seq, qm, formats, progress),
                lambda files: self._task(f"exported {len(files)} files to {folder}"),
            )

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
        self.save_layout()
        self.cancel()
        self.play.setChecked(False)
        self.play_timer.stop()
        self.view.shutdown()
        super().closeEvent(e)
