"""Installing aaquad from a clean copy of the repository, and the standalone bundle."""

import os
import shutil
import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUNDLE = ROOT / "dist" / "aaquad-gui" / "aaquad-gui"


def _clean_copy(dest: Path) -> Path:
    """The files git tracks (what a fresh clone has), without the working tree's extras."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in files.decode().split("\0"):
        if not name:
            continue
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.mark.slow
def test_pip_install_from_a_clean_copy_gives_working_commands(tmp_path):
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    src = _clean_copy(tmp_path / "src")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", str(src)], capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    info = subprocess.run(
        [str(env_dir / "bin" / "aaquad"), "info", "--demo"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        cwd=tmp_path,
    )
    assert info.returncode == 0, info.stderr[-3000:]
    assert "faces" in info.stdout and "demo:bending-tube" in info.stdout
    # the GUI's command exists; without the [gui] extra it says what to install
    gui = subprocess.run(
        [str(env_dir / "bin" / "aaquad-gui"), "--help"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert gui.returncode == 0 and "aaquad-gui" in gui.stdout
    # installed, not imported from the source tree
    where = subprocess.run(
        [str(py), "-c", "import core; print(core.__file__)"], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert str(env_dir) in where.stdout


@pytest.mark.skipif(not BUNDLE.exists(), reason="no bundle built (bash packaging/build_bundle.sh)")
@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="needs an X server (packaging/test.sh starts Xvfb)")
def test_the_built_bundle_passes_its_smoke_test(tmp_path):
    png = tmp_path / "bundle.png"
    env = dict(os.environ)
    env.pop("QT_QPA_PLATFORM", None)
    r = subprocess.run([str(BUNDLE), "--smoke-test", str(png)], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert "USD read back" in r.stdout and png.stat().st_size > 5000
