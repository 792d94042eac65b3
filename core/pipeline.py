"""The pipeline: every stage of the method, each result cached by its inputs.

    sequence -> analysis -> (connection, curvature) -> field -> parametrization
             -> quads -> frames of the quad mesh

Each stage's result is kept with the key of the parameters it was computed from
(its own and its inputs'); asking again with the same parameters returns the cached
result, so changing alpha re-runs the field onward only, and showing another frame
re-runs nothing. Every stage reports progress and can be cancelled through the
:class:`~core.progress.Progress` it is given.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from .analysis import AnalysisResult, CurvatureResult, analyze_sequence, curvature_over_poses
from .errors import InputWarning
from .field import FaceConnection, FieldResult, face_connection, smooth_field
from .field.metric import mean_metric, metric_connection
from .geometry import SEPARATION, TangentBasis, carry, separate_degenerate, tangent_basis
from .io import MeshSequence
from .layout import sizing_density
from .param import ParamResult
from .params import PipelineParams
from .progress import Progress, as_progress
from .quads import QuadMesh, map_and_quads, optimize_quad_mesh
from .quads.fill import COVERAGE_FRAMES, quads_asked
from .quads.optimize import sample_frames

__all__ = ["Pipeline", "PipelineParams"]


#: the field's hard constraints are released before any map where its singular
#: vertices outnumber this many per quad asked, and this many times those of the
#: field without them (an elephant at 484 quads with 987 of them, 161 without:
#: 16 maps in 13 minutes before they were released)
CROWDED_SINGULARITIES_PER_QUAD = 0.25
CROWDED_OVER_SOFT = 2.0


class Pipeline:
    """Runs and caches the stages for one sequence.

    Parameters
    ----------
    seq : MeshSequence
    params : PipelineParams, optional

    Attributes
    ----------
    runs : dict
        How many times each stage was computed (not served from the cache).
    timings : dict
        Seconds of the last computation of each stage.
    """

    STAGES = ("analysis", "connection", "metric", "curvature", "field", "param", "extraction", "quads")

    def __init__(self, seq: MeshSequence, params: PipelineParams | None = None):
        self.seq = seq
        self.params = params or PipelineParams()
        self._cache: dict[str, tuple[object, object]] = {}
        self._lock = threading.RLock()
        self.runs = {s: 0 for s in self.STAGES}
        self.timings: dict[str, float] = {}
        # the field without hard constraints whose quads the last map kept, by its param key
        self._released: tuple[Any, FieldResult] | None = None

    # ------------------------------------------------------------------ keys
    def _keys(self, p: PipelineParams) -> dict:
        a = p.analysis
        f = p.field
        field_curv = f.curvature_weight > 0 or f.hard_constraints
        k_an = ("analysis", a)
        k_conn = ("connection", a.reference)
        k_metric = ("metric", a.reference, a.s_min, a.s_max, f.metric_mean) if f.animation_metric else None
        k_cur = ("curvature", a.reference, f.curvature_frames) if field_curv or p.param.sizing > 0 else None
        k_field = ("field", k_an, k_conn, k_cur if field_curv else None, f)
        # the sizing field reads the curvature and the analysis' stretch
        k_param = ("param", k_field, p.param, (k_an, k_cur) if p.param.sizing > 0 else None)
        k_ext = ("extraction", k_param)
        return {
            "analysis": k_an,
            "connection": k_conn,
            "metric": k_metric,
            "curvature": k_cur,
            "field": k_field,
            "param": k_param,
            "extraction": k_ext,
            "quads": ("quads", k_ext, p.quads),
        }

    def _get(self, stage: str, key: Any, compute: Callable[[], Any]) -> Any:
        with self._lock:
            hit = self._cache.get(stage)
            if hit is not None and hit[0] == key:
                return hit[1]
        t = time.perf_counter()
        value = compute()
        with self._lock:
            self._cache[stage] = (key, value)
            self.runs[stage] += 1
            self.timings[stage] = time.perf_counter() - t
        return value

    def cached(self, stage: str, params: PipelineParams | None = None) -> bool:
        """Whether ``stage`` is cached for ``params`` (default: the current ones)."""
        key = self._keys(params or self.params)[stage]
        hit = self._cache.get(stage)
        return hit is not None and hit[0] == key

    # ------------------------------------------------------------------ stages
    def analysis(self, params: PipelineParams | None = None, progress: Progress | None = None) -> AnalysisResult:
        p = params or self.params
        return self._get(
            "analysis", self._keys(p)["analysis"], lambda: analyze_sequence(self.seq, p.analysis, as_progress(progress))
        )

    def connection(self, params: PipelineParams | None = None, progress: Progress | None = None) -> FaceConnection:
        p = params or self.params
        an = self.analysis(p, progress)
        return self._get("connection", self._keys(p)["connection"], lambda: self._connection(p, an))

    def _connection(self, p: PipelineParams, an: AnalysisResult) -> FaceConnection:
        """The reference frame's connection, on its geometry with the ends of zero-length
        edges moved apart and the flat faces' middle vertices lifted off their opposite
        edges a little (:func:`~core.geometry.separate_degenerate`; the faces at them
        get bases of their own: the analysis gives degenerate faces no weight)."""
        F = self.seq.faces
        V, separated, lifted = separate_degenerate(self.seq.frame(p.analysis.reference), F)
        moved = np.union1d(separated, lifted)
        basis = an.basis
        if moved.size:
            at = np.asarray(np.isin(F, moved).any(axis=1))[:, None]
            own = tangent_basis(V, F)
            basis = TangentBasis(
                x=np.where(at, own.x, basis.x), y=np.where(at, own.y, basis.y), n=np.where(at, own.n, basis.n)
            )
            said = []
            if separated.size:
                said.append(f"{separated.size} vertex(es) at the end of a zero-length edge moved apart")
            if lifted.size:
                said.append(f"{lifted.size} vertex(es) lying on a flat face's opposite edge lifted off it")
            warnings.warn(
                f"{self.seq.source}, frame {p.analysis.reference}: {' and '.join(said)}, by {SEPARATION:g} of "
                "the edges there, for the field and the map",
                InputWarning,
                stacklevel=2,
            )
        return face_connection(V, F, basis)

    def field_connection(
        self, params: PipelineParams | None = None, progress: Progress | None = None
    ) -> FaceConnection:
        """The connection the field and the map are computed on: the reference mesh's, or
        with ``field.animation_metric`` the animation's averaged metric on it."""
        p = params or self.params
        conn = self.connection(p, progress)
        if not p.field.animation_metric:
            return conn

        def compute() -> FaceConnection:
            frames = (V for _, V in self.seq.iter_frames(progress=as_progress(progress)))
            s_range = (p.analysis.s_min, p.analysis.s_max)
            M = mean_metric(frames, conn.F, conn.basis, conn.V, s_range, as_progress(progress), p.field.metric_mean)
            return metric_connection(conn, M)

        return self._get("metric", self._keys(p)["metric"], compute)

    def curvature(
        self, params: PipelineParams | None = None, progress: Progress | None = None
    ) -> CurvatureResult | None:
        p = params or self.params
        key = self._keys(p)["curvature"]
        if key is None:
            return None
        return self._get(
            "curvature",
            key,
            lambda: curvature_over_poses(
                self.seq, p.analysis.reference, p.field.curvature_frames, progress=as_progress(progress)
            ),
        )

    def field(self, params: PipelineParams | None = None, progress: Progress | None = None) -> FieldResult:
        p = params or self.params
        an = self.analysis(p, progress)
        conn, cur = self._metric_and_curvature(p, progress)
        return self._get(
            "field", self._keys(p)["field"], lambda: smooth_field(conn, an, p.field, cur, as_progress(progress))
        )

    def _metric_and_curvature(
        self, p: PipelineParams, progress: Progress | None
    ) -> tuple[FaceConnection, CurvatureResult | None]:
        """:meth:`field_connection` and :meth:`curvature`, side by side on two threads
        when neither is cached: each streams the frames through its own array work,
        much of which runs without the GIL. The curvature's thread reports no progress
        (the metric's does) but is cancelled with it."""
        both = (
            p.field.animation_metric
            and self._keys(p)["curvature"] is not None
            and not self.cached("metric", p)
            and not self.cached("curvature", p)
        )
        if not both:
            return self.field_connection(p, progress), self.curvature(p, progress)
        quiet = Progress(token=as_progress(progress).token)
        with ThreadPoolExecutor(1, thread_name_prefix="aaquad-curvature") as pool:
            pending = pool.submit(self.curvature, p, quiet)
            try:
                conn = self.field_connection(p, progress)
            except BaseException:
                pending.cancel()
                raise
            return conn, pending.result()

    def parametrization(self, params: PipelineParams | None = None, progress: Progress | None = None) -> ParamResult:
        return self._map_and_quads(params, progress)[0]

    def _map_and_quads(
        self, params: PipelineParams | None = None, progress: Progress | None = None
    ) -> tuple[ParamResult, QuadMesh]:
        """The map and its quad mesh, made together: the map is made finer when its
        quads are not valid (:func:`~core.quads.fill.map_and_quads`)."""
        p = params or self.params
        fr = self.field(p, progress)  # first: it computes the metric beside the curvature
        conn = self.field_connection(p, progress)
        return self._get("param", self._keys(p)["param"], lambda: self._made(p, fr, conn, progress))

    def _made(
        self, p: PipelineParams, fr: FieldResult, conn: FaceConnection, progress: Progress | None
    ) -> tuple[ParamResult, QuadMesh]:
        """:func:`~core.quads.fill.map_and_quads` on the field ``fr``, with, where the
        field has curvature hard constraints, the same search on the field without them
        as its alternative (tried where the quads at the target are not valid, before
        finer maps and the triangle fallback; ``report["hard_constraints_released"]``
        tells why). Constraints taken from the curvature of every pose can contradict
        each other on a coarse grid (a cow at 1,500 quads with a third of its faces
        constrained got the triangle fallback's 11,800 quads), and they are a
        preference, not part of the input. Where the constrained field has far more
        singular vertices than the grid can hold (:meth:`_crowded_singularities`), the
        field without them is used from the start."""

        def made_with(f: FieldResult, alternative=None, max_maps: int | None = None) -> tuple[ParamResult, QuadMesh]:
            return map_and_quads(
                conn,
                f.theta,
                f.period_jumps,
                f.singular_vertices,
                p.param,
                as_progress(progress),
                hard_faces=f.constrained_faces,
                hard_angle=f.constrained_angle,
                density=self.density(p, progress),
                frames=lambda: self._tip_frames(p),
                alternative=alternative,
                max_maps=max_maps,
            )

        soft: list[FieldResult] = []

        def soft_field() -> FieldResult:
            if not soft:
                fp = p.field.replace(hard_constraints=False)
                cur = self.curvature(p, progress) if fp.curvature_weight > 0 else None
                soft.append(smooth_field(conn, self.analysis(p, progress), fp, cur, as_progress(progress)))
            return soft[0]

        def without_constraints(because: str, max_maps: int | None = None) -> tuple[ParamResult, QuadMesh]:
            pr2, qm2 = made_with(soft_field(), max_maps=max_maps)
            return pr2, replace(qm2, report=dict(qm2.report, hard_constraints_released=because))

        hard = p.field.hard_constraints and bool((fr.constraint_source == 2).any())
        crowded = hard and self._crowded_singularities(p, fr, conn, soft_field)
        if crowded:
            # a map with them folds over most of the surface and costs minutes (the
            # rounding's dense Schur complement has a row per integer variable: 290 s
            # for elephant-poses' 987 singular vertices): not tried
            made = without_constraints(crowded)
        else:
            made = made_with(fr, without_constraints if hard else None)
        if made[1].report.get("hard_constraints_released"):
            with self._lock:
                self._released = (self._keys(p)["param"], soft[0])
        return made

    @staticmethod
    def _crowded_singularities(p: PipelineParams, fr: FieldResult, conn: FaceConnection, soft_field) -> str:
        """Why the hard constraints' field has too many singularities for the grid
        asked (more than ``CROWDED_SINGULARITIES_PER_QUAD`` per quad and
        ``CROWDED_OVER_SOFT`` times the field's without them), else ''."""
        pp = p.param
        quads = quads_asked(conn, pp)
        n_hard = int(fr.singular_vertices.size)
        if n_hard <= CROWDED_SINGULARITIES_PER_QUAD * quads:
            return ""
        n_soft = int(soft_field().singular_vertices.size)
        if n_hard <= CROWDED_OVER_SOFT * n_soft:
            return ""
        return f"{n_hard} singular vertices for {quads:.0f} quads ({n_soft} without them): not tried"

    def field_used(self, params: PipelineParams | None = None, progress: Progress | None = None) -> FieldResult:
        """The field the map and quads of ``params`` were made from: :meth:`field`, or
        the field without hard constraints where the map released them
        (``report["hard_constraints_released"]``). Makes the map when not cached."""
        p = params or self.params
        self._map_and_quads(p, progress)
        key = self._keys(p)["param"]
        with self._lock:
            released = self._released
        if released is not None and released[0] == key:
            return released[1]
        return self.field(p, progress)

    def _tip_frames(self, p: PipelineParams) -> np.ndarray:
        """The frames the map's quads measure tips on (the reference first): a fixed
        sample, so that the map depends on no optimisation parameter."""
        ref = p.analysis.reference
        idx = [ref] + [int(i) for i in sample_frames(self.seq.n_frames, COVERAGE_FRAMES, ref) if i != ref]
        return np.stack([self.seq.frame(i) for i in idx])

    def density(self, params: PipelineParams | None = None, progress: Progress | None = None) -> np.ndarray | None:
        """The sizing field (m,) of ``params.param.sizing`` (None when it is 0: uniform quads)."""
        p = params or self.params
        if p.param.sizing <= 0:
            return None
        cur = self.curvature(p, progress)
        an = self.analysis(p, progress)
        conn = self.connection(p, progress)
        assert cur is not None  # the curvature key is set whenever sizing is
        return sizing_density(conn.V, conn.F, cur.bending_max, an.stretch, p.param.sizing, cur.k_ref)

    def extraction(self, params: PipelineParams | None = None, progress: Progress | None = None) -> QuadMesh:
        """The quad mesh of the integer-grid map, holes closed (before optimisation)."""
        p = params or self.params
        made = self._map_and_quads(p, progress)
        return self._get("extraction", self._keys(p)["extraction"], lambda: made[1])

    def quads(self, params: PipelineParams | None = None, progress: Progress | None = None) -> QuadMesh:
        """The final quad mesh: extracted, then optimised over the animation."""
        p = params or self.params
        qm = self.extraction(p, progress)
        if not (p.quads.snap_tips or p.quads.unfold) and (not p.quads.optimize or p.quads.iterations == 0):
            return qm
        conn = self.connection(p, progress)
        pr = self.parametrization(p, progress)
        return self._get(
            "quads",
            self._keys(p)["quads"],
            lambda: optimize_quad_mesh(
                self.seq, conn, qm, 1.0 / pr.h, p.quads, p.analysis.reference, as_progress(progress)
            ),
        )

    def run(self, params: PipelineParams | None = None, progress: Progress | None = None) -> QuadMesh:
        """Every stage up to the quad mesh; returns it."""
        return self.quads(params, progress)

    # ------------------------------------------------------------------ frames
    def quad_frame(self, i: int, params: PipelineParams | None = None) -> np.ndarray:
        """Quad vertex positions (q, 3) on frame ``i`` (no stage re-runs)."""
        qm = self.quads(params)
        return carry(self.seq.frame(i), self.seq.faces, qm.face, qm.bary)

    def set_params(self, params: PipelineParams) -> None:
        self.params = params
