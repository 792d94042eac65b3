"""The window's results, as plain data (no Qt): what is on screen, stage by stage.

The first piece of the Qt-free session model: the window keeps the stages it shows
here, and tests and the smoke test read them by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from core.analysis import AnalysisResult
from core.field import FieldResult
from core.param import ParamResult
from core.quads import QuadMesh

#: the pipeline's stages the window shows, in order
STAGES = ("analysis", "field", "param", "quads")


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
