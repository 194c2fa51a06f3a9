#!/usr/bin/env bash
# Create/refresh the repo-local environment and (re)build the package with colcon.
# Idempotent: pip only runs when the requirements changed (stamp file); colcon rebuilds always.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"

if [ -f /opt/ros/jazzy/setup.bash ]; then
  MODE=system
  REQS=(requirements-py.txt)
else
  MODE=wheels
  REQS=(requirements.txt requirements-py.txt)
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV ($MODE)"
  if [ "$MODE" = system ]; then
    "$PY" -m venv --system-site-packages "$VENV"
  else
    "$PY" -m venv "$VENV"
  fi
fi
# colcon must never crawl into the venv.
touch "$VENV/COLCON_IGNORE"

STAMP="$VENV/.invpend_requirements.sha256"
HASH="$(cat "${REQS[@]}" | sha256sum | cut -d' ' -f1)-$MODE"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$HASH" ]; then
  echo "[setup] installing Python requirements (${REQS[*]})"
  export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -r "${REQS[0]}"
  if [ "$MODE" = system ]; then
    # colcon comes from apt with /opt/ros; install it into the venv only if missing.
    command -v colcon >/dev/null 2>&1 || "$VENV/bin/python" -m pip install -q colcon-common-extensions
  fi
  echo "$HASH" > "$STAMP"
fi

# test/test_netns.py splits the loop across network namespaces: it needs iproute2 and root.
# Install it only when we are root and it is missing; otherwise that test skips with the reason.
if [ "$(id -u)" = 0 ] && ! command -v ip >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  echo "[setup] installing iproute2 (for test/test_netns.py)"
  { apt-get install -y -q iproute2 || { apt-get update -q && apt-get install -y -q iproute2; }; } \
    >/dev/null 2>&1 || echo "[setup] iproute2 could not be installed: test_netns.py will skip" >&2
fi

# test/test_dashboard.py drives the system Chromium through Playwright (no browser download).
# Install it only when we are root and it is missing; otherwise that test skips with the reason.
if [ "$(id -u)" = 0 ] && ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  echo "[setup] installing chromium (for test/test_dashboard.py)"
  { apt-get install -y -q chromium || { apt-get update -q && apt-get install -y -q chromium; }; } \
    >/dev/null 2>&1 || echo "[setup] chromium could not be installed: test_dashboard.py will skip" >&2
fi

# shellcheck source=/dev/null
source "$ROOT/scripts/env.sh" --no-install-check

mkdir -p "$ROOT/.colcon"
touch "$ROOT/.colcon/COLCON_IGNORE"
echo "[setup] colcon build"
colcon --log-base "$ROOT/.colcon/log" build \
  --base-paths "$ROOT" \
  --build-base "$ROOT/.colcon/build" \
  --install-base "$ROOT/.colcon/install" \
  --event-handlers console_cohesion- summary- status- \
  >"$ROOT/.colcon/build.log" 2>&1 || { cat "$ROOT/.colcon/build.log"; exit 1; }
echo "[setup] ok: $(ls "$ROOT/.colcon/install/invpend_ros/lib/invpend_ros" | tr '\n' ' ')"
