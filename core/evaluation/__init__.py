"""How good the quad mesh is over the animation: metrics, quad quality, the baseline and the report."""

from .baseline import baseline_quads
from .metrics import FrameMetrics, corner_angles, evaluate_frames, scaled_jacobians, summarize
from .quality import (
    QualitySummary,
    corner_angle_histogram,
    frame_series,
    quad_quality,
    summarize_quality,
    worst_frame,
    worst_quads,
)
from .report import plot_per_frame, render, view_rotation, write_report

__all__ = [
    "FrameMetrics",
    "QualitySummary",
    "baseline_quads",
    "corner_angle_histogram",
    "corner_angles",
    "evaluate_frames",
    "frame_series",
    "plot_per_frame",
    "quad_quality",
    "render",
    "scaled_jacobians",
    "summarize",
    "summarize_quality",
    "view_rotation",
    "worst_frame",
    "worst_quads",
    "write_report",
]
