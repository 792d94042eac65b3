#!/usr/bin/env bash
# Set up (packaging/bootstrap.sh), then open aaquad on the bundled demo animation.
# With a display: the desktop application. Without one (a server, CI): the same
# pipeline from the command line, writing the quad mesh of every frame to demo-out/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/packaging/bootstrap.sh"
if [ -n "${DISPLAY:-}${WAYLAND_DISPLAY:-}" ] && [ -z "${AAQUAD_NO_GUI:-}" ]; then
    exec "$root/.venv/bin/aaquad-gui" "$@"
fi
echo "demo: no display, running the pipeline from the command line (set DISPLAY for the desktop app)"
exec "$root/.venv/bin/aaquad" run --demo --quads 800 --out "${AAQUAD_DEMO_OUT:-$root/demo-out}" --overwrite "$@"
