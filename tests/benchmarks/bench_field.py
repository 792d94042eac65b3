"""Benchmark: cross-field smoothing (run by hand; prints a table).

    .venv/bin/python tests/benchmarks/bench_field.py SEQUENCE [--alphas 0,0.1,0.3,0.5,0.7,1]

For alpha x solver x confidence weighting (on: defaults; off: consistency power 0
and no significance ramp) prints interior singularities, boundary corners,
misalignment with every frame's ideal cross (stretch-weighted mean angle), the two
energy terms and the time of the smoothing alone (the GUI's slider path: analysis,
connection and curvature are cached).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from core import Pipeline, open_sequence
from core.analysis import misalignment, warm_up
from core.params import FieldParams


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--alphas", default="0,0.1,0.3,0.5,0.7,1")
    ap.add_argument("--solvers", default="relaxed,miq")
    args = ap.parse_args()

    warm_up()
    t = time.perf_counter()
    seq = open_sequence(args.sequence)
    t_open = time.perf_counter() - t
    pipe = Pipeline(seq)
    an, _, cur = pipe.analysis(), pipe.connection(), pipe.curvature()
    t_an, t_conn, t_cur = (pipe.timings[s] for s in ("analysis", "connection", "curvature"))
    frames = seq.load_all()
    mis_bar = misalignment(frames[0], seq.faces, frames, an.theta_bar)[0]
    print(
        f"{args.sequence}: {seq.n_frames} frames, {seq.n_faces} faces; open {t_open:.2f} s, analysis {t_an:.2f} s, "
        f"connection {t_conn:.2f} s, curvature ({cur.frames.size} poses) {t_cur:.2f} s"
    )
    print(f"raw deformation field theta_bar: misalignment {mis_bar:.2f} deg")
    print(
        f"{'solver':8} {'conf':4} {'alpha':>5} {'sing':>5} {'v3':>4} {'v5':>4} {'corners':>7} {'misalign':>9} "
        f"{'E_smooth':>9} {'E_soft':>8} {'cancel':>6} {'time':>7}"
    )
    for solver in args.solvers.split(","):
        for conf in (True, False):
            for a in (float(x) for x in args.alphas.split(",")):
                extra = {} if conf else {"consistency_power": 0.0, "significance": 0.0}
                p = FieldParams(alpha=a, solver=solver, **extra)
                r = pipe.field(replace(pipe.params, field=p))
                dt = pipe.timings["field"]
                mis = misalignment(frames[0], seq.faces, frames, r.theta)[0]
                v3 = int((r.singular_index > 0).sum())
                v5 = int((r.singular_index < 0).sum())
                print(
                    f"{solver:8} {'on' if conf else 'off':4} {a:5.2f} {r.n_singularities:5d} {v3:4d} {v5:4d} "
                    f"{r.boundary_singular_vertices.size:7d} {mis:8.2f}d {r.energy_smooth:9.2f} {r.energy_soft:8.3f} "
                    f"{r.cancelled_pairs:6d} {dt:6.2f}s"
                )


if __name__ == "__main__":
    main()
