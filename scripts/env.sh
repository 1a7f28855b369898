# Sourced by demo.sh and test.sh after set-up (or from the repository root:
# `source scripts/env.sh`): the venv's tools on PATH, and DDS kept on this machine on a
# domain of this run's own.
ROOT="${ROOT:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)}"
BIN="$ROOT/.venv/bin"
export PATH="$BIN:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$((1 + $$ % 100))}"
export AMENT_PREFIX_PATH="$ROOT/.venv"
export MPLBACKEND=Agg
