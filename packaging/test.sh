#!/usr/bin/env bash
# Set up (packaging/bootstrap.sh) and run the whole test suite. Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/packaging/bootstrap.sh"
cd "$root"
export QT_QPA_PLATFORM="${QT_QPA_PLATFORM:-offscreen}"
if [ -z "${DISPLAY:-}" ] && command -v xvfb-run >/dev/null 2>&1; then
    # Tests that grab the real window need an X server; the rest ignore it.
    exec xvfb-run -a -s "-screen 0 1600x1000x24" "$root/.venv/bin/python" -m pytest "$@"
fi
exec "$root/.venv/bin/python" -m pytest "$@"
