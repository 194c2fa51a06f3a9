"""First contact: the harness's defaults balance, and a loop that cannot stand its delay says so.

Issue 22 §1: with no arguments the harness runs ``config/single_full_state.yaml`` in realtime
(the seed's cart-only ``single.yaml`` stands 7.8 ms of latency, less than a busy 2-core box
gives); when the delay the design does not know exceeds the controller's delay margin, the
summary says so in one line with what to do.  The delay is made with the plant-only
``actuation_delay`` (2T on ``single.yaml``, lockstep), not with load, so the check is
deterministic.
"""

import json
import os
import re
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _harness(args, cwd):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(ROOT), env.get('PYTHONPATH')) if p)
    return subprocess.run([sys.executable, '-m', 'invpend_ros.tools.harness', *args], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.wallclock
def test_the_no_argument_run_balances(tmp_path):
    """``harness`` alone: the full-state config in realtime for 10 s stabilises."""
    proc = _harness([], cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = next(line for line in proc.stdout.splitlines() if line.startswith('run: '))
    run_dir = Path(out.split()[1])
    try:
        summary = json.loads((run_dir / 'summary.json').read_text())
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    assert summary['params_file'].endswith('config/single_full_state.yaml')
    assert summary['time_mode'] == 'realtime'
    assert summary['stabilised'], summary['stabilised_reason']
    assert summary['delay_warning'] is None
    assert 'WARNING' not in proc.stdout


def test_an_unknown_delay_beyond_the_margin_is_named(tmp_path):
    """single.yaml with a plant-only 2T delay: one WARNING line naming margin and delay."""
    proc = _harness(['--params-file', str(ROOT / 'config' / 'single.yaml'), '--time-mode',
                     'lockstep', '--duration', '3', '--set', 'plant.actuation_delay=0.02',
                     '--out', str(tmp_path / 'run')], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    warning = summary['delay_warning']
    # the margin as the controller last reported it (7.8 ms with the estimator's Vd/Vn, a
    # little less with the schema's before it has heard them): below the 20 ms either way
    m = re.match(r'delay margin ([0-9.]+) ms < actuation delay the design does not know 20 ms: '
                 r'this loop cannot balance here; use lockstep, or measure an angle', warning)
    assert m and 5.0 < float(m.group(1)) < 10.0, warning
    lines = [line for line in proc.stdout.splitlines() if line.startswith('WARNING: ')]
    assert lines == [f'WARNING: {warning}'], proc.stdout


def test_a_known_delay_is_not_warned_about(tmp_path):
    """The same 2T delay known to every node (``/**``): designed for, no warning."""
    proc = _harness(['--params-file', str(ROOT / 'config' / 'single.yaml'), '--time-mode',
                     'lockstep', '--duration', '10', '--set', 'all.actuation_delay=0.02',
                     '--out', str(tmp_path / 'run')], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['delay_warning'] is None
    assert summary['stabilised'], summary['stabilised_reason']
