"""The main window: 3D view, layers, quad quality, ours beside the baseline, parameters,
timeline, plots, files, export.

The window is wiring: its state is a Qt-free :class:`~aaquad_gui.session.Session`
(what is open, computed and shown), what the view draws comes from the layers of
:mod:`aaquad_gui.layers`, and each dock is a widget of :mod:`aaquad_gui.docks`,
:mod:`aaquad_gui.params_panel` or :mod:`aaquad_gui.plots`. Everything that computes
runs on a :class:`~aaquad_gui.worker.JobRunner` thread: the pipeline (a newer
parameter change cancels the stale job), opening sequences and projects, the
baseline, the per-frame evaluation and exports. Results come back as Qt signals on
the GUI thread, which hands them to the session and alone touches widgets and the
renderer. Each pipeline stage is shown as soon as it is computed (input, stretch
map, field and singularities, quads), so a later stage that fails leaves the earlier
ones on screen, with a message in the view's corner saying what to try. Once the
quads are ready the evaluation over the frames starts by itself.
"""

from __future__ import annotations

import html
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, QSize, Qt, QTimer
from PySide6.QtGui import QUndoCommand, QUndoStack
from PySide6.QtWidgets import QDockWidget, QFileDialog, QMainWindow, QMessageBox, QScrollArea, QWidget

from core.errors import AaquadError, OutputError
from core.io import (
    EXPORT_FORMATS,
    Project,
    check_output_file,
    check_output_folder,
    export_animation,
    load_project,
    open_sequence,
    save_project,
)
from core.params import PipelineParams

from . import dialogs, scene
from .dialogs import ExportDialog
from .docks import InspectPanel, LayersPanel, StatusWidgets, TimelinePanel, scrolling
from .layers import Frame, Scene
from .menus import build_menus
from .params_panel import ParamPanel
from .plots import HIST_BINS, PlotsPanel
from .session import MEASURES, STAGE_TITLES, Session, dropped_target
from .view import FIT_DISTANCE, RIGHT, SINGLE, RenderView
from .worker import JobRunner


def _export(folder: Path, seq, qm, formats, progress=None) -> list:
    """export_animation with an OS error (disk full, folder removed) as a message naming the file."""
    try:
        return export_animation(folder, seq, qm, formats, progress)
    except OSError as exc:
        raise OutputError(f"cannot be written ({exc.strerror or exc})", exc.filename or folder) from None


#: seconds each worker is given to end its cancelled job when the window closes
CLOSE_WAIT = 30.0


class ParamCommand(QUndoCommand):
    """An undoable parameter change."""

    def __init__(self, window: MainWindow, old: PipelineParams, new: PipelineParams):
        super().__init__("parameter change")
        self.window, self.old, self.new = window, old, new

    def redo(self):
        self.window.apply_params(self.new)

    def undo(self):
        self.window.apply_params(self.old)


class _FromSession:
    """A window attribute that is the session's (the app, the tests and the benchmarks read them)."""

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, win, owner=None):
        return self if win is None else getattr(win.session, self.name)

    def __set__(self, win, value) -> None:
        setattr(win.session, self.name, value)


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

    seq = _FromSession()
    source = _FromSession()
    pipe = _FromSession()
    frames = _FromSession()
    frame = _FromSession()
    stages = _FromSession()
    results = _FromSession()
    field_updates = _FromSession()
    failure = _FromSession()
    last_error = _FromSession()
    baseline = _FromSession()
    baseline_field = _FromSession()
    baseline_error = _FromSession()
    evaluation = _FromSession()
    quality_series = _FromSession()
    quality_values = _FromSession()
    quality_summary = _FromSession()
    quad_positions = _FromSession()
    baseline_positions = _FromSession()
    measure = _FromSession()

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
        self.recent = dialogs.RecentFiles(self.settings)
        self.auto_evaluate = auto_evaluate
        self.session = Session()
        self.drawing = Scene()
        self.play_fps = 0.0
        self._frame_pending = False
        self._programmatic = False
        self._jobs: dict[tuple[int, int], tuple] = {}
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
        self.play_timer = self._timer(None, self._advance)
        self._hist_timer = self._timer(150, self._update_histograms)
        self._density_timer = self._timer(400, self._auto_density_check)
        ev = self.session.events
        ev.frame.connect(self._frame_changed)
        ev.stage.connect(self._stage_shown)
        ev.finished.connect(self._show_results)
        ev.failed.connect(self._show_failure)
        ev.baseline.connect(self._show_baseline)
        ev.baseline_failed.connect(self._show_baseline_failure)
        ev.evaluation.connect(lambda: self._show_evaluation(now=False))
        for e in (ev.layer, ev.measure):
            e.connect(lambda *_: self.request_frame())
        self._install(seq, params or PipelineParams(), source or {"demo": None, "path": None}, first=True)
        build_menus(self)
        self._rebuild_recent()
        self.setAcceptDrops(True)
        self._restore_layout()
        self.recompute()

    def _timer(self, interval: int | None, slot) -> QTimer:
        t = QTimer(self)
        t.setSingleShot(True)
        if interval is not None:
            t.setInterval(interval)
        t.timeout.connect(slot)
        return t

    # ------------------------------------------------------------------ set-up
    def _install(
        self, seq, params: PipelineParams, source: dict, frames=None, view: dict | None = None, first: bool = False
    ) -> None:
        """Show another sequence (built once, re-filled on every open)."""
        self.session.open(seq, params, source, frames)
        params = self.session.params
        for r in (self.baseline_runner, self.eval_runner):
            r.cancel()
        self.drawing.mesh.reset()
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
        self._programmatic = True
        try:
            self.layer_boxes[key].setChecked(on)
        finally:
            self._programmatic = False

    def _build_docks(self, params: PipelineParams) -> None:
        self.layers = lp = LayersPanel()
        self.layer_boxes = lp.boxes
        for key, cb in self.layer_boxes.items():
            cb.toggled.connect(lambda state, k=key: self._layer_toggled(k, state))
        # the controls the window drives, by name
        self.wireframe, self.stretch_mode, self.density = lp.wireframe, lp.stretch_mode, lp.density
        self.sing_label, self.quad_style, self.quality_measure = lp.sing_label, lp.quad_style, lp.quality_measure
        self.worst_frame_button, self.worst_quads_button = lp.worst_frame_button, lp.worst_quads_button
        self.wireframe.toggled.connect(lambda _: self.request_frame())
        self.stretch_mode.currentIndexChanged.connect(lambda _: self.request_frame())
        self.density.editingFinished.connect(self._restyle)
        self.quad_style.currentIndexChanged.connect(lambda _: self.request_frame())
        self.quality_measure.currentIndexChanged.connect(lambda i: self.session.set_measure(MEASURES[i]))
        self.worst_frame_button.clicked.connect(self.go_to_worst_frame)
        self.worst_quads_button.toggled.connect(self.show_worst_quads)
        self._add_dock("Layers", scrolling(lp, fit_width=True), Qt.LeftDockWidgetArea)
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
        self.timeline = tl = TimelinePanel(self.seq.n_frames, getattr(self.seq, "fps", None))
        self.play, self.slider, self.frame_label = tl.play, tl.slider, tl.frame_label
        self.loop, self.fps, self.fps_reached = tl.loop, tl.fps, tl.fps_reached
        self.play.toggled.connect(self._play_toggled)
        self.slider.valueChanged.connect(self.set_frame)
        tl_dock = self._add_dock("Timeline", tl, Qt.BottomDockWidgetArea)
        self.splitDockWidget(plots_dock, tl_dock, Qt.Vertical)  # the timeline under the plots
        # the status bar
        sb = self.status_widgets = StatusWidgets(self.statusBar())
        self.status, self.quality_label, self.progress = sb.status, sb.quality_label, sb.progress
        self.task_label, self.task_progress, self.cancel_button = sb.task_label, sb.task_progress, sb.cancel_button
        self._task = sb.task
        self.cancel_button.clicked.connect(self.cancel)

    def _add_dock(self, title: str, widget: QWidget, area) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(title)
        dock.setWidget(widget)
        dock.setFeatures(QDockWidget.DockWidgetMovable | QDockWidget.DockWidgetFloatable)
        self.addDockWidget(area, dock)
        return dock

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
        kind, args = dropped_target(path)
        return self.open_project(*args) if kind == "project" else self.open_path(*args)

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
        self.status.setText("computing…")
        self.progress.setValue(0)
        self.session.set_params(params)
        self.eval_runner.cancel()  # stale: the quads are about to change
        return self._submit(
            self.runner,
            self.session.pipeline_job(params),
            lambda r: self.session.run_finished(*r),
            failed=self.session.run_failed,
            partial=lambda r: self.session.stage_arrived(*r),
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

    # ------------------------------------------------------------------ the session's results on screen
    def _stage_shown(self, stage: str) -> None:
        """A stage ahead of the rest: the stretch map, or the new field (the previous quads until they come)."""
        if stage == "analysis":
            self.drawing.restyle_analysis(self.session)
        elif stage == "field":
            self._restyle_field()
            self._update_info()
        self.request_frame()

    def _show_results(self) -> None:
        self.view.message = None
        self.progress.setValue(100)
        self.status.setText("ready")
        self._update_info()
        if self.session.field_auto and self.layer_boxes["field"].isChecked():
            self._set_checked("field", False)  # the quads say it now; the crosses would clutter them
        self.plots.clear("Evaluating over the frames…")
        self._restyle()
        if self.session.wants_baseline() and self.baseline is None:
            self.compute_baseline()
        if self.auto_evaluate:
            self.evaluate()

    def _show_failure(self, failed: str, message: str) -> None:
        """Every stage that succeeded stays on screen; the view says what failed and what to try."""
        self.status.setText("failed: " + message.splitlines()[0])
        self.progress.setValue(0)
        title, text = self.session.failure_text()
        self.view.message = {"title": title, "text": text, "kind": "error"}
        self.pick_info.setText(f"<b>{title}</b><br>" + html.escape(message).replace("\n", "<br>"))
        self.plots.button.setEnabled(False)
        self.plots.clear("No quad mesh: the " + STAGE_TITLES[failed] + " failed.")
        self.eval_runner.cancel()
        self._update_info()
        self._restyle()
        self.view.update()

    def _update_info(self) -> None:
        field = self.stages["field"]
        if field is not None:
            v3 = int((field.singular_index > 0).sum())
            v5 = int((field.singular_index < 0).sum())
            self.sing_label.setText(f"{v3} valence 3 (green), {v5} valence 5 (red)")
        self.info.setText("<br>".join(self.session.info_lines()))

    # ------------------------------------------------------------------ baseline and evaluation
    def compute_baseline(self) -> int | None:
        """Plain MIQ on the reference pose at our quad count (background job)."""
        if self.stages["quads"] is None:
            return None
        if self.baseline_runner.busy and self._jobs.get((id(self.baseline_runner), self.baseline_runner.current)):
            return self.baseline_runner.current  # already on its way
        job = self.session.baseline_job()
        self._task("plain MIQ: starting", 0.0)
        if self.view.split:
            self.view.pane_messages[RIGHT] = "computing plain MIQ…"
        return self._submit(
            self.baseline_runner,
            job,
            lambda r: self.session.baseline_arrived(*r),
            failed=self.session.baseline_failed,
        )

    def _show_baseline(self) -> None:
        self.drawing.restyle_baseline(self.session)
        self.view.pane_messages.pop(RIGHT, None)
        self._task(f"plain MIQ: {self.baseline.quads.Q.shape[0]} quads")
        self.request_frame()
        if self.auto_evaluate and self.stages["quads"] is not None:
            self.evaluate()  # the baseline's curves beside ours (ours' frames are kept)

    def _show_baseline_failure(self, message: str) -> None:
        self._task("plain MIQ failed")
        self.view.pane_messages[RIGHT] = f"plain MIQ failed:\n{message.splitlines()[0]}"
        self.view.update()

    def evaluate(self, samples: int = 5000, again: bool = False) -> int | None:
        """Per-frame quality, Hausdorff distance and angle deviation of ours (and of the
        baseline when computed), in the background; frames already evaluated for the
        same meshes are kept (a cancelled evaluation resumes)."""
        if not self.session.eval_meshes():
            return None
        job = self.session.evaluation_job(samples, again)
        if job is None:
            self._show_evaluation()
            return None
        self._task("evaluation: starting", 0.0)
        self.plots.button.setText("Evaluate again")
        self.plots.button.setEnabled(True)
        return self._submit(
            self.eval_runner, job, self._evaluation_done, partial=lambda r: self.session.evaluation_arrived(*r)
        )

    def _show_evaluation(self, now: bool = True) -> None:
        self.plots.set_quality(self.quality_series, now=False)
        self.plots.set_series(self.session.series(), now=now)
        self._update_histograms()

    def _evaluation_done(self, meshes) -> None:
        n = sum(len(v) for v in self.evaluation.values())
        self._task(f"evaluated {n} frame{'s' if n != 1 else ''}")
        self._show_evaluation(now=True)

    # ------------------------------------------------------------------ quality
    def go_to_worst_frame(self) -> int | None:
        """The frame with the largest mean corner-angle deviation of our quads."""
        had = "ours" in self.quality_series
        f = self.session.worst_frame()
        if f is None:
            return None
        if not had:
            self.plots.set_quality(self.quality_series)
        s = self.quality_series["ours"]
        self.slider.setValue(f)
        self.pick_info.setText(
            f"<b>frame {f}</b>: the largest mean corner-angle deviation of our quads, "
            f"{s['mean'][f]:.2f}° (its worst quad {s['worst'][f]:.1f}°)"
        )
        return f

    def show_worst_quads(self, on: bool = True) -> list[int]:
        """Outline the worst quads of the current frame (kept up to date while scrubbing)
        and turn the camera to the worst one."""
        self.session.worst_on = bool(on)
        if self.worst_quads_button.isChecked() != self.session.worst_on:
            self.worst_quads_button.setChecked(self.session.worst_on)
        if not on or self.stages["quads"] is None:
            self.view.remove("worst")
            return []
        self._draw_frame()
        worst = self.session.worst
        if worst.size:
            qm = self.stages["quads"]
            P = self.quad_positions
            c = P[qm.Q[worst[0]]].mean(0)
            self.view.look_at(
                c, scene.quad_normals(P, qm.Q[worst[:1]])[0], distance=0.5 * FIT_DISTANCE * self.view.radius
            )  # closer, the model around it
            self.pick_info.setText("<br>".join(self.session.worst_lines()))
        return [int(q) for q in worst]

    # ------------------------------------------------------------------ split view
    def set_split(self, on: bool) -> None:
        """Ours (left) beside plain MIQ (right): one camera, one frame, each coloured by
        its quality."""
        on = bool(on)
        if self.split_action.isChecked() != on:
            self.split_action.setChecked(on)
            return
        self.view.set_split(on)
        self.session.set_split(on)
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
            self.session.field_auto = False
        self.layer_boxes[key].setChecked(bool(on))

    def _initial_camera(self) -> None:
        """An open surface (a face, a cloth) is first seen from the side it faces, a little
        from above and to the side; a closed one from the default three-quarter view."""
        d = scene.facing_direction(self.session.reference, self.seq.faces)
        if d is None:
            self.view.azimuth, self.view.elevation = 30.0, 15.0
        else:
            self.view.azimuth = float(np.degrees(np.arctan2(d[0], d[2]))) + 25.0
            self.view.elevation = float(np.clip(np.degrees(np.arcsin(np.clip(d[1], -1, 1))) + 12.0, -80, 80))

    def _layer_toggled(self, key: str, on: bool) -> None:
        self.session.set_layer(key, on, by_user=not self._programmatic)
        if key == "baseline" and on and self.baseline is None:
            self.compute_baseline()

    def cross_count(self) -> int:
        """Crosses drawn: the density control, or (auto) one per ~48 x 48 pixels of the view."""
        v = int(self.density.value())
        if v > 0:
            return v
        w, h = max(self.view.width(), 200), max(self.view.height(), 150)
        return int(np.clip(w * h / 48.0**2, 120, 900))

    def _restyle_field(self) -> None:
        self.drawing.restyle_field(self.session, self.cross_count())

    def _restyle(self) -> None:
        """Per-result drawing data (colours, sampled faces, edges), then the frame."""
        self.drawing.restyle_analysis(self.session)
        self._restyle_field()
        self.drawing.restyle_quads(self.session)
        self.request_frame()

    def _auto_density_check(self) -> None:
        if self.density.value() == 0 and self.stages["field"] is not None:
            k = self.cross_count()
            count = self.drawing.crosses.count
            if abs(k - (k if count is None else count)) > 0.25 * k:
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

    def _frame_data(self) -> Frame:
        return Frame(
            self.session, self.wireframe.isChecked(), self.stretch_mode.currentIndex(), self.quad_style.currentIndex()
        )

    def _draw_frame(self) -> None:
        self._frame_pending = False
        if self.view._closed:
            return
        self.session.update_pose()
        self.drawing.draw(self.view, self._frame_data())
        self.quality_label.setText(self.session.quality_text())
        if not self.play.isChecked():
            self._hist_timer.start()
        self.view.update()

    def _update_histograms(self) -> None:
        self.plots.frame = self.frame
        self.plots.set_histograms(self.session.histograms(HIST_BINS), now=False)

    # ------------------------------------------------------------------ picking
    def pick(self, x: float, y: float, pane: str = SINGLE) -> dict | None:
        """Inspect what is under pane image point (x, y) in [0, 1]^2 on the current frame:
        the quad (its corner angles), the input face, a singularity nearby."""
        view = self.view

        def pixels_to(points):  # how far (in the view's pixels) points are from (x, y), and what is near
            scr = view.project(points)
            w, h = view.render_size()
            return np.hypot((scr[:, 0] - x) * w, (scr[:, 1] - y) * h) / view.render_scale()

        o, d = view.ray(x, y)
        info, lines = self.session.pick(o, d, pane, pixels_to, 14 * view.device_pixel_ratio())
        if lines is None:
            self.pick_info.setText("Nothing under the cursor.")
            view.remove("pick")
            view.remove("pick_quad")
            return info
        self.pick_info.setText("<br>".join(lines))
        self.drawing.pick.draw(view, self._frame_data())
        view.request_render()
        self.last_pick = info
        return info

    # ------------------------------------------------------------------ timeline
    def set_frame(self, i: int) -> None:
        self.session.set_frame(i)

    def _frame_changed(self, frame: int) -> None:
        self._update_frame_label()
        self.plots.set_frame(frame)
        if self.session.pick_quad is None:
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
        elif k == Qt.Key_Escape and self.session.worst_on:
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
                    self.session.field_auto = False  # the project's choice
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
        return self.recent.items()

    def _add_recent(self, item: dict) -> None:
        self.recent.add(item)
        self._rebuild_recent()

    def _rebuild_recent(self) -> None:
        if hasattr(self, "recent_menu"):
            self.recent.fill(self.recent_menu, self.open_project, self.open_path)

    def open_folder_dialog(self):
        d = dialogs.ask_folder(self)
        if d:
            self.open_path(d)

    def open_file_dialog(self):
        chosen = dialogs.ask_sequence_file(self)
        if chosen:
            self.open_path(*chosen)

    def open_project_dialog(self):
        f = dialogs.ask_project(self)
        if f:
            self.open_project(f)

    def save_project_dialog(self):
        f = dialogs.ask_project(self, save=True)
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
        # the jobs run compiled code (numba, qdldl, libigl) on daemon threads: the
        # interpreter's exit would stop one mid-call, which aborts the process
        # ("exception not rethrown"); cancelled, they end at their next check
        for r in (self.runner, self.baseline_runner, self.eval_runner, self.side_runner):
            r.wait(CLOSE_WAIT)
        self.play.setChecked(False)
        self.play_timer.stop()
        self.view.shutdown()
        super().closeEvent(e)
