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
# --randomly-seed=N), every skip reported with its reason (-rs, setup.cfg). One process by
# default; INVPEND_TEST_WORKERS=N runs N pytest-xdist workers (a file's tests on one worker,
# each worker in a DDS domain of its own: test/conftest.py) -- on a 2-core machine the realtime
# tests then share the CPU with another loop (docs/testing.md).
# BLAS single-threaded: its threads only fight the node processes for the cores.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
python -m pytest test -q -p randomly --durations=25 -n "${INVPEND_TEST_WORKERS:-0}" --dist loadfile "$@" \
  || rc=$?
if [ "$rc" -eq 5 ]; then
  echo "[test] pytest collected no tests: treating as failure" >&2
  exit 1
fi
exit "$rc"
