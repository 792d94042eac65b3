"""Benchmark: the desktop application's responsiveness (run by hand, under Xvfb).

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python tests/benchmarks/bench_gui.py SEQUENCE \
        [--quads 4000] [--minutes 10]

Prints: frame-scrub redraw time (geometry rebuilt + rendered), orbit redraw time with
every layer and while dragging (dense layers left out), the time from an alpha change
to the updated field on screen and to the updated quad mesh on screen, the longest
stall of the GUI thread during that change, and the resident memory before and after
scrubbing for ``--minutes``. On a machine without a GPU Open3D renders through
lavapipe (CPU): the figures are those of software rendering.
"""
from __future__ import annotations

import argparse
import os
import resource
import time


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--quads", type=int, default=4000)
    ap.add_argument("--minutes", type=float, default=2.0)
    args = ap.parse_args()
    os.environ.pop("QT_QPA_PLATFORM", None)

    from PySide6.QtCore import QSettings, QTimer
    from PySide6.QtWidgets import QApplication

    from aaquad_gui.window import MainWindow
    from core.pipeline import PipelineParams
    from core.sequence import open_sequence

    app = QApplication([])
    seq = open_sequence(args.sequence)
    p = PipelineParams()
    settings = QSettings("/tmp/aaquad-bench.ini", QSettings.IniFormat)
    win = MainWindow(seq, PipelineParams(p.analysis, p.field, p.param.replace(target_quads=args.quads)),
                     source={"path": args.sequence}, settings=settings)
    win.show()

    def wait(cond, timeout=600.0):
        t = time.perf_counter()
        while not cond():
            app.processEvents()
            time.sleep(0.002)
            if time.perf_counter() - t > timeout:
                raise TimeoutError
    t = time.perf_counter()
    wait(lambda: win.status.text() == "ready")
    wait(lambda: not win._frame_pending and not win.view._pending)
    print(f"{seq.source}: {seq.n_frames} frames, {seq.n_faces} faces; first result on screen after "
          f"{time.perf_counter() - t:.1f} s")
    view = win.view
    render_times = []
    plain_render = view._render

    def timed_render():
        plain_render()
        render_times.append(view.last_render_seconds)

    view._render = timed_render  # every render, whoever asked for it
    # frame scrubbing as the slider does it: the frame is redrawn on the next event-loop
    # turn (geometry of the visible layers rebuilt), then rendered
    def show_frame(i):
        n = view.render_count
        win.slider.setValue(i)
        wait(lambda: not win._frame_pending and not view._pending and view.render_count > n)

    times = []
    for i in range(1, min(seq.n_frames, 25)):
        t = time.perf_counter()
        show_frame(i)
        times.append(time.perf_counter() - t)
    print(f"frame scrub     {1000 * sum(times) / len(times):.0f} ms per frame (geometry + render), "
          f"render alone {1000 * view.last_render_seconds:.0f} ms")
    # orbit: full layers and while dragging
    for label, drag in (("all layers", False), ("while dragging", True)):
        if drag:
            view._begin_drag()
        ts = []
        for k in range(10):
            view.azimuth += 3.0
            t = time.perf_counter()
            view.render_now()
            ts.append(time.perf_counter() - t)
        if drag:
            view._end_drag()
        print(f"orbit redraw    {label}: {1000 * sum(ts) / len(ts):.0f} ms")
    # alpha change -> field on screen, -> quads on screen; longest GUI-thread stall meanwhile
    win.field_updates = 0
    stalls = []
    last = [time.perf_counter()]

    def tick():
        now = time.perf_counter()
        stalls.append(now - last[0])
        last[0] = now

    timer = QTimer()
    timer.timeout.connect(tick)
    timer.start(10)
    old_q = win.results[3]
    renders = view.render_count
    t = time.perf_counter()
    win.panel.controls[("field", "alpha")].slider.setValue(30)
    wait(lambda: win.field_updates > 0 and not win._frame_pending)
    wait(lambda: view.render_count > renders)
    t_field = time.perf_counter() - t
    wait(lambda: win.results[3] is not old_q and win.status.text() == "ready")
    renders = view.render_count
    wait(lambda: not win._frame_pending and view.render_count > renders)
    t_quads = time.perf_counter() - t
    timer.stop()
    print(f"renders so far  {len(render_times)}, longest {max(render_times):.2f} s")
    print(f"alpha 0.4->0.3  field on screen {t_field:.2f} s, quad mesh on screen {t_quads:.2f} s; longest "
          f"GUI-thread stall meanwhile {1000 * max(stalls):.0f} ms (a render is on the GUI thread)")
    # memory while scrubbing
    m0 = m50 = rss_mb()
    t_end = time.perf_counter() + 60 * args.minutes
    n = 0
    while time.perf_counter() < t_end:
        show_frame((win.frame + 1) % seq.n_frames)
        n += 1
        if n == 50:
            m50 = rss_mb()
    m1 = rss_mb()
    print(f"memory          {m0:.0f} MB before, {m50:.0f} MB after 50 frames, {m1:.0f} MB after {n} frames "
          f"({args.minutes:g} min of scrubbing)")
    win.close()


if __name__ == "__main__":
    main()
