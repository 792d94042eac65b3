"""The engine must run where Qt and Open3D are not importable, and never import them."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BLOCKER = textwrap.dedent("""
    import sys, importlib.abc
    BLOCKED = ("PySide6", "PyQt5", "PyQt6", "qtpy", "open3d", "aaquad_gui", "shiboken6")
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{name} is blocked in this test")
            return None
    sys.meta_path.insert(0, Block())
""")


def test_core_runs_with_gui_packages_blocked(tmp_path):
    script = BLOCKER + textwrap.dedent("""
        import pkgutil, importlib, core
        for mod in pkgutil.walk_packages(core.__path__, "core."):
            importlib.import_module(mod.name)
        from core.cli import main
        rc = main(["analyze", "--demo", "--out", sys.argv[1]])
        assert rc == 0, rc
        bad = [m for m in sys.modules if m.split(".")[0] in BLOCKED]
        assert not bad, bad
        print("ok")
    """)
    out = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "a.npz")], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")
    assert (tmp_path / "a.npz").exists()


def test_no_gui_import_in_core_sources():
    offenders = []
    for p in (ROOT / "core").rglob("*.py"):
        for ln in p.read_text().splitlines():
            s = ln.strip()
            if s.startswith(("import ", "from ")) and any(
                w in s.split("#")[0].split() or s.split()[1].split(".")[0] == w
                for w in ("PySide6", "PyQt5", "PyQt6", "qtpy", "open3d", "aaquad_gui")
            ):
                offenders.append(f"{p.name}: {s}")
    assert not offenders, offenders
