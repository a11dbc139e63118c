#!/usr/bin/env bash
# CI for the RLlib path: its own venv (Ray 2.60 pins gymnasium 1.2.2, the main .venv has newer),
# then tests/test_rllib.py. Works from a clean clone with only python3.11 and pip.
#
#   bash scripts/ci_rllib.sh [pytest options...]
#
# Creates (or reuses) .venv-rllib beside the project (CURVE_ENV_RLLIB_VENV overrides the path),
# installs torch 2.13.0 first (so nothing pulls a CUDA build; TORCH_INDEX_URL, if set, is passed
# to pip as --index-url), then the project with the rllib extra. Installation is skipped while
# pyproject.toml is unchanged since the last one (a hash kept in the venv).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
VENV="${CURVE_ENV_RLLIB_VENV:-$ROOT/.venv-rllib}"
PY="$VENV/bin/python"
TORCH="torch==2.13.0"
BASE_PYTHON="${PYTHON:-$(command -v python3.11 || command -v python3)}"

if [ ! -x "$PY" ]; then
    echo "+ $BASE_PYTHON -m venv $VENV"
    "$BASE_PYTHON" -m venv "$VENV"
fi
STAMP="$VENV/.curve_env_rllib_install"
DIGEST="$(cat "$ROOT/pyproject.toml" "$0" | "$PY" -c 'import hashlib, sys; print(hashlib.sha256(sys.stdin.buffer.read()).hexdigest())')"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$DIGEST" ]; then
    echo "+ pip install $TORCH, then -e $ROOT[rllib] pytest"
    "$PY" -m pip install -q --upgrade pip
    "$PY" -m pip install -q ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"} "$TORCH"
    "$PY" -m pip install -q -e "$ROOT[rllib]" "pytest>=8"
    echo "$DIGEST" > "$STAMP"
fi

# A missing Ray would only skip the tests; here that is a failure.
"$PY" -c 'import gymnasium, ray, ray.rllib; print(f"ray {ray.__version__}, gymnasium {gymnasium.__version__}")'
cd "$ROOT"
export RAY_USAGE_STATS_ENABLED=0
exec "$PY" -m pytest -q -p no:cacheprovider tests/test_rllib.py "$@"
