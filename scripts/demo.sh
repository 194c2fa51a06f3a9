#!/usr/bin/env bash
# Run the closed-loop demo: scripts/demo.sh [harness args...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/scripts/env.sh"
cd "$ROOT"
exec python -m invpend_ros.tools.harness --params-file config/single.yaml --duration 20 "$@"
