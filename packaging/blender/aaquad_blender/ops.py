"""The remesh operator and the job it runs.

A :class:`RemeshJob` does the work in steps, so that the same code runs both ways:

- modal (the panel's button, ``INVOKE_DEFAULT``): a timer calls :func:`tick`, which
  reads a few frames per tick, then polls the engine running on a worker thread;
  Esc cancels; the window manager's progress and the status bar show how far it is;
- blocking (``EXEC_DEFAULT``, scripts and tests): :meth:`RemeshJob.run_blocking`
  runs the same steps in the calling thread.

The scene's current frame is restored as soon as the frames are read; the source
object is only read. The result is made in one step at the end, so the operator's
undo step removes it whole.
"""

from __future__ import annotations

import importlib
import time

import bpy

from . import engine as eng
from .capture import CaptureError, FrameCapture
from .props import engine_settings, frame_list, reference_index
from .result import build_result

#: the job the modal operator runs (one at a time)
_running: RemeshJob | None = None

TERMINAL = ("done", "failed", "cancelled")


class JobError(Exception):
    """The job cannot start; the message is for the user."""


class RemeshJob:
    """Remesh the active object of ``context`` with the scene's aaquad settings."""

    def __init__(self, context):
        scene = context.scene
        settings = scene.aaquad
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            raise JobError("select a mesh object (aaquad remeshes the active object)")
        frames = frame_list(settings, scene)
        if not frames:
            raise JobError("the frame range is empty")
        try:
            ref = reference_index(settings, frames)
        except ValueError as exc:
            raise JobError(str(exc)) from None
        eng.prepare_numba()  # before numba is first imported
        missing = eng.missing_modules()
        if missing:
            raise JobError(
                "aaquad's engine needs " + ", ".join(missing) + " in Blender's Python: install the "
                "add-on zip built with its wheels (see aaquad's README, 'Blender add-on')"
            )
        core = eng.load_core()
        errors = importlib.import_module(core.__name__ + ".errors")
        try:
            self.params = eng.make_params(engine_settings(settings), ref)
        except errors.ParameterError as exc:
            raise JobError(str(exc)) from None
        self.notes: list[str] = []
        self.storage = settings.storage
        if self.storage == "PC2" and not bpy.data.filepath:
            self.storage = "SHAPE_KEYS"
            self.notes.append(
                "the .blend is not saved, so there is no folder for a point cache: "
                "the result is animated with shape keys"
            )
        self.frames = frames
        self.source_name = obj.name
        self.scene_name = scene.name
        cols = [c for c in obj.users_collection if isinstance(c, bpy.types.Collection)]
        self.collection_name = cols[0].name if cols and cols[0].name in bpy.data.collections else None
        self.frame0 = (scene.frame_current, scene.frame_subframe)
        self.capture = FrameCapture(obj, frames)
        self.engine: eng.EngineThread | None = None
        self.state = "read"
        self.message = ""
        self.result_name: str | None = None
        self.cache_path: str | None = None
        self.world_space = False
        self.started = time.perf_counter()

    # ------------------------------------------------------------------ steps
    def step(self, context, budget: float = 0.05, blocking: bool = False) -> str:
        """Do about ``budget`` seconds of work; returns the state ("read", "engine",
        or one of "done", "failed", "cancelled")."""
        try:
            if self.state == "read":
                t = time.perf_counter()
                self.capture.read_next(context)  # at least one frame per step
                while not self.capture.done and (blocking or time.perf_counter() - t < budget):
                    self.capture.read_next(context)
                if self.capture.done:
                    self._restore_frame(context)
                    self._start_engine(blocking)
            elif self.state == "engine" and self.engine.done:
                if self.engine.cancelled:
                    self.state, self.message = "cancelled", "cancelled"
                elif self.engine.error:
                    self.state, self.message = "failed", self.engine.error
                elif self.engine.result.Q.shape[0] == 0:
                    problems = self.engine.result.report.get("validity", {}).get("problems", [])
                    self.state = "failed"
                    self.message = (
                        "the engine made no quads"
                        + (f" ({'; '.join(problems)})" if problems else "")
                        + ": try another alpha or target quad count; nothing was created"
                    )
                else:
                    self._build(context)
        except CaptureError as exc:
            self._restore_frame(context)
            self.state, self.message = "failed", str(exc)
        except Exception as exc:
            self._restore_frame(context)
            import traceback

            traceback.print_exc()
            self.state, self.message = "failed", f"{type(exc).__name__}: {exc}"
        return self.state

    def run_blocking(self, context) -> str:
        while self.state not in TERMINAL:
            self.step(context, blocking=True)
        return self.state

    def cancel(self, context=None) -> None:
        """Stop: at once while reading frames, at the engine's next progress report
        while it runs (:meth:`step` then reports "cancelled")."""
        if self.state == "read":
            if context is not None:
                self._restore_frame(context)
            self.state, self.message = "cancelled", "cancelled"
        elif self.state == "engine" and self.engine is not None:
            self.engine.cancel()

    # ------------------------------------------------------------------ parts
    def _restore_frame(self, context) -> None:
        scene = bpy.data.scenes.get(self.scene_name)
        if scene is not None and (scene.frame_current, scene.frame_subframe) != self.frame0:
            scene.frame_set(self.frame0[0], subframe=self.frame0[1])

    def _start_engine(self, blocking: bool) -> None:
        V, F, self.matrix, self.world_space = self.capture.arrays()
        if self.world_space:
            self.notes.append(
                f'"{self.source_name}" moves as a whole over the frames: the result is built in '
                f"world space (identity transform)"
            )
        scene = bpy.data.scenes.get(self.scene_name)
        fps = scene.render.fps / scene.render.fps_base if scene is not None else 24.0
        self.engine = eng.EngineThread(
            V, F, self.params, source=self.source_name, fps=fps, frame_names=[f"frame {f}" for f in self.frames]
        )
        self.capture.positions.clear()  # the engine holds the frames now
        self.state = "engine"
        if blocking:
            self.engine.run_here()
        else:
            self.engine.start()

    def _build(self, context) -> None:
        res = self.engine.result
        scene = bpy.data.scenes.get(self.scene_name) or context.scene
        col = bpy.data.collections.get(self.collection_name) if self.collection_name else None
        if col is None or col.name not in {c.name for c in scene.collection.children_recursive}:
            col = scene.collection
        core = eng.load_core()
        caches = importlib.import_module(core.__name__ + ".io.caches")
        step = self.frames[1] - self.frames[0] if len(self.frames) > 1 else 1
        rep = res.report
        info = {
            "source": self.source_name,
            "frames": [self.frames[0], self.frames[-1], step],
            "reference_frame": self.frames[res.reference],
            "storage": self.storage,
            "world_space": self.world_space,
            "params": self.params.to_dict(),
            "quads": int(res.Q.shape[0]),
            "singular_vertices": int(res.singular.size),
            "valid": bool(rep.get("validity", {}).get("valid", True)),
            "problems": list(rep.get("validity", {}).get("problems", [])),
            "seconds": round(res.seconds, 3),
        }
        obj, path = build_result(
            scene, self.source_name, col, res, self.frames, self.matrix, self.storage, caches.write_pc2, info
        )
        self.result_name, self.cache_path = obj.name, path
        where = f"point cache {bpy.path.relpath(path)}" if path else "shape keys"
        self.message = (
            f'"{obj.name}": {res.Q.shape[0]} quads, {res.singular.size} singular vertices, '
            f"frames {self.frames[0]}-{self.frames[-1]}"
            + (f" step {step}" if step > 1 else "")
            + f", animated by {where} ({time.perf_counter() - self.started:.1f} s)"
        )
        self.notes.extend(res.warnings)
        if info["problems"]:
            self.notes.append("quad mesh: " + "; ".join(info["problems"]))
        self.state = "done"

    # ------------------------------------------------------------------ display
    def progress(self) -> float:
        if self.state == "read":
            return 0.1 * self.capture.fraction
        if self.state == "engine":
            return 0.1 + 0.85 * self.engine.overall()
        return 1.0

    def status(self) -> str:
        if self.state == "read":
            return f"aaquad: reading frame {len(self.capture.positions) + 1} of {len(self.frames)}"
        if self.state == "engine":
            stage = self.engine.stage
            if self.engine.token.cancelled:
                return "aaquad: cancelling..."
            return f"aaquad: {stage} {100 * self.engine.fraction:.0f}%"
        return f"aaquad: {self.message}"


# ----------------------------------------------------------------------------- modal driving


def running() -> RemeshJob | None:
    return _running


def _ui_update(context, job: RemeshJob | None) -> None:
    wm = context.window_manager
    try:
        if job is None:
            wm.progress_end()
        else:
            wm.progress_update(int(round(1000 * job.progress())))
    except Exception:
        pass
    ws = getattr(context, "workspace", None)
    if ws is not None:
        try:
            ws.status_text_set(None if job is None else job.status() + "  (Esc to cancel)")
        except Exception:
            pass
    screen = getattr(context, "screen", None)
    if screen is not None:
        for area in screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def start(context) -> RemeshJob:
    """Make the job the modal operator runs and make it the running one (JobError or
    CaptureError when it cannot start). The operator's invoke calls this, then
    :func:`tick` on every timer event; a script or a test may do the same."""
    global _running
    if _running is not None:
        raise JobError("aaquad is already remeshing")
    _running = RemeshJob(context)
    return _running


def tick(context, budget: float = 0.05) -> str:
    """One timer tick of the running job: a step of work and the progress display.
    Returns the job's state; on a terminal state the job is no longer running."""
    global _running
    job = _running
    if job is None:
        return "cancelled"
    state = job.step(context, budget=budget)
    if state in TERMINAL:
        _running = None
        _ui_update(context, None)
    else:
        _ui_update(context, job)
    return state


def cancel_running(context=None) -> None:
    if _running is not None:
        _running.cancel(context)


def _report_end(op, job: RemeshJob) -> set:
    for note in job.notes:
        op.report({"WARNING"}, note)
    if job.state == "done":
        op.report({"INFO"}, "aaquad: " + job.message)
        return {"FINISHED"}
    if job.state == "cancelled":
        op.report({"WARNING"}, "aaquad: cancelled, nothing was created")
        return {"CANCELLED"}
    op.report({"ERROR"}, "aaquad: " + job.message)
    return {"CANCELLED"}


class AAQUAD_OT_remesh(bpy.types.Operator):
    """Quad-remesh the active mesh object over the animation; the result is a new object"""

    bl_idname = "aaquad.remesh"
    bl_label = "Remesh with aaquad"
    bl_options = {"REGISTER", "UNDO"}

    _timer = None

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if _running is not None:
            cls.poll_message_set("aaquad is already remeshing")
            return False
        if obj is None or obj.type != "MESH" or context.mode != "OBJECT":
            cls.poll_message_set("select a mesh object in Object Mode")
            return False
        return True

    def _new_job(self, context) -> RemeshJob | None:
        try:
            return RemeshJob(context)
        except (JobError, CaptureError) as exc:
            self.report({"ERROR"}, f"aaquad: {exc}")
            return None

    def execute(self, context):
        job = self._new_job(context)
        if job is None:
            return {"CANCELLED"}
        job.run_blocking(context)
        return _report_end(self, job)

    def invoke(self, context, event):
        if bpy.app.background:  # no event loop to run a modal operator
            return self.execute(context)
        try:
            job = start(context)
        except (JobError, CaptureError) as exc:
            self.report({"ERROR"}, f"aaquad: {exc}")
            return {"CANCELLED"}
        self._job = job
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        _ui_update(context, job)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel(context)
            _ui_update(context, job)
            return {"RUNNING_MODAL"}
        if event.type != "TIMER" or event.timer is not self._timer:
            return {"PASS_THROUGH"}  # the viewport stays usable meanwhile
        if _running is job:
            tick(context)
        if job.state not in TERMINAL:
            return {"RUNNING_MODAL"}
        self._stop(context)
        return _report_end(self, job)

    def _stop(self, context) -> None:
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def cancel(self, context):
        """Blender ends the modal operator (a file is loaded, Blender quits)."""
        global _running
        job = getattr(self, "_job", None)
        if job is not None and job.state not in TERMINAL:
            job.cancel(context)
            if job.engine is not None:
                job.engine.join(5.0)
        if _running is job:
            _running = None
        self._stop(context)
        _ui_update(context, None)


class AAQUAD_OT_cancel(bpy.types.Operator):
    """Stop the running aaquad remesh (like Esc)"""

    bl_idname = "aaquad.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context):
        return _running is not None

    def execute(self, context):
        cancel_running(context)
        return {"FINISHED"}


classes = (AAQUAD_OT_remesh, AAQUAD_OT_cancel)


def register():
    for c in classes:
        bpy.utils.register_class(c)


def unregister():
    global _running
    if _running is not None:
        _running.cancel()
        _running = None
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
