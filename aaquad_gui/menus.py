"""The window's menus: File, Edit, View and Quality, each action connected to the window's slot."""

from __future__ import annotations

from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QDockWidget


def build_menus(win) -> None:
    """The menu bar of ``win`` (a MainWindow); keeps ``recent_menu``, ``split_action``,
    ``quality_action`` and ``worst_action`` on it."""
    m = win.menuBar().addMenu("&File")
    for text, key, fn in (
        ("Open sequence folder…", QKeySequence.Open, win.open_folder_dialog),
        ("Open sequence file (npz, USD, PC2/MDD)…", None, win.open_file_dialog),
        ("Open project…", None, win.open_project_dialog),
        ("Save project…", QKeySequence.Save, win.save_project_dialog),
    ):
        a = QAction(text, win)
        if key is not None:
            a.setShortcut(key)
        a.triggered.connect(fn)
        m.addAction(a)
    win.recent_menu = m.addMenu("Recent")
    m.addSeparator()
    for text, fn in (("Export quad mesh…", win.export_dialog), ("Save view as PNG…", win.screenshot_dialog)):
        a = QAction(text, win)
        a.triggered.connect(fn)
        m.addAction(a)
    m.addSeparator()
    q = QAction("Quit", win)
    q.setShortcut(QKeySequence.Quit)
    q.triggered.connect(win.close)
    m.addAction(q)
    e = win.menuBar().addMenu("&Edit")
    undo = win.undo_stack.createUndoAction(win, "Undo")
    undo.setShortcut(QKeySequence.Undo)
    redo = win.undo_stack.createRedoAction(win, "Redo")
    redo.setShortcut(QKeySequence.Redo)
    e.addAction(undo)
    e.addAction(redo)
    v = win.menuBar().addMenu("&View")
    fit = QAction("Fit the frame", win)
    fit.setShortcut("F")
    fit.triggered.connect(lambda: win.fit_view())
    v.addAction(fit)
    fit_all = QAction("Fit the whole animation", win)
    fit_all.setShortcut("Shift+F")
    fit_all.setToolTip("Frame every pose of the animation: the model stays in view while it plays")
    fit_all.triggered.connect(lambda: win.fit_view(animation=True))
    v.addAction(fit_all)
    win.split_action = QAction("Side by side: ours | plain MIQ", win)
    win.split_action.setCheckable(True)
    win.split_action.setShortcut("S")
    win.split_action.toggled.connect(win.set_split)
    v.addAction(win.split_action)
    v.addSeparator()
    for dock in win.findChildren(QDockWidget):
        v.addAction(dock.toggleViewAction())
    qm = win.menuBar().addMenu("&Quality")
    win.quality_action = QAction("Colour the quads by quality", win)
    win.quality_action.setCheckable(True)
    win.quality_action.setShortcut("Q")
    win.quality_action.toggled.connect(lambda on: win.layer_boxes["quality"].setChecked(on))
    win.layer_boxes["quality"].toggled.connect(win.quality_action.setChecked)
    qm.addAction(win.quality_action)
    a = QAction("Go to the worst frame", win)
    a.setShortcut("W")
    a.triggered.connect(win.go_to_worst_frame)
    qm.addAction(a)
    win.worst_action = QAction("Show the worst quads", win)
    win.worst_action.setCheckable(True)
    win.worst_action.setShortcut("Shift+W")
    win.worst_action.toggled.connect(win.worst_quads_button.setChecked)
    win.worst_quads_button.toggled.connect(win.worst_action.setChecked)
    qm.addAction(win.worst_action)
