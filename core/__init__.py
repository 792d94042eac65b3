"""aaquad's engine: animation-aware quad meshing on numpy arrays.

The stages, in the order data flows through them (each subpackage imports only
from the ones before it and from the shared modules ``geometry``, ``linalg``,
``params``, ``errors`` and ``progress``)::

    io -> analysis -> field -> param -> quads -> evaluation

:class:`Pipeline` wires them and caches each result. No Qt and no viewer is
imported here or in any submodule: the engine runs in a batch job, a test or the
GUI's worker thread alike.

The names below are the public API; they are imported on first use, so that
``import core`` stays cheap (the command line's ``--help`` needs none of them).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> the submodule (relative to this package) that defines it
_API = {
    "AaquadError": "errors",
    "Cancelled": "errors",
    "InputError": "errors",
    "OutputError": "errors",
    "ParameterError": "errors",
    "StageError": "errors",
    "AnalysisParams": "params",
    "FieldParams": "params",
    "ParamParams": "params",
    "QuadParams": "params",
    "PipelineParams": "params",
    "Pipeline": "pipeline",
    "Progress": "progress",
    "MeshSequence": "io",
    "open_sequence": "io",
    "demo_sequence": "io",
    "export_animation": "io",
    "analyze_sequence": "analysis",
    "curvature_over_poses": "analysis",
    "face_connection": "field",
    "smooth_field": "field",
    "parametrize": "param",
    "QuadMesh": "quads",
    "quad_mesh_from_map": "quads",
    "optimize_quad_mesh": "quads",
    "evaluate_frames": "evaluation",
}

__all__ = [
    "__version__",
    "AaquadError",
    "Cancelled",
    "InputError",
    "OutputError",
    "ParameterError",
    "StageError",
    "AnalysisParams",
    "FieldParams",
    "ParamParams",
    "QuadParams",
    "PipelineParams",
    "Pipeline",
    "Progress",
    "MeshSequence",
    "open_sequence",
    "demo_sequence",
    "export_animation",
    "analyze_sequence",
    "curvature_over_poses",
    "face_connection",
    "smooth_field",
    "parametrize",
    "QuadMesh",
    "quad_mesh_from_map",
    "optimize_quad_mesh",
    "evaluate_frames",
]

if TYPE_CHECKING:
    from .analysis import analyze_sequence, curvature_over_poses
    from .errors import AaquadError, Cancelled, InputError, OutputError, ParameterError, StageError
    from .evaluation import evaluate_frames
    from .field import face_connection, smooth_field
    from .io import MeshSequence, demo_sequence, export_animation, open_sequence
    from .param import parametrize
    from .params import AnalysisParams, FieldParams, ParamParams, PipelineParams, QuadParams
    from .pipeline import Pipeline
    from .progress import Progress
    from .quads import QuadMesh, optimize_quad_mesh, quad_mesh_from_map


def __getattr__(name: str) -> Any:
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
