"""Faults in a running loop over real DDS: dead and stalled nodes, falls, resets, signals.

Realtime (the faults are about time), the controller in one run and the estimator in another
(at once): the node SIGKILLed and restarted 0.3 s later from a warm spare (the plant's
watchdog zeroes the force, the loop re-acquires and balances again); then SIGSTOPped for
0.3 s and SIGCONT. Lockstep (timing does not matter): a fall with ``fall_policy: stop`` and a
track-limit hit with ``continue``, each cleared by ``plant/reset``. Every run ends with
SIGINT or SIGTERM, and every node (the monitor too) must exit 0 without a traceback.
"""

import math
import signal
import time

from invpend_ros.nodes.ros.messages import stamp_ns
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from support.loops import assert_clean_exit, LoopRun, record_qos
from support.nodes import CONFIG, lockstep_layer, NODES, SLOW_POLE

pytestmark = [pytest.mark.ros, pytest.mark.slow]
FULL = CONFIG / 'single_full_state.yaml'
PERIOD = 0.01
WATCHDOG = 0.2   # watchdog_timeout in single_full_state.yaml
BALANCED = 0.05  # rad, over the last 0.5 s


def _layer(tmp_path, name, text):
    path = tmp_path / f'{name}.yaml'
    path.write_text(text)
    return path


def applied_force_ages(run, since_wall=-math.inf, until_wall=math.inf):
    """Age (s) of each applied force when the plant decided to apply it, by the plant's rule.

    The effort of sample t_k is the force held over the period(s) before t_k, decided at the
    start of the last one, t_k − T (the plant integrates several periods at once when its
    timer ticks late, and judges the age at the start of the last): its age is t_k − T minus
    the force's stamp (0 in a fresh loop: the force computed from sample t_(k-1)).  Stamps
    only, so it holds however starved the plant or the probe was.  Zero efforts (watchdog) and
    efforts whose force message the probe missed are left out.
    """
    stamp_of = {u: t for t, u, _ in run.forces}
    return np.array([r[0] - PERIOD - stamp_of[r[5]] for r in run.states
                     if since_wall < r[-1] < until_wall and r[5] != 0.0 and r[5] in stamp_of])


def _theta(run, since_wall=-math.inf):
    x = run.x(since_wall)
    return np.abs(x[:, 2]) if len(x) else np.zeros(0)


def _stall(run, name, seconds=0.3):
    """SIGSTOP a node for ``seconds`` (the probe keeps spinning), then SIGCONT it."""
    t0 = time.monotonic()
    run.kill(name, signal.SIGSTOP)
    run.spin_for(seconds)
    run.kill(name, signal.SIGCONT)
    return t0


def _outage(run, t_kill, timeout=30.0):
    """Spin until the loop is back after a kill; return (reaction, ages, outage).

    On the sample stamps (the plant's clock: system time in realtime): reaction = first
    zero-force sample − kill; ages = (age of the last applied force at the plant's decision
    for that zero sample, the same at the decision for the sample before it, the last with
    that force), see :func:`applied_force_ages`; outage = first non-zero force after that −
    kill.  The watchdog zeroes exactly when the age crosses watchdog_timeout: the first age
    must exceed it, the second must not.
    """
    def zero_and_back():
        rows = [r for r in run.states if r[0] > t_kill]
        zero = next((i for i, r in enumerate(rows) if i and r[5] == 0.0), None)
        if zero is None:
            return None
        back = next((r for r in rows[zero:] if r[5] != 0.0), None)
        stamp_of = {u: t for t, u, _ in run.forces}
        last = stamp_of.get(rows[zero - 1][5], math.nan)
        ages = (rows[zero][0] - PERIOD - last, rows[zero - 1][0] - PERIOD - last)
        return None if back is None else (rows[zero][0] - t_kill, ages, back[0] - t_kill)
    if not run.spin_until(lambda: zero_and_back() is not None, timeout):
        tail = [tuple(round(v, 4) for v in r[:6]) for r in run.states[-5:]]
        nodes = sorted(n for n, ns in run.node.get_node_names_and_namespaces() if ns == run.ns)
        raise AssertionError(f'no watchdog zero / no re-acquisition (exited: {run.exited()}, '
                             f'nodes: {nodes}, plant: {run.diag.get("plant")}, '
                             f'last states: {tail})')
    return zero_and_back()


def _stall_kill_restart(name, tmp_path):
    """One realtime run: SIGKILL and restart ``name``, then stall it 0.3 s; return a report."""
    names = ('plant', 'estimator', 'controller') + (('monitor',) if name == 'controller' else ())
    run = LoopRun([FULL, _layer(tmp_path, 'slow', SLOW_POLE)], tmp_path, 'realtime', names=names,
                  args={'monitor': ('--plain',)}, compose=False)   # a node is killed
    estimates = []
    run.node.create_subscription(
        JointState, 'state_estimate',
        lambda m: estimates.append((stamp_ns(m.header.stamp) * 1e-9, *m.position, *m.velocity)),
        record_qos('realtime'))
    report = {}
    try:
        spare = run.start(name, '_restarted', standby=True)
        run.wait_started()
        run.spin_for(1.0)
        assert _theta(run)[-50:].max() < BALANCED, 'no balance'
        # (a) first, from rest: kill and restart 0.3 s later (a warm spare: Python's start-up
        # takes 1.5-6 s on a loaded 2-core machine): watchdog zero force, re-acquire, balance
        t_kill, wall = time.time(), time.monotonic()
        run.swap_in(name, spare, delay=WATCHDOG + 0.1)  # an outage the watchdog must see
        report['watchdog_s'], report['watchdog_force_age_s'], report['outage_s'] = \
            _outage(run, t_kill)
        report['watchdog_on_diagnostics'] = bool(run.wait_diag(
            'plant', lambda level, m, v: level >= 1 and v.get('watchdog_active') == 'True',
            0.0, after=wall))
        t_back = time.monotonic()
        balanced = run.spin_until(lambda: _theta(run, t_back).size > 100
                                  and _theta(run, t_back)[-50:].max() < BALANCED, 20.0)
        report['rebalanced_after_s'] = time.monotonic() - t_back + report['outage_s']
        report['max_theta_rad'] = float(_theta(run, wall).max())
        assert balanced, f'{name}: not balanced again ({report})'
        report['plant_ok_again'] = bool(run.wait_diag('plant', lambda lv, m, v: lv == 0, 5.0))
        if name == 'estimator':
            report['integrator_resets'] = run.value('controller', 'integrator_resets')
            # the probe may match the new estimator's writer only at its next announcement
            run.spin_until(lambda: any(e[0] > t_kill for e in estimates), 10.0)
            truth = {r[0]: np.array(r[1:5]) for r in run.states}
            after = [e for e in estimates if e[0] > t_kill]
            first = next((e for e in after if e[0] in truth), None)
            assert first is not None, ('no estimate of the restarted estimator matched a '
                                       f'state: {len(after)} after the kill, '
                                       f'{len(estimates)} in all')
            report['reinit_error'] = float(np.abs(np.array(first[1:]) - truth[first[0]]).max())
        # (b) then a stall: stale data refused by its stamp, no backlog of old forces applied
        stale0, watchdog0 = (run.value('plant', k) or 0.0 for k in ('stale_force', 'watchdog'))
        t0 = _stall(run, name)
        run.spin_for(1.0)
        diag = run.wait_diag('plant', lambda *e: True, 3.0)
        report['stall_stale_force'] = float(diag[2]['stale_force']) - stale0
        report['stall_max_applied_age_s'] = float(applied_force_ages(run, t0).max())
        report['stall_watchdog_steps'] = float(diag[2]['watchdog']) - watchdog0
        report['stall_max_theta_rad'] = float(_theta(run, t0).max())
        report['max_applied_age_s'] = float(applied_force_ages(run).max())
    finally:
        codes = run.stop(signal.SIGINT if name == 'controller' else signal.SIGTERM)
    return report, codes


SCENARIOS = ('controller', 'estimator')


@pytest.fixture(scope='module')
def realtime_faults(tmp_path_factory):
    """Run the two scenarios one after the other (each starts balanced at rest: a fault each).

    Not at once: two realtime loops and their probes on two cores made the restart outage
    7.4 s in a CI run on a slow VM (the 5 m pole fell); the test is about the fault handling.
    A scenario runs a second time, and only then, when the probe's best-effort reader lost the
    last force before the kill (seen once in a CI run on a loaded VM): without its stamp the
    watchdog's timing cannot be judged.  That is the instrument failing, not the plant; the
    second run's result stands whatever it is, and ``attempts`` in the report says it happened.
    """
    results = {}
    for name in SCENARIOS:
        for attempt in (1, 2):
            try:
                results[name] = _stall_kill_restart(name, tmp_path_factory.mktemp(name))
            except Exception as exc:  # noqa: B902 - re-raised by the test
                results[name] = exc
                break
            report = results[name][0]
            report['attempts'] = attempt
            if math.isfinite(report['watchdog_force_age_s'][0]):
                break
    return results


@pytest.mark.wallclock
@pytest.mark.parametrize('name', SCENARIOS)
def test_realtime_stall_then_kill_and_restart(realtime_faults, name):
    result = realtime_faults[name]
    if isinstance(result, BaseException):
        raise result
    report, codes = result
    print(name, report)
    # (b) the stall: no applied force older than the watchdog (+ stamp jitter), still upright
    assert report['stall_max_applied_age_s'] <= WATCHDOG + 1e-6, report
    assert report['stall_max_theta_rad'] < 2 * BALANCED, report
    # (a) the kill: zero force after watchdog_timeout, reported, re-acquired, OK again
    assert 0.0 < report['watchdog_s'], report
    # zero force exactly once the newest force is older than watchdog_timeout, judged on the
    # stamps at the plant's decisions (no wall clock: a starved plant still obeys this)
    at_zero, before = report['watchdog_force_age_s']
    assert math.isfinite(at_zero), f'the probe missed the last force message: {report}'
    assert before <= WATCHDOG + 1e-6 < at_zero, report
    assert report['watchdog_on_diagnostics'], report
    assert report['plant_ok_again'], report
    assert report['max_applied_age_s'] <= WATCHDOG + 1e-6, report
    if name == 'estimator':
        assert report['integrator_resets'] >= 1, report
        assert report['reinit_error'] < 1e-3, report  # re-initialised from the measurement
    # (e) SIGINT (controller run, with the monitor) / SIGTERM (estimator run): exit 0
    assert_clean_exit(codes)


FALL = """/**/plant:
  ros__parameters:
    initial_state: [0.0, 0.5, 0.0, 0.0]
/**/controller:
  ros__parameters:
    force_limit: 2.0
"""


def _since(run, t_sim):
    x = run.x()
    return x[x[:, 0] > t_sim] if len(x) else x


def _sim_now(run):
    return run.states[-1][0] if run.states else 0.0


def test_lockstep_fall_stop_track_limit_continue_and_reset(tmp_path):
    params = [FULL, lockstep_layer(tmp_path), _layer(tmp_path, 'fall', FALL)]
    run = LoopRun(params, tmp_path, 'lockstep', names=NODES + ('monitor',),
                  args={'monitor': ('--plain',)})
    ns = run.ns
    report = {}
    try:
        run.wait_started()
        # (d) a fall with fall_policy stop: ERROR on /diagnostics, frozen, no force
        fell = run.wait_diag('plant', lambda lv, m, v: lv == 2 and m == 'fell', 30.0, after=0)
        assert fell, 'the pole did not fall (or it was not reported)'
        t = _sim_now(run)
        run.spin_until(lambda: _sim_now(run) > t + 1.0, 10.0)
        frozen = _since(run, t)
        assert len(frozen) > 50
        assert np.ptp(frozen[:, 1:5], axis=0).max() == 0.0, 'the state moved after the fall'
        assert np.all(frozen[:, 5] == 0.0), 'a force was applied after the fall'
        report['fell_at_theta'] = float(abs(frozen[0, 2]))
        # frozen at the first sample beyond fall_angle (1.0 rad): at most one period past it
        assert 1.0 < report['fell_at_theta'] <= 1.0 + 2 * PERIOD * abs(frozen[0, 4]), \
            (report, frozen[0])
        # reset with a recoverable initial state and no force limit: balances again
        for node, param in (('plant', Parameter('initial_state', value=[0.0, 0.05, 0.0, 0.0])),
                            ('controller', Parameter('force_limit', value=0.0))):
            (res,) = run.probe.set(f'{ns}/{node}', [param])
            assert res.successful, res.reason
        assert run.reset('plant').success
        t_reset = time.monotonic()
        ok = run.wait_diag('plant', lambda lv, m, v: lv == 0 and v['failure'] == 'none', 10.0)
        assert ok, 'the failure was not cleared'
        t = _sim_now(run)
        assert run.spin_until(lambda: _since(run, t + 3.0).shape[0] > 50
                              and np.abs(_since(run, t + 3.0)[:, 2]).max() < BALANCED, 30.0), \
            'not balanced after the reset'
        report['max_theta_after_reset'] = float(np.abs(_since(run, t)[:, 2]).max())
        assert report['max_theta_after_reset'] < 2 * 0.05, report  # restarted at 0.05 rad
        # (d) a track-limit hit with fall_policy continue: ERROR, the loop goes on controlling
        for node, name, value in (('plant', 'fall_policy', 'continue'),
                                  ('plant', 'track_limit', 0.3),
                                  ('controller', 'setpoint', 1.0)):
            (res,) = run.probe.set(f'{ns}/{node}', [Parameter(name, value=value)])
            assert res.successful, res.reason
        hit = run.wait_diag('plant', lambda lv, m, v: lv == 2 and m == 'track limit', 20.0,
                            after=t_reset)
        assert hit, 'the track limit was not reported'
        t = _sim_now(run)
        run.spin_until(lambda: _sim_now(run) > t + 2.0, 10.0)
        going = _since(run, t)
        # not frozen (stop freezes the state exactly and zeroes the force): the state moves and
        # the force acts.  No bound on how far the cart moves in these 2 s: the hit is heard on
        # the 1 Hz diagnostics, by when a fast (composed) lockstep loop may have the cart at
        # its 1 m setpoint already (measured ptp 0.039 m, settling)
        assert len(going) > 50 and np.ptp(going[:, 1:5], axis=0).max() > 0.0 \
            and np.abs(going[:, 5]).max() > 0.0, 'fall_policy continue froze the plant'
        report['cart_after_hit_m'] = float(going[-1, 1])
        assert report['cart_after_hit_m'] > 0.3, report  # on past the 0.3 m limit to x = 1
        # back to the start: the plant jumps 1.3 m, so the estimator and the controller
        # (integrator) are reset too, and the track limit is lifted
        for node, name, value in (('controller', 'setpoint', 0.0), ('plant', 'track_limit', 0.0),
                                  ('plant', 'fall_policy', 'stop')):
            (res,) = run.probe.set(f'{ns}/{node}', [Parameter(name, value=value)])
            assert res.successful, res.reason
        t_reset = time.monotonic()
        for node in ('plant', 'estimator', 'controller'):
            assert run.reset(node).success, node
        assert run.wait_diag('plant', lambda lv, m, v: lv == 0 and v['failure'] == 'none', 10.0,
                             after=t_reset)
        assert run.value('plant', 'falls') == 2
    finally:
        codes = run.stop(signal.SIGTERM)
    print(report)
    assert_clean_exit(codes)  # (e) SIGTERM in lockstep, monitor included
