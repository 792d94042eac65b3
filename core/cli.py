"""The ``aaquad`` command line.

Every command that reads a sequence takes SEQUENCE (a folder of frames, .npz, USD,
or .pc2/.mdd with --base) or ``--demo``, and ``--frames START:STOP[:STEP]``.
Exit codes: 0 success, 2 bad input or parameters (one-line error on stderr),
130 interrupted, 1 unexpected failure.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .analysis import misalignment
from .errors import AaquadError, InputError, OutputError, ParameterError
from .evaluation import baseline_quads, evaluate_frames, plot_per_frame, render, summarize, view_rotation, write_report
from .geometry import carry, face_areas
from .io import (
    EXPORT_FORMATS,
    MESH_EXTENSIONS,
    MeshSequence,
    Project,
    StagedFolder,
    check_output_file,
    check_output_folder,
    demo_sequence,
    export_animation,
    load_project,
    open_sequence,
    parse_frame_range,
    read_mesh,
    save_analysis,
    save_field,
    save_json,
    save_param,
    save_project,
)
from .params import AnalysisParams, FieldParams, ParamParams, PipelineParams, QuadParams
from .pipeline import Pipeline
from .progress import Progress, TerminalBar
from .quads import WIDE_TUBE_RADIUS_QUAD_EDGES, QuadMesh, embed_points, quad_mesh_report

#: Surface samples per mesh and frame accepted by the evaluation, and the default.
MAX_SAMPLES = 10_000_000
DEFAULT_SAMPLES = 20_000
#: A quad target is refused above this many quads per input triangle (or above
#: MIN_QUAD_LIMIT on small inputs), and when its estimated memory exceeds half of
#: what the machine has available.
QUADS_PER_TRIANGLE = 50
MIN_QUAD_LIMIT = 100_000
#: Peak memory per quad measured on `run` (extraction, export and evaluation), rounded up.
BYTES_PER_QUAD = 4096


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's one-line errors (exit 2), like every other error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# '--frames -2:' would be read as an option by argparse (only numbers may start with '-'):
# such a value is joined to its option before parsing
_VALUE_OPTIONS = ("--frames",)
_SLICE = re.compile(r"^-\d*(:-?\d*){0,2}$")


def _join_negative_values(argv: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            out.extend(argv[i:])
            break
        if a in _VALUE_OPTIONS and i + 1 < len(argv) and _SLICE.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _nonempty(value: str | None, option: str) -> str | None:
    """An option's path value, refusing an empty one ('' would mean the current folder)."""
    if value is not None and not value.strip():
        raise ParameterError(f"{option} is empty: give a path")
    return value


def _check_samples(samples: int) -> None:
    if not 1 <= samples <= MAX_SAMPLES:
        raise ParameterError(f"--samples must be a number of surface samples in [1, {MAX_SAMPLES}], got {samples}")


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo", "rb") as fh:
            for ln in fh:
                if ln.startswith(b"MemAvailable:"):
                    return int(ln.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _check_size(seq: MeshSequence, pp: ParamParams, reference: int) -> None:
    """Refuse, before computing, a quad target the input cannot carry (it would run out of memory)."""
    m = seq.n_faces
    if pp.edge_length > 0:
        area = float(face_areas(seq.frame(reference), seq.faces).sum())
        quads = area / pp.edge_length**2
        what = f"--edge-length {pp.edge_length:g} asks for about {quads:.3g} quads"
    else:
        quads = pp.target_quads
        what = f"--quads {quads}"
    limit = max(QUADS_PER_TRIANGLE * m, MIN_QUAD_LIMIT)
    if quads > limit:
        raise ParameterError(
            f"{what}: more than this input can carry (at most {limit} quads for {m} triangles: "
            f"{QUADS_PER_TRIANGLE} per triangle, at least {MIN_QUAD_LIMIT})"
        )
    avail = _available_memory()
    if avail is not None and quads * BYTES_PER_QUAD > avail / 2:
        raise ParameterError(
            f"{what}: would need about {quads * BYTES_PER_QUAD / 2**30:.1f} GB of memory, "
            f"{avail / 2**30:.1f} GB are available"
        )


# ----------------------------------------------------------------------------- common options


def _add_sequence_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("sequence", nargs="?", help="folder of frames, .npz, .usd/.usda/.usdc, or .pc2/.mdd cache")
    p.add_argument(
        "--demo",
        nargs="?",
        const="bending-tube",
        default=None,
        metavar="NAME",
        help="use a bundled, generated demo sequence instead (bending-tube, twisting-bar)",
    )
    p.add_argument("--frames", metavar="START:STOP[:STEP]", help="frame selection (Python slice syntax)")
    p.add_argument("--pattern", metavar="GLOB", help="frame files of a folder (default: all mesh files)")
    p.add_argument("--base", metavar="MESH", help="base mesh giving the faces of a .pc2/.mdd cache")
    p.add_argument("--prim", metavar="PATH", help="USD prim path of the animated mesh")


def _open(args: argparse.Namespace) -> MeshSequence:
    if args.demo is not None:
        if args.sequence:
            raise InputError("give either SEQUENCE or --demo, not both")
        try:
            seq = demo_sequence(args.demo)
        except KeyError as exc:
            raise InputError(str(exc.args[0])) from None
        return seq.select(parse_frame_range(args.frames))
    if not args.sequence:
        raise InputError("no SEQUENCE given (or use --demo)")
    return open_sequence(args.sequence, pattern=args.pattern, frames=args.frames, base=args.base, prim=args.prim)


def _progress() -> Progress:
    return Progress(TerminalBar())


# ----------------------------------------------------------------------------- info


def cmd_info(args) -> int:
    t0 = time.perf_counter()
    seq = _open(args)
    info = seq.info()
    if args.all_frames:
        seq.validate_all(_progress())
    dt = time.perf_counter() - t0
    lo, hi = np.array(info.bbox_min), np.array(info.bbox_max)
    print(f"sequence     {seq.source} ({seq.kind})")
    print(
        f"frames       {seq.n_frames}" + (f"  ({seq.frame_names[0]} .. {seq.frame_names[-1]})" if seq.n_frames else "")
    )
    print(f"vertices     {info.n_vertices}")
    poly = f"  (from {seq.n_polygons} input polygons)" if seq.n_polygons != seq.n_faces else ""
    print(f"faces        {info.n_faces} triangles{poly}")
    print(f"edges        {info.n_edges}")
    print(f"components   {info.n_components}")
    loops = info.boundary_loop_lengths
    print(f"boundaries   {len(loops)} loop(s)" + (f" of {', '.join(map(str, loops))} edges" if loops else ""))
    print(f"genus        {', '.join(map(str, info.genus))}")
    print(f"euler char.  {info.euler_characteristic}")
    print(
        f"bounding box [{lo[0]:.4g}, {lo[1]:.4g}, {lo[2]:.4g}] .. [{hi[0]:.4g}, {hi[1]:.4g}, {hi[2]:.4g}]"
        f"  (diagonal {info.bbox_diagonal:.4g})"
    )
    print(f"checked      {'all frames' if args.all_frames else 'frame 0'} in {dt:.2f} s")
    if seq.repair:
        print(f"repaired     {seq.repair}")
    for w in info.warnings:
        print(f"warning      {w}")
    return 0


# ----------------------------------------------------------------------------- analyze


def cmd_analyze(args: argparse.Namespace) -> int:
    _nonempty(args.out, "--out")
    t0 = time.perf_counter()
    seq = _open(args)
    t_open = time.perf_counter() - t0
    params = _analysis_params(args)
    if args.out is not None:
        check_output_file(args.out, seq.input_paths)
    _check_reference(seq, params.reference)
    t1 = time.perf_counter()
    res = Pipeline(seq, PipelineParams(analysis=params)).analysis(progress=_progress())
    t_an = time.perf_counter() - t1
    m = seq.n_faces
    live = ~res.flagged
    pct = np.percentile(res.stretch[live], [5, 25, 50, 75, 95]) if live.any() else np.zeros(5)
    print(f"sequence      {seq.source}: {seq.n_frames} frames, {seq.n_vertices} vertices, {m} faces")
    print(
        f"reference     frame {params.reference} ({seq.frame_names[params.reference]}); "
        f"singular values clamped to [{params.s_min:g}, {params.s_max:g}]"
    )
    print(
        "stretch s_t   p5 {:.4g}  p25 {:.4g}  median {:.4g}  p75 {:.4g}  p95 {:.4g}  max {:.4g}".format(
            *pct, float(res.stretch.max()) if m else 0.0
        )
    )
    if live.any():
        print(f"consistency   median {np.median(res.consistency[live]):.3f} (1 = same cross in every frame)")
    print(
        f"flagged       {int(res.flagged.sum())} face(s) never stretched"
        + (f", {int(res.degenerate.sum())} degenerate" if res.degenerate.any() else "")
    )
    ff = seq.n_frames * m
    print(
        f"time          open {t_open:.3f} s, read + analysis {t_an:.3f} s "
        f"(kernel {res.seconds * 1e3:.1f} ms, {ff / max(res.seconds, 1e-9) / 1e6:.0f} M face-frames/s)"
    )
    if args.out is not None:
        save_analysis(args.out, res, seq)
        print(f"wrote         {args.out}")
    return 0


# ----------------------------------------------------------------------------- field


def _add_analysis_args(p: argparse.ArgumentParser) -> None:
    d = AnalysisParams()
    p.add_argument(
        "--reference", type=int, default=d.reference, metavar="N", help=f"reference frame (default {d.reference})"
    )
    p.add_argument("--smin", type=float, default=d.s_min, help=f"lower clamp of singular values (default {d.s_min:g})")
    p.add_argument("--smax", type=float, default=d.s_max, help=f"upper clamp of singular values (default {d.s_max:g})")


def _add_field_args(p: argparse.ArgumentParser) -> None:
    d = FieldParams()
    g = p.add_argument_group("field smoothing")
    g.add_argument(
        "--alpha",
        type=float,
        default=d.alpha,
        help=f"0: smoothest field (plain MIQ), 1: the deformation field as is (default {d.alpha})",
    )
    g.add_argument("--solver", choices=("relaxed", "miq"), default=d.solver, help=f"default {d.solver}")
    g.add_argument(
        "--hard-constraints",
        action="store_true",
        help="fix faces whose curvature anisotropy exceeds --anisotropy in every pose",
    )
    g.add_argument(
        "--anisotropy",
        type=float,
        default=d.anisotropy_threshold,
        metavar="T",
        help=f"anisotropy threshold in [0, 1] (default {d.anisotropy_threshold})",
    )
    g.add_argument("--no-boundary-alignment", action="store_true", help="do not align the field to open boundaries")
    g.add_argument(
        "--curvature-weight",
        type=float,
        default=d.curvature_weight,
        help=f"weight of the curvature fallback, 0 disables (default {d.curvature_weight})",
    )
    g.add_argument("--soft-scale", type=float, default=d.soft_scale, help=f"default {d.soft_scale:g}")
    g.add_argument("--no-cancel-pairs", action="store_true", help="keep close +-1/4 singularity pairs")
    g.add_argument(
        "--reference-metric",
        action="store_true",
        help="compute the field and the map in the reference pose's metric, not the animation's averaged one",
    )
    g.add_argument(
        "--metric-mean",
        choices=("arithmetic", "logarithmic"),
        default=d.metric_mean,
        help=f"how the averaged metric averages the frames (default {d.metric_mean})",
    )


def _add_size_args(p: argparse.ArgumentParser) -> None:
    size = p.add_mutually_exclusive_group()
    size.add_argument(
        "--quads", type=int, metavar="N", help=f"target number of quads (default {ParamParams().target_quads})"
    )
    size.add_argument("--edge-length", type=float, metavar="L", help="target quad edge length (model units)")
    p.add_argument(
        "--no-optimize",
        action="store_true",
        help="keep the quad vertices where extraction put them (no optimisation over the animation)",
    )
    p.add_argument(
        "--optimize-steps", type=int, metavar="N", help=f"optimisation steps (default {QuadParams().iterations})"
    )
    p.add_argument(
        "--no-snap-tips",
        action="store_true",
        help="leave sharp tips (ears, hooves, fingertips) without a quad vertex on them",
    )
    p.add_argument(
        "--unfold",
        action="store_true",
        help="move the vertices of quads bent over on some frame until they are convex "
        "(fewer such quads, the others less square)",
    )
    p.add_argument(
        "--no-boundary-slide",
        action="store_true",
        help="keep the quad vertices on the input's open boundary where extraction put them",
    )
    p.add_argument(
        "--sizing",
        type=float,
        default=ParamParams().sizing,
        metavar="S",
        help="0 (default): quads of one size; up to 1: smaller where the surface bends or stretches most",
    )


def _analysis_params(args: argparse.Namespace) -> AnalysisParams:
    return AnalysisParams(
        reference=args.reference,
        s_min=args.smin,
        s_max=args.smax,
        keep_frame_stretch=getattr(args, "keep_frame_stretch", False),
    )


def _field_params(args: argparse.Namespace) -> FieldParams:
    return FieldParams(
        alpha=args.alpha,
        solver=args.solver,
        hard_constraints=args.hard_constraints,
        anisotropy_threshold=args.anisotropy,
        boundary_alignment=not args.no_boundary_alignment,
        curvature_weight=args.curvature_weight,
        soft_scale=args.soft_scale,
        cancel_pairs=not args.no_cancel_pairs,
        animation_metric=not args.reference_metric,
        metric_mean=args.metric_mean,
    )


def cmd_field(args: argparse.Namespace) -> int:
    _nonempty(args.out, "--out")
    times: dict[str, float] = {}
    t = time.perf_counter()
    seq = _open(args)
    ap = _analysis_params(args)
    fp = _field_params(args)  # validate before the long stages
    if args.out is not None:
        check_output_file(args.out, seq.input_paths)
    _check_reference(seq, ap.reference)
    times["open"] = time.perf_counter() - t
    pipe = Pipeline(seq, PipelineParams(analysis=ap, field=fp))
    res = pipe.field(progress=_progress())
    an = pipe.analysis()
    times.update(pipe.timings)
    V_ref = seq.frame(ap.reference)
    t = time.perf_counter()
    mis, _, _ = misalignment(V_ref, seq.faces, (V for _, V in seq.iter_frames()), res.theta, ap)
    mis0, _, _ = misalignment(V_ref, seq.faces, (V for _, V in seq.iter_frames()), an.theta_bar, ap)
    times["misalignment"] = time.perf_counter() - t
    v3 = int((res.singular_index > 0).sum())
    v5 = int((res.singular_index < 0).sum())
    other = int((np.abs(res.singular_index) > 1).sum())
    print(f"sequence       {seq.source}: {seq.n_frames} frames, {seq.n_vertices} vertices, {seq.n_faces} faces")
    print(
        f"field          solver {fp.solver}, alpha {fp.alpha:g}, {res.rounds} solve(s), "
        f"{res.cancelled_pairs} close pair(s) cancelled"
    )
    print(
        f"singularities  {res.n_singularities} interior: {v3} valence-3 (+1/4), {v5} valence-5 (-1/4)"
        + (f", {other} of higher order" if other else "")
        + (f"; {res.boundary_singular_vertices.size} boundary corner(s)" if res.boundary_singular_vertices.size else "")
    )
    src = np.bincount(res.constraint_source, minlength=3)
    print(f"constraints    {res.constrained_faces.size} hard face(s) ({src[1]} boundary, {src[2]} curvature)")
    print(f"energy         E = {res.energy:.4g}  (smooth {res.energy_smooth:.4g}, soft {res.energy_soft:.4g})")
    print(f"misalignment   {mis:.2f} deg to the frames' ideal crosses (analysis field: {mis0:.2f} deg)")
    print("time           " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items()))
    if args.out is not None:
        save_field(args.out, res, an, seq)
        print(f"wrote          {args.out}")
    return 0


# ----------------------------------------------------------------------------- param


def _quad_params(args: argparse.Namespace) -> QuadParams:
    q = QuadParams(
        snap_tips=not getattr(args, "no_snap_tips", False),
        unfold=bool(getattr(args, "unfold", False)),
        slide_boundary=not getattr(args, "no_boundary_slide", False),
    )
    if getattr(args, "no_optimize", False):
        return q.replace(optimize=False)
    if getattr(args, "optimize_steps", None) is not None:
        return q.replace(iterations=args.optimize_steps)
    return q


def _param_params(args: argparse.Namespace) -> ParamParams:
    # 0 is refused like any other non-positive size (it is not "the default")
    if args.quads is not None and args.quads < 1:
        raise ParameterError(f"--quads must be a positive number of quads, got {args.quads}")
    if args.edge_length is not None and not args.edge_length > 0:
        raise ParameterError(f"--edge-length must be a positive length, got {args.edge_length:g}")
    return ParamParams(
        target_quads=args.quads if args.quads is not None else ParamParams().target_quads,
        edge_length=args.edge_length if args.edge_length is not None else 0.0,
        boundary_alignment=not args.no_boundary_alignment,
        sizing=getattr(args, "sizing", ParamParams().sizing),
    )


def cmd_param(args: argparse.Namespace) -> int:
    _nonempty(args.out, "--out")
    times: dict[str, float] = {}
    t = time.perf_counter()
    pp = _param_params(args)
    seq = _open(args)
    ap = _analysis_params(args)
    fp = _field_params(args)
    if args.out is not None:
        check_output_file(args.out, seq.input_paths)
    _check_reference(seq, ap.reference)
    _check_size(seq, pp, ap.reference)
    times["open"] = time.perf_counter() - t
    pipe = Pipeline(seq, PipelineParams(analysis=ap, field=fp, param=pp))
    res = pipe.parametrization(progress=_progress())
    field = pipe.field_used()
    times.update(pipe.timings)
    times["parametrization"] = times.pop("param")
    rep = res.report
    print(f"sequence       {seq.source}: {seq.n_frames} frames, {seq.n_vertices} vertices, {seq.n_faces} faces")
    print(
        f"field          {field.n_singularities} singularities ({res.cancelled_pairs} pair(s) closer than the grid "
        f"spacing cancelled -> {res.singular_vertices.size})"
    )
    target = f"{pp.edge_length:g} edge length" if pp.edge_length > 0 else f"{pp.target_quads} quads"
    print(
        f"grid           target {target}; scale h = {res.h:.4g} ({1 / res.h:.4g} per quad edge); "
        f"quads ~ {rep.quads_estimate:.0f}"
    )
    print(f"seams          {len(res.cut.arcs)} arc(s), {int(res.cut.cut_edge.sum())} edge(s)")
    print(
        f"validity       {rep.flipped} flipped, {rep.degenerate} degenerate UV triangle(s); integer residual "
        f"{rep.integer_residual:.2e} (seams {rep.seam_residual:.2e}, singular {rep.singular_residual:.2e}, "
        f"boundary {rep.boundary_residual:.2e})"
    )
    print(
        f"distortion     angle mean {rep.angle_distortion_mean:.3g} max {rep.angle_distortion_max:.3g}; "
        f"area |log| p95 {rep.area_distortion_p95:.3g}"
    )
    print(f"rounding       {res.rounds} batch(es), {res.stiffening} stiffening solve(s)")
    print("time           " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items()))
    print(
        "               parametrization: "
        + ", ".join(
            f"{k} {v:.2f}" + ("" if isinstance(v, float) else "")
            for k, v in res.timings.items()
            if isinstance(v, float)
        )
    )
    if args.out is not None:
        save_param(args.out, res, seq)
        print(f"wrote          {args.out}")
    return 0


# ----------------------------------------------------------------------------- run


def _run_inputs(args: argparse.Namespace) -> tuple[MeshSequence, PipelineParams, Project, list]:
    """Sequence and parameters of ``run``: from the command line, or from --project."""
    if args.project:
        if args.sequence or args.demo is not None:
            raise InputError("give either SEQUENCE/--demo or --project, not both")
        proj = load_project(args.project)
        seq = proj.open_sequence()
        return seq, proj.params, proj, [*seq.input_paths, args.project]
    seq = _open(args)
    params = _pipeline_params(args)
    proj = Project(
        path=str(Path(args.sequence).resolve()) if args.sequence else None,
        demo=args.demo,
        pattern=args.pattern,
        frames=args.frames,
        base=args.base,
        prim=args.prim,
        params=params,
    )
    return seq, params, proj, seq.input_paths


def _pipeline_params(args: argparse.Namespace) -> PipelineParams:
    return PipelineParams(_analysis_params(args), _field_params(args), _param_params(args), _quad_params(args))


def _check_reference(seq: MeshSequence, reference: int) -> None:
    if reference >= seq.n_frames:
        raise ParameterError(f"Reference frame (reference) must be in [0, {seq.n_frames - 1}], got {reference}")


def _run_formats(text: str) -> tuple[str, ...]:
    """The export formats of ``run --formats``, refused when one is unknown."""
    formats = tuple(f.strip() for f in text.split(",") if f.strip())
    bad = sorted(set(formats) - set(EXPORT_FORMATS))
    if bad:
        raise ParameterError(f"unknown format(s) {', '.join(bad)}; choose from {', '.join(EXPORT_FORMATS)}")
    return formats


def cmd_run(args: argparse.Namespace) -> int:
    _nonempty(args.out, "--out")
    _nonempty(args.save_project, "--save-project")
    _nonempty(args.project, "--project")
    _check_samples(args.samples)
    formats = _run_formats(args.formats)
    t0 = time.perf_counter()
    seq, params, proj, inputs = _run_inputs(args)
    t_open = time.perf_counter() - t0
    # every output location is checked before the long stages
    out = check_output_folder(args.out, inputs, overwrite=args.overwrite)
    if args.save_project:
        check_output_file(args.save_project, inputs)
    _check_reference(seq, params.analysis.reference)
    _check_size(seq, params.param, params.analysis.reference)
    report, n_written = _run_staged(out, args, seq, params, formats, t_open)
    if args.save_project:
        save_project(args.save_project, proj)
        n_written += 1
    print(
        "time           "
        + ", ".join(f"{k} {v:.2f} s" for k, v in report["timings"].items())
        + f"; total {time.perf_counter() - t0:.2f} s"
    )
    print(f"wrote          {n_written} file(s) in {out}")
    return 0


def _run_staged(
    out: Path, args: argparse.Namespace, seq: MeshSequence, params: PipelineParams, formats, t_open: float
) -> tuple[dict, int]:
    """:func:`_run_into` a temporary folder beside ``out``, put in place when complete.

    An error or Ctrl-C leaves no partial output.
    """
    staged = StagedFolder(out)
    try:
        with staged as tmp:
            result = _run_into(tmp, args, seq, params, formats, t_open)
            staged.commit()
    except KeyboardInterrupt:
        raise KeyboardInterrupt(f"the unfinished output was removed, {out} was not written") from None
    except OSError as exc:  # disk full, a folder removed meanwhile: name the final path, not the temporary one
        name = str(exc.filename or "")
        if staged.tmp is not None and name.startswith(str(staged.tmp)):
            name = str(out) + name[len(str(staged.tmp)) :]
        raise OutputError(
            f"cannot be written ({exc.strerror or exc}); nothing was written to {out}", name or out
        ) from None
    return result


@dataclass
class _Baseline:
    """Plain MIQ's quad mesh in ``run --baseline`` and the facts the report keeps of it."""

    qm: QuadMesh
    info: dict


def _run_into(
    out: Path, args: argparse.Namespace, seq: MeshSequence, params: PipelineParams, formats, t_open: float
) -> tuple[dict, int]:
    """The stages of ``run``, writing into ``out``; prints the summary, returns the report and file count."""
    pipe = Pipeline(seq, params)
    prog = _progress()
    qm = pipe.run(progress=prog)
    t = time.perf_counter()
    files = export_animation(out, seq, qm, formats, prog)
    save_field(out / "field.npz", pipe.field_used(), pipe.analysis(), seq)
    save_param(out / "param.npz", pipe.parametrization(), seq)
    timings = {"open": t_open, **pipe.timings, "export": time.perf_counter() - t}
    base = None
    if args.baseline:
        t = time.perf_counter()
        base = _run_baseline(seq, params, qm)
        timings["baseline"] = time.perf_counter() - t
        # the baseline's quad animation too, in the same formats, to compare in Blender
        files += export_animation(out / "baseline", seq, base.qm, formats, _progress())
    evaluation = {}
    if not args.no_evaluate:
        t = time.perf_counter()
        evaluation["ours"] = _evaluate(seq, qm, args.samples, "ours")
        if base is not None:
            evaluation["baseline"] = _evaluate(seq, base.qm, args.samples, "plain MIQ")
        timings["evaluation"] = time.perf_counter() - t
    report = _run_report(seq, pipe, qm, timings, base, evaluation)
    n_written = len(files) + 3
    if not args.no_report:
        t = time.perf_counter()
        images = _report_images(out, seq, pipe, qm, evaluation, None if base is None else base.qm)
        report["timings"]["report"] = round(time.perf_counter() - t, 4)
        report["evaluation"] = {k: {"summary": v["summary"]} for k, v in evaluation.items()}
        write_report(out, report, images)
        del report["evaluation"]
        n_written += 2 + len(images)
    save_json(out / "report.json", report)
    _print_run_summary(seq, pipe, qm, base, evaluation)
    return report, n_written


def _run_baseline(seq: MeshSequence, params: PipelineParams, qm: QuadMesh) -> _Baseline:
    """Plain MIQ on the reference pose at the quad count of ours."""
    b_field, b_pr, b_qm = baseline_quads(seq, params, params.param.target_quads, _progress(), match=qm.Q.shape[0])
    info = {
        "quads": int(b_qm.Q.shape[0]),
        "singularities": b_field.n_singularities,
        "flipped": b_pr.report.flipped,
        "validity": b_qm.report.get("validity"),
    }
    return _Baseline(qm=b_qm, info=info)


def _run_report(
    seq: MeshSequence, pipe: Pipeline, qm: QuadMesh, timings: dict, base: _Baseline | None, evaluation: dict
) -> dict:
    """The content of report.json."""
    field, pr = pipe.field_used(), pipe.parametrization()
    report: dict[str, Any] = {
        "version": __version__,
        "input": seq.source,
        "frames": seq.n_frames,
        "faces": seq.n_faces,
        "input_repaired": seq.repair,
        "parameters": pipe.params.to_dict(),
        "timings": {k: round(v, 4) for k, v in timings.items()},
        "field": {
            "singularities": field.n_singularities,
            "valence3": int((field.singular_index > 0).sum()),
            "valence5": int((field.singular_index < 0).sum()),
        },
        "parametrization": {
            "flipped": pr.report.flipped,
            "degenerate": pr.report.degenerate,
            "integer_residual": pr.report.integer_residual,
            "h": pr.h,
        },
        "quads": {k: v for k, v in qm.report.items() if k != "missing_faces"},
    }
    if base is not None:
        report["baseline"] = base.info
    for key, res in evaluation.items():
        report.setdefault(key, {}).update(frames=res["frames"], summary=res["summary"])
    return report


def _print_run_summary(
    seq: MeshSequence, pipe: Pipeline, qm: QuadMesh, base: _Baseline | None, evaluation: dict
) -> None:
    field, pr, r = pipe.field_used(), pipe.parametrization(), qm.report
    chi_in = seq.info().euler_characteristic
    print(f"sequence       {seq.source}: {seq.n_frames} frames, {seq.n_faces} faces (euler char. {chi_in})")
    metric = "the animation's averaged metric" if field.metric is not None else "the reference pose's metric"
    print(f"field          {field.n_singularities} singularities (alpha {pipe.params.field.alpha:g}; in {metric})")
    released = int(pr.timings.get("integers released", 0))
    print(
        f"parametrized   {pr.report.flipped} flipped UV triangle(s), integer residual {pr.report.integer_residual:.1e}"
        + (f" ({released} rounded integers contradicted the seams: left to them)" if released else "")
    )
    print(
        f"quad mesh      {r['quads']} quads, {r['vertices']} vertices, {r['irregular_vertices']} irregular, "
        f"euler char. {r['euler_characteristic']}, {r['non_manifold_edges']} non-manifold edge(s), "
        f"{r['squares_missing']} square(s) not extracted, {r.get('clipped_at_boundary', 0)} clipped at the "
        "boundary"
    )
    _print_validity("quad mesh", r)
    if base is not None:
        _print_validity("baseline", base.qm.report)
    if evaluation:
        _print_metrics_table([(v["label"][:12], v["summary"]) for v in evaluation.values()])


def _print_validity(label: str, r: dict) -> None:
    """One line: valid or what is wrong, and what was repaired or left out."""
    v = r.get("validity") or {}
    repaired = [
        f"{r[k]} {k.replace('_', ' ')}" for k in ("filled_quads", "chords_inserted", "fragments_dropped") if r.get(k)
    ]
    if v.get("components_dropped"):
        repaired.append(f"{v['components_dropped']} component(s) too small for a quad left out")
    if r.get("fallback_components"):
        repaired.append(
            f"{len(r['fallback_components'])} component(s) the map could not serve quadrangulated from their "
            "decimated triangles (split in three or paired, not field-aligned)"
        )
    if r.get("handles_joined"):
        repaired.append(f"{r['handles_joined']} thin handle(s) left out by the map joined by a tube of quads")
    if r.get("stumps_grown"):
        across = f" (up to {2 * WIDE_TUBE_RADIUS_QUAD_EDGES:g} quad edges across: no map tried covered them)"
        wide = across if r.get("wide_tubes_because") else ""
        repaired.append(f"{r['stumps_grown']} thin part(s) the map left uncovered covered by a tube of quads{wide}")
    cover = r.get("tips_for_coverage") or {}
    if cover.get("snapped"):
        repaired.append(
            f"{cover['snapped']} quad vertex(es) put on tips the quads cut across, to cover "
            f"{cover['uncovered_quads_before']:g} quads' area of input left uncovered"
        )
    if r.get("singularity_distance_raised_to"):
        repaired.append(
            f"singularity pairs cancelled up to {r['singularity_distance_raised_to']:g} quad edges: "
            f"at the default, {r['singularity_distance_raised_because']}"
        )
    if r.get("hard_constraints_released"):
        repaired.append(f"quads from the field without hard constraints: with them, {r['hard_constraints_released']}")
    if r.get("refined_where_coarse"):
        repaired.append(f"quads made smaller where the grid was too coarse: at one size, {r['refined_because']}")
    if r.get("target_raised_to"):
        repaired.append(f"made at {r['target_raised_to']} quads: at the target, {r['target_raised_because']}")
    if r.get("components_made_finer"):
        repaired.append(f"{len(r['components_made_finer'])} component(s) from a finer map")
    if r.get("grid_too_small"):
        repaired.append(f"the grid at the target is too small for the field: {r['grid_too_small']}")
    if r.get("maps_made", 1) > 1:
        spent = ", the most a run makes (the rest of the search skipped)" if r.get("map_budget_spent") else ""
        repaired.append(f"{r['maps_made']} maps solved to find one that holds{spent}")
    if v.get("fold_region_triangles"):
        repaired.append(
            f"{v['map_flipped']} folded map triangle(s) and {v['fold_region_triangles']} around them "
            "left out and filled"
        )
    if r.get("boundary_detours_closed"):
        repaired.append(f"{r['boundary_detours_closed']} notch(es) or channel(s) at the boundary closed")
    opt = r.get("optimization") or {}
    if opt.get("reverted_because"):
        repaired.append(f"optimisation over the frames dropped: it left {opt['reverted_because']}")
    elif opt.get("shortened_because"):
        repaired.append(f"optimisation over the frames shortened to {opt.get('iterations_allowed')} steps")
    tips = r.get("tips") or {}
    if tips.get("snapped"):
        repaired.append(
            f"{tips['snapped']} vertex(es) put on sharp tips (farthest input vertex "
            f"{tips['farthest_before']:.2f} -> {tips['farthest_after']:.2f} quad edges from the quads)"
        )
    elif tips.get("reverted_because"):
        repaired.append(f"tips left: snapping them left {tips['reverted_because']}")
    unf = r.get("unfold") or {}
    if unf.get("bent_before"):
        kept = unf["bent_before"] if unf.get("reverted_because") else unf["bent_after"]
        repaired.append(
            f"{unf['bent_before']} quad(s) bent over on some frame, {kept} left bent"
            + (f" (unfolding them left {unf['reverted_because']})" if unf.get("reverted_because") else "")
        )
    state = "valid" if v.get("valid") else "NOT VALID: " + "; ".join(v.get("problems", ["not checked"]))
    print(
        ("validity" if label == "quad mesh" else f"{label} check").ljust(15)
        + state
        + (f" ({', '.join(repaired)})" if repaired else "")
    )


def _report_images(out: Path, seq, pipe, qm, evaluation: dict, base_qm) -> dict[str, str]:
    """PNGs of the report: per-frame curves, stretch map, quad mesh on a few frames."""

    images = {}
    if evaluation:
        series = {v["label"]: v["frames"] for v in evaluation.values()}
        plot_per_frame(series, out / "per_frame.png")
        images["Per-frame Hausdorff distance and corner-angle deviation"] = "per_frame.png"
    an = pipe.analysis()
    ref = pipe.params.analysis.reference
    V0 = seq.frame(ref)
    rot = view_rotation(V0)
    render(
        V0,
        seq.faces,
        out / "stretch.png",
        face_values=an.stretch,
        rotation=rot,
        title=f"average stretch s_t (reference frame {ref})",
    )
    images["Stretch map"] = "stretch.png"
    shown = sorted({0, seq.n_frames // 2, seq.n_frames - 1})
    for i in shown:
        V = seq.frame(i)
        P = carry(V, seq.faces, qm.face, qm.bary)
        render(V, seq.faces, out / f"quads_{i:04d}.png", quads=(P, qm.Q), rotation=rot, title=f"ours, frame {i}")
        images[f"Quad mesh, frame {i}"] = f"quads_{i:04d}.png"
        if base_qm is not None:
            Pb = carry(V, seq.faces, base_qm.face, base_qm.bary)
            render(
                V,
                seq.faces,
                out / f"baseline_{i:04d}.png",
                quads=(Pb, base_qm.Q),
                rotation=rot,
                title=f"plain MIQ, frame {i}",
            )
            images[f"Plain MIQ quad mesh, frame {i}"] = f"baseline_{i:04d}.png"
    return images


# ----------------------------------------------------------------------------- evaluation


def _print_metrics_table(rows: list[tuple[str, dict]]) -> None:
    print(
        f"{'mesh':12} {'quads':>6} {'H mean':>8} {'H max':>8} {'d mean':>8} {'ang ref':>8} {'ang grow':>8} "
        f"{'ang mean':>8} {'minSJ':>6}"
    )
    for name, s in rows:
        print(
            f"{name:12} {s['quads']:6d} {100 * s['hausdorff_rel_mean']:7.3f}% {100 * s['hausdorff_rel_max']:7.3f}% "
            f"{100 * s['mean_dist_rel_mean']:7.4f}% {s['angle_dev_deg_reference']:7.2f}d "
            f"{s['angle_dev_growth_deg']:+7.2f}d {s['angle_dev_deg_mean']:7.2f}d {s['min_scaled_jacobian']:6.2f}"
        )
    print(
        "H: sampled symmetric Hausdorff, d: mean distance (both / bounding-box diagonal); ang: mean |corner - 90 deg| "
        "on the reference frame, its growth over the animation, and its mean"
    )


def _evaluate(seq, qm, samples, label):
    frames = evaluate_frames(seq, qm.Q, qm.face, qm.bary, samples, progress=_progress())
    summ = summarize(frames)
    summ["quads"] = int(qm.Q.shape[0])
    return {"label": label, "frames": [f.to_dict() for f in frames], "summary": summ}


def cmd_evaluate(args) -> int:
    if args.demo is not None and Path(args.demo).suffix.lower() in MESH_EXTENSIONS:
        args.sequence, args.demo = args.demo, "bending-tube"  # "--demo QUADS.obj": the file is not a demo name
    if args.quads_file is None:  # "aaquad evaluate --demo QUADS.obj"
        if args.demo is None or not args.sequence:
            raise InputError("give SEQUENCE and QUADS.obj (or --demo and QUADS.obj)")
        args.quads_file, args.sequence = args.sequence, None

    _nonempty(args.out, "--out")
    _check_samples(args.samples)
    seq = _open(args)
    mesh = read_mesh(args.quads_file)
    if args.out is not None:
        check_output_file(args.out, [*seq.input_paths, args.quads_file])
    polys = mesh.face_map
    counts = np.bincount(polys)
    if not np.all(counts == 2):
        raise InputError("is not a pure quad mesh (every face must have 4 vertices)", args.quads_file)
    T = mesh.F.reshape(-1, 2, 3)
    Q = np.concatenate([T[:, 0, :], T[:, 1, 2:3]], axis=1)  # fan (0 1 2)(0 2 3) -> (0 1 2 3)
    face, bary, dist = embed_points(seq.frame(0), seq.faces, mesh.V)
    diag = seq.info().bbox_diagonal
    qm = QuadMesh(V=mesh.V, Q=Q, face=face, bary=bary, report=quad_mesh_report(Q, mesh.V.shape[0]))
    res = _evaluate(seq, qm, args.samples, Path(args.quads_file).name)
    print(f"sequence       {seq.source}: {seq.n_frames} frames")
    print(
        f"quad mesh      {args.quads_file}: {Q.shape[0]} quads, {mesh.V.shape[0]} vertices; embedded on frame 0 by "
        f"closest point (largest distance {dist.max() / diag * 100:.3f}% of the diagonal)"
    )
    _print_metrics_table([(res["label"][:12], res["summary"])])
    if args.out is not None:
        save_json(args.out, res)
        print(f"wrote          {args.out}")
    return 0


def cmd_compare(args) -> int:
    _nonempty(args.out, "--out")
    _check_samples(args.samples)
    params = _pipeline_params(args)
    seq = _open(args)
    if args.out is not None:
        check_output_file(args.out, seq.input_paths)
    _check_reference(seq, params.analysis.reference)
    _check_size(seq, params.param, params.analysis.reference)
    t = time.perf_counter()
    ours = Pipeline(seq, params).run(progress=_progress())
    t_ours = time.perf_counter() - t
    t = time.perf_counter()
    _, _, base = baseline_quads(seq, params, params.param.target_quads, _progress(), match=ours.Q.shape[0])
    t_base = time.perf_counter() - t
    r_ours = _evaluate(seq, ours, args.samples, "ours")
    r_base = _evaluate(seq, base, args.samples, "plain MIQ")
    print(
        f"sequence       {seq.source}: {seq.n_frames} frames, {seq.n_faces} faces; ours {t_ours:.1f} s, "
        f"baseline {t_base:.1f} s"
    )
    _print_metrics_table([("ours", r_ours["summary"]), ("plain MIQ", r_base["summary"])])
    if args.out is not None:
        save_json(args.out, {"parameters": params.to_dict(), "ours": r_ours, "baseline": r_base})
        print(f"wrote          {args.out}")
    return 0


# ----------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="aaquad",
        description="Animation-aware quad meshing "
        "(Marcias et al., SGP 2013): quad meshes that follow how a surface deforms.",
    )
    parser.add_argument("--version", action="version", version=f"aaquad {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("info", help="validate and describe a sequence")
    _add_sequence_args(p)
    p.add_argument("--all-frames", action="store_true", help="read and check every frame, not only frame 0")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("analyze", help="local deformation analysis (per-face stretch and ideal cross)")
    _add_sequence_args(p)
    _add_analysis_args(p)
    p.add_argument("--keep-frame-stretch", action="store_true", help="store the per-frame stretch (frames, faces)")
    p.add_argument("--out", metavar="FILE.npz", help="write the analysis")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("field", help="smooth the cross field (energy (1)): singularities, energy, misalignment")
    _add_sequence_args(p)
    _add_analysis_args(p)
    _add_field_args(p)
    p.add_argument("--out", metavar="FILE.npz", help="write the field")
    p.set_defaults(func=cmd_field)

    p = sub.add_parser("param", help="seamless integer-grid parametrization guided by the field (MIQ)")
    _add_sequence_args(p)
    _add_analysis_args(p)
    _add_field_args(p)
    _add_size_args(p)
    p.add_argument("--out", metavar="FILE.npz", help="write the parametrization")
    p.set_defaults(func=cmd_param)

    p = sub.add_parser("evaluate", help="measure any quad mesh carried over the animation (closest point on frame 0)")
    _add_sequence_args(p)
    p.add_argument("quads_file", metavar="QUADS.obj", nargs="?", help="a pure quad mesh of the reference frame")
    p.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"surface samples per mesh and frame (default {DEFAULT_SAMPLES})",
    )
    p.add_argument("--out", metavar="FILE.json", help="write per-frame figures")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("compare", help="ours against plain MIQ on the reference pose, at the same quad count")
    _add_sequence_args(p)
    _add_analysis_args(p)
    _add_field_args(p)
    _add_size_args(p)
    p.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"surface samples per mesh and frame (default {DEFAULT_SAMPLES})",
    )
    p.add_argument("--out", metavar="FILE.json", help="write per-frame figures of both")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("run", help="everything: field, quad mesh, carried over the frames, exported")
    _add_sequence_args(p)
    _add_analysis_args(p)
    _add_field_args(p)
    _add_size_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--formats", default=",".join(EXPORT_FORMATS), help=f"comma-separated: {', '.join(EXPORT_FORMATS)}")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty output folder")
    p.add_argument(
        "--baseline",
        action="store_true",
        help="also run plain MIQ on the reference pose at the same quad count, and compare",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"surface samples per mesh and frame (default {DEFAULT_SAMPLES})",
    )
    p.add_argument("--no-evaluate", action="store_true", help="skip the per-frame Hausdorff / angle evaluation")
    p.add_argument("--no-report", action="store_true", help="skip report.md / report.html and their PNGs")
    p.add_argument("--project", metavar="FILE", help="read the input and every parameter from a project file")
    p.add_argument("--save-project", metavar="FILE", help="write the input and parameters to a project file")
    p.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0, 2 bad input or parameter, 130 interrupted)."""
    parser = build_parser()
    try:
        args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    except SystemExit as exc:  # --help, --version, or a usage error already printed
        return int(exc.code or 0)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2

    def show_warning(message, category, filename, lineno, file=None, line=None):
        print(f"warning: {message}", file=sys.stderr)

    warnings.showwarning = show_warning
    try:
        return int(args.func(args) or 0)
    except (AaquadError, ParameterError) as exc:
        print(f"aaquad {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a location that failed although it was checked (disk full, removed meanwhile)
        where = f"{exc.filename}: " if exc.filename else ""
        print(
            f"aaquad {args.command}: error: {where}cannot be written or read ({exc.strerror or exc})", file=sys.stderr
        )
        return 2
    except KeyboardInterrupt as exc:
        print("aaquad: interrupted" + (f"; {exc.args[0]}" if exc.args else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
