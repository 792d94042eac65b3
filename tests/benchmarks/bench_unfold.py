"""Benchmark: quads bent over on some frame, with and without the unfolding (run by hand).

    .venv/bin/python tests/benchmarks/bench_unfold.py SEQUENCE [SEQUENCE ...] [--targets 6]
        [--min 300] [--max 30000] [--frames 0:1000:1] [--corpus]

For each sequence and log-spaced target, the quad mesh is made twice, the unfolding
off and on (everything before it is cached, so the two differ by that step only), and
each is measured on every selected frame, independently of what the step itself
measured: the quads whose scaled Jacobian (corners against the normal of the
diagonals, as in the report's ``min_scaled_jacobian``) falls below 0 on some frame,
below 0.2, the smallest value, the mean |corner angle - 90 deg| and the sampled
Hausdorff distance (as ``aaquad evaluate``) over the frames, the validity and the
step's time. The closing line totals the folded quads.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def measure(seq, qm, samples: int) -> tuple[int, int, float, float, float]:
    """(bent over on some frame, below 0.2 on some frame, smallest value, mean angle
    deviation, mean sampled Hausdorff distance / bounding-box diagonal, over the frames)."""
    from core.evaluation import evaluate_frames, scaled_jacobians, summarize
    from core.geometry import carry

    worst = np.full(qm.Q.shape[0], np.inf)
    for i in range(seq.n_frames):
        P = carry(seq.frame(i), seq.faces, qm.face, qm.bary)
        worst = np.minimum(worst, scaled_jacobians(P, qm.Q))
    s = summarize(evaluate_frames(seq, qm.Q, qm.face, qm.bary, samples=samples))
    return (
        int((worst < 0).sum()),
        int((worst < 0.2).sum()),
        float(worst.min()),
        float(s["angle_dev_deg_mean"]),
        float(s["hausdorff_rel_mean"]),
    )


def main(argv=None) -> int:
    from core.io import open_sequence
    from core.io.corpus import corpus_names, corpus_sequence
    from core.pipeline import Pipeline, PipelineParams

    ap = argparse.ArgumentParser()
    ap.add_argument("sequences", nargs="*")
    ap.add_argument("--targets", type=int, default=6)
    ap.add_argument("--min", type=float, default=300)
    ap.add_argument("--max", type=float, default=30000)
    ap.add_argument("--frames", default="0:1000:1")
    ap.add_argument("--corpus", action="store_true", help="also the generated robustness corpus")
    ap.add_argument("--samples", type=int, default=20000, help="surface samples per mesh and frame")
    args = ap.parse_args(argv)
    targets = [int(round(t)) for t in np.geomspace(args.min, args.max, args.targets)]
    work = [(s, lambda s=s: open_sequence(s, frames=args.frames)) for s in args.sequences]
    if args.corpus:
        work += [(n, lambda n=n: corpus_sequence(n)) for n in corpus_names()]
    total = [0, 0, 0]  # runs, bent without, bent with
    for name, load in work:
        seq = load()
        print(f"{name}: {seq.n_frames} frames, {seq.n_faces} faces", flush=True)
        pipe = Pipeline(seq)
        for q in targets:
            base = PipelineParams(pipe.params.analysis, pipe.params.field, pipe.params.param.replace(target_quads=q))
            on = PipelineParams(base.analysis, base.field, base.param, base.quads.replace(unfold=True))
            off = PipelineParams(base.analysis, base.field, base.param, base.quads.replace(unfold=False))
            a = pipe.quads(off)
            b = pipe.quads(on)
            dt = float((b.report.get("unfold") or {}).get("seconds", 0.0))
            ma, mb = measure(seq, a, args.samples), measure(seq, b, args.samples)
            va, vb = a.report["validity"]["valid"], b.report["validity"]["valid"]
            total[0] += 1
            total[1] += ma[0]
            total[2] += mb[0]
            print(
                f"  {q:6d}: {b.Q.shape[0]:6d} quads  bent {ma[0]:4d} -> {mb[0]:4d}, "
                f"below 0.2 {ma[1]:4d} -> {mb[1]:4d}, "
                f"smallest {ma[2]:+.2f} -> {mb[2]:+.2f}, angle {ma[3]:.2f} -> {mb[3]:.2f} deg, "
                f"H {100 * ma[4]:.3f} -> {100 * mb[4]:.3f} %, "
                f"valid {va}/{vb}, the step {dt:.2f} s",
                flush=True,
            )
    print(f"{total[0]} runs: {total[1]} quads bent over on some frame without the unfolding, {total[2]} with it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
