"""The paper's comparison: plain MIQ on one pose, carried over the animation.

The field comes from the reference pose alone: principal curvature directions as
hard constraints where the curvature anisotropy of that pose exceeds
:data:`BASELINE_ANISOTROPY`, alpha = 0 smoothing (no deformation term), then the same
parametrization, extraction, hole filling and carrying over the frames as ours, at the
same quad count (+-5 %). The optimisation over the animation is ours, not the
baseline's.
"""

from __future__ import annotations

from dataclasses import replace

from ..field import FieldResult
from ..io import MeshSequence
from ..param import ParamResult, parametrize
from ..params import ParamParams, PipelineParams
from ..pipeline import Pipeline
from ..progress import Progress, as_progress
from ..quads import QuadMesh, quad_mesh_from_map
from ..quads.fill import degradation

#: hard curvature constraints where the reference pose's anisotropy exceeds this: the
#: threshold that gave the best corner angles on the reference poses of the
#: development data (the figures are in the README)
BASELINE_ANISOTROPY = 0.95


def baseline_quads(
    seq: MeshSequence,
    params: PipelineParams,
    target_quads: int,
    progress: Progress | None = None,
    match: int | None = None,
    tolerance: float = 0.05,
) -> tuple[FieldResult, ParamResult, QuadMesh]:
    """Plain-MIQ quad mesh of the reference pose.

    Parameters
    ----------
    seq : MeshSequence
    params : PipelineParams
        Ours: the reference frame, boundary alignment and parametrization settings
        are shared.
    target_quads : int
    match : int, optional
        Quad count to match within ``tolerance`` (the target is re-chosen up to
        three times).

    Returns
    -------
    (FieldResult, ParamResult, QuadMesh)
    """
    prog = as_progress(progress)
    ref = params.analysis.reference
    V = seq.frame(ref)
    one = MeshSequence.from_arrays(V[None], seq.faces, source=f"{seq.source} (frame {ref})", validate=False)
    fp = replace(
        params.field,
        alpha=0.0,
        hard_constraints=True,
        anisotropy_threshold=BASELINE_ANISOTROPY,
        curvature_weight=0.0,
        animation_metric=False,
    )
    # one pose: its analysis has no deformation (alpha = 0 ignores it anyway), its
    # curvature is that pose's, which hard_constraints makes the Pipeline compute
    pipe = Pipeline(one, replace(params, analysis=replace(params.analysis, reference=0), field=fp))
    field = pipe.field(progress=prog)
    target = int(target_quads)

    def run(pp: ParamParams) -> tuple[ParamResult, QuadMesh]:
        p = replace(pipe.params, param=pp)
        return pipe.parametrization(p, prog), pipe.extraction(p, prog)

    # the size is matched without the variants tried on folds (each costs a whole
    # map); they run once, at the size found
    for _ in range(4):
        pp = replace(params.param, target_quads=max(target, 1), edge_length=0.0, retries=0, sizing=0.0)
        pr, qm = run(pp)
        got = qm.report["quads"]
        if match is None or got == 0 or abs(got / match - 1) <= tolerance:
            break
        target = int(round(target * match / got))
    # the field the map came from (without its hard constraints where they defeated it)
    field = pipe.field_used(replace(pipe.params, param=pp), prog)
    if pr.report.flipped and params.param.retries:
        pr, qm = _with_variants(pipe.connection(), field, replace(pp, retries=params.param.retries), pr, qm, prog)
    return field, pr, qm


def _with_variants(conn, field: FieldResult, pp: ParamParams, pr: ParamResult, qm: QuadMesh, prog):
    """The map's variants tried on the folded map ``pr`` (``pp.retries`` of them,
    starting from it): the one they return and its quads, when those are no worse
    (:func:`~core.quads.fill.degradation`) than ``qm``, the search's, which finer
    maps, tips or the fallback may have made valid; else ``(pr, qm)``."""
    pr2 = parametrize(
        conn,
        field.theta,
        field.period_jumps,
        field.singular_vertices,
        pp,
        prog,
        hard_faces=field.constrained_faces,
        hard_angle=field.constrained_angle,
        first=pr,
    )
    if pr2 is pr:
        return pr, qm
    qm2 = quad_mesh_from_map(conn, pr2)
    if degradation(qm2, pp.target_quads) > degradation(qm, pp.target_quads):
        return pr, qm
    maps = int(qm.report.get("maps_made", 1)) + int(pr2.timings.get("variants tried", 0))
    return pr2, replace(qm2, report=dict(qm2.report, maps_made=maps))
