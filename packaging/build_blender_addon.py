#!/usr/bin/env python3
"""Build the Blender add-on (a Blender 4.2+ extension) as an installable zip.

    python packaging/build_blender_addon.py                    # this platform, engine wheels bundled
    python packaging/build_blender_addon.py --platform windows-x64
    python packaging/build_blender_addon.py --no-wheels        # engine dependencies not bundled

The zip holds, at its root: ``blender_manifest.toml``, the add-on's modules
(packaging/blender/aaquad_blender), the engine (``core/``, vendored as the package
``core`` inside the add-on) and, unless ``--no-wheels``, ``wheels/``: scipy, numba
with llvmlite, libigl and qdldl for one platform and Python version, listed in the
manifest, which Blender installs when the extension is enabled. numpy is not bundled:
Blender ships its own, and the wheels are chosen (by pip) to work with that version
(``--numpy``, Blender 4.2-4.5 ship 1.26.4).

Output: ``dist/aaquad-blender-VERSION-PLATFORM.zip`` (``-noarch`` without wheels).
Downloaded wheels are kept in ``build/blender_wheels/`` for the next build.
"""

from __future__ import annotations

import argparse
import platform
import re
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ADDON_SRC = ROOT / "packaging" / "blender" / "aaquad_blender"
CORE_SRC = ROOT / "core"

#: what the engine imports besides numpy (the distributions to bundle)
ENGINE_WHEELS = ("scipy", "numba", "libigl", "qdldl")
DEFAULT_NUMPY = "1.26.4"

#: Blender's platform names -> the wheel platform tags pip may pick for them
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64"]
    + [f"manylinux_2_{i}_x86_64" for i in range(27, 16, -1)]
    + ["manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in range(15, 10, -1)],
    "macos-x64": [f"macosx_{v}_0_x86_64" for v in range(15, 10, -1)]
    + [f"macosx_10_{v}_x86_64" for v in range(15, 8, -1)],
}


def this_platform() -> str:
    system = {"darwin": "macos", "windows": "windows", "linux": "linux"}.get(platform.system().lower(), "linux")
    machine = platform.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    return f"{system}-{arch}"


def version() -> str:
    text = (CORE_SRC / "__init__.py").read_text()
    return re.search(r'__version__\s*=\s*"([^"]+)"', text).group(1)


def download_wheels(plat: str, python: str, numpy_version: str, cache: Path) -> list[Path]:
    """The engine's wheels for ``plat`` and CPython ``python``, resolved by pip together
    with Blender's numpy (which is then left out)."""
    cache.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--disable-pip-version-check",
        "--only-binary=:all:",
        "--dest",
        str(cache),
        "--python-version",
        python,
        "--implementation",
        "cp",
        "--abi",
        "cp" + python.replace(".", ""),
    ]
    for tag in PLATFORM_TAGS[plat]:
        cmd += ["--platform", tag]
    cmd += list(ENGINE_WHEELS) + [f"numpy=={numpy_version}"]
    print("build_blender_addon: " + " ".join(cmd[3:]), flush=True)
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.stderr.write(out.stdout[-3000:] + out.stderr[-3000:])
        raise SystemExit(f"build_blender_addon: pip could not fetch the wheels for {plat} (exit {out.returncode})")
    saved = set(re.findall(r"(?:Saved|File was already downloaded) (\S+\.whl)", out.stdout))
    wheels = sorted(Path(p) for p in saved)
    wheels = [w for w in wheels if not w.name.startswith("numpy-")]
    names = {re.split(r"-\d", w.name, maxsplit=1)[0].lower().replace("_", "-") for w in wheels}
    missing = [d for d in ENGINE_WHEELS if d.replace("_", "-") not in names]
    if missing:
        raise SystemExit(f"build_blender_addon: no wheel for {', '.join(missing)} among {[w.name for w in wheels]}")
    return wheels


def manifest_text(ver: str, plat: str | None, wheels: list[Path]) -> str:
    text = (ADDON_SRC / "blender_manifest.toml").read_text()
    text = re.sub(r'(?m)^version = "[^"]*"', f'version = "{ver}"', text)
    if wheels:
        extra = (
            f'platforms = ["{plat}"]\n'
            + "wheels = [\n"
            + "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
            + "]\n\n"
        )
        text = text.replace("[permissions]", extra + "[permissions]", 1)
    return text


def build(out_dir: Path, plat: str | None, python: str, numpy_version: str) -> Path:
    ver = version()
    wheels = (
        download_wheels(
            plat,
            python,
            numpy_version,
            ROOT / "build" / "blender_wheels" / f"{plat}-cp{python.replace('.', '')}-numpy{numpy_version}",
        )
        if plat
        else []
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    zpath = out_dir / f"aaquad-blender-{ver}-{plat or 'noarch'}.zip"
    tmp = zpath.with_suffix(".zip.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("blender_manifest.toml", manifest_text(ver, plat, wheels))
        for p in sorted(ADDON_SRC.glob("*.py")):
            z.write(p, p.name)
        for p in sorted(CORE_SRC.rglob("*.py")):
            z.write(p, f"core/{p.relative_to(CORE_SRC).as_posix()}")
        if (CORE_SRC / "py.typed").exists():
            z.write(CORE_SRC / "py.typed", "core/py.typed")
        z.write(ROOT / "LICENSE", "LICENSE")
        for w in wheels:
            z.write(w, f"wheels/{w.name}", compress_type=zipfile.ZIP_STORED)
    tmp.replace(zpath)
    size = zpath.stat().st_size / 1e6
    print(
        f"build_blender_addon: wrote {zpath} ({size:.1f} MB"
        + (
            f", {len(wheels)} wheels: " + ", ".join(w.name.split("-")[0] + " " + w.name.split("-")[1] for w in wheels)
            if wheels
            else ", no wheels"
        )
        + ")"
    )
    return zpath


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "dist", help="output folder (default dist/)")
    ap.add_argument(
        "--platform",
        choices=sorted(PLATFORM_TAGS),
        default=None,
        help=f"Blender platform of the bundled wheels (default this one: {this_platform()})",
    )
    ap.add_argument("--python", default="3.11", help="Blender's Python version (4.2-5.0: 3.11)")
    ap.add_argument("--numpy", default=DEFAULT_NUMPY, help=f"Blender's numpy version (default {DEFAULT_NUMPY})")
    ap.add_argument(
        "--no-wheels",
        action="store_true",
        help="bundle no wheels: the engine's dependencies must be installed into Blender's Python",
    )
    args = ap.parse_args(argv)
    plat = None if args.no_wheels else (args.platform or this_platform())
    build(args.out, plat, args.python, args.numpy)
    return 0


if __name__ == "__main__":
    sys.exit(main())
