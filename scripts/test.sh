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
# mypy runs beside pytest, niced: it takes the cores' idle time (pytest-xdist leaves
# about a sixth of it while nodes wait on DDS); its output follows pytest's
MYPY_OUT=$(mktemp)
MYPY_PID=
trap 'if [ -n "$MYPY_PID" ]; then kill "$MYPY_PID" 2>/dev/null || true; fi; rm -f "$MYPY_OUT"' EXIT
nice -n 10 "$BIN/mypy" src/phrii_sim_node/phrii_sim_node src/phrii_indentation/phrii_indentation \
  >"$MYPY_OUT" 2>&1 &
MYPY_PID=$!
echo '== pytest'
# one worker more than cores (pytest-xdist; each worker on a ROS domain of its own,
# test/conftest.py): the DDS and replay tests wait in real time, and a third worker on 2
# cores runs the suite in 192 s against 220 s with two. Tests of one module share a
# worker, so a module's fixtures are built once
status=0
"$BIN/python" -m pytest -q -n "$(($(nproc) + 1))" --dist loadscope "$@" || status=$?
echo '== mypy (strict on the ROS-free cores)'
mypy_status=0
wait "$MYPY_PID" || mypy_status=$?
cat "$MYPY_OUT"
[ "$status" -ne 0 ] && exit "$status"
exit "$mypy_status"
