# shellcheck shell=bash
# Source me: `source scripts/env.sh`. Activates .venv, ROS (if installed) and the colcon install.
# Safe under `set -euo pipefail`.
_invpend_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# The ROS/colcon/venv setup scripts reference unset variables: relax -u while sourcing.
case $- in *u*) _invpend_had_u=1; set +u ;; *) _invpend_had_u=0 ;; esac

if [ -f /opt/ros/jazzy/setup.bash ]; then
  # shellcheck source=/dev/null
  source /opt/ros/jazzy/setup.bash
fi
if [ -f "$_invpend_root/.venv/bin/activate" ]; then
  # shellcheck source=/dev/null
  source "$_invpend_root/.venv/bin/activate"
elif [ "${1:-}" != "--no-install-check" ]; then
  echo "[env] $_invpend_root/.venv missing: run scripts/setup.sh" >&2
fi
if [ -f "$_invpend_root/.colcon/install/local_setup.bash" ]; then
  # shellcheck source=/dev/null
  COLCON_CURRENT_PREFIX="$_invpend_root/.colcon/install" \
    source "$_invpend_root/.colcon/install/local_setup.bash"
fi

# The pip ROS wheels install their ament index under the venv prefix (share/ament_index):
# make it visible to ament_index_python, after the colcon install prefix.
if [ -n "${VIRTUAL_ENV:-}" ]; then
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
  esac
fi

export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export INVPEND_ROOT="$_invpend_root"

[ "$_invpend_had_u" = 1 ] && set -u
unset _invpend_had_u _invpend_root
true
