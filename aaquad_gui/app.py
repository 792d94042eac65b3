"""``aaquad-gui [SEQUENCE|PROJECT]``: the desktop application (the bundled demo when no argument is given)."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import replace

# Open3D ships an older TBB than numba's TBB layer wants; numba then uses its own
# threads, which is what aaquad uses anyway
warnings.filterwarnings("ignore", message="The TBB threading layer requires TBB version")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="aaquad-gui", description="aaquad: animation-aware quad meshing")
    ap.add_argument(
        "sequence", nargs="?", help="folder of frames, .npz, USD, .pc2/.mdd, or a project (.json); default: the demo"
    )
    ap.add_argument("--base", help="base mesh of a point cache")
    ap.add_argument("--quads", type=int, default=None, help="target quads")
    ap.add_argument("--screenshot", metavar="PNG", help="once computed and rendered, save the window to PNG and exit")
    ap.add_argument("--frame", type=int, default=0, help="frame to show first")
    ap.add_argument("--split", action="store_true", help="start in the split view: ours | plain MIQ")
    ap.add_argument("--quality", action="store_true", help="start with the quads coloured by their quality")
    ap.add_argument(
        "--show",
        metavar="LAYERS",
        default="",
        help="layers to tick, comma-separated: mesh, stretch, field0, field, sing, hard, quads, quality, "
        "baseline (a ticked cross field stays on once the quads exist)",
    )
    ap.add_argument("--size", metavar="WxH", help="window size (default: the size it had last, or most of the screen)")
    ap.add_argument(
        "--smoke-test",
        metavar="PNG",
        nargs="?",
        const="",
        help="start, load the demo (or SEQUENCE), run the pipeline, render one frame to an image "
        "(PNG, default a temporary file), print timings and exit 0",
    )
    args = ap.parse_args(argv)
    t_start = time.perf_counter()

    from PySide6.QtWidgets import QApplication, QMessageBox

    from core.errors import AaquadError
    from core.pipeline import PipelineParams

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setOrganizationName("aaquad")
    app.setApplicationName("aaquad")
    params = PipelineParams()
    source = {"demo": "bending-tube", "path": None}
    project = None
    try:
        if args.sequence and args.sequence.lower().endswith(".json"):
            from core.io.project import load_project

            project = load_project(args.sequence)
            seq = project.open_sequence()
            params = project.params
            source = {"demo": project.demo, "path": project.path, "base": project.base}
        elif args.sequence:
            from pathlib import Path

            from core.io.sequence import open_sequence

            seq = open_sequence(args.sequence, base=args.base)
            source = {"demo": None, "path": str(Path(args.sequence).resolve()), "base": args.base}
        else:
            from core.io.demo import demo_sequence

            seq = demo_sequence()
    except AaquadError as exc:
        if args.smoke_test is not None:
            print(f"aaquad-gui: error: {exc}", file=sys.stderr)
        else:
            QMessageBox.critical(None, "aaquad", str(exc))
        return 2
    from .window import MainWindow

    if project is None or args.quads:
        params = replace(
            params,
            param=params.param.replace(
                target_quads=args.quads or (800 if not args.sequence else params.param.target_quads)
            ),
        )
    win = MainWindow(seq, params, source=source)
    if project is not None and project.view:
        win._apply_view(project.view)
    if args.size:
        try:
            w, h = (int(x) for x in args.size.lower().split("x"))
            win.resize(w, h)
        except ValueError:
            ap.error(f"--size: expected WxH, got {args.size!r}")
    win.show()
    if args.frame:
        win.slider.setValue(min(max(args.frame, 0), seq.n_frames - 1))
        if win.view.auto_fit:  # the camera not set by a project: frame the frame shown
            win.fit_view()
    if args.quality:
        win.layer_boxes["quality"].setChecked(True)
    for key in filter(None, (k.strip() for k in args.show.split(","))):
        if key not in win.layer_boxes:
            ap.error(f"--show: unknown layer {key!r} (one of {', '.join(win.layer_boxes)})")
        win.set_layer(key, True)
    if args.split:
        win.set_split(True)
    out = args.screenshot
    if args.smoke_test is not None:
        import tempfile

        out = args.smoke_test or tempfile.mktemp(prefix="aaquad-smoke-", suffix=".png")
    if out:
        from PySide6.QtCore import QTimer

        state = {"code": 1}

        t_wait = time.perf_counter()

        def settled() -> bool:
            """Computed (or failed), the baseline and the evaluation done, the frame drawn."""
            if win.status.text().startswith("failed"):
                return True
            if win.results is None:
                return False
            if args.smoke_test is None and time.perf_counter() - t_wait < 600:
                if win.baseline_runner.busy or win.eval_runner.busy:
                    return False
                if args.split and win.baseline is None and win.baseline_error is None:
                    return False
            return not win._frame_pending

        def shoot():
            if not settled():
                QTimer.singleShot(100, shoot)
                return
            failed = win.status.text().startswith("failed")
            if failed:
                print(f"aaquad-gui: {win.status.text()}", file=sys.stderr)
            app.processEvents()
            if args.smoke_test is not None:
                if failed:
                    app.quit()
                    return
                ok = win.screenshot(out)
                img = win.view.grab_image()
                drawn = img is not None and not img.isNull() and img.width() > 0
                q = win.results.quads.report
                print(
                    f"smoke test: {seq.source}, {q['quads']} quads, first frame rendered in "
                    f"{time.perf_counter() - t_start:.1f} s since start; image {out}"
                )
                # every export format, read back (USD through usd-core: the bundle carries it)
                import tempfile

                from core.io.sequence import open_sequence

                with tempfile.TemporaryDirectory() as tmp:
                    files = win.export_to(tmp)
                    back = open_sequence(f"{tmp}/quads.usd")
                    exported = back.n_frames == seq.n_frames and back.n_polygons == q["quads"]
                print(
                    f"smoke test: exported {len(files)} files; USD read back: {back.n_frames} frames, "
                    f"{back.n_polygons} quads"
                )
                state["code"] = 0 if ok and drawn and exported else 1
            else:
                win.view.render_now()  # the scene as it is now, not an earlier render
                win.plots.canvas.draw()
                app.processEvents()
                win.grab().save(out)
                state["code"] = 1 if failed else 0  # a failure is shot too: it is drawn
            app.quit()

        QTimer.singleShot(100, shoot)
        app.exec()
        win.close()
        return state["code"]
    return app.exec()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
