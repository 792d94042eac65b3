#!/usr/bin/env bash
# Make a fresh Debian/Ubuntu machine ready to run and test aaquad.
#   - installs the system libraries the app needs, only when missing (apt);
#   - creates .venv and installs the project with its GUI, test and blender extras.
# Idempotent: a second run checks, finds nothing to do and returns in about a second.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${AAQUAD_VENV:-$root/.venv}"
python="${PYTHON:-python3}"

# System packages: Open3D (libusb, GL, gomp), Qt's xcb platform (xkbcommon-x11,
# xcb-cursor), Open3D's renderer without a GPU (Vulkan loader + lavapipe, EGL),
# Xvfb for GUI tests and screenshots.
apt_packages=(
    libusb-1.0-0 libgl1 libegl1 libgomp1 libglib2.0-0 libfontconfig1 libdbus-1-3
    libxkbcommon0 libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1
    libxcb-shape0 libxcb-render-util0 libxcb-image0 libxcb-xinerama0 libxcb-randr0
    libvulkan1 mesa-vulkan-drivers xvfb xauth
)
missing=()
for p in "${apt_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ! "$python" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    missing+=(python3-venv)
fi
if [ ${#missing[@]} -gt 0 ]; then
    if command -v apt-get >/dev/null 2>&1; then
        sudo=""
        [ "$(id -u)" -eq 0 ] || sudo="sudo"
        echo "bootstrap: installing system packages: ${missing[*]}"
        $sudo apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    else
        echo "bootstrap: warning: no apt-get; please install: ${missing[*]}" >&2
    fi
fi

# Python environment. The stamp holds a hash of what the install depends on, so an
# unchanged project is not reinstalled.
if [ ! -x "$venv/bin/python" ]; then
    echo "bootstrap: creating $venv"
    "$python" -m venv "$venv"
fi
stamp="$venv/.aaquad-install-stamp"
want="$(cat "$root/pyproject.toml" | sha256sum | cut -d' ' -f1)"
# The blender extra (bpy, Blender as a module, for the add-on's tests) installs only on
# the Python its wheels are built for (see pyproject.toml); elsewhere those tests skip.
check='import core, aaquad_gui, sys, importlib.util
sys.exit(sys.version_info[:2] == (3, 11) and importlib.util.find_spec("bpy") is None)'
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! "$venv/bin/python" -c "$check" >/dev/null 2>&1; then
    echo "bootstrap: installing aaquad and its dependencies into $venv"
    # (pip's notes about this machine's local index folders are filtered out)
    "$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 >/dev/null | grep -v "^WARNING: Location" >&2 || true
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -e "$root[gui,test,blender]" 2> >(grep -v "^WARNING: Location" >&2)
    echo "$want" > "$stamp"
fi
