"""Swing-up in the three nodes: from hanging at rest to balanced and centred (lockstep, EKF).

The scenario is the harness run documented in ``config/single_swingup.yaml``:

    python -m invpend_ros.tools.harness --params-file config/single_swingup.yaml \
        --duration 20 --time-mode lockstep

cart position measured only, the estimator told that the pendulum starts hanging
(``initial_estimate``), controller ``mode: swingup``, 20 N force limit.
"""

import json
import math
import os
from pathlib import Path
import subprocess
import sys

from invpend_ros.tools.harness_parts import mcap_io
from invpend_ros.tools.harness_parts import table as run_table
from invpend_ros.tools.harness_parts.processes import with_package_path
import numpy as np
import pytest

from support.nodes import CONFIG, node_lines, run_config_error

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
SWINGUP = CONFIG / 'single_swingup.yaml'


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    """One 20 s lockstep harness run of single_swingup.yaml: (summary, table, diagnostics)."""
    out = tmp_path_factory.mktemp('swingup') / 'run'
    env = with_package_path(os.environ)
    p = subprocess.run([sys.executable, '-m', 'invpend_ros.tools.harness',
                        '--params-file', str(SWINGUP), '--duration', '20',
                        '--time-mode', 'lockstep', '--compose', '--out', str(out), '--no-plot',
                        '--json'], capture_output=True, text=True, timeout=150, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    summary = json.loads(p.stdout)
    table = run_table.read_csv(out / 'run.csv')
    diag = [(m, {kv.key: kv.value for kv in s.values})
            for topic, _t, _p, m in mcap_io.read_mcap(out / 'run.mcap') if topic == '/diagnostics'
            for s in m.status if s.name == 'controller: loop']
    return summary, table, [d for _m, d in diag]


def test_swings_up_from_hanging_and_ends_balanced_and_centred(run):
    s, table, _ = run
    t, th, x = table['t'], table['true_pole1_angle'], table['true_cart_position']
    assert abs(th[0] - 3.1) < 1e-9 and t[-1] == pytest.approx(20.0)
    end = t >= t[-1] - 0.5
    assert np.abs(wrap(th[end])).max() < 0.02, wrap(th[end])
    assert np.abs(x[end]).max() < 0.1, x[end]
    assert s['completed'] and s['stabilised'], s['stabilised_reason']
    assert not s['fell']
    force = np.where(np.isnan(table['force']), table['applied_force'], table['force'])
    peak = float(np.nanmax(np.abs(force)))
    t_up = s['time_to_upright_s']
    print(f'\nswing-up in the nodes: time to upright {t_up:.2f} s (wrapped |θ| < 0.05 rad), '
          f'settled (|θ| ≤ 0.02 rad from then on) at {s["settling_time_s"]:.2f} s, '
          f'peak |force| {peak:.2f} N, peak |x| {np.abs(x).max():.2f} m, '
          f'real-time factor {s["real_time_factor"]:.2f}')
    # Regression bands, not derived bounds: one lockstep run (seeded, deterministic) measured
    # 7.96 s to upright and settled at 12.84 s; they catch a stalled or much slower swing-up.
    assert 4.0 < t_up < 12.0
    assert s['settling_time_s'] < 17.0
    assert peak == pytest.approx(20.0)      # the limit is used and never exceeded
    assert s['peak_abs_force_N'] == pytest.approx(20.0)
    assert np.abs(x).max() < 2.5            # the plant's track limit is 3 m (measured 1.6 m)
    assert s['rms_estimation_error']['pole1_angle'] < 0.05  # cart-only EKF tracks the swing


def test_controller_reports_its_mode(run):
    _, _, diag = run
    assert diag, 'no controller diagnostics recorded'
    # it starts in swingup (the config's mode); judged by the counter, not by whether a 1 Hz
    # wall-clock report happened to fall in the pumping (on a slow VM the first did not)
    assert diag[-1]['mode'] == 'balance'
    assert diag[-1]['mode_switches'] == '1'  # one hand-over swingup → balance, no chattering


def test_swingup_mode_needs_the_single_pendulum(tmp_path):
    code, err, _ = run_config_error('controller', [CONFIG / 'double.yaml',
                                                   layer(tmp_path, 'controller', 'mode: swingup')])
    assert code == 2, err
    assert node_lines(err, 'controller') == [
        "[controller] mode: swingup needs model single (no reliable catch for more links), "
        "got 'double'"], err


def layer(tmp_path, node, text):
    path = tmp_path / f'{node}.yaml'
    path.write_text(f'/**/{node}:\n  ros__parameters:\n    {text}\n')
    return path


def test_bad_mode_and_prior_are_config_errors(tmp_path):
    code, err, _ = run_config_error('controller',
                                    [SWINGUP, layer(tmp_path, 'controller', 'mode: spin')])
    assert code == 2 and node_lines(err, 'controller') == [
        "[controller] mode: must be one of balance, swingup; got 'spin'"], err
    code, err, _ = run_config_error(
        'estimator', [SWINGUP, layer(tmp_path, 'estimator', 'initial_estimate: [0.0, 3.1]')])
    assert code == 2 and node_lines(err, 'estimator') == [
        '[estimator] initial_estimate: expected 4 values [x, θ1..θ1, ẋ, θ̇1..] or none, '
        'got 2'], err
