"""Benchmark: seconds of the whole pipeline, analysis to quads (run by hand).

    .venv/bin/python tests/benchmarks/bench_pipeline.py SEQUENCE [SEQUENCE ...]
        [--quads 4000] [--repeat 3] [--subdivide] [--frames 0:1000:1]

For each sequence (``--subdivide`` adds it after a 1-to-4 midpoint subdivision of
every frame: horse-gallop's 17K faces become 67K), runs a fresh ``Pipeline`` from
the analysis to the optimised quads ``--repeat`` times (frames read from their files
on the first run only: a sequence keeps the frames it has read) and prints, for the
fastest run, the seconds of every stage and of the map's steps, of the optimisation
over the animation and the tips, the maps solved, the quad count, the validity and
the issue's target for the mesh's size (1.5 s at 20K faces, 5 s at 85K, at 4000
quads; export excluded). ``--quads 5000`` gives the quality issue's figure for the
optimisation (1 s for 5,000 quads over 48 frames).
"""

from __future__ import annotations

import argparse
import time
import warnings


def target_seconds(n_faces: int) -> float:
    """The robustness issue's time target for a mesh of ``n_faces`` (linear between its two figures)."""
    lo, hi = (20000, 1.5), (85000, 5.0)
    return lo[1] + (hi[1] - lo[1]) * (n_faces - lo[0]) / (hi[0] - lo[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+")
    ap.add_argument("--quads", type=int, default=4000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--subdivide", action="store_true")
    ap.add_argument("--frames", default=None, help="frame selection START:STOP:STEP (default all)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")

    from dataclasses import replace

    from bench_sweep import subdivided

    from core import Pipeline, open_sequence
    from core.analysis import warm_up
    from core.io.sequence import parse_frame_range

    warm_up()
    for path in args.sequences:
        seq = open_sequence(path)
        if args.frames:
            seq = seq.select(parse_frame_range(args.frames))
        seqs = [seq] + ([subdivided(seq)] if args.subdivide else [])
        for s in seqs:
            best = None
            for _ in range(max(args.repeat, 1)):
                pipe = Pipeline(s)
                pipe = Pipeline(s, replace(pipe.params, param=pipe.params.param.replace(target_quads=args.quads)))
                t = time.perf_counter()
                res = pipe.run()
                total = time.perf_counter() - t
                if best is None or total < best[0]:
                    best = (total, dict(pipe.timings), dict(pipe.parametrization().timings), res)
            total, stages, steps, res = best
            goal = target_seconds(s.n_faces)
            print(f"{s.source}: {s.n_frames} frames, {s.n_faces} faces, target {args.quads} quads")
            print("  stages: " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items() if isinstance(v, float)))
            print("  map:    " + ", ".join(f"{k} {v:.2f}" for k, v in steps.items()))
            opt, tips = res.report.get("optimization") or {}, res.report.get("tips") or {}
            if opt:
                # the quality issue's line: 1 s for the optimisation of 5,000 quads over 48 frames
                print(
                    f"  quads:  optimisation {opt.get('seconds', 0.0):.2f} s ({opt.get('iterations')} steps over "
                    f"{opt.get('frames')} frames), tips {tips.get('seconds', 0.0):.2f} s ({tips.get('snapped', 0)} "
                    f"snapped), maps solved {res.report.get('maps_made', '?')}"
                )
            valid = res.report.get("validity", {}).get("valid")
            print(
                f"  total {total:.2f} s (fastest of {args.repeat}), {res.Q.shape[0]} quads, "
                f"{'valid' if valid else 'INVALID'}; target {goal:.1f} s: {'met' if total <= goal else 'not met'}"
            )


if __name__ == "__main__":
    main()
