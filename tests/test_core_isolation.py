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


# ----------------------------------------------------------------------------- layering

#: the stages in the order data flows through them; each imports only from earlier ones
STAGES = ("io", "analysis", "field", "layout", "param", "quads", "evaluation")
#: shared by every stage; they import only from one another
FOUNDATION = ("geometry", "linalg", "params", "errors", "progress")


def _core_imports():
    """(importing module, imported core module, imported names) for every import in core/, at any depth."""
    import ast

    out = []
    for p in sorted((ROOT / "core").rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
            package = parts
        else:
            package = parts[:-1]
        mod = ".".join(parts)
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
                names = [a.name for a in node.names]
                if node.module is None:  # from . import x: x is a module, or an attribute such as __version__
                    out += [(mod, target if n.startswith("__") else f"{target}.{n}", []) for n in names]
                else:
                    out.append((mod, target, names))
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "core":
                out.append((mod, node.module, [a.name for a in node.names]))
            elif isinstance(node, ast.Import):
                out += [(mod, a.name, []) for a in node.names if a.name.split(".")[0] == "core"]
    return out


def _layer(module: str) -> str:
    """core.quads.fill -> quads; core.geometry -> geometry; core -> core."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "core"


def _allowed(src: str, dst: str) -> bool:
    a, b = _layer(src), _layer(dst)
    if a in ("core", "cli") or dst == "core":
        return True  # the public API and the command line sit on top; core itself holds only __version__
    if a in FOUNDATION:
        return b in FOUNDATION
    if a == "pipeline":
        return b in FOUNDATION or b in STAGES[:-1]
    if a in STAGES:
        i = STAGES.index(a)
        # evaluation runs the pipeline (the baseline is a second run of it)
        return b in FOUNDATION or b in STAGES[: i + 1] or (a == "evaluation" and b == "pipeline")
    return b in FOUNDATION or b in STAGES  # any other top-level module (none today)


def test_stages_import_only_from_earlier_stages():
    imports = _core_imports()
    assert any(_layer(s) == "quads" and _layer(d) == "field" for s, d, _ in imports)  # the scan sees imports
    bad = [f"{s} imports {d}" for s, d, _ in imports if not _allowed(s, d)]
    assert not bad, bad


def test_private_names_stay_in_their_stage():
    bad = [
        f"{s} imports {n} from {d}"
        for s, d, names in _core_imports()
        for n in names
        if n.startswith("_") and not n.startswith("__") and _layer(s) != _layer(d)
    ]
    assert not bad, bad


def test_the_layering_check_refuses_a_backward_import():
    assert not _allowed("core.io.export", "core.quads.animation")
    assert not _allowed("core.geometry", "core.analysis.deformation")
    assert not _allowed("core.pipeline", "core.evaluation.baseline")
    assert _allowed("core.quads.fill", "core.field.connection")


def test_public_api_names_resolve():
    import importlib

    import core

    for name in core.__all__:
        assert getattr(core, name) is not None, name
    for stage in STAGES:
        sub = importlib.import_module(f"core.{stage}")
        missing = [n for n in sub.__all__ if not hasattr(sub, n)]
        assert not missing, (stage, missing)
        assert not [n for n in sub.__all__ if n.startswith("_")], stage
