#!/usr/bin/env bash
# Build the standalone aaquad-gui bundle (dist/aaquad-gui/) and smoke-test it.
#
#     bash packaging/build_bundle.sh
#
# Runs the bootstrap first (system packages, .venv), installs PyInstaller into the
# venv (a build tool, not a dependency of the app), builds from packaging/aaquad-gui.spec,
# adds the .desktop file and icon, then starts the bundle with --smoke-test under Xvfb.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash packaging/bootstrap.sh
PY="$ROOT/.venv/bin/python"
"$PY" -m pip install -q "pyinstaller>=6.5"
start=$(date +%s)
"$PY" -m PyInstaller --noconfirm --clean --log-level WARN --distpath dist --workpath build/pyinstaller \
    packaging/aaquad-gui.spec
cp packaging/aaquad.desktop resources/aaquad.png dist/aaquad-gui/
end=$(date +%s)
echo "built dist/aaquad-gui in $((end - start)) s; size $(du -sh dist/aaquad-gui | cut -f1)"
run() { if [ -n "${DISPLAY:-}" ]; then "$@"; else xvfb-run -a -s "-screen 0 1600x1000x24" "$@"; fi; }
t0=$(date +%s.%N)
run dist/aaquad-gui/aaquad-gui --smoke-test "$ROOT/build/bundle-smoke.png"
t1=$(date +%s.%N)
echo "bundle smoke test passed in $(echo "$t1 - $t0" | bc) s (image build/bundle-smoke.png)"
