#!/usr/bin/env bash
# Lint (ruff), type-check (mypy, graph_opt/core) and test (pytest) with the venv's tools.
# Extra arguments go to pytest, e.g.:  bash scripts/test.sh -m "slow or not slow" -x
# Exits non-zero if any step fails; pytest's "no tests collected" (exit 5) is a failure.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

VENV="${VENV:-$ROOT/.venv}"
PY="$VENV/bin/python"
if [ ! -x "$PY" ]; then
    echo "[test] error: $PY not found; run: bash scripts/setup.sh" >&2
    exit 2
fi

# ROS 2 / DDS hygiene for tests: stay on this host, use a per-run domain, keep logs local.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 90 + 10 ))}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$ROOT/out/ros_log}"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$VENV}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
mkdir -p "$ROS_LOG_DIR"

failed=()

echo '[test] ruff check graph_opt test scripts benchmarks launch'
"$VENV/bin/ruff" check graph_opt test scripts benchmarks launch || failed+=(ruff)

echo '[test] mypy graph_opt/core'
"$PY" -m mypy graph_opt/core || failed+=(mypy)

echo "[test] pytest (ROS_DOMAIN_ID=$ROS_DOMAIN_ID)"
rc=0
"$PY" -m pytest "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo '[test] error: pytest collected no tests (exit 5)' >&2
    failed+=('pytest(no tests)')
elif [ "$rc" -ne 0 ]; then
    failed+=("pytest(exit $rc)")
fi

if [ "${#failed[@]}" -ne 0 ]; then
    echo "[test] FAILED: ${failed[*]}" >&2
    exit 1
fi
