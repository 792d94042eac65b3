"""Parameters of the pipeline stages: frozen dataclasses with bounds and docs.

Each field carries metadata (title, bounds, doc, choices) that the CLI and the GUI
read to build their options and widgets, so the bounds are stated once, here.
Instances validate themselves on construction and raise
:class:`~core.errors.ParameterError` with the field's title and bounds.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from .errors import ParameterError


def param(default: Any, *, title: str, doc: str, lo: float | None = None, hi: float | None = None,
          choices: tuple | None = None, step: float | None = None, suggested: tuple[float, float] | None = None):
    """A dataclass field with the metadata the CLI and GUI need."""
    return field(default=default, metadata={
        "title": title, "doc": doc, "lo": lo, "hi": hi, "choices": choices, "step": step, "suggested": suggested})


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's description (see :func:`describe`)."""

    name: str
    type: type
    default: Any
    title: str
    doc: str
    lo: float | None
    hi: float | None
    choices: tuple | None
    step: float | None
    suggested: tuple[float, float] | None


def describe(cls_or_obj) -> list[ParamSpec]:
    """The :class:`ParamSpec` of every field of a parameter dataclass."""
    cls = cls_or_obj if isinstance(cls_or_obj, type) else type(cls_or_obj)
    hints = {f.name: f.type for f in dataclasses.fields(cls)}
    out = []
    for f in dataclasses.fields(cls):
        md = f.metadata
        typ = {"float": float, "int": int, "bool": bool, "str": str}.get(hints[f.name], hints[f.name])
        out.append(ParamSpec(f.name, typ, f.default, md.get("title", f.name), md.get("doc", ""), md.get("lo"),
                             md.get("hi"), md.get("choices"), md.get("step"), md.get("suggested")))
    return out


def validate(obj) -> None:
    """Check every field of ``obj`` against its bounds and choices."""
    for spec in describe(obj):
        v = getattr(obj, spec.name)
        if spec.type is bool:
            if not isinstance(v, bool):
                raise ParameterError(f"{spec.title} ({spec.name}) must be true or false, got {v!r}")
            continue
        if spec.choices is not None:
            if v not in spec.choices:
                raise ParameterError(f"{spec.title} ({spec.name}) must be one of {', '.join(map(str, spec.choices))}, "
                                     f"got {v!r}")
            continue
        if spec.type in (int, float):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (spec.type is int and not float(v).is_integer()):
                raise ParameterError(f"{spec.title} ({spec.name}) must be a number, got {v!r}")
            if v != v:
                raise ParameterError(f"{spec.title} ({spec.name}) must be a number, got NaN")
            if (spec.lo is not None and v < spec.lo) or (spec.hi is not None and v > spec.hi):
                lo = "-inf" if spec.lo is None else f"{spec.lo:g}"
                hi = "inf" if spec.hi is None else f"{spec.hi:g}"
                raise ParameterError(f"{spec.title} ({spec.name}) must be in [{lo}, {hi}], got {v!r}")


class _Validated:
    def __post_init__(self):
        validate(self)

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} parameter(s): {', '.join(unknown)}")
        return cls(**d)


@dataclass(frozen=True)
class AnalysisParams(_Validated):
    """Local deformation analysis (paper Sec. 3.1)."""

    reference: int = param(0, lo=0, title="Reference frame",
                           doc="Frame whose shape is the rest pose: fields and quads are built on it.")
    s_min: float = param(0.25, lo=1e-3, hi=1.0, step=0.05, title="Minimum singular value",
                         doc="Singular values of the deformation gradient are clamped to [s_min, s_max], so that "
                             "collapsed or exploded triangles do not dominate the stretch.")
    s_max: float = param(4.0, lo=1.0, hi=1000.0, step=0.5, title="Maximum singular value",
                         doc="Upper clamp of the singular values (see s_min).")
    min_stretch: float = param(1e-5, lo=0.0, hi=1.0, title="Stretch noise floor",
                               doc="A face whose summed stretch over the frames is below this value times the "
                                   "number of frames is flagged as never stretched (zero weight).")
    keep_frame_stretch: bool = param(False, title="Keep per-frame stretch",
                                     doc="Keep the (frames, faces) stretch as float32 for display.")

    def __post_init__(self):
        super().__post_init__()
        if self.s_min >= self.s_max:
            raise ParameterError(f"s_min ({self.s_min:g}) must be smaller than s_max ({self.s_max:g})")
