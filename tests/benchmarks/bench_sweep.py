"""Benchmark: validity of the quad mesh over many sizes and inputs (run by hand).

    .venv/bin/python tests/benchmarks/bench_sweep.py SEQUENCE [SEQUENCE ...] [--targets 12]
        [--min 300 --max 30000] [--frames 0:1000:8] [--subdivide] [--corpus]
        [--random-params N --seed S] [--edge-lengths] [--baseline]

For each sequence (``--subdivide`` adds each one after a 1-to-4 midpoint subdivision
of every frame, ``--corpus`` adds the generated robustness corpus) and each target
(log-spaced from --min to --max), runs the pipeline from the field to the quads and
prints one line: exit, flipped UV triangles the quads were taken from (and the
map's, and the triangles left out around them), Euler characteristic against the
expected one, boundary loops, new holes, squares not extracted and filled, quads
against the target, the farthest input vertex from the quads and quad point from the
input in quad edges (over 4 frames; not part of the validity), maps solved (the
first, its variants and every retry), seconds (map + extraction; the analysis and
field are computed once per sequence and printed on its header line).
``--random-params N`` makes, instead, N runs per sequence (and per corpus mesh,
targets up to ``--corpus-max``) at parameters a user may set drawn at random
(reference frame, alpha, solver, hard constraints, boundary alignment, pair
cancelling, sizing) and targets log-uniform in [--min, --max], each timed from the
analysis on. ``--edge-lengths`` asks each run for the quad edge length of its target
(sqrt(reference area / target)) instead of the count; ``--baseline`` makes the
plain-MIQ baseline's quads (:func:`~core.evaluation.baseline.baseline_quads`, on the
reference pose) instead of ours. Closes with ``N runs, N valid``.
"""

from __future__ import annotations

import argparse
import random
import time
import traceback


def subdivided(seq):
    """The sequence after one 1-to-4 midpoint subdivision of every frame (same connectivity)."""
    import numpy as np

    from core.geometry import edge_topology
    from core.io.sequence import MeshSequence

    F = seq.faces
    topo = edge_topology(F)
    n = seq.n_vertices
    e = topo.face_edges + n  # new vertex of each edge
    F2 = np.concatenate(
        [
            np.stack([F[:, 0], e[:, 0], e[:, 2]], 1),
            np.stack([F[:, 1], e[:, 1], e[:, 0]], 1),
            np.stack([F[:, 2], e[:, 2], e[:, 1]], 1),
            e,
        ]
    )
    frames = seq.load_all()
    mid = 0.5 * (frames[:, topo.edges[:, 0]] + frames[:, topo.edges[:, 1]])
    return MeshSequence.from_arrays(
        np.concatenate([frames, mid], axis=1), F2, list(seq.frame_names), source=f"{seq.source} (subdivided)"
    )


#: set by --edge-lengths: each run asks for the edge length of its target instead
EDGE_LENGTHS = False
#: set by --baseline: each run makes the plain-MIQ baseline's quads instead of ours
BASELINE = False


def run_one(pipe, target: int) -> tuple[str, dict | None, dict | None, float]:
    """Field -> quads at one target (or its edge length, sqrt(reference area /
    target), with :data:`EDGE_LENGTHS`); returns (exit, check, extraction report,
    seconds)."""
    import numpy as np

    from core.errors import AaquadError
    from core.geometry import face_areas
    from core.quads.check import check_quad_mesh

    p = pipe.params
    if EDGE_LENGTHS:
        area = face_areas(pipe.seq.frame(p.analysis.reference), pipe.seq.faces).sum()
        p = type(p)(p.analysis, p.field, p.param.replace(edge_length=float(np.sqrt(area / target))))
    else:
        p = type(p)(p.analysis, p.field, p.param.replace(target_quads=target))
    t = time.perf_counter()
    try:
        if BASELINE:
            from core.evaluation.baseline import baseline_quads

            _, pr, qm = baseline_quads(pipe.seq, p, p.param.target_quads)
        else:
            pr = pipe.parametrization(p)
            qm = pipe.quads(p)
    except AaquadError as exc:
        return f"error: {exc}", None, None, time.perf_counter() - t
    except Exception as exc:  # noqa: BLE001 - the sweep counts crashes, it does not stop at one
        return (
            f"CRASH {type(exc).__name__}: {exc} [{traceback.extract_tb(exc.__traceback__)[-1].name}]",
            None,
            None,
            time.perf_counter() - t,
        )
    dt = time.perf_counter() - t
    conn = pipe.connection(p)
    v = qm.report.get("validity", {})
    # folded triangles the quads were taken from (none: folds are left out and filled)
    chk = check_quad_mesh(conn.V, conn.F, qm.Q, qm.V, qm.face, 1.0 / pr.h, v.get("flipped", pr.report.flipped))
    chk["map_flipped"] = pr.report.flipped
    chk["fold_region"] = v.get("fold_region_triangles", 0)
    idx = np.unique(np.rint(np.linspace(0, pipe.seq.n_frames - 1, FARTHEST_FRAMES)).astype(int))
    chk["farthest"] = farthest([pipe.seq.frame(i) for i in idx], conn.F, qm)
    return "ok", chk, qm.report, dt


#: frames (spread evenly) the farthest distances are measured on
FARTHEST_FRAMES = 4


def farthest(frames, F, qm) -> tuple[float, float]:
    """Largest over ``frames`` (each (n, 3), the quads carried onto them), in quad
    edges (the quads' mean edge length on the reference, not the map's nominal one:
    a refined or merged mesh is finer than that): the farthest input vertex from the
    quads, and the farthest quad point (corners, edge midpoints, centres) from the
    input. The validity check bounds the input's *area* farther than a quad edge, on
    the reference only; these tell how far a thin tip cut off or a fan across a fold
    region goes on any frame."""
    import numpy as np

    from core.geometry import carry, point_mesh_distances, quads_to_triangles

    if qm.Q.size == 0:
        return float("inf"), float("inf")
    h = 1.0 / float(np.linalg.norm(qm.V[qm.Q] - qm.V[np.roll(qm.Q, -1, axis=1)], axis=2).mean())
    T = quads_to_triangles(qm.Q)
    far_in = far_quads = 0.0
    for V in frames:
        P = carry(V, F, qm.face, qm.bary)
        corners = P[qm.Q]  # (f, 4, 3)
        samples = np.concatenate(
            [P[np.unique(qm.Q)], 0.5 * (corners + np.roll(corners, -1, axis=1)).reshape(-1, 3), corners.mean(axis=1)]
        )
        far_in = max(far_in, float(point_mesh_distances(V, P, T).max()))
        far_quads = max(far_quads, float(point_mesh_distances(samples, V, F).max()))
    return far_in * h, far_quads * h


def sweep(name: str, seq, targets: list[int]) -> tuple[int, int]:
    from core.pipeline import Pipeline

    pipe = Pipeline(seq)
    t = time.perf_counter()
    pipe.field()
    info = seq.info()
    print(
        f"{name}: {seq.n_frames} frames, {seq.n_faces} faces, {info.n_components} components, "
        f"boundary loops {list(info.boundary_loop_lengths)[:8]}, chi {info.euler_characteristic}; "
        f"analysis + field {time.perf_counter() - t:.1f} s",
        flush=True,
    )
    valid = 0
    for q in targets:
        valid += _report(q, *run_one(pipe, q))
    return len(targets), valid


def _report(q: int, status: str, chk: dict | None, rep: dict | None, dt: float) -> bool:
    """Print one run's line; returns whether it is valid."""
    if chk is None or rep is None:
        print(f"  {q:6d}: {status}  ({dt:.1f} s)", flush=True)
        return False
    ok = status == "ok" and chk["valid"]
    raised = f", made at {rep['target_raised_to']}" if rep.get("target_raised_to") else ""
    if rep.get("refined_where_coarse"):
        raised += ", refined where coarse"
    if rep.get("components_made_finer"):
        raised += f", {len(rep['components_made_finer'])} components finer"
    if rep.get("singularity_distance_raised_to"):
        raised += f", pairs cancelled to {rep['singularity_distance_raised_to']:g}"
    if rep.get("tips_for_coverage"):
        raised += f", {rep['tips_for_coverage']['snapped']} tips snapped to cover"
    if rep.get("fallback_components"):
        raised += f", {len(rep['fallback_components'])} components by the fallback"
    if rep.get("hard_constraints_released"):
        raised += ", hard constraints released"
    if rep.get("handles_joined"):
        raised += f", {rep['handles_joined']} handles joined"
    if rep.get("map_budget_spent"):
        raised += ", map budget spent"
    if rep.get("grid_too_small"):
        raised += ", grid too small for the field"
    print(
        f"  {q:6d}: {'valid  ' if ok else 'INVALID'} flipped used {chk['flipped']} (map {chk['map_flipped']}, "
        f"{chk['fold_region']} triangles left out), chi {chk['euler_characteristic']}"
        f"/{chk['expected_euler_characteristic']}, loops {chk['boundary_loops']}, new holes {chk['new_holes']}, "
        f"uncovered {chk['uncovered_quads']:g}, missing {rep.get('squares_missing', 0)}, "
        f"filled {rep.get('filled_quads', 0)}, boundary detours closed {rep.get('boundary_detours_closed', 0)}, "
        f"dropped comps {chk['components_dropped']}, quads {chk['quads']} ({chk['quads'] / q - 1:+.0%}{raised}), "
        f"farthest input/quads {chk['farthest'][0]:.1f}/{chk['farthest'][1]:.1f} quad edges, "
        f"maps {rep.get('maps_made', '?')}, {dt:.1f} s" + ("" if ok else f"  [{'; '.join(chk['problems'])}]"),
        flush=True,
    )
    return ok


def random_params(rng, n_frames: int, lo: float, hi: float):
    """Parameters a user may set (reference frame, alpha, solver, hard constraints and
    their threshold, boundary alignment, pair cancelling, sizing) drawn at random,
    with a target log-uniform in [lo, hi]; returns (params, target, description)."""
    import numpy as np

    from core.params import PipelineParams

    p0 = PipelineParams()
    analysis = p0.analysis.replace(reference=rng.randrange(n_frames))
    field = p0.field.replace(
        alpha=round(rng.uniform(0.0, 1.0), 2),
        solver=rng.choice(["relaxed", "miq"]),
        hard_constraints=rng.random() < 0.4,
        anisotropy_threshold=round(rng.uniform(0.2, 0.9), 2),
        boundary_alignment=rng.random() < 0.8,
        cancel_pairs=rng.random() < 0.8,
    )
    target = int(round(10 ** rng.uniform(np.log10(lo), np.log10(hi))))
    param = p0.param.replace(
        target_quads=target, sizing=rng.choice([0.0, 0.0, 0.5, 1.0]), boundary_alignment=field.boundary_alignment
    )
    desc = (
        f"reference {analysis.reference}, alpha {field.alpha}, {field.solver}, "
        f"hard {f'{field.anisotropy_threshold:g}' if field.hard_constraints else 'off'}, "
        f"boundary alignment {'on' if field.boundary_alignment else 'off'}, "
        f"pairs {'cancelled' if field.cancel_pairs else 'kept'}, sizing {param.sizing:g}"
    )
    return PipelineParams(analysis, field, param, p0.quads), target, desc


def sweep_random(name: str, seq, runs: int, rng, lo: float, hi: float) -> tuple[int, int]:
    """``runs`` runs at random parameters (:func:`random_params`); each line is timed
    from the analysis on (every run has its own field)."""
    from core.pipeline import Pipeline

    print(f"{name}: {seq.n_frames} frames, {seq.n_faces} faces, random parameters", flush=True)
    valid = 0
    for _ in range(runs):
        params, q, desc = random_params(rng, seq.n_frames, lo, hi)
        print(f"    {desc}", flush=True)
        t = time.perf_counter()
        pipe = Pipeline(seq, params)
        status, chk, rep, _ = run_one(pipe, q)
        valid += _report(q, status, chk, rep, time.perf_counter() - t)
    return runs, valid


def main() -> None:
    import numpy as np

    ap = argparse.ArgumentParser()
    ap.add_argument("sequences", nargs="*")
    ap.add_argument("--targets", type=int, default=12, help="how many log-spaced targets")
    ap.add_argument("--min", type=float, default=300)
    ap.add_argument("--max", type=float, default=30000)
    ap.add_argument("--frames", default="0:1000:8", help="frames of each sequence (slice syntax)")
    ap.add_argument("--subdivide", action="store_true", help="also each sequence subdivided once")
    ap.add_argument("--corpus", action="store_true", help="also the generated robustness corpus")
    ap.add_argument("--corpus-max", type=float, default=5000, help="largest target on the corpus")
    ap.add_argument(
        "--random-params",
        type=int,
        default=0,
        metavar="N",
        help="instead of the targets: N runs per sequence at random user parameters and targets in [min, max]",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of --random-params")
    ap.add_argument(
        "--edge-lengths", action="store_true", help="each run asks for its target's edge length instead of a count"
    )
    ap.add_argument("--baseline", action="store_true", help="the plain-MIQ baseline's quads instead of ours")
    args = ap.parse_args()
    global EDGE_LENGTHS, BASELINE
    EDGE_LENGTHS, BASELINE = args.edge_lengths, args.baseline

    from core.io.sequence import open_sequence

    targets = [int(round(x)) for x in np.geomspace(args.min, args.max, args.targets)]
    rng = random.Random(args.seed)
    runs = valid = 0
    t0 = time.perf_counter()
    for path in args.sequences:
        seq = open_sequence(path, frames=args.frames)
        items = [(path, seq)] + ([(f"{path} (subdivided)", subdivided(seq))] if args.subdivide else [])
        for name, s in items:
            if args.random_params:
                n, v = sweep_random(name, s, args.random_params, rng, args.min, args.max)
            else:
                n, v = sweep(name, s, targets)
            runs, valid = runs + n, valid + v
    if args.corpus:
        from core.io.corpus import corpus_names, corpus_sequence

        ct = [int(round(x)) for x in np.geomspace(min(args.min, 200), args.corpus_max, max(3, args.targets // 2))]
        for name in corpus_names():
            if args.random_params:
                lo = min(args.min, 200)
                n, v = sweep_random(
                    f"corpus:{name}", corpus_sequence(name), args.random_params, rng, lo, args.corpus_max
                )
            else:
                n, v = sweep(f"corpus:{name}", corpus_sequence(name), ct)
            runs, valid = runs + n, valid + v
    print(f"{runs} runs, {valid} valid ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
