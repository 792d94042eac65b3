"""The window's dialogs: export, the file choosers, and the File ▸ Recent menu."""

from __future__ import annotations

import json
from pathlib import Path

from PySide6.QtGui import QAction
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMenu,
    QPushButton,
    QSpinBox,
)

from core.io import EXPORT_FORMATS


class ExportDialog(QDialog):
    """Formats, frames and folder of an export."""

    def __init__(self, parent, n_frames: int, folder: str = ""):
        super().__init__(parent)
        self.setWindowTitle("Export the quad mesh")
        form = QFormLayout(self)
        self.boxes = {}
        row = QHBoxLayout()
        for f in EXPORT_FORMATS:
            cb = QCheckBox(f.upper())
            cb.setChecked(True)
            self.boxes[f] = cb
            row.addWidget(cb)
        form.addRow("Formats", row)
        self.start, self.stop, self.step = QSpinBox(), QSpinBox(), QSpinBox()
        self.start.setRange(0, n_frames - 1)
        self.stop.setRange(1, n_frames)
        self.stop.setValue(n_frames)
        self.step.setRange(1, max(n_frames, 1))
        fr = QHBoxLayout()
        for lab, w in (("from", self.start), ("to (excl.)", self.stop), ("every", self.step)):
            fr.addWidget(QLabel(lab))
            fr.addWidget(w)
        form.addRow("Frames", fr)
        self.folder = QLineEdit(folder)
        browse = QPushButton("…")
        browse.clicked.connect(self._browse)
        fo = QHBoxLayout()
        fo.addWidget(self.folder)
        fo.addWidget(browse)
        form.addRow("Folder", fo)
        bb = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        bb.accepted.connect(self.accept)
        bb.rejected.connect(self.reject)
        form.addRow(bb)

    def _browse(self):
        d = QFileDialog.getExistingDirectory(self, "Export to", self.folder.text())
        if d:
            self.folder.setText(d)

    def choice(self):
        formats = tuple(f for f, cb in self.boxes.items() if cb.isChecked())
        return self.folder.text(), formats, slice(self.start.value(), self.stop.value(), self.step.value())


def ask_folder(parent) -> str:
    return QFileDialog.getExistingDirectory(parent, "Open a folder of frames (OBJ, PLY, OFF, STL)")


def ask_sequence_file(parent) -> tuple[str, str | None] | None:
    """A sequence file and, for a point cache without an OBJ beside it, its base mesh."""
    f, _ = QFileDialog.getOpenFileName(
        parent, "Open a sequence", "", "Sequences (*.npz *.usd *.usda *.usdc *.pc2 *.mdd);;All files (*)"
    )
    if not f:
        return None
    base = None
    if Path(f).suffix.lower() in (".pc2", ".mdd") and not Path(f).with_suffix(".obj").exists():
        base, _ = QFileDialog.getOpenFileName(
            parent, "Base mesh of the point cache", str(Path(f).parent), "Meshes (*.obj *.ply *.off *.stl)"
        )
        if not base:
            return None
    return f, base or None


def ask_project(parent, save: bool = False) -> str:
    if save:
        return QFileDialog.getSaveFileName(parent, "Save project", "shot.aaquad.json", "aaquad projects (*.json)")[0]
    return QFileDialog.getOpenFileName(parent, "Open a project", "", "aaquad projects (*.json);;All files (*)")[0]


class RecentFiles:
    """The sequences and projects opened last, newest first, kept in ``settings``."""

    MAX = 8

    def __init__(self, settings) -> None:
        self.settings = settings

    def items(self) -> list[dict]:
        raw = self.settings.value("recent", "[]")
        try:
            items = json.loads(raw) if isinstance(raw, str) else []
        except json.JSONDecodeError:
            items = []
        return [r for r in items if isinstance(r, dict) and r.get("path")]

    def add(self, item: dict) -> None:
        items = [r for r in self.items() if r.get("path") != item.get("path")]
        self.settings.setValue("recent", json.dumps([item] + items[: self.MAX - 1]))

    def fill(self, menu: QMenu, open_project, open_path) -> None:
        """An action per recent file in ``menu``: ``open_project(path)`` or ``open_path(path, base)``."""
        menu.clear()
        for r in self.items():
            a = QAction(("project: " if r["kind"] == "project" else "") + r["path"], menu.parent())
            if r["kind"] == "project":
                a.triggered.connect(lambda _=False, p=r["path"]: open_project(p))
            else:
                base = r.get("base")
                a.triggered.connect(lambda _=False, p=r["path"], b=base: open_path(p, b))
            menu.addAction(a)
        menu.setEnabled(bool(self.items()))
