"""Bad messages and message loss injected into a running realtime loop (real DDS).

The estimator listens to ``measurement_lossy`` (``-r measurement:=measurement_lossy``); the
test's probe relays ``measurement`` there, dropping 20 % at random in one phase and replacing
or adding corrupted ones in another.  The probe also publishes garbage forces (to the plant
and the estimator) and garbage estimates (to the controller).  Each node must refuse and
count every bad message, warn at most once per 5 s per refusal site, and the loop must
balance all along (the Kalman filter predicts through the gaps).
"""

import copy
import math
import random
import signal
import time

from geometry_msgs.msg import WrenchStamped
from invpend_ros.nodes.ros.messages import set_stamp, stamp_ns
from invpend_ros.nodes.ros.qos import loop_qos
from invpend_ros.params.schema import default
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from support.loops import assert_clean_exit, LoopRun, record_qos
from support.nodes import CONFIG

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.wallclock]
SECOND = 1_000_000_000
REINIT_GAP_NS = round(default('reinit_gap') * SECOND)   # the configs leave it unset
AT_REST = '/**/plant:\n  ros__parameters:\n    initial_state: [0.0, 0.0, 0.0, 0.0]\n'


class Relay:
    """measurement → measurement_lossy, in one of the modes pass / lossy / corrupt."""

    KINDS = ('nan', 'names', 'lengths', 'old', 'future')

    def __init__(self, run):
        self.mode, self.rng = 'pass', random.Random(5)
        self.seen = self.forwarded = 0
        self.sent = dict.fromkeys(self.KINDS, 0)
        self.last_ns = 0
        self.forwarded_ns = []   # stamps passed on, in order (the estimator's input)
        self.pub = run.node.create_publisher(JointState, 'measurement_lossy',
                                             loop_qos('realtime'))
        run.node.create_subscription(JointState, 'measurement', self._on, record_qos('realtime'))

    def _on(self, m):
        self.seen += 1
        self.last_ns = stamp_ns(m.header.stamp)
        if self.mode == 'lossy' and self.rng.random() < 0.2:
            return
        if self.mode == 'corrupt' and self.seen % 5 == 0:
            kind = self.KINDS[(self.seen // 5) % len(self.KINDS)]
            self.sent[kind] += 1
            bad = copy.deepcopy(m)
            if kind == 'nan':
                bad.position = [float('nan')] * len(m.position)
            elif kind == 'names':
                bad.name = ['wagon']
            elif kind == 'lengths':
                bad.position = list(m.position) * 2
            if kind in ('old', 'future'):  # an extra message after the real one
                self.pub.publish(m)
                set_stamp(bad.header.stamp,
                          self.last_ns + (-SECOND if kind == 'old' else 10 * SECOND))
            self.pub.publish(bad)
            return
        self.forwarded += 1
        self.forwarded_ns.append(self.last_ns)
        self.pub.publish(m)


def _counter(run, node, key):
    return run.value(node, key) or 0.0


def test_bad_messages_and_loss_are_refused_counted_and_survived(tmp_path):
    layer = tmp_path / 'at_rest.yaml'
    layer.write_text(AT_REST)
    run = LoopRun([CONFIG / 'single_full_state.yaml', layer], tmp_path, 'realtime',
                  ros_args={'estimator': ('-r', 'measurement:=measurement_lossy')})
    relay = Relay(run)
    report = {}
    try:
        run.wait_started()
        run.spin_for(1.0)
        # (4c) 20 % of the measurements lost at random
        base = {k: _counter(run, 'estimator', k) for k in ('estimates', 'reinit')}
        seen0, fwd0 = relay.seen, relay.forwarded
        relay.mode = 'lossy'
        run.spin_for(2.0)
        relay.mode = 'pass'
        diag = run.wait_diag('estimator', lambda *e: True, 3.0)
        report['lossy_measurements'] = relay.seen - seen0
        report['lossy_forwarded'] = relay.forwarded - fwd0
        report['lossy_reinit'] = float(diag[2]['reinit']) - base['reinit']
        # Gaps the estimator really saw (stamps it was given, in stamp time): a stall of the
        # test's relay or of the plant under load can open one; 20 % random loss alone
        # needs 10 drops in a row (p = 1e-7) to open a gap longer than reinit_gap (0.1 s).
        fwd = relay.forwarded_ns[max(fwd0 - 1, 0):]
        report['gaps_over_reinit_gap'] = sum(b - a > REINIT_GAP_NS for a, b in zip(fwd, fwd[1:]))
        # (3) corrupted measurements, garbage forces and estimates
        force_pub = run.node.create_publisher(WrenchStamped, 'force', loop_qos('realtime'))
        est_pub = run.node.create_publisher(JointState, 'state_estimate', loop_qos('realtime'))
        force_kinds = ('nan_force', 'inf_force', 'absurd_force', 'old_force', 'future_force')
        estimate_kinds = ('bad_names_estimate', 'nan_estimate', 'old_estimate',
                          'future_estimate')
        injected = dict.fromkeys(force_kinds + estimate_kinds, 0)
        before = {(n, k): _counter(run, n, k) for n, k in (
            ('plant', 'rejected_force'), ('plant', 'stale_force'),
            ('estimator', 'rejected_force'), ('estimator', 'stale_force'),
            ('estimator', 'future_stamp'), ('estimator', 'rejected_measurement'),
            ('estimator', 'non_finite_measurement'), ('estimator', 'out_of_order'),
            ('controller', 'rejected_estimate'), ('controller', 'out_of_order'),
            ('controller', 'future_stamp'))}
        seen = {'force': 0, 'estimate': 0, 'on': False}

        def real(m, ns):  # the loop's own message for the newest sample, not one of ours
            return ns == relay.last_ns and all(math.isfinite(v) and abs(v) < 1e6 for v in m)

        # A bad message goes out just after the real one of the same period, so that the
        # receiver (KEEP_LAST 1, shared by all writers) takes it before the next real one
        # ~10 ms later: injected on a timer it would often be overwritten, and not counted.
        def after_force(m):
            ns = stamp_ns(m.header.stamp)
            if not seen['on'] or not real([m.wrench.force.x], ns):
                return
            seen['force'] += 1
            if seen['force'] % 4:
                return
            kind = force_kinds[sum(injected[k] for k in force_kinds) % len(force_kinds)]
            injected[kind] += 1
            msg = WrenchStamped()
            msg.header.frame_id = 'cart'
            msg.wrench.force.x = {'nan_force': math.nan, 'inf_force': math.inf,
                                  'absurd_force': 2e6}.get(kind, 0.5)
            set_stamp(msg.header.stamp, ns + {'old_force': -SECOND,
                                              'future_force': 10 * SECOND}.get(kind, 0))
            force_pub.publish(msg)

        def after_estimate(m):
            ns = stamp_ns(m.header.stamp)
            if not seen['on'] or list(m.name) != ['cart', 'pole1'] or \
                    not real([*m.position, *m.velocity], ns):
                return
            seen['estimate'] += 1
            if seen['estimate'] % 4 != 2:
                return
            kind = estimate_kinds[sum(injected[k] for k in estimate_kinds)
                                  % len(estimate_kinds)]
            injected[kind] += 1
            msg = JointState(name=['cart', 'pole1'], position=list(m.position),
                             velocity=list(m.velocity))
            if kind == 'bad_names_estimate':
                msg.name = ['cart', 'pole2']
            elif kind == 'nan_estimate':
                msg.position = [0.0, math.nan]
            set_stamp(msg.header.stamp, ns + {'old_estimate': -SECOND,
                                              'future_estimate': 10 * SECOND}.get(kind, 0))
            est_pub.publish(msg)
        run.node.create_subscription(WrenchStamped, 'force', after_force, record_qos('realtime'))
        run.node.create_subscription(JointState, 'state_estimate', after_estimate,
                                     record_qos('realtime'))
        seen['on'] = True
        relay.mode = 'corrupt'
        # at least 2.5 s, and until every kind went out 5 times (a slow VM injected only 4)
        t0 = time.monotonic()
        run.spin_until(lambda: time.monotonic() - t0 >= 2.5 and min(injected.values()) >= 5
                       and min(relay.sent.values(), default=0) >= 5, 30.0)
        relay.mode = 'pass'
        seen['on'] = False
        t_end = time.monotonic() + 0.1  # then a diagnostics round of every node
        for node in ('plant', 'estimator', 'controller'):
            assert run.wait_diag(node, lambda *e: True, 3.0, after=t_end), node
        after = {key: _counter(run, *key) - v for key, v in before.items()}
        report.update(sent=dict(relay.sent), injected=dict(injected),
                      counted={f'{n}.{k}': v for (n, k), v in after.items()})
        x = run.x()
        report['max_theta_rad'] = float(np.abs(x[:, 2]).max())
        report['max_abs_applied_force_N'] = float(np.abs(x[:, 5]).max())
    finally:
        codes = run.stop(signal.SIGINT)
    print(report)
    assert_clean_exit(codes)
    # loss: the estimator saw ~80 % of the measurements and never had to re-initialise
    assert 0.7 < report['lossy_forwarded'] / report['lossy_measurements'] < 0.9, report
    # and re-initialised only where its input had a gap longer than reinit_gap (none, unless
    # the machine stalled the relay or the plant): never for the loss itself
    assert report['lossy_reinit'] <= report['gaps_over_reinit_gap'], report
    if report['gaps_over_reinit_gap'] == 0:
        assert report['lossy_reinit'] == 0, report
    # every bad message refused and counted.  Never more than were sent: exact, so a good
    # message refused or a bad one counted twice fails.  Fewer only by the receivers' loss:
    # they keep 1 sample (realtime, BEST_EFFORT KEEP_LAST 1), and one a node did not take
    # within its ~10 ms period is overwritten by the next (2 of 19 once at load 11 on 2
    # cores), so no exact count exists here: a quarter of a kind (at least 2) may be lost.
    # Each kind was sent several times (a kind never sent cannot pass as 0 ≤ 0).
    c, sent, inj = report['counted'], relay.sent, injected
    assert min(sent.values()) >= 5 and min(inj.values()) >= 5, report

    def counted(count, expected):
        return expected - max(2, expected // 4) <= count <= expected

    bad_forces = inj['nan_force'] + inj['inf_force'] + inj['absurd_force']
    for key, expected in (
            ('estimator.non_finite_measurement', sent['nan']),
            ('estimator.rejected_measurement', sent['names'] + sent['lengths']),
            ('estimator.future_stamp', sent['future'] + inj['future_force']),
            ('estimator.out_of_order', sent['old']),
            ('plant.rejected_force', bad_forces),
            ('plant.stale_force', inj['old_force'] + inj['future_force']),
            ('estimator.rejected_force', bad_forces),
            ('estimator.stale_force', inj['old_force']),
            ('controller.rejected_estimate', inj['bad_names_estimate'] + inj['nan_estimate']),
            ('controller.out_of_order', inj['old_estimate']),
            ('controller.future_stamp', inj['future_estimate'])):
        assert counted(c[key], expected), (key, c[key], expected, report)
    # garbage never reached the cart, the loop balanced throughout
    assert report['max_abs_applied_force_N'] < 100.0, report
    assert report['max_theta_rad'] < 0.05, report
    # throttled warnings: one line per refusal site per 5 s, not one per message
    plant_err = codes['plant'][1]
    assert 1 <= plant_err.count('force refused') <= 2, plant_err
    est_err = codes['estimator'][1]
    assert 1 <= est_err.count('measurement refused') <= 2, est_err  # names and lengths
