"""Parameters of the pipeline stages: frozen dataclasses with bounds and docs.

Each field carries metadata (title, bounds, doc, choices) that the CLI and the GUI
read to build their options and widgets, so the bounds are stated once, here.
Instances validate themselves on construction and raise
:class:`~core.errors.ParameterError` with the field's title and bounds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from dataclasses import field as dc_field
from typing import Any, TypeVar

from .errors import ParameterError


def param(
    default: Any,
    *,
    title: str,
    doc: str,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple | None = None,
    step: float | None = None,
    suggested: tuple[float, float] | None = None,
) -> Any:
    """A dataclass field with the metadata the CLI and GUI need."""
    return field(
        default=default,
        metadata={
            "title": title,
            "doc": doc,
            "lo": lo,
            "hi": hi,
            "choices": choices,
            "step": step,
            "suggested": suggested,
        },
    )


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


def describe(cls_or_obj: Any) -> list[ParamSpec]:
    """The :class:`ParamSpec` of every field of a parameter dataclass."""
    cls = cls_or_obj if isinstance(cls_or_obj, type) else type(cls_or_obj)
    hints = {f.name: f.type for f in dataclasses.fields(cls)}
    out = []
    for f in dataclasses.fields(cls):
        md = f.metadata
        # with postponed annotations a field's type is its name (a str)
        hint = hints[f.name]
        typ: Any = (
            {"float": float, "int": int, "bool": bool, "str": str}.get(hint, hint) if isinstance(hint, str) else hint
        )
        out.append(
            ParamSpec(
                f.name,
                typ,
                f.default,
                md.get("title", f.name),
                md.get("doc", ""),
                md.get("lo"),
                md.get("hi"),
                md.get("choices"),
                md.get("step"),
                md.get("suggested"),
            )
        )
    return out


def validate(obj: Any) -> None:
    """Check every field of ``obj`` against its bounds and choices."""
    for spec in describe(obj):
        v = getattr(obj, spec.name)
        if spec.type is bool:
            if not isinstance(v, bool):
                raise ParameterError(f"{spec.title} ({spec.name}) must be true or false, got {v!r}")
            continue
        if spec.choices is not None:
            if v not in spec.choices:
                raise ParameterError(
                    f"{spec.title} ({spec.name}) must be one of {', '.join(map(str, spec.choices))}, got {v!r}"
                )
            continue
        if spec.type in (int, float):
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or (spec.type is int and not float(v).is_integer())
            ):
                raise ParameterError(f"{spec.title} ({spec.name}) must be a number, got {v!r}")
            if v != v:
                raise ParameterError(f"{spec.title} ({spec.name}) must be a number, got NaN")
            if (spec.lo is not None and v < spec.lo) or (spec.hi is not None and v > spec.hi):
                lo = "-inf" if spec.lo is None else f"{spec.lo:g}"
                hi = "inf" if spec.hi is None else f"{spec.hi:g}"
                raise ParameterError(f"{spec.title} ({spec.name}) must be in [{lo}, {hi}], got {v!r}")


_V = TypeVar("_V", bound="_Validated")


class _Validated:
    def __post_init__(self) -> None:
        validate(self)

    def replace(self: _V, **changes: Any) -> _V:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]  # every subclass is a dataclass

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[call-overload]  # every subclass is a dataclass

    @classmethod
    def from_dict(cls: type[_V], d: dict) -> _V:
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]  # every subclass is a dataclass
        unknown = sorted(set(d) - names)
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} parameter(s): {', '.join(unknown)}")
        return cls(**d)


@dataclass(frozen=True)
class AnalysisParams(_Validated):
    """Local deformation analysis (paper Sec. 3.1)."""

    reference: int = param(
        0, lo=0, title="Reference frame", doc="Frame whose shape is the rest pose: fields and quads are built on it."
    )
    s_min: float = param(
        0.25,
        lo=1e-3,
        hi=1.0,
        step=0.05,
        title="Minimum singular value",
        doc="Singular values of the deformation gradient are clamped to [s_min, s_max], so that "
        "collapsed or exploded triangles do not dominate the stretch.",
    )
    s_max: float = param(
        4.0,
        lo=1.0,
        hi=1000.0,
        step=0.5,
        title="Maximum singular value",
        doc="Upper clamp of the singular values (see s_min).",
    )
    min_stretch: float = param(
        1e-5,
        lo=0.0,
        hi=1.0,
        title="Stretch noise floor",
        doc="A face whose summed stretch over the frames is below this value times the "
        "number of frames is flagged as never stretched (zero weight).",
    )
    keep_frame_stretch: bool = param(
        False, title="Keep per-frame stretch", doc="Keep the (frames, faces) stretch as float32 for display."
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.s_min >= self.s_max:
            raise ParameterError(f"s_min ({self.s_min:g}) must be smaller than s_max ({self.s_max:g})")


@dataclass(frozen=True)
class FieldParams(_Validated):
    """Cross-field smoothing (paper Sec. 3.2, energy (1)).

    E = (1 - alpha) E_smooth + alpha E_soft, with E_smooth = sum_e w_e (theta_t + kappa +
    p pi/2 - theta_t')^2 over interior edges (w_e a Dirichlet-energy edge weight) and
    E_soft = soft_scale / area * sum_t area_t c_t (theta_t - theta_bar_t)^2: both terms
    are independent of the mesh resolution, so one alpha means one balance.
    """

    alpha: float = param(
        0.4,
        lo=0.0,
        hi=1.0,
        step=0.01,
        suggested=(0.3, 0.5),
        title="Alpha",
        doc="Balance between smoothness (0: the smoothest field, plain MIQ) and following the "
        "deformation (1: the analysis' field unchanged). The paper suggests 0.3-0.5.",
    )
    solver: str = param(
        "relaxed",
        choices=("relaxed", "miq"),
        title="Solver",
        doc="'miq': greedy mixed-integer rounding of the period jumps (Bommes et al. 2009), "
        "started from the relaxed solution; 'relaxed': the 4th-power representation, one "
        "sparse solve, no integer variables.",
    )
    soft_scale: float = param(
        1000.0,
        lo=1e-3,
        hi=1e7,
        title="Soft-term scale",
        doc="Constant in front of the area-normalised soft term; sets the length scale "
        "(about sqrt((1-alpha)/alpha * area / soft_scale)) over which the field follows "
        "the deformation.",
    )
    consistency_power: float = param(
        2.0,
        lo=0.0,
        hi=8.0,
        title="Consistency power",
        doc="Soft weights are multiplied by consistency^power, the agreement of the per-frame directions (0 disables).",
    )
    significance: float = param(
        0.5,
        lo=0.0,
        hi=1.0,
        title="Stretch significance quantile",
        doc="Faces whose stretch is below this quantile of the sequence's stretch get a "
        "weight ramping quadratically to zero (0 disables).",
    )
    curvature_weight: float = param(
        0.3,
        lo=0.0,
        hi=1.0,
        title="Curvature fallback weight",
        doc="Weight of soft constraints towards principal curvature directions that are "
        "anisotropic and stable in all poses, applied where the deformation weight "
        "is low (0 disables; skips the curvature computation).",
    )
    hard_constraints: bool = param(
        False,
        title="Hard curvature constraints",
        doc="Fix the direction of faces whose curvature anisotropy exceeds the threshold "
        "in every pose (paper Sec. 3.2).",
    )
    anisotropy_threshold: float = param(
        0.7,
        lo=0.0,
        hi=1.0,
        step=0.01,
        title="Anisotropy threshold",
        doc="Curvature anisotropy (0..1) above which, in all poses, a face is hard-constrained.",
    )
    boundary_alignment: bool = param(
        True,
        title="Boundary alignment",
        doc="On open surfaces, fix faces along the boundary to the boundary edge's "
        "direction so that quads end cleanly there.",
    )
    cancel_pairs: bool = param(
        True,
        title="Cancel close singularity pairs",
        doc="Cancel +1/4 / -1/4 singularity pairs joined by a short path of edges by "
        "changing the period jumps along it, then re-solve the angles: such pairs "
        "come from noise, not from the deformation's structure.",
    )
    pair_radius: float = param(
        0.05,
        lo=0.0,
        hi=1.0,
        step=0.01,
        title="Pair radius",
        doc="Largest distance between the two singularities of a cancelled pair, as a "
        "fraction of the square root of the surface area (independent of the "
        "resolution).",
    )
    curvature_frames: int = param(
        12,
        lo=1,
        hi=10000,
        title="Curvature poses",
        doc="Number of poses (evenly spaced) sampled for curvature stability.",
    )
    animation_metric: bool = param(
        True,
        title="Averaged metric",
        doc="Compute the field and the integer-grid map in the animation's averaged metric "
        "(per face the mean over the frames of J^T J) instead of the reference pose's: "
        "quads square on average over the frames rather than on the reference.",
    )
    metric_mean: str = param(
        "arithmetic",
        choices=("arithmetic", "logarithmic"),
        title="Metric mean",
        doc="How the averaged metric averages the frames: 'arithmetic' (mean of J^T J: "
        "the most stretched frames count most) or 'logarithmic' (exp of the mean of "
        "log J^T J: stretching and shrinking count alike).",
    )


@dataclass(frozen=True)
class ParamParams(_Validated):
    """Seamless integer-grid parametrization (MIQ, Bommes et al. 2009)."""

    target_quads: int = param(
        4000,
        lo=1,
        hi=10_000_000,
        title="Target quads",
        doc="Number of quads to aim for; the grid scale is chosen so that the quad count "
        "lands within the size tolerance of it. Ignored when an edge length is given.",
    )
    edge_length: float = param(
        0.0,
        lo=0.0,
        hi=1e9,
        title="Target edge length",
        doc="Quad edge length in model units (0: use the target quad count).",
    )
    sizing: float = param(
        0.0,
        lo=0.0,
        hi=1.0,
        title="Adapt quad size",
        doc="0: quads of one size; up to 1: smaller quads where the surface bends or the animation "
        "stretches it most, larger where it stays flat and rigid, at the same number of quads "
        "(edges from half to twice the mean).",
    )
    boundary_alignment: bool = param(
        True, title="Boundary alignment", doc="Put open boundaries on integer iso-lines so that quads end on them."
    )
    min_singularity_distance: float = param(
        1.0,
        lo=0.0,
        hi=10.0,
        title="Minimum singularity distance",
        doc="+1/4 / -1/4 singularity pairs closer than this many quad edges "
        "are cancelled before the map is built: they cannot sit on "
        "distinct grid points (0 keeps them). When the quads at this "
        "distance are not valid, a map with pairs up to 4 quad edges "
        "apart cancelled is tried at the target before a finer one.",
    )
    rounding_tolerance: float = param(
        0.1,
        lo=0.0,
        hi=0.5,
        title="Rounding batch tolerance",
        doc="Integer variables within this distance of an integer are rounded together in one batch.",
    )
    batch_fraction: float = param(
        0.3,
        lo=0.0,
        hi=1.0,
        title="Rounding batch fraction",
        doc="When no variable is within the tolerance, round this fraction of the "
        "remaining ones (the closest) before re-solving (at least one).",
    )
    long_triangle_weight: float = param(
        2.0,
        lo=0.0,
        hi=100.0,
        title="Weight of long triangles",
        doc="A triangle longer than two quad edges counts in the map's energy "
        "as a strip this many quad edges wide along it, so that slivers "
        "are not squashed (0: by its area only).",
    )
    singularity_spread: float = param(
        0.0,
        lo=0.0,
        hi=10.0,
        title="Singularity spread",
        doc="Singularities of the same sign closer than this many quad edges are "
        "moved apart before the map: they must land on distinct grid points "
        "(0: off).",
    )
    singularity_stiffness: float = param(
        1.0,
        lo=1.0,
        hi=1000.0,
        title="Stiffness around singularities",
        doc="Weight of the triangles within 0.6 quad edges of a singular vertex "
        "while rounding; they then keep the relaxed map's shape and move "
        "as a whole (1: off).",
    )
    stiffening_iterations: int = param(
        10,
        lo=0,
        hi=1000,
        title="Stiffening iterations",
        doc="Re-solves that raise the weight of distorted or flipped triangles.",
    )
    stiffening_rate: float = param(
        1.0,
        lo=0.0,
        hi=100.0,
        title="Stiffening rate",
        doc="Weight increase per unit of distortion in one stiffening iteration.",
    )
    untangle_iterations: int = param(
        30,
        lo=0,
        hi=1000,
        title="Untangling iterations",
        doc="Local-global steps that unfold remaining flipped triangles with the integers fixed.",
    )
    untangle_small_folds: bool = param(
        False,
        title="Untangle small folds",
        doc="On meshes of more than 5000 triangles, untangle folds (each step a "
        "factorisation, seconds at 50K triangles) even when they and their margin cover "
        "under 1 % of the surface; otherwise such folds are left out and filled. The "
        "maps made again when the quads are not valid always untangle.",
    )
    retries: int = param(
        4,
        lo=0,
        hi=6,
        title="Variants when folded",
        doc="When the map has folded triangles, try up to this many variants (minimum "
        "singularity distance, stiff disks around singularities, singularity spread, "
        "batch size) and keep the best.",
    )
    retry_time: float = param(
        1.0,
        lo=0.0,
        hi=6.0,
        title="Time for variants",
        doc="On meshes of more than 5000 triangles at most this many variants are tried "
        "(each takes about as long as the first map), so that the variants cost at most "
        "this multiple of one map's time (1: a map with retries takes at most twice as long).",
    )
    size_tolerance: float = param(
        0.1,
        lo=0.0,
        hi=1.0,
        title="Size tolerance",
        doc="Relative tolerance on the quad count; the scale is re-chosen when the rounded map misses it.",
    )


@dataclass(frozen=True)
class QuadParams(_Validated):
    """Tips snapped and the quad mesh optimised over the animation
    (:mod:`core.quads.tips`, :mod:`core.quads.optimize`)."""

    optimize: bool = param(
        True,
        title="Optimise over the animation",
        doc="Slide the quad vertices on the surface so that the quads stay square over the "
        "frames (the connectivity is kept).",
    )
    slide_boundary: bool = param(
        True,
        title="Slide along the boundary",
        doc="Quad vertices on the input's open boundary move along it while the quads are "
        "squared (they never leave it); off: they stay where the extraction put them.",
    )
    snap_tips: bool = param(
        True,
        title="Keep the tips",
        doc="Put quad vertices on the sharp tips that the quads would cut across (ears, hooves, "
        "fingertips): the quad surface then stays as close to the input as its size allows.",
    )
    unfold: bool = param(
        False,
        title="Unfold bent quads",
        doc="Move the vertices of quads bent over on some frame (a corner the wrong way against "
        "the quad's diagonals, across a crease or the rim of a thin sheet) until they are convex, "
        "where the surface allows. Off by default: it makes the quads around less square.",
    )
    iterations: int = param(
        45,
        lo=0,
        hi=500,
        title="Optimisation steps",
        doc="Gradient steps of the optimisation (each moves a vertex by at most a twentieth of a quad edge).",
    )
    max_frames: int = param(
        8,
        lo=1,
        hi=10000,
        title="Frames optimised over",
        doc="The frames the energy is summed over: all, or this many spread evenly.",
    )
    chord_weight: float = param(
        30.0,
        lo=0.0,
        hi=1e5,
        title="Fit to the surface",
        doc="Weight of the quads' sagitta over the curved surface, which keeps the quad surface close to every frame.",
    )
    anchor_weight: float = param(
        0.03,
        lo=0.0,
        hi=1e3,
        title="Stay near the grid",
        doc="Weight of the distance to where extraction put each vertex.",
    )
    regularity: float = param(
        0.0,
        lo=0.0,
        hi=100.0,
        title="Edge regularity",
        doc="Weight of the difference between a quad's opposite edge lengths.",
    )


@dataclass(frozen=True)
class PipelineParams:
    """All parameters of one run."""

    analysis: AnalysisParams = dc_field(default_factory=AnalysisParams)
    field: FieldParams = dc_field(default_factory=FieldParams)
    param: ParamParams = dc_field(default_factory=ParamParams)
    quads: QuadParams = dc_field(default_factory=QuadParams)

    def to_dict(self) -> dict:
        return {
            "analysis": self.analysis.to_dict(),
            "field": self.field.to_dict(),
            "param": self.param.to_dict(),
            "quads": self.quads.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> PipelineParams:
        return cls(
            AnalysisParams.from_dict(d.get("analysis", {})),
            FieldParams.from_dict(d.get("field", {})),
            ParamParams.from_dict(d.get("param", {})),
            QuadParams.from_dict(d.get("quads", {})),
        )
