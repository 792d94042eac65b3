# PyInstaller spec of the standalone aaquad-gui bundle (one folder, Linux).
#
#     bash packaging/build_bundle.sh        (bootstrap, then this spec, then a smoke test)
#
# Open3D's wheel is ~900 MB, mostly machine-learning ops (TensorFlow / PyTorch) the app
# never loads: only the renderer's library, its resources (shaders, fonts, materials)
# and the Python bindings are taken. usd-core needs its plugInfo.json files, numba
# its llvmlite library; our own packages are kept as .py files so numba can cache the
# compiled kernels (see rthook_aaquad.py).
import os
from pathlib import Path

from PyInstaller.utils.hooks import collect_data_files, collect_dynamic_libs, collect_submodules

ROOT = Path(SPECPATH).resolve().parent  # noqa: F821 - defined by PyInstaller

datas = []
datas += collect_data_files("open3d", includes=["resources/**"])
datas += collect_data_files("pxr", includes=["**/plugInfo.json", "**/*.usda", "**/generatedSchema.usda",
                                             "**/resources/**"])
datas += [(str(ROOT / "resources"), "resources")]
binaries = []
binaries += collect_dynamic_libs("open3d", search_patterns=["libOpen3D.so*", "libtbb.so*"])
hidden = collect_submodules("core") + collect_submodules("aaquad_gui") + collect_submodules("pxr") + ["qdldl", "igl", "scipy.sparse.csgraph",
                                                                           "matplotlib.backends.backend_qtagg",
                                                                           "matplotlib.backends.backend_agg"]
# open3d.visualization imports its plotly/dash helpers unconditionally; the app never
# uses them, so they are left out and stubbed at start-up (rthook_aaquad.py): ~70 MB less
excludes = ["open3d._ml3d", "open3d.ml.vis", "open3d.ml.datasets", "open3d.ml.configs", "torch", "tensorflow",
            "IPython", "jupyter", "notebook", "ipywidgets", "open3d.visualization.tensorboard_plugin", "dash",
            "plotly", "flask", "werkzeug", "pandas", "sklearn", "tkinter", "PySide6.QtWebEngineCore",
            "PySide6.QtQuick3D"]

a = Analysis(  # noqa: F821
    [str(ROOT / "packaging" / "aaquad_gui_entry.py")],
    pathex=[str(ROOT)],
    binaries=binaries,
    datas=datas,
    hiddenimports=hidden,
    runtime_hooks=[str(ROOT / "packaging" / "rthook_aaquad.py")],
    excludes=excludes,
    module_collection_mode={"core": "py", "aaquad_gui": "py"},
    noarchive=False,
)
# drop the ML ops and notebook extensions that collect_* or imports may have pulled in
drop = ("open3d_tf_ops", "open3d_torch_ops", "labextension", "nbextension", "open3d/examples")
a.binaries = [b for b in a.binaries if not any(d in b[0] or d in b[1] for d in drop)]
a.datas = [d for d in a.datas if not any(x in d[0] for x in drop)]
pyz = PYZ(a.pure)  # noqa: F821
exe = EXE(  # noqa: F821
    pyz, a.scripts, [], exclude_binaries=True, name="aaquad-gui", console=True, strip=False, upx=False,
    icon=str(ROOT / "resources" / "aaquad.png"))
coll = COLLECT(exe, a.binaries, a.datas, strip=False, upx=False, name="aaquad-gui")  # noqa: F821
