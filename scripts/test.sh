#!/usr/bin/env bash
# The whole test suite: set-up (idempotent), lint, type checks, then pytest.
# DDS stays on this machine, on a domain of this run's own.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
bash scripts/setup.sh
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
export PHRII_TEST_DOMAIN_ID="$ROS_DOMAIN_ID"
LINT_PATHS=(src test bench scripts)
echo '== ruff'
"$BIN/ruff" check "${LINT_PATHS[@]}"
"$BIN/ruff" format --check "${LINT_PATHS[@]}"
# mypy (one core) beside pytest (both cores, often waiting on DDS): its report follows
mypy_log=$(mktemp)
trap 'rm -f "$mypy_log"' EXIT
"$BIN/mypy" src/phrii_sim_node/phrii_sim_node src/phrii_indentation/phrii_indentation \
  > "$mypy_log" 2>&1 &
mypy_pid=$!
echo '== pytest'
# both cores (pytest-xdist; each worker on a ROS domain of its own, test/conftest.py);
# tests of one module share a worker, so a module's fixtures are built once
rc=0
"$BIN/python" -m pytest -q -n auto --dist loadscope "$@" || rc=$?
mypy_rc=0
wait "$mypy_pid" || mypy_rc=$?
echo '== mypy (strict on the ROS-free cores)'
cat "$mypy_log"
[ "$mypy_rc" -eq 0 ] || exit "$mypy_rc"
exit "$rc"
