"""Composed mode (issue 17): plant, estimator and controller in one process, the ``loop`` exe.

Through the harness's session API (``Scenario(compose=True)``): a lockstep run gives the very
trajectory of the three-process run with the same seed and stabilises, and a realtime run stays
up.  Started directly: a bad parameter exits 2 with that node's one line, and a parameter set
on the composed controller is answered while the loop runs lockstep at full speed (the
executor serves services in a full wait at least every ``SERVICE_PERIOD``).
"""

import time

from invpend_ros.nodes.ros.executor import SERVICE_PERIOD
from invpend_ros.tools.harness_parts import session
from invpend_ros.tools.harness_parts.scenario import Scenario
from invpend_ros.tools.harness_parts.table import read_csv
from support.nodes import (CONFIG, fresh_namespace, lockstep_layer, node_lines, NodeProcess, Probe,
                           run_config_error)
import numpy as np
import pytest
from rclpy.parameter import Parameter

pytestmark = [pytest.mark.ros, pytest.mark.slow]
FULL_STATE = CONFIG / 'single_full_state.yaml'


def _run(tmp, compose, mode='lockstep', duration=10.0):
    sc = Scenario(params_file=FULL_STATE, duration=duration, time_mode=mode, seed=5,
                  out=tmp / f'{mode}_{"composed" if compose else "three"}', plot=False,
                  compose=compose, startup_timeout=60.0)
    return session.run(sc, log=lambda _msg: None)


def test_lockstep_composed_gives_the_three_process_trajectory(tmp_path):
    """Same seed, same trajectory, bit for bit; the composed run stabilises too.

    Three-process and composed runs of the same lockstep scenario are the same loop: the
    messages, the order each node sees them in (the lockstep rules), the computation.
    """
    three = _run(tmp_path, False)
    composed = _run(tmp_path, True)
    for res in (three, composed):
        assert res.completed, res.error
        assert res.summary['missing_steps'] == 0
    assert composed.summary['composed'] and not three.summary['composed']
    assert composed.summary['exit_codes'] == {'loop': 0}
    assert three.summary['exit_codes'] == {'plant': 0, 'estimator': 0, 'controller': 0}
    assert composed.stabilised, composed.summary['stabilised_reason']
    a, b = read_csv(three.out / 'run.csv'), read_csv(composed.out / 'run.csv')
    n = min(a['t'].size, b['t'].size)
    assert n >= 1000
    np.testing.assert_array_equal(a['t'][:n], b['t'][:n])
    # the plant's side, every step: true state, measurement, applied force — bit-identical
    for key in [k for k in a if k.startswith(('true_', 'meas_'))] + ['applied_force']:
        assert np.array_equal(a[key][:n], b[key][:n]), key
    # the estimate and the force too, wherever both recordings have them: the recorder can
    # miss the first of them when the estimator's or controller's writer matches it late
    # (more than the writers' 100-sample history after sample 0; a harness start-up race that
    # the tree before issue 17 shows too), which is not the loop's doing
    for key in [k for k in a if k.startswith('est_')] + ['force']:
        both = ~np.isnan(a[key][:n]) & ~np.isnan(b[key][:n])
        assert both.sum() >= n // 4, (key, both.sum())
        assert np.array_equal(a[key][:n][both], b[key][:n][both]), key
    assert np.abs(a['true_pole1_angle'][:n]).max() > 0.05   # a real trajectory
    print(f"real-time factor: three processes {three.summary['real_time_factor']:.2f}, "
          f"composed {composed.summary['real_time_factor']:.2f}")


@pytest.mark.wallclock
def test_realtime_composed_stays_up(tmp_path):
    res = _run(tmp_path, True, mode='realtime', duration=5.0)
    assert res.completed, res.error
    s = res.summary
    assert s['steps'] >= 300 and not s['fell'], s
    assert s['exit_codes'] == {'loop': 0}
    print(f"composed realtime latency p50/p99 {s['latency_ms']['p50']:.2f} / "
          f"{s['latency_ms']['p99']:.2f} ms")


def test_loop_with_a_bad_config_exits_2_with_one_line(tmp_path):
    layer = tmp_path / 'bad.yaml'
    layer.write_text('/**/controller:\n  ros__parameters:\n    Q: [1.0, 10.0, 10.0]\n')
    code, err, seconds = run_config_error('loop', [CONFIG / 'single.yaml', layer])
    print(f'loop refused its config in {seconds:.1f} s')
    assert code == 2, err
    assert 'Traceback' not in err
    lines = [ln for ln in err.splitlines() if ln.startswith('[')
             and ln.split(']')[0][1:] in ('plant', 'estimator', 'controller', 'loop')]
    assert lines == node_lines(err, 'controller') and len(lines) == 1, err
    assert lines[0].startswith('[controller] Q: ') and 'expected 4 numbers' in lines[0]


def test_parameter_set_on_the_composed_controller_is_answered(tmp_path):
    """While the composed loop runs lockstep flat out, a SetParameters call is answered."""
    ns = fresh_namespace()
    proc = NodeProcess('loop', ns, [FULL_STATE, lockstep_layer(tmp_path)], tmp_path)
    probe = Probe(ns)
    try:
        client = probe.parameters(f'{ns}/controller')
        latencies = []

        def setpoint():
            got = probe.get(f'{ns}/estimator', ['control_rate'])   # a service of another node
            assert got == {'control_rate': 100.0}
            return probe.call(client.get_parameters(['setpoint'])).values[0].double_value
        assert setpoint() == 0.0
        for value in (0.05, 0.0, 0.05):
            t0 = time.monotonic()
            (result,) = probe.call(client.set_parameters([Parameter('setpoint',
                                                                    value=value)])).results
            latencies.append(time.monotonic() - t0)
            assert result.successful, result.reason
            assert setpoint() == value
        print(f'set_parameters answered in {", ".join(f"{1e3 * s:.1f}" for s in latencies)} ms '
              f'(service period {1e3 * SERVICE_PERIOD:g} ms)')
        assert proc.proc.poll() is None, 'the loop exited'
    finally:
        probe.close()
        code, err = proc.stop()
    assert code == 0 and 'Traceback' not in err, err[-2000:]
