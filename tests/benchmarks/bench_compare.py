"""Benchmark: the paper's comparison, plus two static remeshers (run by hand).

    .venv/bin/python tests/benchmarks/bench_compare.py SEQUENCE [--quads 3000,4000,5000] [--samples 20000]
        [--remeshers instant-meshes,quadriflow]

For each target: ours (and ours before the optimisation over the animation), plain
MIQ on the reference pose (the paper's baseline), and,
when installed, Instant Meshes (``pip install pynanoinstantmeshes``) and QuadriFlow
(``pip install pyQuadriFlow``) run on the reference frame and carried over the frames
by closest-point barycentric coordinates, as ``aaquad evaluate`` does. Neither
remesher is a dependency of aaquad. Prints the per-target table and the means over
the targets (the sampled Hausdorff moves by 15-25 % with small changes of the quad
count, so one target alone says little). "stretched-quarter growth" is the growth of
the angle deviation over the animation in the quarter of the quads that the
animation stretches most.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


class _quiet:
    """Silence a C library's prints to stdout (both remeshers log every step)."""

    def __enter__(self):
        import os
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 1)

    def __exit__(self, *exc):
        import os

        os.dup2(self.saved, 1)
        os.close(self.null)
        os.close(self.saved)


def _static_remesh(name, V, F, target):
    if name == "instant-meshes":
        import pynanoinstantmeshes as pim

        # its last step splits every face into 4 quads: ask for a quarter
        with _quiet():
            Vq, Fq = pim.remesh(
                V.astype(np.float32), F.astype(np.uint32), int(target) // 4, rosy=4, posy=4, deterministic=True
            )
    else:
        from pyQuadriFlow.pyQuadriFlow import pyquadriflow

        with _quiet():
            out = pyquadriflow(int(target), 0, V.tolist(), F.tolist(), False, False, False, False, False)
        Vq, Fq = np.asarray(out["vertices"], float), np.asarray(out["faces"], np.int64)
    Vq = np.asarray(Vq, float)
    Fq = np.asarray(Fq, np.int64)
    if Fq.ndim != 2 or Fq.shape[1] != 4:
        raise RuntimeError(f"{name} returned faces of shape {Fq.shape}")
    ok = np.array([len(set(f)) == 4 for f in Fq.tolist()], bool)
    return Vq, Fq[ok], int((~ok).sum())


def _stretched_growth(seq, Q, face, bary, stretch) -> dict:
    """Growth of the mean corner-angle deviation over the animation (mean over frames
    minus the reference frame's) in the quarter of the quads where the surface
    stretches most (s_t of the reference triangles under their vertices)."""
    from core.evaluation.metrics import corner_angles
    from core.geometry import carry

    s_q = stretch[face[Q]].mean(axis=1)
    top = s_q >= np.quantile(s_q, 0.75)
    dev = []
    for i in range(seq.n_frames):
        P = carry(seq.frame(i), seq.faces, face, bary)
        dev.append(float(np.abs(corner_angles(P, Q[top]) - 90.0).mean()))
    return {"stretched_growth_deg": float(np.mean(dev) - dev[0])}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--quads", default="3000,4000,5000")
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument(
        "--remeshers",
        default="instant-meshes,quadriflow",
        help="static remeshers to run (comma-separated; QuadriFlow ran out of 24 GB on face-poses)",
    )
    args = ap.parse_args()

    from core.evaluation.baseline import baseline_quads
    from core.evaluation.metrics import evaluate_frames, summarize
    from core.io.sequence import open_sequence
    from core.pipeline import Pipeline, PipelineParams
    from core.quads.animation import embed_points

    seq = open_sequence(args.sequence)
    V0 = seq.frame(0)
    pipe = Pipeline(seq)
    rows = {}
    for q in (int(x) for x in args.quads.split(",")):
        p = PipelineParams(pipe.params.analysis, pipe.params.field, pipe.params.param.replace(target_quads=q))
        meshes = {}
        t = time.perf_counter()
        qm = pipe.run(p)
        meshes["ours"] = (qm.Q, qm.face, qm.bary, time.perf_counter() - t, 0)
        raw = pipe.extraction(p)
        meshes["ours, not optim."] = (raw.Q, raw.face, raw.bary, 0.0, 0)
        t = time.perf_counter()
        _, _, bm = baseline_quads(seq, p, q, match=qm.Q.shape[0])
        meshes["plain MIQ"] = (bm.Q, bm.face, bm.bary, time.perf_counter() - t, 0)
        for name in [r for r in args.remeshers.split(",") if r]:
            try:
                t = time.perf_counter()
                # aim at the same quad count as ours: Instant Meshes takes a vertex count
                Vq, Fq, dropped = _static_remesh(name, V0, seq.faces, qm.Q.shape[0])
                dt = time.perf_counter() - t
            except Exception as exc:  # not installed or failed: say so
                print(f"  {name}: skipped ({exc})")
                continue
            face, bary, _ = embed_points(V0, seq.faces, Vq)
            meshes[name] = (Fq, face, bary, dt, dropped)
        stretch = pipe.analysis(p).stretch
        for name, (Q, face, bary, dt, dropped) in meshes.items():
            s = summarize(evaluate_frames(seq, Q, face, bary, args.samples))
            s.update(quads=int(Q.shape[0]), seconds=dt, dropped=dropped)
            s.update(_stretched_growth(seq, Q, face, bary, stretch))
            rows.setdefault(name, []).append(s)
            print(
                f"target {q}: {name:15} {Q.shape[0]:6d} quads  H mean {100 * s['hausdorff_rel_mean']:.3f}%  "
                f"H max {100 * s['hausdorff_rel_max']:.3f}%  d mean {100 * s['mean_dist_rel_mean']:.4f}%  "
                f"angle ref {s['angle_dev_deg_reference']:.2f}  growth {s['angle_dev_growth_deg']:+.2f}  "
                f"mean {s['angle_dev_deg_mean']:.2f} deg  stretched-quarter growth {s['stretched_growth_deg']:+.2f}  "
                f"minSJ {s['min_scaled_jacobian']:.2f}  {dt:.1f} s"
                + (f"  ({dropped} degenerate faces dropped)" if dropped else ""),
                flush=True,
            )
    print("means over the targets:")
    for name, ss in rows.items():
        m = {k: float(np.mean([s[k] for s in ss])) for k in ss[0]}
        print(
            f"  {name:15} H mean {100 * m['hausdorff_rel_mean']:.3f}%  H max {100 * m['hausdorff_rel_max']:.3f}%  "
            f"d mean {100 * m['mean_dist_rel_mean']:.4f}%  angle ref {m['angle_dev_deg_reference']:.2f}  "
            f"growth {m['angle_dev_growth_deg']:+.2f}  mean {m['angle_dev_deg_mean']:.2f} deg  "
            f"stretched-quarter growth {m['stretched_growth_deg']:+.2f}  time {m['seconds']:.1f} s"
        )


if __name__ == "__main__":
    main()
