"""``aaquad-gui [SEQUENCE]``: the desktop application (the bundled demo when no sequence is given)."""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="aaquad-gui", description="aaquad: animation-aware quad meshing")
    ap.add_argument("sequence", nargs="?", help="folder of frames, .npz, USD, or .pc2/.mdd (default: the demo)")
    ap.add_argument("--base", help="base mesh of a point cache")
    ap.add_argument("--quads", type=int, default=None, help="target quads")
    ap.add_argument("--screenshot", metavar="PNG", help="render once, save the window to PNG and exit")
    ap.add_argument("--frame", type=int, default=0, help="frame to show first")
    args = ap.parse_args(argv)

    from PySide6.QtWidgets import QApplication, QMessageBox

    from core.errors import AaquadError
    from core.pipeline import PipelineParams

    app = QApplication.instance() or QApplication(sys.argv[:1])
    try:
        if args.sequence:
            from core.sequence import open_sequence

            seq = open_sequence(args.sequence, base=args.base)
        else:
            from core.demo import demo_sequence

            seq = demo_sequence()
    except AaquadError as exc:
        QMessageBox.critical(None, "aaquad", str(exc))
        return 2
    from .window import MainWindow

    params = PipelineParams()
    params = PipelineParams(params.analysis, params.field,
                            params.param.replace(target_quads=args.quads or (800 if not args.sequence else 4000)))
    win = MainWindow(seq, params)
    win.show()
    if args.frame:
        win.slider.setValue(min(max(args.frame, 0), seq.n_frames - 1))
    if args.screenshot:
        from PySide6.QtCore import QTimer

        def shoot():
            if win.results is None or win.view.render_count < 2:
                QTimer.singleShot(200, shoot)
                return
            app.processEvents()
            win.grab().save(args.screenshot)
            app.quit()

        QTimer.singleShot(200, shoot)
    return app.exec()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
