#!/usr/bin/env bash
# Run the test suite: scripts/test.sh [pytest args...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/scripts/env.sh"
cd "$ROOT"
rc=0
# Random order (pytest-randomly; its seed is in the header, rerun with -p randomly
# --randomly-seed=N), every skip reported with its reason (-rs, setup.cfg), on
# INVPEND_TEST_WORKERS pytest-xdist workers (2; 0: one process), each in a DDS domain of its
# own (test/conftest.py); a file's tests on one worker, so a module fixture runs once.
python -m pytest test -q -p randomly -n "${INVPEND_TEST_WORKERS:-2}" --dist loadfile "$@" \
  || rc=$?
if [ "$rc" -eq 5 ]; then
  echo "[test] pytest collected no tests: treating as failure" >&2
  exit 1
fi
exit "$rc"
