"""Benchmark: integer-grid parametrization (run by hand; prints a table).

    .venv/bin/python tests/benchmarks/bench_param.py SEQUENCE [--quads 1000,4000,16000]

Runs the field at its defaults once, then the parametrization per target: time per
step, flipped / degenerate UV triangles, integer residual, quads.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from core import Pipeline, open_sequence
from core.analysis import warm_up
from core.params import ParamParams


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--quads", default="1000,4000,16000")
    args = ap.parse_args()

    warm_up()
    seq = open_sequence(args.sequence)
    pipe = Pipeline(seq)
    field = pipe.field()
    t_field = pipe.timings["field"]
    print(f"{args.sequence}: {seq.n_faces} faces; field {t_field:.2f} s, {field.n_singularities} singularities")
    for q in (int(x) for x in args.quads.split(",")):
        t = time.perf_counter()
        res = pipe.parametrization(replace(pipe.params, param=ParamParams(target_quads=q)))
        total = time.perf_counter() - t
        r = res.report
        steps = ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items() if isinstance(v, float))
        print(
            f"target {q:6d}: {total:6.2f} s ({steps}); quads {r.quads_estimate:.0f}, flipped {r.flipped}, "
            f"degenerate {r.degenerate}, integer residual {r.integer_residual:.1e}, "
            f"singularities {res.singular_vertices.size} ({res.cancelled_pairs} pairs cancelled), "
            f"{res.rounds} rounding batches"
        )


if __name__ == "__main__":
    main()
