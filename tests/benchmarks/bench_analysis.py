"""Benchmark: frame loading and local analysis (run by hand; prints figures).

    .venv/bin/python tests/benchmarks/bench_analysis.py SEQUENCE [--repeat N]

Prints: load time of the first frame and of later frames (vertices/s), local
analysis throughput in face-frames/s with I/O excluded (frames already in memory),
and the peak resident memory of a streaming analysis.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    import numpy as np

    from core.analysis.deformation import accumulate_chunk, local_analysis, reference_setup, warm_up
    from core.io.sequence import open_sequence

    t0 = time.perf_counter()
    seq = open_sequence(args.sequence, validate=False)
    t_first = time.perf_counter() - t0
    n, m, k = seq.n_vertices, seq.n_faces, seq.n_frames
    print(f"sequence        {args.sequence}: {k} frames, {n} vertices, {m} faces")
    print(f"first frame     {t_first * 1e3:.1f} ms (full parse incl. faces)")
    t0 = time.perf_counter()
    t0v = time.perf_counter()
    seq.info()
    t_val = time.perf_counter() - t0v
    print(f"validation      {t_val * 1e3:.1f} ms (manifoldness, orientation, components, boundaries)")
    best = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        for i in range(1, k):
            seq.frame(i)
        best = min(best, time.perf_counter() - t0)
    if k > 1:
        print(
            f"later frames    {best / (k - 1) * 1e3:.2f} ms/frame, {(k - 1) * n / best / 1e6:.2f} M vertices/s "
            f"(best of {args.repeat})"
        )
    frames = seq.load_all()
    warm_up()
    F = np.array(seq.faces)
    pinv = reference_setup(frames[0], F).pinv
    best_k = np.inf
    for _ in range(args.repeat):
        acc = np.zeros((m, 4))
        t0 = time.perf_counter()
        for j in range(0, k, 16):
            accumulate_chunk(F, pinv, frames[j : j + 16], 0.25, 4.0, acc)
        best_k = min(best_k, time.perf_counter() - t0)
    print(f"kernel          {best_k * 1e3:.2f} ms, {k * m / best_k / 1e6:.0f} M face-frames/s (I/O excluded)")
    best_a = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        local_analysis(frames[0], seq.faces, iter(frames), k)
        best_a = min(best_a, time.perf_counter() - t0)
    print(
        f"local_analysis  {best_a * 1e3:.2f} ms, {k * m / best_a / 1e6:.0f} M face-frames/s "
        "(I/O excluded; incl. per-face set-up and result)"
    )
    # a long sequence: the frames repeated to ~300 frames, as in the paper's 287-frame figure
    reps = max(1, 300 // k)
    long = np.concatenate([frames] * reps)
    t0 = time.perf_counter()
    local_analysis(long[0], seq.faces, iter(long), len(long))
    dt = time.perf_counter() - t0
    print(f"long sequence   {len(long)} frames: {dt * 1e3:.1f} ms, {len(long) * m / dt / 1e6:.0f} M face-frames/s")
    # peak memory of a streaming analysis (frames read from disk), in a fresh process:
    # numpy's allocations as traced by tracemalloc, and the process's resident peak
    code = (
        "import resource,sys,tracemalloc; from core.io.sequence import open_sequence;"
        "from core.analysis.deformation import analyze_sequence, warm_up; warm_up();"
        "s=open_sequence(sys.argv[1], validate=False); tracemalloc.start(); analyze_sequence(s);"
        "cur, peak = tracemalloc.get_traced_memory();"
        "print(peak, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    out = subprocess.run([sys.executable, "-c", code, args.sequence], capture_output=True, text=True, check=True)
    peak, rss = map(int, out.stdout.split())
    print(
        f"peak memory     {peak / 2**20:.1f} MiB allocated during a streaming analysis of {k} frames "
        f"(all frames at once would be {k * n * 24 / 2**20:.1f} MiB); process peak RSS {rss / 1024:.0f} MiB"
    )


if __name__ == "__main__":
    main()
