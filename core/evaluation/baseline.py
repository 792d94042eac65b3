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

from ..pipeline import PipelineParams
from ..progress import Progress, as_progress

#: hard curvature constraints where the reference pose's anisotropy exceeds this: the
#: threshold that gave the best corner angles on the reference poses of the
#: development data (the figures are in the README)
BASELINE_ANISOTROPY = 0.95


def baseline_quads(
    seq,
    params: PipelineParams,
    target_quads: int,
    progress: Progress | None = None,
    match: int | None = None,
    tolerance: float = 0.05,
):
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
    from ..analysis.curvature import curvature_over_poses
    from ..analysis.deformation import analyze_sequence
    from ..field.connection import face_connection
    from ..field.smoothing import smooth_field
    from ..io.sequence import MeshSequence
    from ..param.parametrization import parametrize
    from ..quads.fill import quad_mesh_from_map

    prog = as_progress(progress)
    ref = params.analysis.reference
    V = seq.frame(ref)
    one = MeshSequence.from_arrays(V[None], seq.faces, source=f"{seq.source} (frame {ref})", validate=False)
    an = analyze_sequence(one, replace(params.analysis, reference=0))
    conn = face_connection(V, seq.faces, an.basis)
    cur = curvature_over_poses(one, 0, 1)
    fp = replace(
        params.field, alpha=0.0, hard_constraints=True, anisotropy_threshold=BASELINE_ANISOTROPY, curvature_weight=0.0
    )
    field = smooth_field(conn, an, fp, cur, prog)
    target = int(target_quads)

    def run(pp, first=None):
        pr = parametrize(
            conn,
            field.theta,
            field.period_jumps,
            field.singular_vertices,
            pp,
            prog,
            hard_faces=field.constrained_faces,
            hard_angle=field.constrained_angle,
            first=first,
        )
        return pr, quad_mesh_from_map(conn, pr)

    # the size is matched without the variants tried on folds (each costs a whole
    # map: five minutes per target on a 58K-face scan); they run once, at the size found
    for _ in range(4):
        pp = replace(params.param, target_quads=max(target, 1), edge_length=0.0, retries=0)
        pr, qm = run(pp)
        got = qm.report["quads"]
        if match is None or got == 0 or abs(got / match - 1) <= tolerance:
            break
        target = int(round(target * match / got))
    if pr.report.flipped and params.param.retries:
        pr2, qm2 = run(replace(pp, retries=params.param.retries), first=pr)
        if pr2 is not pr:
            pr, qm = pr2, qm2
    return field, pr, qm
