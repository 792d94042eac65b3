"""The window's session as plain Python (no Qt): what is open, what is computed, what is shown.

:class:`Session` keeps the state of one window: the open sequence and its
:class:`~core.pipeline.Pipeline`, the parameters asked for, the frame, every stage's
result, the baseline, the per-frame evaluation, which layers are on, the quality
measure, the split view and the last failure. Its methods are the state's
transitions (open, set the parameters or the frame, a stage arrived, the run
finished or failed...); each announces itself on :attr:`Session.events`, to which
the window (or a test) connects plain callbacks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from core.analysis import AnalysisResult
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
from core.field import FieldResult
from core.geometry import carry
from core.io import MeshSequence
from core.param import ParamResult
from core.params import PipelineParams
from core.pipeline import Pipeline
from core.quads import QuadMesh

from . import scene

#: the pipeline's stages the window shows, in order
STAGES = ("analysis", "field", "param", "quads")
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
#: (key, title, shown at start) of every layer, in the order of the Layers dock
LAYERS = [
    ("mesh", "Input mesh", True),
    ("stretch", "Stretch map", False),
    ("field0", "Initial cross field (from the deformation)", False),
    ("field", "Smoothed cross field", True),
    ("sing", "Singularities", True),
    ("hard", "Hard-constraint faces", False),
    ("quads", "Quad mesh", True),
    ("quality", "Quad quality", False),
    ("baseline", "Baseline quad mesh (plain MIQ), red", False),
]
#: the quality measures, in the order of the Layers dock's choice
MEASURES = ("angle", "jacobian")


@dataclass(frozen=True)
class Results:
    """All four stages of one run, once every one of them is on screen."""

    analysis: AnalysisResult
    field: FieldResult
    param: ParamResult
    quads: QuadMesh

    @classmethod
    def from_stages(cls, stages: dict[str, Any]) -> Results | None:
        """The results of ``stages`` (stage -> value or None); None while one is missing."""
        if any(stages.get(k) is None for k in STAGES):
            return None
        return cls(*(stages[k] for k in STAGES))


@dataclass(frozen=True)
class BaselineResult:
    """Plain MIQ's quad mesh and the parameters (``key``) it was computed for."""

    key: Any
    quads: QuadMesh


def dropped_target(path: str) -> tuple[str, tuple]:
    """What a path dropped on the window opens: ``("project", (path,))`` or ``("sequence",
    (path, base))`` (a frame of a folder of frames: the folder; a point cache's base mesh:
    the cache with it)."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        return "project", (str(p),)
    if p.is_file() and p.suffix.lower() in (".obj", ".ply", ".off", ".stl"):
        base = p.with_suffix(".pc2") if p.with_suffix(".pc2").exists() else None
        if base is not None:
            return "sequence", (str(base), str(p))
        return "sequence", (str(p.parent),)
    return "sequence", (str(p),)


def baseline_key(params: PipelineParams) -> tuple:
    """The parameters plain MIQ depends on: a baseline for other ones is stale."""
    return (
        params.analysis.reference,
        params.field.anisotropy_threshold,
        params.field.boundary_alignment,
        params.param.target_quads,
    )


class Event:
    """Callbacks called, in the order connected, with what :meth:`emit` is given."""

    def __init__(self) -> None:
        self._callbacks: list[Callable] = []

    def connect(self, callback: Callable) -> Callable:
        self._callbacks.append(callback)
        return callback

    def disconnect(self, callback: Callable) -> None:
        self._callbacks.remove(callback)

    def emit(self, *args: Any) -> None:
        for cb in list(self._callbacks):
            cb(*args)


class SessionEvents:
    """The session's events (napari-style: ``session.events.frame.connect(cb)``).

    ``opened()``, ``params(params)``, ``frame(index)``, ``stage(name)`` (a stage shown
    ahead of the rest), ``finished()`` (all four stages), ``failed(stage, message)``,
    ``baseline()``, ``baseline_failed(message)``, ``evaluation()``,
    ``layer(key, on)``, ``measure(name)``, ``split(on)``.
    """

    NAMES = (
        "opened",
        "params",
        "frame",
        "stage",
        "finished",
        "failed",
        "baseline",
        "baseline_failed",
        "evaluation",
        "layer",
        "measure",
        "split",
    )

    def __init__(self) -> None:
        for name in self.NAMES:
            setattr(self, name, Event())


class Session:
    """One window's state and its transitions (no Qt: tests drive it directly)."""

    def __init__(self) -> None:
        self.events = SessionEvents()
        self.seq: MeshSequence | None = None
        self.source: dict = {}
        self.pipe: Pipeline | None = None
        self.params: PipelineParams | None = None  # the parameters asked for last
        self.frames: np.ndarray | None = None
        self.frame = 0
        self.layers: dict[str, bool] = {k: on for k, _, on in LAYERS}
        self.measure = "angle"
        self.split = False
        self.worst_on = False
        self.field_updates = 0  # fields shown ahead of their quads (partial results)
        self.last_error: str | None = None
        self.pick_point = None  # the last click: the point, its pane
        self.pick_pane: str | None = None
        self._reset()

    def _reset(self) -> None:
        self.stages: dict[str, Any] = dict.fromkeys(STAGES)
        self.results: Results | None = None  # once all four stages are on screen
        self.job_stage: str | None = None  # the last stage the running job handed over
        self.baseline: BaselineResult | None = None
        self.baseline_field: FieldResult | None = None
        self.baseline_error: str | None = None
        self.failure: dict | None = None  # the pipeline's last failure: stage, message
        self.quality_series: dict[str, dict] = {}
        self.evaluation: dict[str, dict[int, dict]] = {}
        self.field_auto = True  # the crosses turn off when the first quads arrive, unless the user chose
        # the current frame's poses and quality (update_pose)
        self.quad_positions: np.ndarray | None = None
        self._pose_of: tuple | None = None  # the sources of the figures below (_pose_key)
        self.baseline_positions: np.ndarray | None = None
        self.quality_values: dict[str, np.ndarray] = {}  # key -> per-quad values on the current frame
        self.quality_summary: dict[str, Any] = {}
        self.worst = np.zeros(0, int)
        self.pick_quad: tuple[str, int] | None = None

    # ------------------------------------------------------------------ opening, parameters, frame
    def open(self, seq: MeshSequence, params: PipelineParams, source: dict, frames=None) -> None:
        """Another sequence: every result of the previous one is dropped."""
        params = replace(params, analysis=params.analysis.replace(keep_frame_stretch=True))
        self.seq, self.source, self.params = seq, source, params
        self.pipe = Pipeline(seq, params)
        self.frames = frames if frames is not None else seq.load_all()
        self.frame = 0
        self._reset()
        self.events.opened.emit()

    @property
    def reference(self) -> np.ndarray:
        """The reference pose (the one the field is defined on)."""
        return self.frames[self.pipe.params.analysis.reference]

    def set_params(self, params: PipelineParams) -> None:
        """The parameters to compute (the job has not started yet)."""
        self.params = params
        self.job_stage = None
        self.events.params.emit(params)

    def pipeline_job(self, params: PipelineParams) -> Callable:
        """The job running the stages ``params`` need (cached ones are reused), handing each
        stage over (``progress.partial((stage, value))``) as soon as it is computed."""
        pipe = self.pipe

        def job(progress):
            an = pipe.analysis(params, progress)
            progress.partial(("analysis", an))
            field = pipe.field(params, progress)
            progress.partial(("field", field))
            pr = pipe.parametrization(params, progress)
            # the field shown is the one the quads came from (without its hard
            # constraints where they defeated the map)
            used = pipe.field_used(params, progress)
            if used is not field:
                field = used
                progress.partial(("field", field))
            progress.partial(("param", pr))
            qm = pipe.run(params, progress)
            return params, an, field, pr, qm

        return job

    def set_frame(self, index: int) -> None:
        self.frame = int(index)
        if self.pick_quad is None:
            self.pick_point = None
        self.events.frame.emit(self.frame)

    def set_layer(self, key: str, on: bool, by_user: bool = True) -> None:
        """A layer on or off; the user's choice of the cross field is kept from then on."""
        if key == "field" and by_user:
            self.field_auto = False
        self.layers[key] = bool(on)
        self.events.layer.emit(key, bool(on))

    def set_measure(self, measure: str) -> None:
        self.measure = measure
        self.events.measure.emit(measure)

    def set_split(self, on: bool) -> None:
        self.split = bool(on)
        self.events.split.emit(self.split)

    def wants_baseline(self) -> bool:
        return self.layers["baseline"] or self.split

    # ------------------------------------------------------------------ pipeline results
    def _set_stage(self, stage: str, value) -> bool:
        if self.stages.get(stage) is value:
            return False
        self.stages[stage] = value
        self.results = Results.from_stages(self.stages)
        return True

    def stage_arrived(self, stage: str, value) -> bool:
        """One stage computed ahead of the rest; False when it is the one shown already."""
        self.job_stage = stage
        if not self._set_stage(stage, value):
            return False
        if stage == "field":
            self.field_updates += 1  # the new field, the previous quads until they come
        self.events.stage.emit(stage)
        return True

    def run_finished(self, params: PipelineParams, an, field, pr, qm) -> None:
        """All four stages of ``params``: a baseline for other parameters and our curves are stale."""
        self.pipe.set_params(params)
        self.job_stage = "quads"
        for stage, value in zip(STAGES, (an, field, pr, qm)):
            self._set_stage(stage, value)
        self.failure = None
        if self.baseline is not None and self.baseline.key != baseline_key(params):
            self.baseline = self.baseline_field = None
            self.quality_series.pop("baseline", None)
            self.evaluation.pop("baseline", None)
        self.quality_series.pop("ours", None)
        self.evaluation.pop("ours", None)
        self.events.finished.emit()

    def run_failed(self, message: str) -> str:
        """The stage after the last one handed over failed: it and the later ones are dropped
        (they came from other parameters), the earlier ones kept. Returns the failed stage."""
        order = list(STAGES)
        failed = (
            order[order.index(self.job_stage) + 1]
            if self.job_stage in order[:-1]
            else ("analysis" if self.job_stage is None else "quads")
        )
        for stage in order[order.index(failed) :]:
            self._set_stage(stage, None)
        self.last_error = message
        self.failure = {"stage": failed, "message": message}
        self.events.failed.emit(failed, message)
        return failed

    def failure_text(self) -> tuple[str, str]:
        """The failure's title and text: what failed, what to try, what was kept."""
        failed, message = self.failure["stage"], self.failure["message"]
        order = list(STAGES)
        shown = [STAGE_SHOWN[s] for s in order[: order.index(failed)] if STAGE_SHOWN.get(s)]
        text = message.splitlines()[0] + "\n\nTry: " + FAILURE_HINTS[failed]
        if shown:
            text += "\n\nKept from this run: " + ", ".join(shown) + "."
        return f"The {STAGE_TITLES[failed]} failed", text

    def info_lines(self) -> list[str]:
        """What the run found, as lines of HTML for the Inspect dock."""
        s = self.stages
        lines = [f"<b>{self.seq.n_frames} frames, {self.seq.n_faces} faces</b>"]
        if self.seq.repair:  # connectivity defects fixed on reading (core.io.repair)
            lines.append(f"<span style='color:#a60'>repaired on reading: {self.seq.repair}</span>")
        field, pr, qm = s["field"], s["param"], s["quads"]
        if field is not None:
            lines.append(f"{field.n_singularities} singularities, {field.constrained_faces.size} hard-constraint faces")
        if qm is not None and pr is not None:
            r = qm.report
            lines.append(
                f"{r['quads']} quads, {r['irregular_vertices']} irregular vertices, "
                f"{pr.report.flipped} folded UV triangles, {r['squares_missing']} squares not extracted"
            )
            unf = r.get("unfold") or {}
            if unf.get("bent_before"):
                left = unf["bent_before"] if unf.get("reverted_because") else unf["bent_after"]
                lines.append(f"{unf['bent_before']} quads bent over on some frame, {left} left bent")
            if r.get("stumps_grown"):
                lines.append(f"tubes of quads grown down {r['stumps_grown']} thin part(s)")
            cover = r.get("tips_for_coverage") or {}
            if cover.get("snapped"):
                lines.append(f"{cover['snapped']} quad vertices put on tips to cover the input")
            released = int(pr.timings.get("integers released", 0))
            if released:
                lines.append(f"{released} rounded integers contradicted the seams: left to them")
            if r.get("hard_constraints_released"):
                lines.append(
                    "<span style='color:#a60'>quads from the field without hard constraints: with them, "
                    f"{r['hard_constraints_released']}</span>"
                )
            if r.get("grid_too_small"):
                lines.append(
                    f"<span style='color:#a60'>the grid at the target is too small for the field: "
                    f"{r['grid_too_small']}</span>"
                )
            if r.get("map_budget_spent"):
                lines.append(
                    f"<span style='color:#a60'>the search stopped at {r['maps_made']} maps, the most a run makes: "
                    "the quads are its last resort's</span>"
                )
        if self.failure is not None:
            lines.append(f"<span style='color:#b00'>{STAGE_TITLES[self.failure['stage']]} failed</span>")
        return lines

    # ------------------------------------------------------------------ baseline
    def baseline_job(self) -> Callable:
        """The job computing plain MIQ on the reference pose at our quad count."""
        params, seq = self.pipe.params, self.seq
        n_ours = self.stages["quads"].Q.shape[0]
        key = baseline_key(params)
        self.baseline_error = None

        def job(progress):
            field, _, qm = baseline_quads(seq, params, params.param.target_quads, progress, match=n_ours)
            return key, field, qm

        return job

    def baseline_arrived(self, key, field: FieldResult, qm: QuadMesh) -> None:
        self.baseline = BaselineResult(key, qm)
        self.baseline_field = field
        self.events.baseline.emit()

    def baseline_failed(self, message: str) -> None:
        self.baseline_error = message
        self.events.baseline_failed.emit(message)

    def mesh(self, key: str) -> QuadMesh | None:
        """Our quads (``"ours"``) or the baseline's."""
        return self.stages["quads"] if key == "ours" else (self.baseline.quads if self.baseline else None)

    # ------------------------------------------------------------------ evaluation
    def eval_meshes(self) -> dict:
        meshes = {}
        if self.stages["quads"] is not None:
            meshes["ours"] = self.stages["quads"]
        if self.baseline is not None:
            meshes["baseline"] = self.baseline.quads
        return meshes

    def evaluation_job(self, samples: int = 5000, again: bool = False) -> Callable | None:
        """The job evaluating what is not evaluated yet (every frame with ``again``); None
        when there is nothing to evaluate or nothing left to."""
        meshes = self.eval_meshes()
        if not meshes:
            return None
        if again:
            self.quality_series, self.evaluation = {}, {}
        seq, frames, F = self.seq, self.frames, self.seq.faces
        n = seq.n_frames
        todo_q = [k for k in meshes if k not in self.quality_series]
        todo_h = {k: [i for i in range(n) if i not in self.evaluation.get(k, {})] for k in meshes}
        if not todo_q and not any(todo_h.values()):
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

        return job

    def evaluation_arrived(self, kind: str, key: str, qm: QuadMesh, value) -> bool:
        """A mesh's quality series or one frame's figures; False for a stale mesh's."""
        if qm is not self.mesh(key):
            return False
        if kind == "quality":
            self.quality_series[key] = value
        else:
            self.evaluation.setdefault(key, {})[value["frame"]] = value
        self.events.evaluation.emit()
        return True

    def series(self) -> dict[str, list]:
        return {k: list(v.values()) for k, v in self.evaluation.items()}

    def worst_frame(self) -> int | None:
        """The frame with the largest mean corner-angle deviation of our quads."""
        qm = self.stages["quads"]
        if qm is None:
            return None
        if "ours" not in self.quality_series:  # the evaluation has not got there yet: a second's work
            self.quality_series["ours"] = frame_series(self.frames, self.seq.faces, qm.Q, qm.face, qm.bary)
        return worst_frame(self.quality_series["ours"], "angle", "mean")

    # ------------------------------------------------------------------ the current frame
    def update_pose(self) -> None:
        """The quads carried onto the current frame, their quality and (when asked for) the worst."""
        V, F = self.frames[self.frame], self.seq.faces
        qm, measure = self.stages["quads"], self.measure
        baseline = self.baseline.quads if self.baseline is not None else None
        P = Pb = None
        self.quality_values, self.quality_summary = {}, {}
        if qm is not None:
            P = carry(V, F, qm.face, qm.bary)
            self.quality_values["ours"] = quad_quality(P, qm.Q, measure)
            self.quality_summary["ours"] = summarize_quality(self.quality_values["ours"], measure)
            if self.worst_on:
                k = max(5, min(50, int(np.ceil(0.01 * qm.Q.shape[0]))))
                self.worst = worst_quads(self.quality_values["ours"], measure, k)
            else:
                self.worst = np.zeros(0, int)
        if baseline is not None and (self.split or self.layers["baseline"]):
            Pb = carry(V, F, baseline.face, baseline.bary)
            self.quality_values["baseline"] = quad_quality(Pb, baseline.Q, measure)
            self.quality_summary["baseline"] = summarize_quality(self.quality_values["baseline"], measure)
        self.quad_positions = P
        self.baseline_positions = Pb
        self._pose_of = self._pose_key()

    def _pose_key(self) -> tuple:
        # what update_pose's figures were computed from: a stage arriving between a redraw and a
        # deferred reader (the histograms' timer) makes them stale
        bq = self.baseline.quads if self.baseline is not None else None
        return (self.stages["quads"], bq, self.frame, self.measure, self.worst_on, self.wants_baseline())

    def _fresh_pose(self) -> None:
        key = self._pose_key()
        old = self._pose_of
        if old is None or key[0] is not old[0] or key[1] is not old[1] or key[2:] != old[2:]:
            self.update_pose()

    def positions(self, key: str) -> np.ndarray | None:
        self._fresh_pose()
        return self.quad_positions if key == "ours" else self.baseline_positions

    def quality_text(self) -> str:
        """The status bar's figures: each mesh's mean and worst on this frame."""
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

    # ------------------------------------------------------------------ picking
    def pick(self, o, d, pane: str, pixels_to: Callable, near: float) -> tuple[dict, list[str] | None]:
        """What the ray ``o + t d`` meets on the current frame in ``pane``: the quad (its
        corner angles), the input face, a singularity nearer than ``near`` pixels
        (``pixels_to(points)``: their distances to the click). Returns the figures and
        their lines of HTML (None: nothing under the cursor); the pick is kept."""
        key = "baseline" if pane == "right" else "ours"
        an, field = self.stages["analysis"], self.stages["field"]
        qm, P = self.mesh(key), self.positions(key)
        V, F = self.frames[self.frame], self.seq.faces
        f, hit = scene.pick_face(V, F, o, d)
        info: dict = {"face": f, "pane": pane}
        lines = []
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
                self.pick_quad = (key, q)
                if f < 0:
                    hit = qhit
        if f < 0 and "quad" not in info:
            self.pick_quad = None
            return {"face": -1, "pane": pane}, None
        if "quad" not in info:
            self.pick_quad = None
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
            d = field.direction[f]  # the first arm, in the reference basis (the solver's angle may be a metric one)
            info["theta_deg"] = float(np.degrees(np.arctan2(d @ an.basis.y[f], d @ an.basis.x[f])))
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
            dist = pixels_to(V[sv])
            j = int(np.argmin(dist))
            if dist[j] < near:
                idx = int(fld.singular_index[j])
                info["singularity"] = {"vertex": int(sv[j]), "index": idx}
                val = "valence 3" if idx == 1 else "valence 5" if idx == -1 else f"{idx}/4 turn"
                lines.append(f"<b>singularity</b> at vertex {int(sv[j])}: index {idx:+d}/4 ({val})")
        self.pick_point, self.pick_pane = hit, pane
        return info, lines

    def worst_lines(self) -> list[str]:
        """The worst quads of the frame (update_pose with worst_on), as lines of HTML."""
        self._fresh_pose()
        qm, P, worst = self.stages["quads"], self.quad_positions, self.worst
        vals = self.quality_values["ours"]
        unit = "°" if self.measure == "angle" else ""
        lines = [f"<b>the {worst.size} worst quads on frame {self.frame}</b> (outlined in cyan)"]
        for q in worst[:6]:
            ang = corner_angles(P, qm.Q[q : q + 1])[0]
            lines.append(f"quad {int(q)}: {vals[q]:.2f}{unit}; corners " + ", ".join(f"{a:.0f}°" for a in ang))
        return lines

    def histograms(self, bins) -> dict[str, np.ndarray]:
        """The current frame's histograms of corner angles, ours and the baseline's."""
        self._fresh_pose()
        hist = {}
        if self.quad_positions is not None and self.stages["quads"] is not None:
            hist["ours"] = corner_angle_histogram(self.quad_positions, self.stages["quads"].Q, bins)[0]
        if self.baseline is not None:
            Pb = self.baseline_positions
            if Pb is None:
                bq = self.baseline.quads
                Pb = carry(self.frames[self.frame], self.seq.faces, bq.face, bq.bary)
            hist["baseline"] = corner_angle_histogram(Pb, self.baseline.quads.Q, bins)[0]
        return hist
