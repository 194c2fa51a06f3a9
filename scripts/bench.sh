#!/usr/bin/env bash
# Run every benchmark in one go: scripts/bench.sh [bench args...]  (e.g. --quick, --json FILE)
# Writes bench.json (or --json FILE) and prints markdown tables; see docs/benchmarks.md.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh" >&2
# shellcheck source=/dev/null
source "$ROOT/scripts/env.sh"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec python -m invpend_ros.bench.run "$@"
