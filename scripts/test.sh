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
echo '== mypy (strict on the ROS-free cores)'
"$BIN/mypy" src/phrii_sim_node/phrii_sim_node src/phrii_indentation/phrii_indentation
echo '== pytest'
# both cores (pytest-xdist; each worker on a ROS domain of its own, test/conftest.py);
# tests of one module share a worker, so a module's fixtures are built once
"$BIN/python" -m pytest -q -n auto --dist loadscope "$@"
