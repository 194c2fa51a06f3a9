#!/usr/bin/env bash
# Run the closed-loop demo: scripts/demo.sh [harness args...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/scripts/env.sh"
cd "$ROOT"
# single_full_state: the cart-only single.yaml tolerates < 8 ms of delay (docs/robustness.md),
# less than the arrival latency of a busy machine in realtime
exec python -m invpend_ros.tools.harness --params-file config/single_full_state.yaml --duration 20 "$@"
