#!/usr/bin/env bash
# Set up (venv + deps) and run the service: API on http://127.0.0.1:8000 with embedded queue and workers.
# Usage: scripts/serve.sh [kneesim serve args, e.g. --port 8000 --workers 2 --data-dir ./data]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c docker/constraints.txt -e .
export RERUN_ANALYTICS=0 MPLBACKEND=Agg
# Compile and cache the numba kernels once (~110 s cold, a few s when cached) so no job or test pays for it.
.venv/bin/python -m sim.warmup
exec .venv/bin/kneesim serve "$@"
