"""Per-frame curves (Hausdorff distance, corner-angle deviation), ours vs the baseline.

matplotlib's Qt canvas: matplotlib is already the engine's plotting library (the
run report's PNGs), its QtAgg backend drives PySide6 directly, and it adds no
package; QtCharts would need PySide6-Addons (a much larger wheel) and pyqtgraph
would be another dependency for two line plots.
"""
from __future__ import annotations

from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

COLOURS = {"ours": "#1f77b4", "baseline": "#d62728"}
LABELS = {"ours": "ours", "baseline": "plain MIQ"}


class PlotsPanel(QWidget):
    """Two stacked plots; clicking a point emits :attr:`frame_clicked`.

    Signals
    -------
    frame_clicked(int)
    evaluate_requested()
    """

    frame_clicked = Signal(int)
    evaluate_requested = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.fig = Figure(figsize=(4, 4), dpi=90)
        self.canvas = FigureCanvasQTAgg(self.fig)
        self.ax_h, self.ax_a = self.fig.subplots(2, 1, sharex=True)
        self.series: dict[str, list[dict]] = {}
        self._markers = []
        self.frame = 0
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.canvas, 1)
        row = QHBoxLayout()
        self.button = QPushButton("Evaluate over the frames")
        self.button.setToolTip("Per-frame Hausdorff distance and corner-angle deviation of the quad mesh "
                               "(and of the baseline, when its layer has been computed)")
        self.button.clicked.connect(self.evaluate_requested)
        self.summary = QLabel("")
        self.summary.setWordWrap(True)
        row.addWidget(self.button)
        lay.addLayout(row)
        lay.addWidget(self.summary)
        self.canvas.mpl_connect("button_press_event", self._clicked)
        self._draw()

    def set_series(self, series: dict[str, list[dict]]) -> None:
        """``series``: key ('ours', 'baseline') -> per-frame dicts (frame, hausdorff_rel, angle_dev_deg)."""
        self.series = dict(series)
        lines = []
        for k, frames in self.series.items():
            if frames:
                h = sum(f["hausdorff_rel"] for f in frames) / len(frames)
                a = sum(f["angle_dev_deg"] for f in frames) / len(frames)
                lines.append(f"{LABELS.get(k, k)}: Hausdorff {100 * h:.3f}%, angle dev. {a:.2f}° (means)")
        self.summary.setText("\n".join(lines))
        self._draw()

    def clear(self) -> None:
        self.set_series({})

    def set_frame(self, i: int) -> None:
        self.frame = int(i)
        for m in self._markers:
            m.set_xdata([self.frame, self.frame])
        self.canvas.draw_idle()

    def _draw(self) -> None:
        for ax in (self.ax_h, self.ax_a):
            ax.clear()
            ax.grid(alpha=0.3)
        for k, frames in self.series.items():
            x = [f["frame"] for f in frames]
            self.ax_h.plot(x, [100 * f["hausdorff_rel"] for f in frames], ".-", color=COLOURS.get(k), label=LABELS.get(k, k),
                           picker=5)
            self.ax_a.plot(x, [f["angle_dev_deg"] for f in frames], ".-", color=COLOURS.get(k), label=LABELS.get(k, k),
                           picker=5)
        self.ax_h.set_ylabel("Hausdorff %")
        self.ax_a.set_ylabel("angle dev. °")
        self.ax_a.set_xlabel("frame")
        if self.series:
            self.ax_h.legend(fontsize=7)
        self._markers = [ax.axvline(self.frame, color="#555", lw=0.8, ls="--") for ax in (self.ax_h, self.ax_a)]
        self.fig.tight_layout()
        self.canvas.draw_idle()

    def _clicked(self, event) -> None:
        if event.inaxes in (self.ax_h, self.ax_a) and event.xdata is not None and self.series:
            frames = [f["frame"] for f in next(iter(self.series.values()))]
            if frames:
                self.frame_clicked.emit(min(frames, key=lambda f: abs(f - event.xdata)))
