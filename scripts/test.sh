#!/usr/bin/env bash
# Set up (venv + deps + test servers) and run the whole check: ruff, mypy, pytest. Usage: scripts/test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c docker/constraints.txt -e '.[test]'
# Servers the service tests start on loopback (real Redis, real PostgreSQL).
need=()
command -v redis-server >/dev/null 2>&1 || need+=(redis-server)
ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1 || need+=(postgresql)
command -v chromium >/dev/null 2>&1 || need+=(chromium)  # the dashboard's browser test (tests/service/test_ui_browser.py)
command -v chromedriver >/dev/null 2>&1 || need+=(chromium-driver)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "scripts/test.sh: install ${need[*]} (Debian: sudo apt-get install ${need[*]}); the service tests need them" >&2
    [ -n "${CI:-}" ] && exit 1
  fi
fi
export RERUN_ANALYTICS=0 MPLBACKEND=Agg
# Compile and cache the numba kernels once (~110 s cold, a few s when cached) so no job or test pays for it.
.venv/bin/python -m sim.warmup
# Byte-compile the product once (a few s). Where PYTHONDONTWRITEBYTECODE is set (this machine's environment sets
# it) nothing else writes .pyc files for the checkout, so every `kneesim serve` / `kneesim worker` / CLI process
# the service tests start compiled its ~140 modules again: ~2 s more per API start-up here (measured: 10.2 s
# against 8.1 s to import the app and its scenario registry).
.venv/bin/python -m compileall -q schemas service sim
.venv/bin/ruff check .
.venv/bin/mypy
# The 25 slowest tests are listed at the end (the suite aims at ≲ 20 min on 2 cores).
exec .venv/bin/python -m pytest -q --durations=25 "$@"
