#!/usr/bin/env bash
# Set up (packaging/bootstrap.sh), then run aaquad on the bundled demo sequence: the
# quad mesh carried over every frame, written to demo-out/ (OBJ per frame, USD, PC2/MDD).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/packaging/bootstrap.sh"
exec "$root/.venv/bin/aaquad" run --demo --quads 800 --out "${AAQUAD_DEMO_OUT:-$root/demo-out}" --overwrite "$@"
