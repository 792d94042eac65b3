#!/usr/bin/env bash
# Set up (packaging/bootstrap.sh) and run aaquad on the bundled demo sequence.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/packaging/bootstrap.sh"
exec "$root/.venv/bin/aaquad" analyze --demo --out "${AAQUAD_DEMO_OUT:-$root/demo-out}/analysis.npz" "$@"
