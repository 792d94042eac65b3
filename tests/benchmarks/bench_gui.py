"""Benchmark: the desktop application's responsiveness (run by hand, under Xvfb).

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python tests/benchmarks/bench_gui.py SEQUENCE \
        [--quads 4000] [--minutes 2] [--play-seconds 8] [--size 1536x940]

Prints: the time to the first result on screen; frame-scrub redraw time (geometry
rebuilt + rendered, full resolution); orbit redraw time at rest and while dragging
(full resolution, dense layers left out); the stall when playback switches to its
lower resolution; playback rate (frames rendered per second, every frame shown,
the lower resolution of playback) with the default layers once the quads exist
(light surface, quad edges, singularities), with the quads coloured by quality, and
in the split view beside the baseline; the time from an alpha change to the updated
field and quad mesh on screen and the longest GUI-thread stall meanwhile; resident
memory before and after scrubbing for ``--minutes``. On a machine without a GPU
Open3D renders through lavapipe (CPU): the figures are those of software rendering.

A pipeline that fails is reported (its stage and message, what stayed on screen)
and the benchmark exits with status 1 instead of waiting; every wait has a timeout.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


class PipelineFailed(RuntimeError):
    pass


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--quads", type=int, default=4000)
    ap.add_argument("--minutes", type=float, default=2.0)
    ap.add_argument("--play-seconds", type=float, default=8.0)
    ap.add_argument("--size", default="1536x940", help="window size WxH")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds any one wait may take")
    args = ap.parse_args()
    os.environ.pop("QT_QPA_PLATFORM", None)

    from PySide6.QtCore import QSettings, QTimer
    from PySide6.QtWidgets import QApplication

    from aaquad_gui.window import MainWindow
    from core.io.sequence import open_sequence
    from core.pipeline import PipelineParams

    app = QApplication([])
    seq = open_sequence(args.sequence)
    p = PipelineParams()
    settings = QSettings("/tmp/aaquad-bench.ini", QSettings.IniFormat)
    settings.clear()  # the default layout, not the last run's
    win = MainWindow(
        seq,
        PipelineParams(p.analysis, p.field, p.param.replace(target_quads=args.quads)),
        source={"path": args.sequence},
        settings=settings,
    )
    w, h = (int(x) for x in args.size.lower().split("x"))
    win.resize(w, h)
    win.show()
    view = win.view

    def wait(cond, timeout=None, what="a result"):
        t = time.perf_counter()
        while not cond():
            if win.status.text().startswith("failed"):
                raise PipelineFailed(win.status.text())
            app.processEvents()
            time.sleep(0.002)
            if time.perf_counter() - t > (timeout or args.timeout):
                raise TimeoutError(f"no {what} after {timeout or args.timeout:.0f} s; status: {win.status.text()!r}")

    def pump(seconds):
        t = time.perf_counter()
        while time.perf_counter() - t < seconds:
            app.processEvents()
            time.sleep(0.001)

    t = time.perf_counter()
    try:
        wait(lambda: win.status.text() == "ready", what="quad mesh")
    except (PipelineFailed, TimeoutError) as exc:
        pump(0.5)  # let the failure be drawn
        shown = [k for k, v in win.stages.items() if v is not None]
        print(
            f"{seq.source}: {seq.n_frames} frames, {seq.n_faces} faces: pipeline {exc} after "
            f"{time.perf_counter() - t:.1f} s"
        )
        if win.failure:
            print(f"failed stage    {win.failure['stage']}: {win.failure['message'].splitlines()[0]}")
        print(
            f"still on screen {', '.join(shown) or 'the input only'}; view message: "
            f"{(view.message or {}).get('title', 'none')}"
        )
        win.close()
        return 1
    wait(lambda: not win._frame_pending and not view._pending, what="first frame")
    print(
        f"{seq.source}: {seq.n_frames} frames, {seq.n_faces} faces, {win.results.quads.Q.shape[0]} quads; "
        f"first result on screen after {time.perf_counter() - t:.1f} s; view {view.device_size()[0]}x"
        f"{view.device_size()[1]} px"
    )

    def evaluated():
        return not win.eval_runner.busy and (id(win.eval_runner), win.eval_runner.current) not in win._jobs

    wait(evaluated, what="evaluation")
    print(f"evaluation      {len(win.plots.series.get('ours', []))} frames in the plots without a click")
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
        wait(lambda: not win._frame_pending and not view._pending and view.render_count > n, what="frame")

    pump(0.5)
    times = []
    for i in range(1, min(seq.n_frames, 25)):
        t = time.perf_counter()
        show_frame(i)
        times.append(time.perf_counter() - t)
    print(
        f"frame scrub     {1000 * sum(times) / len(times):.0f} ms per frame (geometry + render, full resolution "
        f"{view.render_size()[0]}x{view.render_size()[1]}), render alone {1000 * view.last_render_seconds:.0f} ms"
    )
    # orbit at rest and while dragging (full resolution; dense layers left out while dragging)
    for label, drag in (("at rest", False), ("while dragging", True)):
        if drag:
            view._last = view._press = None
            view._begin_drag()
        ts = []
        for _ in range(10):
            view.azimuth += 3.0
            t = time.perf_counter()
            view.render_now()
            ts.append(time.perf_counter() - t)
        size = view.render_size()
        if drag:
            view._end_drag()
        print(f"orbit redraw    {label}: {1000 * sum(ts) / len(ts):.0f} ms ({size[0]}x{size[1]})")
    view.render_now()

    # playback: every frame rendered in turn, as fast as the renders go (fps asked: 60)
    def play(label, seconds):
        frames = []

        def on_rendered():
            frames.append((time.perf_counter(), win.frame))

        view.rendered.connect(on_rendered)
        win.fps.setValue(60)
        t = time.perf_counter()
        n0 = view.render_count
        win.play.setChecked(True)
        while view.render_count == n0:
            app.processEvents()
        first = time.perf_counter() - t
        pump(1.0)  # warm-up
        frames.clear()
        pump(seconds)
        size = view.render_size()
        win.play.setChecked(False)
        view.rendered.disconnect(on_rendered)
        distinct = [f for j, f in enumerate(frames) if j == 0 or f[1] != frames[j - 1][1]]
        fps = (len(distinct) - 1) / (distinct[-1][0] - distinct[0][0]) if len(distinct) > 1 else 0.0
        pump(0.6)
        print(
            f"playback        {label}: {fps:.1f} fps ({len(distinct)} frames in {seconds:g} s"
            + f", {size[0]}x{size[1]} per pane; first frame after {1000 * first:.0f} ms, "
            "the renderer re-created at the playback resolution)"
        )
        return fps

    win.view._playing = True
    play_size = view.render_size()
    win.view._playing = False
    fps_default = play("quads shown (default layers)", args.play_seconds)
    win.layer_boxes["quality"].setChecked(True)
    fps_quality = play("quads coloured by quality", args.play_seconds)
    win.set_split(True)
    wait(lambda: win.baseline is not None or win.baseline_error is not None, what="baseline")
    wait(evaluated, what="evaluation of the baseline")
    wait(lambda: not win._frame_pending, what="split frame")
    fps_split = play("split view ours | plain MIQ", args.play_seconds)
    win.set_split(False)
    win.layer_boxes["quality"].setChecked(False)
    pump(0.5)
    print(
        f"playback        summary: {fps_default:.1f} / {fps_quality:.1f} / {fps_split:.1f} fps at "
        f"{play_size[0]}x{play_size[1]} (target: 8 fps with the quads shown)"
    )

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
    old_q = win.results.quads
    renders = view.render_count
    t = time.perf_counter()
    try:
        win.panel.controls[("field", "alpha")].slider.setValue(30)
        wait(lambda: win.field_updates > 0 and not win._frame_pending, what="field")
        wait(lambda: view.render_count > renders, what="render")
        t_field = time.perf_counter() - t
        wait(
            lambda: win.results is not None and win.results.quads is not old_q and win.status.text() == "ready",
            what="quad mesh",
        )
        renders = view.render_count
        wait(lambda: not win._frame_pending and view.render_count > renders, what="render")
        t_quads = time.perf_counter() - t
    except PipelineFailed as exc:
        print(f"alpha 0.4->0.3  pipeline {exc}")
        win.close()
        return 1
    timer.stop()
    print(f"renders so far  {len(render_times)}, longest {max(render_times):.2f} s")
    print(
        f"alpha 0.4->0.3  field on screen {t_field:.2f} s, quad mesh on screen {t_quads:.2f} s; longest "
        f"GUI-thread stall meanwhile {1000 * max(stalls):.0f} ms (a render is on the GUI thread)"
    )
    wait(evaluated, what="evaluation")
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
    print(
        f"memory          {m0:.0f} MB before, {m50:.0f} MB after 50 frames, {m1:.0f} MB after {n} frames "
        f"({args.minutes:g} min of scrubbing); renderers created {view.renderers_created}"
    )
    win.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
