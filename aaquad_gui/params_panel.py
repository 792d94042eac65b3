"""The parameter panel, generated from the engine's parameter definitions.

Every control is built from :func:`core.params.describe` (title, bounds, step,
choices, doc as tooltip), so the bounds are stated once, in ``core/params.py``.
Sliders commit on release (or on a keyboard step), other controls when edited; each
commit emits :attr:`ParamPanel.committed` with the old and the new parameter set,
which the window turns into an undoable command.
"""

from __future__ import annotations

from dataclasses import replace

from PySide6.QtCore import QRect, Qt, Signal
from PySide6.QtGui import QColor, QPainter
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QSlider,
    QSpinBox,
    QStyle,
    QStyleOptionSlider,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from core.params import describe
from core.pipeline import PipelineParams

#: parameters shown up front; the others sit in each stage's "more" section
MAIN = {
    ("field", "alpha"),
    ("field", "hard_constraints"),
    ("field", "anisotropy_threshold"),
    ("field", "solver"),
    ("field", "boundary_alignment"),
    ("field", "animation_metric"),
    ("param", "target_quads"),
    ("analysis", "reference"),
    ("analysis", "s_min"),
    ("analysis", "s_max"),
    ("quads", "optimize"),
    ("quads", "iterations"),
    ("quads", "snap_tips"),
}
#: not user-facing in the GUI (set by the application itself)
HIDDEN = {("analysis", "keep_frame_stretch"), ("param", "boundary_alignment")}
STAGES = (
    ("field", "Cross field"),
    ("param", "Quad mesh"),
    ("quads", "Quads over the animation"),
    ("analysis", "Deformation analysis"),
)


class SuggestedSlider(QSlider):
    """A horizontal slider that shades a suggested range of its values."""

    def __init__(self, suggested: tuple[int, int] | None = None, parent=None):
        super().__init__(Qt.Horizontal, parent)
        self.suggested = suggested

    def paintEvent(self, event):  # noqa: N802
        if self.suggested is not None:
            opt = QStyleOptionSlider()
            self.initStyleOption(opt)
            groove = self.style().subControlRect(QStyle.CC_Slider, opt, QStyle.SC_SliderGroove, self)
            span = max(self.maximum() - self.minimum(), 1)
            x0 = groove.left() + groove.width() * (self.suggested[0] - self.minimum()) / span
            x1 = groove.left() + groove.width() * (self.suggested[1] - self.minimum()) / span
            p = QPainter(self)
            p.fillRect(QRect(int(x0), groove.top() - 3, int(x1 - x0), groove.height() + 6), QColor(90, 170, 90, 90))
            p.end()
        super().paintEvent(event)


class _Control:
    """One parameter's widget, with get/set of its value."""

    def __init__(self, stage: str, spec, n_frames: int, on_commit):
        self.stage, self.spec = stage, spec
        self._on_commit = on_commit
        t, lo, hi = spec.type, spec.lo, spec.hi
        if spec.name == "reference":
            hi = max(n_frames - 1, 0)
        self.label = QLabel(spec.title)
        self.label.setToolTip(spec.doc)
        self.value_label = None
        if spec.choices:
            w = QComboBox()
            w.addItems([str(c) for c in spec.choices])
            w.currentIndexChanged.connect(lambda _: on_commit(self))
            self.kind = "choice"
        elif t is bool:
            w = QCheckBox()
            w.toggled.connect(lambda _: on_commit(self))
            self.kind = "bool"
        elif t is float and lo is not None and hi is not None and lo == 0.0 and hi == 1.0:
            sug = tuple(int(round(100 * x)) for x in spec.suggested) if spec.suggested else None
            self.slider = SuggestedSlider(sug)
            self.slider.setRange(0, 100)
            self.slider.setPageStep(5)
            self.value_label = QLabel()
            self.value_label.setMinimumWidth(36)
            self.slider.valueChanged.connect(self._slider_moved)
            self.slider.sliderReleased.connect(lambda: on_commit(self))
            w = QWidget()
            row = QHBoxLayout(w)
            row.setContentsMargins(0, 0, 0, 0)
            row.addWidget(self.slider)
            row.addWidget(self.value_label)
            self.kind = "unit"
        elif t is float:
            w = QDoubleSpinBox()
            w.setDecimals(4 if (hi or 1) <= 10 else 2)
            w.setRange(lo if lo is not None else -1e12, hi if hi is not None else 1e12)
            w.setSingleStep(spec.step or 0.1)
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda _: on_commit(self))
            self.kind = "float"
        else:
            w = QSpinBox()
            w.setRange(
                int(lo if lo is not None else -(2**31) + 1), int(min(hi if hi is not None else 2**31 - 1, 2**31 - 1))
            )
            if spec.name == "target_quads":
                w.setSingleStep(500)
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda _: on_commit(self))
            self.kind = "int"
        w.setToolTip(spec.doc + (f"\nSuggested: {spec.suggested[0]:g}-{spec.suggested[1]:g}" if spec.suggested else ""))
        self.widget = w

    def _slider_moved(self, v: int) -> None:
        self.value_label.setText(f"{v / 100:.2f}")
        if not self.slider.isSliderDown():  # a keyboard or wheel step commits at once
            self._on_commit(self)

    def get(self):
        if self.kind == "choice":
            return self.spec.choices[self.widget.currentIndex()]
        if self.kind == "bool":
            return self.widget.isChecked()
        if self.kind == "unit":
            return self.slider.value() / 100.0
        return self.widget.value()

    def set(self, value) -> None:
        if self.kind == "choice":
            self.widget.setCurrentIndex(list(self.spec.choices).index(value))
        elif self.kind == "bool":
            self.widget.setChecked(bool(value))
        elif self.kind == "unit":
            self.slider.setValue(int(round(float(value) * 100)))
            self.value_label.setText(f"{float(value):.2f}")
        else:
            self.widget.setValue(value)


class ParamPanel(QWidget):
    """Controls for every parameter of a :class:`PipelineParams`.

    Signals
    -------
    committed(old, new) : PipelineParams, PipelineParams
        A user edit changed the parameters.
    """

    committed = Signal(object, object)

    def __init__(self, params: PipelineParams, n_frames: int, parent=None):
        super().__init__(parent)
        self._params = params
        self._quiet = False
        self.controls: dict[tuple[str, str], _Control] = {}
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        for stage, title in STAGES:
            box = QGroupBox(title)
            form = QFormLayout(box)
            more = QWidget()
            more_form = QFormLayout(more)
            more_form.setContentsMargins(0, 0, 0, 0)
            for spec in describe(getattr(params, stage)):
                if (stage, spec.name) in HIDDEN:
                    continue
                c = _Control(stage, spec, n_frames, self._commit)
                self.controls[(stage, spec.name)] = c
                (form if (stage, spec.name) in MAIN else more_form).addRow(c.label, c.widget)
            toggle = QToolButton()
            toggle.setText("more…")
            toggle.setCheckable(True)
            toggle.toggled.connect(more.setVisible)
            more.setVisible(False)
            form.addRow(toggle)
            form.addRow(more)
            lay.addWidget(box)
        lay.addStretch(1)  # the groups keep their height; the space is left below them
        self.set_params(params)

    @property
    def params(self) -> PipelineParams:
        return self._params

    def set_params(self, params: PipelineParams) -> None:
        """Show ``params`` (no signal)."""
        self._quiet = True
        try:
            for (stage, name), c in self.controls.items():
                c.set(getattr(getattr(params, stage), name))
            self._params = params
        finally:
            self._quiet = False
        self._update_enabled()

    def _update_enabled(self) -> None:
        hard = self.controls.get(("field", "hard_constraints"))
        thr = self.controls.get(("field", "anisotropy_threshold"))
        if hard and thr:
            thr.widget.setEnabled(hard.get())

    def _commit(self, control: _Control) -> None:
        if self._quiet:
            return
        old = self._params
        stage_obj = getattr(old, control.stage)
        value = control.get()
        if getattr(stage_obj, control.spec.name) == value:
            return
        try:
            new_stage = stage_obj.replace(**{control.spec.name: value})
            if control.stage == "field" and control.spec.name == "boundary_alignment":
                # one switch for both stages: the field's alignment and the map's iso-lines
                new = replace(old, field=new_stage, param=old.param.replace(boundary_alignment=value))
            else:
                new = replace(old, **{control.stage: new_stage})
        except ValueError as exc:  # out of bounds: show the old value again
            self.set_params(old)
            control.widget.setToolTip(str(exc))
            return
        self._params = new
        self._update_enabled()
        self.committed.emit(old, new)
