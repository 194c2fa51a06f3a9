"""Closed loop through real DDS: lockstep balance and determinism, realtime, live parameters.

The nodes run as separate OS processes in their own namespace; a probe node in the test
process records ``true_state`` (and ``/diagnostics``).
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from invpend_ros.nodes.ros.messages import stamp_ns
from invpend_ros.nodes.ros.qos import loop_qos
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from support.nodes import (CONFIG, fresh_namespace, lockstep_layer, observer_layer, Probe, start,
                           stop_all)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def record(params, until_sim, log_dir, mode='lockstep', timeout=90.0, during=None):
    """Run the three nodes until sim time ``until_sim`` (s); return the recording.

    ``during(probe, ns, rec)`` is called once the first sample arrived (realtime tests).
    """
    ns = fresh_namespace()
    probe = Probe(ns)
    rec = {'t': [], 'x': [], 'wall': [], 'diag': {}, 'ns': ns}

    def on_state(m):
        rec['t'].append(stamp_ns(m.header.stamp) * 1e-9)
        rec['x'].append((*m.position, *m.velocity))
        rec['wall'].append(time.monotonic())

    def on_diag(m):
        for s in m.status:
            if s.hardware_id.startswith(ns + '/'):
                values = {v.key: v.value for v in s.values}
                rec['diag'][s.hardware_id[len(ns) + 1:]] = (s.message, values)
    qos = loop_qos(mode)
    qos.depth = 10_000  # the probe's own queue: nothing lost while its Python is starved
    probe.node.create_subscription(JointState, 'true_state', on_state, qos)
    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    procs = start(ns, [observer_layer(log_dir), *params], log_dir)   # the plant waits for us
    try:
        def exited():
            return any(p.proc.poll() is not None for p in procs.values())
        assert probe.spin_until(lambda: rec['t'] or exited(), 40.0) and not exited(), \
            'the loop did not start'
        first = rec['t'][0]
        if during is not None:
            during(probe, ns, rec)
        probe.spin_until(lambda: rec['t'][-1] - first >= until_sim or exited(), timeout)
        assert not exited(), 'a node exited during the run'
    finally:
        codes = stop_all(procs)
        probe.close()
    for name, (code, err) in codes.items():
        assert code == 0 and 'Traceback' not in err, (name, code, err)
    rec['t'], rec['x'] = np.array(rec['t']) - first, np.array(rec['x'])
    rec['wall'] = np.array(rec['wall'])
    return rec


def real_time_factor(rec):
    """Return simulated seconds per wall second over the recording."""
    return (rec['t'][-1] - rec['t'][0]) / (rec['wall'][-1] - rec['wall'][0])


@pytest.fixture(scope='module')
def lockstep_single(tmp_path_factory):
    """Two lockstep runs of single.yaml (cart-only measurement) with the same seed."""
    tmp = tmp_path_factory.mktemp('lockstep_single')
    params = [CONFIG / 'single.yaml', lockstep_layer(tmp)]
    a = record(params, 10.5, tmp)
    b = record(params, 3.0, tmp)
    return a, b


def test_lockstep_single_balances_from_0_1_rad(lockstep_single):
    a, _ = lockstep_single
    assert np.all(np.abs(a['x'][:, 1]) < 0.5), 'the pole fell'
    late = a['t'] >= 10.0
    assert late.any()
    assert np.abs(a['x'][late, 1]).max() < 0.02
    steps = np.diff(a['t'])
    assert np.allclose(steps[steps > 0], 0.01, atol=1e-9)  # one sample per control period


def test_lockstep_records_every_step_on_the_simulated_clock(lockstep_single):
    """Every sample k·T from 0 to the end arrives once, in order (RELIABLE, gated steps).

    Judged on the stamps alone; the real-time factor is printed, not asserted: it measures
    the machine's load (docs/benchmarks.md), not the loop.
    """
    a, _ = lockstep_single
    print(f'lockstep single real-time factor: {real_time_factor(a):.2f}')
    k = np.round(a['t'] / 0.01)
    np.testing.assert_allclose(a['t'], k * 0.01, atol=1e-9)
    np.testing.assert_array_equal(k, np.arange(len(k)))


def test_lockstep_is_deterministic_for_a_seed(lockstep_single):
    a, b = lockstep_single
    n = 250
    ta = {round(t, 6): x for t, x in zip(a['t'], a['x'])}
    common = [(ta[round(t, 6)], x) for t, x in zip(b['t'], b['x']) if round(t, 6) in ta][:n]
    assert len(common) == n
    xa, xb = np.array([c[0] for c in common]), np.array([c[1] for c in common])
    assert np.array_equal(xa, xb)  # bit-identical, not merely close
    assert np.abs(xa[:, 1]).max() > 0.05  # and it is a real trajectory, not a constant


def test_lockstep_double_balances(tmp_path):
    rec = record([CONFIG / 'double.yaml', lockstep_layer(tmp_path)], 10.5, tmp_path)
    angles = rec['x'][:, 1:3]
    assert np.all(np.abs(angles) < 0.5), 'a pole fell'
    late = rec['t'] >= 10.0
    assert np.abs(angles[late]).max() < 0.02
    print(f'lockstep double real-time factor: {real_time_factor(rec):.2f}')


def _gain(rec):
    values = rec['diag'].get('controller', ('', {}))[1]
    return values.get('K')


@pytest.mark.wallclock
def test_realtime_stays_up_and_live_q_change(tmp_path):
    results = {}

    def during(probe, ns, rec):
        assert probe.spin_until(lambda: _gain(rec) is not None, 10.0)
        k0 = _gain(rec)
        probe.spin_for(1.0)
        bad = [float(v) for v in range(1, 17)]  # not symmetric
        (res,) = probe.set(f'{ns}/controller', [Parameter('Q', value=bad)])
        results['bad'] = res
        results['q_after_bad'] = probe.get(f'{ns}/controller', ['Q'])['Q']
        steps = float(rec['diag']['controller'][1]['steps'])
        results['kept_running'] = probe.spin_until(
            lambda: float(rec['diag']['controller'][1]['steps']) > steps + 50, 10.0)
        (res,) = probe.set(f'{ns}/controller', [Parameter('Q', value=[10.0, 100.0, 10.0, 100.0])])
        results['good'] = res
        results['changed'] = probe.spin_until(lambda: _gain(rec) != k0, 5.0)
        results['k'] = (k0, _gain(rec))

    # single_full_state, not the cart-only single.yaml: realtime latency is a real input delay,
    # and the cart-only loop's delay margin (7.8 ms, docs/robustness.md) is within the
    # scheduling jitter of a loaded 2-core machine; this test is about live changes.
    rec = record([CONFIG / 'single_full_state.yaml'], 5.0, tmp_path, mode='realtime',
                 during=during)
    assert not results['bad'].successful
    assert results['bad'].reason.startswith('Q: '), results['bad'].reason
    assert list(results['q_after_bad']) == [1.0, 10.0, 10.0, 100.0]
    assert results['kept_running']  # the controller's step counter went on after the refusal
    assert results['good'].successful, results['good'].reason
    assert results['changed'], results['k']
    assert rec['t'][-1] >= 5.0
    assert np.all(np.abs(rec['x'][:, 1]) < 0.5), 'the pole fell'
    assert rec['diag']['plant'][0] != 'fell'
    assert math.isfinite(rec['x'][-1, 0])
