"""Benchmark: integer-grid parametrization (run by hand; prints a table).

    .venv/bin/python tests/benchmarks/bench_param.py SEQUENCE [--quads 1000,4000,16000]

Runs the field at its defaults once, then the parametrization per target: time per
step, flipped / degenerate UV triangles, integer residual, quads.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--quads", default="1000,4000,16000")
    args = ap.parse_args()

    from core.analysis.curvature import curvature_over_poses
    from core.analysis.deformation import analyze_sequence, warm_up
    from core.field.connection import face_connection
    from core.field.smoothing import smooth_field
    from core.io.sequence import open_sequence
    from core.param.parametrization import parametrize
    from core.params import FieldParams, ParamParams

    warm_up()
    seq = open_sequence(args.sequence)
    an = analyze_sequence(seq)
    conn = face_connection(seq.rest, seq.faces, an.basis)
    cur = curvature_over_poses(seq)
    t = time.perf_counter()
    field = smooth_field(conn, an, FieldParams(), cur)
    t_field = time.perf_counter() - t
    print(f"{args.sequence}: {seq.n_faces} faces; field {t_field:.2f} s, {field.n_singularities} singularities")
    for q in (int(x) for x in args.quads.split(",")):
        t = time.perf_counter()
        res = parametrize(
            conn,
            field.theta,
            field.period_jumps,
            field.singular_vertices,
            ParamParams(target_quads=q),
            hard_faces=field.constrained_faces,
            hard_angle=field.constrained_angle,
        )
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
