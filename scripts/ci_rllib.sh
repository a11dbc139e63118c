#!/usr/bin/env bash
# CI for the RLlib path: its own venv (Ray 2.60 pins gymnasium 1.2.2, the main .venv has newer),
# then tests/test_rllib.py. Works from a clean clone with only python3.11 and pip.
#
#   bash scripts/ci_rllib.sh [pytest options...]
#
# Creates (or reuses) .venv-rllib beside the project (CURVE_ENV_RLLIB_VENV overrides the path)
# and installs the exact versions these tests passed with, `locks/rllib.txt` (hash-checked, torch
# as its CPU build; `python3 scripts/dev.py lock --rllib` rewrites it from a venv that passed),
# then the project itself without dependencies, and runs `pip check`. Installation is skipped
# while the lock, pyproject.toml and this script are unchanged since the last one (a hash kept in
# the venv).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
VENV="${CURVE_ENV_RLLIB_VENV:-$ROOT/.venv-rllib}"
PY="$VENV/bin/python"
PIP="pip==26.3.1"
LOCK="$ROOT/locks/rllib.txt"
BASE_PYTHON="${PYTHON:-$(command -v python3.11 || command -v python3)}"

if [ ! -x "$PY" ]; then
    echo "+ $BASE_PYTHON -m venv $VENV"
    "$BASE_PYTHON" -m venv "$VENV"
fi
STAMP="$VENV/.curve_env_rllib_install"
DIGEST="$(cat "$LOCK" "$ROOT/pyproject.toml" "$0" | "$PY" -c 'import hashlib, sys; print(hashlib.sha256(sys.stdin.buffer.read()).hexdigest())')"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$DIGEST" ]; then
    echo "+ pip install --require-hashes --no-deps -r locks/rllib.txt, then -e $ROOT --no-deps"
    "$PY" -m pip install -q "$PIP"
    "$PY" -m pip install -q --require-hashes --no-deps -r "$LOCK"
    "$PY" -m pip install -q --no-deps --no-build-isolation -e "$ROOT"
    "$PY" -m pip check
    echo "$DIGEST" > "$STAMP"
fi

# A missing Ray would only skip the tests; here that is a failure.
"$PY" -c 'import gymnasium, ray, ray.rllib; print(f"ray {ray.__version__}, gymnasium {gymnasium.__version__}")'
cd "$ROOT"
export RAY_USAGE_STATS_ENABLED=0
exec "$PY" -m pytest -q -p no:cacheprovider tests/test_rllib.py "$@"
