"""Per-frame curves (Hausdorff distance, corner-angle deviation) of ours and the baseline,
and the current frame's histogram of corner angles.

matplotlib's Qt canvas: matplotlib is already the engine's plotting library (the
run report's PNGs), its QtAgg backend drives PySide6 directly, and it adds no
package; QtCharts would need PySide6-Addons (a much larger wheel) and pyqtgraph
would be another dependency for three small plots.

A full redraw of the figure costs tens of milliseconds, too much for every frame of
playback: the current-frame markers are blitted over a cached background, the
curves are redrawn at most a few times a second while the evaluation fills them,
and the histogram only when the frame stops changing.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

COLOURS = {"ours": "#1f77b4", "baseline": "#d62728"}
LABELS = {"ours": "ours", "baseline": "plain MIQ"}
HIST_BINS = np.linspace(0.0, 180.0, 73)


class PlotsPanel(QWidget):
    """Hausdorff and angle deviation over the frames, beside the current frame's
    histogram of corner angles; clicking a curve emits :attr:`frame_clicked`.

    Signals
    -------
    frame_clicked(int)
    evaluate_requested()
        The button: evaluate again (or resume an evaluation that was cancelled).
    """

    frame_clicked = Signal(int)
    evaluate_requested = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.fig = Figure(figsize=(9, 2.4), dpi=90)
        self.canvas = FigureCanvasQTAgg(self.fig)
        self.canvas.setMinimumHeight(110)
        gs = self.fig.add_gridspec(1, 3, width_ratios=[1.25, 1.25, 1.0])
        self.ax_h = self.fig.add_subplot(gs[0, 0])
        self.ax_a = self.fig.add_subplot(gs[0, 1], sharex=self.ax_h)
        self.ax_hist = self.fig.add_subplot(gs[0, 2])
        self.series: dict[str, list[dict]] = {}  # key -> per-frame dicts (frame, hausdorff_rel, ...)
        self.quality: dict[str, dict] = {}  # key -> core.evaluation.quality.frame_series
        self.histograms: dict[str, np.ndarray] = {}  # key -> counts over HIST_BINS
        self.n_frames = 0
        self.frame = 0
        self.placeholder = "The curves fill in once the quad mesh is ready."
        self._markers = []
        self._background = None
        self._laid_out_for = None  # the canvas size tight_layout last ran for
        self.paused = False  # playback: curves and histogram wait (a full redraw costs a frame)
        self.draw_count = 0
        self._redraw = QTimer(self)
        self._redraw.setSingleShot(True)
        self._redraw.setInterval(400)
        self._redraw.timeout.connect(self._draw)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.canvas, 1)
        row = QHBoxLayout()
        self.summary = QLabel("")
        self.summary.setWordWrap(True)
        self.button = QPushButton("Evaluate again")
        self.button.setToolTip(
            "The evaluation runs by itself once the quad mesh is ready (and again for the "
            "baseline); this re-runs it, or resumes it after Cancel"
        )
        self.button.clicked.connect(self.evaluate_requested)
        row.addWidget(self.summary, 1)
        row.addWidget(self.button)
        lay.addLayout(row)
        self.canvas.mpl_connect("button_press_event", self._clicked)
        self.canvas.mpl_connect("draw_event", self._on_draw)
        self.canvas.mpl_connect("resize_event", lambda e: self._schedule(False))
        self._draw()

    # ------------------------------------------------------------------ data
    def set_series(self, series: dict[str, list[dict]], now: bool = True) -> None:
        """``series``: key ('ours', 'baseline') -> per-frame dicts (frame, hausdorff_rel, angle_dev_deg)."""
        self.series = {k: sorted(v, key=lambda f: f["frame"]) for k, v in series.items()}
        self._update_summary()
        self._schedule(now)

    def set_quality(self, quality: dict[str, dict], now: bool = True) -> None:
        """key -> per-frame quality (:func:`core.evaluation.quality.frame_series`: mean, worst)."""
        self.quality = dict(quality)
        self._update_summary()
        self._schedule(now)

    def set_histograms(self, hist: dict[str, np.ndarray], now: bool = True) -> None:
        """key -> corner-angle counts over :data:`HIST_BINS` on the current frame."""
        self.histograms = dict(hist)
        self._schedule(now)

    def clear(self, placeholder: str | None = None) -> None:
        if placeholder is not None:
            self.placeholder = placeholder
        self.series, self.quality, self.histograms = {}, {}, {}
        self.summary.setText("")
        self._draw()

    def set_frame(self, i: int) -> None:
        """Move the current-frame markers (blitted: no full redraw)."""
        self.frame = int(i)
        for m in self._markers:
            m.set_xdata([self.frame, self.frame])
        if self._background is None or self._redraw.isActive():
            return
        try:
            self.canvas.restore_region(self._background)
            for m in self._markers:
                m.axes.draw_artist(m)
            self.canvas.blit(self.fig.bbox)
        except Exception:  # a canvas not drawn yet at this size: the next draw has the markers
            self._schedule(False)

    def set_paused(self, on: bool) -> None:
        self.paused = bool(on)
        if not on and self._dirty:
            self._schedule(True)

    _dirty = False

    def _schedule(self, now: bool) -> None:
        if self.paused:
            self._dirty = True
            return
        if now:
            self._redraw.stop()
            self._draw()
        elif not self._redraw.isActive():
            self._redraw.start()

    def _update_summary(self) -> None:
        lines = []
        for k in ("ours", "baseline"):
            parts = []
            q = self.quality.get(k)
            if q is not None and len(q["mean"]):
                parts.append(f"angle dev. {np.mean(q['mean']):.2f}° mean, worst quad {np.max(q['worst']):.1f}°")
            frames = self.series.get(k) or []
            if frames:
                h = np.mean([f["hausdorff_rel"] for f in frames])
                done = "" if len(frames) >= self.n_frames else f" ({len(frames)}/{self.n_frames} frames)"
                parts.append(f"Hausdorff {100 * h:.3f}% mean{done}")
            if parts:
                lines.append(f"<b>{LABELS[k]}</b>: " + "; ".join(parts))
        self.summary.setText("<br>".join(lines))

    # ------------------------------------------------------------------ drawing
    def _draw(self) -> None:
        if self.paused:
            self._dirty = True
            return
        self._dirty = False
        for ax in (self.ax_h, self.ax_a, self.ax_hist):
            ax.clear()
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
        for k, frames in self.series.items():
            x = [f["frame"] for f in frames]
            self.ax_h.plot(
                x,
                [100 * f["hausdorff_rel"] for f in frames],
                ".-",
                ms=3,
                lw=1,
                color=COLOURS.get(k),
                label=LABELS.get(k, k),
            )
        for k, q in self.quality.items():
            self.ax_a.plot(
                np.arange(len(q["mean"])), q["mean"], ".-", ms=3, lw=1, color=COLOURS.get(k), label=LABELS.get(k, k)
            )
        centres = 0.5 * (HIST_BINS[1:] + HIST_BINS[:-1])
        for k, counts in self.histograms.items():
            c = np.asarray(counts, float)
            share = 100 * c / max(c.sum(), 1)
            self.ax_hist.step(centres, share, where="mid", color=COLOURS.get(k), lw=1.2, label=LABELS.get(k, k))
        self.ax_hist.axvline(90, color="#555", lw=0.8)
        self.ax_hist.set_xlim(30, 150)
        self.ax_h.set_title("Hausdorff distance (% of diagonal)", fontsize=8)
        self.ax_a.set_title("corner-angle deviation (°, mean)", fontsize=8)
        self.ax_hist.set_title(f"corner angles, frame {self.frame} (% of corners)", fontsize=8)
        for ax in (self.ax_h, self.ax_a):
            ax.set_xlabel("frame", fontsize=7)
            if self.n_frames > 1:
                ax.set_xlim(-0.5, self.n_frames - 0.5)
        self.ax_hist.set_xlabel("angle (°)", fontsize=7)
        for ax in (self.ax_h, self.ax_a, self.ax_hist):  # from 0: the size of a change reads right
            ax.set_ylim(bottom=0)
            ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        if not self.series and not self.quality:
            for ax in (self.ax_h, self.ax_a):
                ax.text(
                    0.5,
                    0.5,
                    self.placeholder,
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                    fontsize=7.5,
                    color="#666",
                    wrap=True,
                )
        if self.series or self.quality:
            self.ax_a.legend(fontsize=7, loc="upper right")
        self._markers = [
            ax.axvline(self.frame, color="#555", lw=0.9, ls="--", animated=True) for ax in (self.ax_h, self.ax_a)
        ]
        size = (self.canvas.width(), self.canvas.height())
        if size != self._laid_out_for:  # tight_layout costs ~0.2 s: once per canvas size
            import warnings

            with warnings.catch_warnings():  # a canvas too small to lay out is drawn as it is
                warnings.simplefilter("ignore")
                try:
                    self.fig.tight_layout(pad=0.6, w_pad=1.2)
                    self._laid_out_for = size
                except Exception:
                    pass
        self.draw_count += 1
        self.canvas.draw_idle()

    def _on_draw(self, event) -> None:
        # inside the canvas' paint: keep the figure without the markers, then draw them
        # into the buffer being painted (a blit here would repaint recursively)
        self._background = self.canvas.copy_from_bbox(self.fig.bbox)
        for m in self._markers:
            m.axes.draw_artist(m)

    def _clicked(self, event) -> None:
        if event.inaxes in (self.ax_h, self.ax_a) and event.xdata is not None and self.n_frames:
            self.frame_clicked.emit(int(np.clip(round(event.xdata), 0, self.n_frames - 1)))
