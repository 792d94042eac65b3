"""Benchmark: quad extraction and animation (run by hand; prints a table).

    .venv/bin/python tests/benchmarks/bench_extraction.py SEQUENCE [--quads 1000,4000,16000]

Per target: extraction time, quads, irregular vertices, non-manifold edges, quads
turned inside out, squares not extracted (holes) by cause, Euler characteristic
against the input's, and the time to carry the quad vertices over every frame.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from core import Pipeline, PipelineParams, open_sequence
from core.geometry import carry_all
from core.quads.extraction import extract_quads


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--quads", default="1000,4000,16000")
    args = ap.parse_args()

    seq = open_sequence(args.sequence)
    frames = seq.load_all()
    chi = seq.info().euler_characteristic
    pipe = Pipeline(seq)
    print(f"{args.sequence}: {seq.n_frames} frames, {seq.n_faces} faces, euler characteristic {chi}")
    for q in (int(x) for x in args.quads.split(",")):
        p = PipelineParams(pipe.params.analysis, pipe.params.field, pipe.params.param.replace(target_quads=q))
        t = time.perf_counter()
        pr = pipe.parametrization(p)
        t_param = time.perf_counter() - t
        extract_quads(pipe.connection(p), pr.uv)  # compiled code warm
        t = time.perf_counter()
        qm = extract_quads(pipe.connection(p), pr.uv)
        t_ex = time.perf_counter() - t
        t = time.perf_counter()
        pos = carry_all(frames, seq.faces, qm.face, qm.bary)
        t_an = time.perf_counter() - t
        r = qm.report
        # quads turning clockwise seen from outside (against the surface under their corners)
        C = qm.V[qm.Q]
        qn = np.cross(C[:, 2] - C[:, 0], C[:, 3] - C[:, 1])
        inverted = int(((qn * pipe.connection(p).basis.n[qm.face[qm.Q]].sum(1)).sum(1) <= 0).sum())
        print(
            f"target {q:6d}: param {t_param:5.1f} s ({pr.report.flipped} folded); extraction {t_ex:.2f} s: "
            f"{r['quads']} quads, {r['vertices']} vertices, {r['irregular_vertices']} irregular, "
            f"{r['non_manifold_edges']} non-manifold edges, {inverted} inverted quads, "
            f"{r['clipped_at_boundary']} clipped at the boundary, {r['squares_missing']} squares not "
            f"extracted ({r['missing_at_boundary']} at boundaries, {r['missing_in_folds']} in folds, "
            f"{r['overlapping']} overlapping, {r['collapsed']} collapsed), euler {r['euler_characteristic']}; "
            f"animation of {pos.shape[1]} vertices x {pos.shape[0]} frames {t_an:.3f} s"
        )


if __name__ == "__main__":
    main()
