#!/usr/bin/env bash
# The main job on bundled (synthetic) data, from nothing but this command:
#  1. the bundled indentation bag -> dorsum stiffness map (phrii-indentation)
#  2. the bundled Maestro session bag replayed in real time through the live node
#     (sim_node in its own process, over DDS on loopback), its dorsal tissue
#     calibrated with that map; every output recorded into a new bag (phrii-replay)
#  3. a per-condition summary with plots, and the paper's Experiment 1 sweep (phrii-sim)
# Each run writes a new folder out/demo/RUN; earlier runs are left untouched.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
bash scripts/setup.sh
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
OUT="${1:-out/demo/$(date +%Y%m%d-%H%M%S)}"
mkdir -p "$OUT"
echo "== 1/3 stiffness map from bags/indentation/demo_mcap (synthetic)"
phrii-indentation bags/indentation/demo_mcap -o "$OUT/dorsum_map.yaml" --plot "$OUT/dorsum_map.png"
echo "== 2/3 replaying bags/session/maestro_session (synthetic, 51 s) through sim_node"
phrii-replay bags/session/maestro_session -o "$OUT/estimates" --rate 1.0 \
  --dorsum-map "$OUT/dorsum_map.yaml"
echo "== 3/3 summary and Experiment 1 sweep"
phrii-sim summary "$OUT/estimates" --out "$OUT/summary"
phrii-sim sweep --out "$OUT/sweep"
echo "== done: $OUT (summary/, dorsum_map.yaml/.png, estimates/, sweep/)"
