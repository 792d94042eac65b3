"""Per-quad quality on one frame of the animation, and its summary over the frames.

The desktop application colours each quad by these values and reports a frame's mean
and worst; they are the paper's measures as :mod:`core.evaluation.metrics` computes them
(:func:`~core.evaluation.metrics.corner_angles`, :func:`~core.evaluation.metrics.scaled_jacobians`), kept
per quad instead of averaged over the mesh. The frame mean of the angle deviation
equals :func:`core.evaluation.metrics.evaluate_frames`' ``angle_dev_deg`` (each quad has four
corners, so the mean of the per-quad means is the mean over all corners).

numpy only, no Qt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import carry_all
from ..progress import Progress
from .metrics import corner_angles, scaled_jacobians

#: ``"angle"``: mean |corner angle - 90 deg| of the quad (degrees, 0 is a square,
#: larger is worse); ``"jacobian"``: scaled Jacobian (1 is a square, <= 0 a fold or a
#: non-convex quad, smaller is worse)
MEASURES = ("angle", "jacobian")


def angle_deviation(V: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Mean |corner angle - 90| (f,) of each quad, in degrees."""
    return np.abs(corner_angles(V, Q) - 90.0).mean(axis=1)


def quad_quality(V: np.ndarray, Q: np.ndarray, measure: str = "angle") -> np.ndarray:
    """Per-quad values (f,) of ``measure`` (see :data:`MEASURES`) for quads Q on positions V."""
    if measure == "angle":
        return angle_deviation(V, Q)
    if measure == "jacobian":
        return scaled_jacobians(V, Q)
    raise ValueError(f"unknown quality measure {measure!r} (one of {', '.join(MEASURES)})")


def worse_is_larger(measure: str) -> bool:
    return measure == "angle"


def worst_quads(values: np.ndarray, measure: str = "angle", k: int | None = None) -> np.ndarray:
    """Quad indices sorted worst first (the ``k`` worst when given)."""
    v = np.asarray(values, float)
    order = np.argsort(-v if worse_is_larger(measure) else v, kind="stable")
    return order if k is None else order[: max(int(k), 0)]


@dataclass(frozen=True)
class QualitySummary:
    """One frame's quality: ``mean`` and ``worst`` value, ``worst_quad`` its index,
    ``bad`` the share of quads past ``threshold`` (45 deg off, or a scaled Jacobian
    <= 0)."""

    measure: str
    mean: float
    worst: float
    worst_quad: int
    bad: float


def summarize_quality(values: np.ndarray, measure: str = "angle") -> QualitySummary:
    v = np.asarray(values, float)
    if v.size == 0:
        return QualitySummary(measure, float("nan"), float("nan"), -1, 0.0)
    w = int(worst_quads(v, measure, 1)[0])
    bad = float((v > 45.0).mean()) if measure == "angle" else float((v <= 0.0).mean())
    return QualitySummary(measure, float(v.mean()), float(v[w]), w, bad)


def frame_series(
    frames: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    face: np.ndarray,
    bary: np.ndarray,
    measure: str = "angle",
    chunk: int = 16,
    progress: Progress | None = None,
) -> dict:
    """Per-frame mean and worst of ``measure`` for a quad mesh embedded by (face, bary).

    Parameters
    ----------
    frames : (k, n, 3) float
        Every frame's vertex positions.
    F : (m, 3) int
    Q : (f, 4) int
    face : (q,) int, bary : (q, 3) float
    chunk : int
        Frames carried at once (bounds the memory: chunk x q x 3 floats).

    Returns
    -------
    dict with ``mean`` (k,), ``worst`` (k,) and ``worst_quad`` (k,) arrays.
    """
    frames = np.asarray(frames)
    k = frames.shape[0]
    mean, worst, wq = np.zeros(k), np.zeros(k), np.zeros(k, np.int64)
    for s in range(0, k, max(int(chunk), 1)):
        if progress is not None:
            progress.update("quality over the frames", s / max(k, 1))
        P = carry_all(frames[s : s + chunk], F, face, bary)
        for j, Pj in enumerate(P):
            sm = summarize_quality(quad_quality(Pj, Q, measure), measure)
            mean[s + j], worst[s + j], wq[s + j] = sm.mean, sm.worst, sm.worst_quad
    return {"mean": mean, "worst": worst, "worst_quad": wq}


def worst_frame(series: dict, measure: str = "angle", by: str = "mean") -> int:
    """Frame with the worst ``by`` (``"mean"`` or ``"worst"``) value of a :func:`frame_series`."""
    v = np.asarray(series[by], float)
    return int(np.argmax(v) if worse_is_larger(measure) else np.argmin(v))


def corner_angle_histogram(V: np.ndarray, Q: np.ndarray, bins: np.ndarray | int = 72) -> tuple[np.ndarray, np.ndarray]:
    """Histogram (counts, edges) of the corner angles (degrees, 0-180) of quads Q on positions V."""
    if isinstance(bins, int):
        bins = np.linspace(0.0, 180.0, bins + 1)
    return np.histogram(corner_angles(V, Q).ravel(), bins=bins)
