"""The add-on's side of the engine: no Blender API here, numpy arrays in and out.

:func:`load_core` finds aaquad's engine (``core``): the copy the build vendors into
the add-on (``aaquad_blender/core``), else a ``core`` package on ``sys.path`` (a
development checkout). :func:`compute` runs the whole pipeline on captured frames and
derives what the result object carries: the quad mesh on every frame, its singular
vertices and the per-quad corner-angle deviation. :class:`EngineThread` runs
:func:`compute` on a worker thread with the engine's progress and cancellation.
"""

from __future__ import annotations

import importlib
import os
import sys
import threading
import time
import traceback
import warnings
from dataclasses import dataclass, field

import numpy as np

#: the engine's progress stages in pipeline order, with their share of the run's time
STAGE_WEIGHTS = (
    ("reading frames", 0.0),
    ("local analysis", 0.25),
    ("curvature", 0.1),
    ("field", 0.15),
    ("parametrization", 0.35),
    ("quad optimisation", 0.1),
    ("frames", 0.05),
)

#: what the engine imports besides numpy (module name, distribution to install)
ENGINE_MODULES = (("scipy", "scipy"), ("numba", "numba"), ("igl", "libigl"))


def load_core():
    """The ``core`` package: the vendored copy if the build put one in, else ``core``."""
    import importlib.util

    if importlib.util.find_spec(__package__ + ".core") is not None:
        return importlib.import_module(__package__ + ".core")
    return importlib.import_module("core")


def missing_modules() -> list[str]:
    """Distributions the engine needs that this Python cannot import."""
    out = []
    for mod, dist in (("numpy", "numpy"),) + ENGINE_MODULES:
        try:
            importlib.import_module(mod)
        except Exception:  # ImportError, or a binary built for another numpy
            out.append(dist)
    return out


def prepare_numba() -> None:
    """numba's settings for running inside Blender, before numba is first imported:
    compiled kernels cached in the user's cache folder (the add-on's own folder may
    not be writable), as the standalone bundle does."""
    if "numba" in sys.modules:  # too late: numba read its settings when it was imported
        return
    cache = os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "aaquad", "numba"
    )
    os.environ.setdefault("NUMBA_CACHE_DIR", cache)


# ----------------------------------------------------------------------------- geometry


def fan_triangles(loop_totals: np.ndarray, loop_verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygons given as Blender stores them (loop counts, loop vertices).

    The same triangulation as the engine's readers (core.io.meshio.triangulate_polygons):
    polygon (v0, v1, ..., vk) becomes (v0, vj, vj+1), j = 1..k-2.

    Returns
    -------
    F : (m, 3) int64
    face_map : (m,) int64
        The polygon of each triangle.
    """
    totals = np.asarray(loop_totals, dtype=np.int64)
    verts = np.asarray(loop_verts, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(totals)[:-1]]) if totals.size else np.zeros(0, np.int64)
    n_tri = np.maximum(totals - 2, 0)
    poly = np.repeat(np.arange(totals.size, dtype=np.int64), n_tri)
    # j-th triangle of its polygon, j = 1..k-2
    first = np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    j = np.arange(poly.size, dtype=np.int64) - first + 1
    s = starts[poly]
    F = np.stack([verts[s], verts[s + j], verts[s + j + 1]], axis=1)
    return F, poly


def quad_valence(Q: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Edges at each quad vertex (q,) and whether it lies on the boundary (q,) bool."""
    Q = np.asarray(Q, dtype=np.int64)
    if Q.size == 0:
        return np.zeros(n_vertices, np.int64), np.zeros(n_vertices, bool)
    he = np.stack([Q, np.roll(Q, -1, axis=1)], 2).reshape(-1, 2)
    lo, hi = np.minimum(he[:, 0], he[:, 1]), np.maximum(he[:, 0], he[:, 1])
    key = lo * n_vertices + hi
    uniq, cnt = np.unique(key, return_counts=True)
    a, b = uniq // n_vertices, uniq % n_vertices
    valence = np.bincount(np.concatenate([a, b]), minlength=n_vertices)
    boundary = np.zeros(n_vertices, bool)
    boundary[a[cnt == 1]] = True
    boundary[b[cnt == 1]] = True
    return valence, boundary


def singular_vertices(Q: np.ndarray, n_vertices: int) -> np.ndarray:
    """Irregular quad vertices (s,): interior ones whose valence is not 4, boundary
    ones whose valence is not 3 (corners of the boundary, valence 2 or 4+)."""
    valence, boundary = quad_valence(Q, n_vertices)
    used = np.zeros(n_vertices, bool)
    used[np.asarray(Q, dtype=np.int64).reshape(-1)] = True
    irregular = np.where(boundary, valence != 3, valence != 4) & used
    return np.nonzero(irregular)[0].astype(np.int64)


# ----------------------------------------------------------------------------- the run


@dataclass
class EngineResult:
    """What the result object is made of.

    Attributes
    ----------
    Q : (f, 4) int64
        Quads (counter-clockwise seen from outside, as the input faces).
    positions : (k, q, 3) float32
        The quad vertices on every captured frame.
    reference : int
        Index of the reference frame among the captured ones.
    singular : (s,) int64
        Irregular quad vertices (:func:`singular_vertices`).
    valence : (q,) int64
    angle_dev : (f,) float32
        Per quad: mean over the frames and its four corners of |corner angle - 90 deg|.
    angle_dev_max : (f,) float32
        Per quad: the largest |corner angle - 90 deg| over the frames and corners.
    report : dict
        The engine's quad-mesh report (counts, validity, timings).
    warnings : list of str
        The engine's warnings about the input (degenerate faces, unused vertices...).
    seconds : float
    """

    Q: np.ndarray
    positions: np.ndarray
    reference: int
    singular: np.ndarray
    valence: np.ndarray
    angle_dev: np.ndarray
    angle_dev_max: np.ndarray
    report: dict
    warnings: list = field(default_factory=list)
    seconds: float = 0.0


def make_params(settings: dict, reference: int):
    """PipelineParams from the panel's settings (names as in core.params) and the
    reference frame's index among the captured frames; validated by the engine."""
    core = load_core()
    P = importlib.import_module(core.__name__ + ".params")
    pipe = importlib.import_module(core.__name__ + ".pipeline")
    groups = {"analysis": P.AnalysisParams, "field": P.FieldParams, "param": P.ParamParams, "quads": P.QuadParams}
    kwargs = {g: {} for g in groups}
    for key, value in settings.items():
        g, name = key.split(".", 1)
        kwargs[g][name] = value
    kwargs["analysis"]["reference"] = int(reference)
    return pipe.PipelineParams(**{g: cls(**kwargs[g]) for g, cls in groups.items()})


def compute(
    V: np.ndarray, F: np.ndarray, params, progress=None, source: str = "<blender>", fps: float = 24.0, frame_names=None
) -> EngineResult:
    """Run the pipeline on frames ``V`` (k, n, 3) with triangles ``F`` (m, 3).

    ``progress`` is a ``core.progress.Progress`` (its token cancels the run: the
    engine raises ``core.errors.Cancelled``).
    """
    core = load_core()
    seqmod = importlib.import_module(core.__name__ + ".io.sequence")
    pipemod = importlib.import_module(core.__name__ + ".pipeline")
    anim = importlib.import_module(core.__name__ + ".quads.animation")
    metrics = importlib.import_module(core.__name__ + ".evaluation.metrics")
    progmod = importlib.import_module(core.__name__ + ".progress")
    prog = progmod.as_progress(progress)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = seqmod.MeshSequence.from_arrays(V, F, frame_names=frame_names, source=source, fps=fps)
        pipe = pipemod.Pipeline(seq, params)
        qm = pipe.run(params, prog)
    errors = importlib.import_module(core.__name__ + ".errors")
    notes = []
    for w in caught:
        text = str(w.message)
        if not issubclass(w.category, errors.InputWarning):
            print(f"aaquad: {w.category.__name__}: {text}")  # numerical noise: the console only
        elif text not in notes:
            notes.append(text)
    Q = np.asarray(qm.Q, dtype=np.int64)
    q = qm.V.shape[0]
    k = seq.n_frames
    positions = np.empty((k, q, 3), np.float32)
    dev_sum = np.zeros(Q.shape[0], np.float64)
    dev_max = np.zeros(Q.shape[0], np.float64)
    for i in range(k):
        prog.update("frames", i / max(k, 1))
        P = anim.carry(seq.frame(i), seq.faces, qm.face, qm.bary)
        positions[i] = P
        dev = np.abs(metrics.corner_angles(P, Q) - 90.0) if Q.size else np.zeros((0, 4))
        dev_sum += dev.mean(axis=1)
        np.maximum(dev_max, dev.max(axis=1, initial=0.0), out=dev_max)
    prog.update("frames", 1.0)
    valence, _ = quad_valence(Q, q)
    return EngineResult(
        Q=Q,
        positions=positions,
        reference=int(params.analysis.reference),
        singular=singular_vertices(Q, q),
        valence=valence,
        angle_dev=(dev_sum / max(k, 1)).astype(np.float32),
        angle_dev_max=dev_max.astype(np.float32),
        report=dict(qm.report),
        warnings=notes,
        seconds=time.perf_counter() - t0,
    )


class EngineThread:
    """:func:`compute` on a worker thread; the caller polls :attr:`done`.

    One run at a time in the whole add-on: numba's parallel kernels must not run from
    two threads at once (the desktop app keeps the same rule).
    """

    _lock = threading.Lock()

    def __init__(self, V, F, params, **kwargs):
        core = load_core()
        progmod = importlib.import_module(core.__name__ + ".progress")
        self.token = progmod.CancelToken()
        self.progress = progmod.Progress(self._on_progress, self.token)
        self.stage = "starting the engine"
        self.fraction = 0.0
        self._overall = 0.0
        self.result: EngineResult | None = None
        self.error: str | None = None
        self.cancelled = False
        self._args = (V, F, params)
        self._kwargs = kwargs
        self._thread = threading.Thread(target=self._run, name="aaquad-blender", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def run_here(self) -> None:
        """Run in the calling thread (scripts, tests, the non-modal operator)."""
        self._run()

    @property
    def done(self) -> bool:
        return self.result is not None or self.error is not None or self.cancelled

    def cancel(self) -> None:
        self.token.cancel()

    def join(self, timeout: float | None = None) -> None:
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _on_progress(self, stage: str, fraction: float) -> None:
        self.stage, self.fraction = stage, fraction

    def overall(self) -> float:
        """Fraction of the engine's work done (0..1), from the stage weights; never
        decreasing (stages re-read frames, an unknown stage adds nothing)."""
        total = sum(w for _, w in STAGE_WEIGHTS)
        acc = 0.0
        for name, w in STAGE_WEIGHTS:
            if name == self.stage:
                self._overall = max(self._overall, min(1.0, (acc + w * self.fraction) / total))
                break
            acc += w
        return 1.0 if self.result is not None else self._overall

    def _run(self) -> None:
        core = load_core()
        errors = importlib.import_module(core.__name__ + ".errors")
        with EngineThread._lock:
            try:
                if self.token.cancelled:
                    raise errors.Cancelled("cancelled")
                result = compute(*self._args, progress=self.progress, **self._kwargs)
            except errors.Cancelled:
                self.cancelled = True
            except errors.AaquadError as exc:
                self.error = str(exc)
            except Exception as exc:  # an engine bug: say what, keep Blender up
                traceback.print_exc()
                self.error = f"engine error: {type(exc).__name__}: {exc} (traceback in the system console)"
            else:
                if self.token.cancelled:
                    self.cancelled = True
                else:
                    self.result = result
