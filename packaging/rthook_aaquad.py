"""PyInstaller runtime hook: settings the frozen app needs before anything imports."""

import os
import sys
from pathlib import Path

# numba caches compiled kernels beside their source; inside a bundle that folder may be
# read-only, so the cache goes to the user's cache directory instead
cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "aaquad" / "numba"
os.environ.setdefault("NUMBA_CACHE_DIR", str(cache))
# Qt finds its plugins (xcb, offscreen) inside the bundle
base = Path(getattr(sys, "_MEIPASS", Path(sys.executable).parent))
plugins = base / "PySide6" / "Qt" / "plugins"
if plugins.is_dir():
    os.environ.setdefault("QT_PLUGIN_PATH", str(plugins))

# Open3D's visualization package imports its plotly / dash helpers at import time;
# they are not in the bundle (the app never draws with them): stand-ins that fail
# only if something actually uses them
import types  # noqa: E402


def _stub(name: str, **attrs) -> types.ModuleType:
    mod = types.ModuleType(name)

    def missing(*_a, **_k):
        raise ImportError(f"{name} is not part of the aaquad bundle")

    mod.__getattr__ = lambda attr: attrs.get(attr, missing)
    sys.modules.setdefault(name, mod)
    return mod


_stub("plotly")
_stub("plotly.graph_objects")
_stub("dash")
