#!/usr/bin/env bash
# Run the test suite: scripts/test.sh [pytest args...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/scripts/env.sh"
cd "$ROOT"
# Random order (pytest-randomly; its seed is printed at the end of each phase, rerun with
# -p randomly --randomly-seed=N), every skip reported with its reason (-rs, setup.cfg), the
# slowest tests listed. Two phases (docs/testing.md):
#   1. every test not marked `wallclock`, on INVPEND_TEST_WORKERS pytest-xdist workers (default:
#      the cores, at most 4; a file's tests on one worker, each worker in a DDS domain of its
#      own: test/conftest.py);
#   2. the `wallclock` tests (a realtime loop judged against its deadlines) one at a time, with
#      nothing else on the machine.
# INVPEND_TEST_WORKERS=0 runs everything in one process, in one phase.
# BLAS single-threaded: its threads only fight the node processes for the cores.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
# (getconf, not nproc: GNU nproc obeys the OMP_NUM_THREADS=1 set above)
cores="$(getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1)"
workers="${INVPEND_TEST_WORKERS:-$(( cores < 2 ? 0 : (cores > 4 ? 4 : cores) ))}"
pytest_run() { python -m pytest test -q -p randomly --durations=15 "$@"; }
start=$SECONDS
if [ "$workers" -eq 0 ]; then
  rc1=0
  pytest_run "$@" || rc1=$?
  rc2=5                     # no second phase
else
  echo "[test] phase 1: the tests not marked wallclock, on $workers pytest-xdist workers"
  rc1=0
  # --no-loadscope-reorder: keep test/conftest.py's order (the longest modules first, by
  # test/module_seconds.json), not xdist's (most tests first: the 1-test bench smoke went last)
  pytest_run -n "$workers" --dist loadfile --no-loadscope-reorder -m 'not wallclock' "$@" \
    || rc1=$?
  echo "[test] phase 2: the wallclock tests, one at a time"
  rc2=0
  pytest_run -m wallclock "$@" || rc2=$?
  echo "[test] phase 1 exit $rc1, phase 2 exit $rc2; $(( SECONDS - start )) s for both"
fi
if [ "$rc1" -eq 5 ] && [ "$rc2" -eq 5 ]; then
  echo "[test] pytest collected no tests: treating as failure" >&2
  exit 1
fi
# one phase collecting nothing (exit 5) is fine when the other ran tests
for rc in "$rc1" "$rc2"; do
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then exit "$rc"; fi
done
exit 0
