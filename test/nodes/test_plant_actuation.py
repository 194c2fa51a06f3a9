"""The plant's actuator and pushes through the real nodes, in lockstep (deterministic).

Plant-only ``actuator_gain`` / ``actuation_delay`` are a truth the design does not know: inside
the margins :mod:`invpend_ros.analysis.margins` computes for the configured loop the pendulum stays
up, well outside them it falls, and the nodes' trajectory equals the batch simulation's
(:mod:`invpend_ros.analysis.monte_carlo`, separate code) for the same truth.  A stamped push
repeats bit for bit and changes the system's horizontal momentum by F·Δt.
"""

import math

from geometry_msgs.msg import WrenchStamped
from invpend_ros.analysis import monte_carlo as cs
from invpend_ros.plant.actuation import Disturbance
from invpend_ros.analysis.margins import analyse
from invpend_ros.analysis.monte_carlo import truth_from_params
from invpend_ros.assembly.designed_loop import build_belief, configured_loop
from invpend_ros.nodes.ros.messages import set_stamp
from invpend_ros.nodes.ros.qos import DEFAULT_QOS
from invpend_ros.params.files import loop_params
from invpend_ros.tools.harness_parts.scenario import Scenario
from invpend_ros.tools.harness_parts.session import run
from invpend_ros.tools.harness_parts.table import read_csv, state_block
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from support.loops import LoopRun, record_qos
from support.nodes import CONFIG, DISCOVERY, fresh_namespace, lockstep_layer


def loop_of(path, time_mode='lockstep'):
    """Build the configured loop of a params file, as ``robustness`` does."""
    return configured_loop(**loop_params(path, time_mode))


pytestmark = [pytest.mark.ros, pytest.mark.slow]
FULL = CONFIG / 'single_full_state.yaml'
DURATION = 8.0


@pytest.fixture(scope='module')
def margins():
    """Gain margins and delay margin of single_full_state.yaml in lockstep (core analysis)."""
    r = analyse(loop_of(str(FULL)).loop)
    return r.gain_margin, r.delay_margin_s


def _harness(tmp_path, name, sets, duration=DURATION):
    sc = Scenario(params_file=FULL, duration=duration, time_mode='lockstep', sets=sets,
                  plot=False, namespace=fresh_namespace(), out=tmp_path / name, compose=True)
    result = run(sc, log=lambda _msg: None)
    assert result.completed, result.error
    return result, read_csv(result.out / 'run.csv')


def _agree(table, case):
    """Max |Δx| between the recorded true states and the batch run (rows by their stamps)."""
    k = np.round(table['t'] / 0.01).astype(int)
    assert len(k) > 0.5 * (k[-1] + 1), 'too many steps lost by the recorder'
    return np.abs(state_block(table, 'true') - _batch(case, k[-1])[k]).max()


def _batch(case, steps, disturbance=None):
    """Return the same truth's states from the batch simulation of the lockstep loop."""
    p = Scenario(params_file=FULL, time_mode='lockstep').params()
    belief = build_belief(p['estimator'], p['controller'], steps)
    return cs.simulate(belief, [truth_from_params(p['plant'], case)], steps,
                       disturbance).x[:, 0]


@pytest.mark.parametrize('name, factor, stays', [
    ('actuator_gain', 1.3, True), ('actuator_gain', 0.7, False),
    ('actuation_delay', 0.6, True), ('actuation_delay', 1.5, False)])
def test_plant_only_gain_and_delay_against_the_margins(tmp_path, margins, name, factor, stays):
    """Gain: factor × the lower gain margin; delay: factor × the delay margin."""
    (lower, _), delay_margin = margins
    value = factor * (lower if name == 'actuator_gain' else delay_margin)
    result, table = _harness(tmp_path, name, [f'plant.{name}={value!r}'])
    s = result.summary
    plant = s['last_diagnostics']['plant']
    assert name in plant['truth_differs'] and name in s['truth_differs'], plant
    x = state_block(table, 'true')
    if stays:   # up: no fall, and |θ| < 0.05 rad over the last 2 s
        assert plant['failure'] == 'none' and np.abs(x[-200:, 1]).max() < 0.05
    else:
        # judged on the recorded states (the harness's verdict): the plant's 1 Hz status may
        # predate the fall when a short composed run ends (it is 'none' or 'fell' then)
        assert not s['stabilised'] and 'fell' in s['stabilised_reason'], s['stabilised_reason']
        assert np.abs(x[:, 1]).max() >= 1.0 and plant['failure'] in ('none', 'fell'), plant
    assert _agree(table, {name: value}) < 1e-9


def test_a_physical_parameter_in_the_plant_section_is_the_truth_alone(tmp_path):
    """plant.link_masses = [1.2]: the plant simulates 1.2 kg, the belief stays 1.0 kg."""
    result, table = _harness(tmp_path, 'mass', ['plant.link_masses=[1.2]'], 3.0)
    assert result.summary['truth_differs'] == {'link_masses': [[1.2], [1.0]]}
    assert result.summary['last_diagnostics']['plant']['truth_differs'] == \
        'link_masses [1.2] (belief [1.0])'
    assert _agree(table, {'link_masses': [1.2]}) < 1e-9 and _agree(table, {}) > 1e-3


def test_gain_one_and_no_delay_change_nothing(tmp_path):
    """Explicit actuator_gain 1 and actuation_delay 0 give today's trajectory bit for bit."""
    _, plain = _harness(tmp_path, 'plain', [], 3.0)
    _, explicit = _harness(tmp_path, 'explicit', ['plant.actuator_gain=1.0',
                                                  'plant.actuation_delay=0.0'], 3.0)
    assert np.array_equal(state_block(plain, 'true'), state_block(explicit, 'true'))
    assert np.array_equal(plain['applied_force'], explicit['applied_force'])


PUSH_F, PUSH_START, PUSH_S = 20.0, 1.0, 0.03


def _push(pub, force, torque=0.0, start=PUSH_START):
    m = WrenchStamped()
    m.wrench.force.x, m.wrench.torque.z = force, torque
    set_stamp(m.header.stamp, int(round(start * 1e9)))
    pub.publish(m)


def _pushed_run(tmp_path):
    """One lockstep run: bad pushes and a stamped one published before sample 0.

    The plant waits for two true_state readers; the second subscribes after the pushes went
    out to the plant's matched subscription, so they are there before the plant starts.
    """
    layer = tmp_path / 'push.yaml'
    layer.write_text('/**/plant:\n  ros__parameters:\n    observers: 2\n'
                     f'    disturbance_duration: {PUSH_S}\n')
    with LoopRun([FULL, lockstep_layer(tmp_path), layer], tmp_path, 'lockstep') as loop:
        pub = loop.node.create_publisher(WrenchStamped, 'disturbance', DEFAULT_QOS)
        assert loop.spin_until(lambda: pub.get_subscription_count() > 0, DISCOVERY)
        _push(pub, float('nan'))
        _push(pub, 1.0, torque=2e6)
        _push(pub, PUSH_F)
        loop.spin_for(0.3)
        loop.node.create_subscription(JointState, 'true_state', lambda _m: None,
                                      record_qos('lockstep'))
        assert loop.spin_until(lambda: len(loop.states) > 300, 60.0)
        diag = loop.wait_diag('plant', lambda _l, _m, v: int(v['step']) > 300, 20.0)
        assert diag is not None
    return np.array([r[:-1] for r in loop.states[:301]]), diag[2]


def test_a_stamped_push_repeats_and_gives_its_impulse(tmp_path):
    """Same push twice: bit-identical; Δp = F·Δt + ∫(u − b ẋ)dt; the batch agrees; 2 refused."""
    first, diag = _pushed_run(tmp_path)
    second, _ = _pushed_run(tmp_path)
    assert np.array_equal(first, second)
    assert diag['disturbances'] == '1' and diag['rejected_disturbance'] == '2', diag
    t, x, u = first[:, 0], first[:, 1:5], first[:, 5]
    assert np.allclose(t, np.arange(len(t)) * 0.01, atol=1e-12)
    # horizontal momentum of cart + point bob: p = (m0 + m1) ẋ + m1 l cos θ θ̇
    m0, m1, length, b = 5.0, 1.0, 2.0, 1.0
    p = (m0 + m1) * x[:, 2] + m1 * length * np.cos(x[:, 1]) * x[:, 3]
    k0, k1 = int(round(PUSH_START / 0.01)), int(round((PUSH_START + PUSH_S) / 0.01))
    # effort at row k is the force in effect over the period ending at t_k (lockstep: u_{k-1})
    impulse_u = 0.01 * u[k0 + 1:k1 + 1].sum()
    v = b * x[k0:k1 + 1, 2]
    friction = 0.01 * (v.sum() - 0.5 * (v[0] + v[-1]))   # trapezoid rule
    dp = p[k1] - p[k0] - impulse_u + friction
    assert dp == pytest.approx(PUSH_F * PUSH_S, rel=0.01), dp
    ref = _batch({}, len(x) - 1, Disturbance(force=PUSH_F, start=PUSH_START, duration=PUSH_S))
    assert np.abs(x - ref).max() < 1e-9
    assert not math.isclose(x[k1 + 10, 2], _batch({}, k1 + 10)[-1, 2], abs_tol=1e-3)
