"""Managed nodes: transitions through the lifecycle services of real node processes.

A refused configure (bad parameters: the node stays unconfigured, the reason on
``/diagnostics`` and in one log line) and a corrected one; in lockstep, an inactive estimator
publishes no estimate while the plant steps on by its timeout, and pausing all three (the
dashboard's pause: plant first) then resuming gives the very run an unpaused loop gives;
in realtime, an inactive controller is met by the plant's watchdog (zero force) and
reactivating it brings the force back, and a paused plant publishes nothing and resumes with
stamps that skip the pause.  Times are step counters and stamps; the wall clock
only bounds the waits.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from invpend_ros import interface as ifc
from invpend_ros.nodes.ros.messages import stamp_ns
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from support.lifecycle import Lifecycle, service_types, SERVICES
from support.loops import record_qos
from support.nodes import CONFIG, fresh_namespace, lockstep_layer, NODES

pytestmark = pytest.mark.ros
T = 0.01    # single.yaml: control_rate 100 Hz


def _layer(tmp_path, name, node, lines):
    path = tmp_path / name
    body = ''.join(f'    {line}\n' for line in lines)
    path.write_text(f'/**/{node}:\n  ros__parameters:\n{body}')
    return path


def test_refused_configure_stays_unconfigured_with_the_reason(tmp_path, open_probe, start_node):
    bad = _layer(tmp_path, 'bad.yaml', 'controller',
                 ['autostart: false', 'Q: [1.0, -10.0, 10.0, 100.0]'])
    ns = fresh_namespace()
    probe = open_probe(ns)
    status = []
    probe.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: status.extend(s for s in m.status if s.hardware_id == f'{ns}/controller'), 50)
    proc = start_node('controller', ns, [CONFIG / 'single.yaml', bad])

    def latest(predicate):
        assert probe.spin_until(lambda: status and predicate(status[-1]), 15.0), status[-1:]
        return {v.key: v.value for v in status[-1].values}
    lc = Lifecycle(probe, 'controller')
    types = service_types(probe.node, ns, 'controller')
    assert all(t in types.get(s, []) for s, t in SERVICES.items()), types
    assert lc.state() == 'unconfigured'
    assert not lc.set('configure')
    assert lc.state() == 'unconfigured'
    values = latest(lambda s: any(v.key == ifc.LIFECYCLE_REFUSED and v.value
                                  for v in s.values))
    assert values[ifc.LIFECYCLE_STATE] == 'unconfigured'
    assert values[ifc.LIFECYCLE_REFUSED].startswith('Q: ')
    assert 'positive semidefinite' in values[ifc.LIFECYCLE_REFUSED]
    assert values['K'] == '' and status[-1].level == bytes([ifc.ERROR])
    assert probe.spin_until(lambda: lc.events, 5.0)
    assert (lc.events[-1].start_state.label, lc.events[-1].goal_state.label) == \
        ('configuring', 'unconfigured')
    # Q is live: corrected on the unconfigured node, the next configure succeeds
    fixed = probe.set('controller', [Parameter('Q', value=[1.0, 10.0, 10.0, 100.0])])
    assert fixed[0].successful, fixed[0].reason
    assert lc.set('configure') and lc.state() == 'inactive'
    assert lc.set('activate') and lc.state() == 'active'
    values = latest(lambda s: s.values[-3].value == 'active')
    assert values[ifc.LIFECYCLE_REFUSED] == '' and values[ifc.LIFECYCLE_TRANSITIONS] == '2'
    assert values['K'] != ''
    for label, state in (('deactivate', 'inactive'), ('cleanup', 'unconfigured'),
                         ('configure', 'inactive'), ('shutdown', 'finalized')):
        assert lc.set(label) and lc.state() == state, label
    code, err = proc.stop()
    refused = [line for line in err.splitlines() if 'configure refused' in line]
    assert len(refused) == 1 and 'Q: ' in refused[0], err
    assert code == 0 and 'Traceback' not in err, err


def _stamps(run):
    return np.round(run.x()[:, 0] / T).astype(int)


def _lockstep(start_loop, tmp_path, *layers):
    return start_loop([CONFIG / 'single.yaml', lockstep_layer(tmp_path), *layers], 'lockstep')


def test_lockstep_inactive_estimator(tmp_path, start_loop):
    # the plant steps with the last force while the estimator is inactive; long gaps let the
    # estimator predict over the gap with that same force (a re-initialisation from the cart
    # position alone would start it at θ̂ = 0) and the controller keep its integral
    run = _lockstep(start_loop, tmp_path,
                    _layer(tmp_path, 'timeout.yaml', 'plant', ['lockstep_timeout: 0.2']),
                    _layer(tmp_path, 'gap.yaml', 'estimator', ['reinit_gap: 100.0']),
                    _layer(tmp_path, 'reset.yaml', 'controller', ['reset_gap: 100.0']))
    estimates = []
    run.node.create_subscription(JointState, 'state_estimate',
                                 lambda m: estimates.append(stamp_ns(m.header.stamp)),
                                 record_qos('lockstep'))
    run.wait_started()
    lcs = {n: Lifecycle(run.probe, n) for n in NODES}
    assert all(lc.state() == 'active' for lc in lcs.values())
    # 3 steps by the plant's timeout only: each holds the last force, open loop
    timeouts = int(run.wait_diag('plant', lambda *e: True, timeout=15.0)[2][ifc.TIMEOUTS])
    assert lcs['estimator'].set('deactivate')
    assert run.wait_diag('estimator', lambda *e: e[2][ifc.LIFECYCLE_STATE] == 'inactive')
    assert run.wait_diag('plant', lambda *e: int(e[2][ifc.TIMEOUTS]) >= timeouts + 3, 30.0)
    assert lcs['estimator'].set('activate')
    t_active = run.states[-1][0]
    assert run.spin_until(lambda: len(estimates) > 0 and estimates[-1] * 1e-9 >
                          t_active + 3.0, 30.0)
    # the samples the plant stepped by its timeout are those no force answers (the probe's
    # readers are reliable and deep: it has every sample and every force), judged on the
    # stamps, not on when the probe happened to receive them
    answered = {round(f[0] / T) for f in run.forces}
    skipped = {round(r[0] / T) for r in run.states} - answered
    skipped = {k for k in skipped if k < max(answered)}   # not the newest, still to answer
    assert len(skipped) >= 3, skipped
    both = skipped & {round(s * 1e-9 / T) for s in estimates}
    assert not both, ('estimated while inactive', both, sorted(skipped))
    codes = run.stop()
    theta = np.abs(run.x()[:, 2])   # pole1 angle; single.yaml starts at 0.1 rad
    assert theta.max() < 0.5 and theta[-20:].max() < 0.1, ('not balanced', theta[::25])
    assert run.diag['plant'][2][ifc.FAILURE] == 'none'
    assert all(code == 0 for code, _ in codes.values()), codes


def test_lockstep_pause_and_resume_is_transparent(tmp_path, start_loop):
    """Pause all three (plant first) for a while: the run is bit-identical to one without."""
    # The pause lands wherever the lifecycle calls complete (lockstep runs several hundred
    # samples a second): the reference is long, and the run goes on 300 samples past the pause.
    reference = _lockstep(start_loop, tmp_path)
    assert reference.spin_until(lambda: len(reference.states) >= 4000, 120.0)
    codes = reference.stop()
    run = _lockstep(start_loop, tmp_path)
    run.wait_started()
    lcs = {n: Lifecycle(run.probe, n) for n in NODES}
    for n in ('plant', 'controller', 'estimator'):
        assert lcs[n].set('deactivate') and lcs[n].state() == 'inactive', n
    run.spin_for(0.3)
    paused = len(run.states)
    level, message, values = run.wait_diag('plant', lambda *e: True)
    assert message.startswith('inactive') and level >= ifc.WARN
    run.spin_for(1.0)
    assert len(run.states) == paused, 'the plant published while paused'
    assert run.wait_diag('plant', lambda *e: True)[2][ifc.STEP] == values[ifc.STEP]
    for n in ('estimator', 'controller', 'plant'):
        assert lcs[n].set('activate') and lcs[n].state() == 'active', n
    samples = paused + 300
    assert run.spin_until(lambda: len(run.states) >= samples, 90.0)
    codes.update({f'paused {n}': c for n, c in run.stop().items()})
    assert all(code == 0 for code, _ in codes.values()), codes
    k = _stamps(run)
    assert np.array_equal(k, np.arange(len(k))), 'a sample lost or repeated'
    assert samples <= len(reference.states), (paused, len(reference.states))
    assert np.array_equal(run.x()[:samples, :-1], reference.x()[:samples, :-1])


@pytest.mark.wallclock
def test_realtime_inactive_controller_meets_the_watchdog(start_loop):
    # full state (delay margin 152 ms), not the cart-only single.yaml: its 7.8 ms delay margin is
    # below the realtime latency p99 of a busy box (13-16 ms measured in a CI run, where it fell)
    run = start_loop([CONFIG / 'single_full_state.yaml'], 'realtime')
    run.wait_started()
    controller = Lifecycle(run.probe, 'controller')
    assert controller.set('deactivate')
    off = time.monotonic()

    def zero_force_for(n):
        effort = run.x(since_wall=off)[:, -2]
        return len(effort) > n and not np.any(effort[-n:])
    assert run.spin_until(lambda: zero_force_for(20), 20.0), 'no zero force'
    assert run.wait_diag('plant', lambda *e: e[2][ifc.WATCHDOG_ACTIVE] == 'True')
    # the estimator, still active, predicts with the last force heard while the plant
    # applies zero: deactivate it too, and start both again as at start-up (the fall
    # under zero force depends on how long the machine took to get here)
    estimator = Lifecycle(run.probe, 'estimator')
    assert estimator.set('deactivate')
    assert run.reset('plant').success and run.reset('estimator').success
    assert estimator.set('activate') and controller.set('activate')
    on = time.monotonic()
    assert run.spin_until(lambda: np.any(run.x(since_wall=on + 0.1)[:, -2]), 20.0)
    assert run.wait_diag('plant', lambda *e: e[2][ifc.WATCHDOG_ACTIVE] == 'False')
    # a paused realtime plant: nothing published; on resume the stamps skip the pause
    plant = Lifecycle(run.probe, 'plant')
    assert plant.set('deactivate')
    run.spin_for(1.0)   # what was in flight arrives
    paused, last = len(run.states), run.states[-1][0]
    run.spin_for(1.0)
    assert len(run.states) == paused
    assert plant.set('activate')
    on = time.monotonic()
    assert run.spin_until(lambda: len(run.states) > paused + 50, 20.0)
    assert run.states[paused][0] - last > 1.0
    assert run.spin_until(lambda: np.any(run.x(since_wall=on)[:, -2]), 20.0), \
        'no force after resume'
    codes = run.stop()
    assert all(code == 0 for code, _ in codes.values()), codes
