"""How the surface deforms over the animation (paper Sec. 3.1), and its curvature over the poses."""

from .curvature import CurvatureResult, curvature_over_poses
from .deformation import AnalysisResult, analyze_sequence, misalignment, warm_up

__all__ = ["AnalysisResult", "CurvatureResult", "analyze_sequence", "curvature_over_poses", "misalignment", "warm_up"]
