"""Live parameter changes over rclpy's parameter services, in a running lockstep loop.

Through ``rcl_interfaces/srv/SetParameters`` (``AsyncParameterClient``, as ``ros2 param set``):
an invalid value is refused with a reason naming the parameter and changes nothing (the
parameter reads back unchanged, no configuration swap, the loop goes on); a read-only one is
refused by rclpy; a valid one re-designs (the gains on /diagnostics equal ``control.dlqr`` on
the ZOH model, computed in the test for the new values) and takes effect whole at a
control-step boundary (``config_changes``; the forces saturate at the new limit).  One loop
serves the module; each test first restores the baseline (:data:`BASELINE`) and waits until
the pendulum is settled, so any test passes alone and in any order.
"""

import math
import signal
from types import SimpleNamespace

import control
from invpend_ros.params.settings import model_from_params
from invpend_ros.nodes.ros.parameters import plain
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.parameter import Parameter
import scipy.linalg

from support.loops import assert_clean_exit, LoopRun
from support.nodes import CONFIG, lockstep_layer

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NAN, INF = math.nan, math.inf
# (node, parameter, invalid value): each must be refused with a reason naming the parameter
INVALID = [
    ('controller', 'Q', [1.0, 2.0, 3.0]),                       # wrong size
    ('controller', 'Q', [float(v) for v in range(1, 17)]),      # not symmetric
    ('controller', 'Q', [1.0, -10.0, 10.0, 100.0]),             # indefinite
    ('controller', 'Q', [NAN, 10.0, 10.0, 100.0]),
    ('controller', 'R', [0.0]),
    ('controller', 'R', [-1.0]),
    ('controller', 'integral', 'pid'),
    ('controller', 'K_I', [1.0]),
    ('controller', 'Qi', -1.0),
    ('controller', 'Qi', NAN),
    ('controller', 'setpoint', NAN),
    ('controller', 'setpoint', INF),
    ('controller', 'force_limit', -1.0),
    ('controller', 'design', 'magic'),
    ('estimator', 'Vd', [1.0, -1.0, 1.0, 1.0]),
    ('estimator', 'Vd', [1.0, 2.0]),
    ('estimator', 'Vn', [0.0, 0.0, 0.0, 0.0]),
    ('estimator', 'Vn', [NAN, 1e-6, 1e-6, 1e-6]),
    ('plant', 'force_limit', -1.0),
    ('plant', 'Vd', [1.0, 2.0, 3.0]),
    ('plant', 'Vn', [-1.0, 0.0, 0.0, 0.0]),
    ('plant', 'initial_state', [0.0, NAN, 0.0, 0.0]),
    ('plant', 'initial_state', [0.0, 0.1]),
    ('plant', 'fall_policy', 'explode'),
    ('plant', 'watchdog_timeout', 0.0),
    ('plant', 'lockstep_timeout', -1.0),
    ('plant', 'track_limit', NAN),
]
READ_ONLY = [('controller', 'model', 'double'), ('controller', 'control_rate', 50.0),
             ('estimator', 'measured', ['cart_position']), ('estimator', 'filter', 'ekf'),
             ('plant', 'seed', 7), ('plant', 'physics_rate', 800.0),
             ('plant', 'link_masses', [2.0]), ('plant', 'time_mode', 'realtime')]


class Params:
    """One ready parameter client per node of the run."""

    def __init__(self, run):
        self.run = run
        self.clients = {n: run.probe.parameters(f'{run.ns}/{n}')
                        for n in ('plant', 'estimator', 'controller')}

    def set(self, node, params, atomically=False):
        client = self.clients[node]
        if atomically:
            return [self.run.probe.call(client.set_parameters_atomically(params)).result]
        return self.run.probe.call(client.set_parameters(params)).results

    def get(self, node, names):
        response = self.run.probe.call(self.clients[node].get_parameters(list(names)))
        return {n: Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, response.values)}


# the controller section of single_full_state.yaml: every test starts from it
BASELINE = {'controller': [('integral', 'lqi'), ('Q', [1.0, 10.0, 10.0, 100.0]), ('R', [1.0]),
                           ('Qi', 10.0), ('setpoint', 0.0), ('force_limit', 0.0)],
            'plant': [('force_limit', 0.0)],
            'estimator': [('Vd', [1e-4] * 4), ('Vn', [1e-6] * 4)]}


def expected_gains(params):
    """K, k_z, K_I written out here: control.dlqr on the ZOH model (block expm), not ``build``.

    LQI augments z⁺ = z + T·x₀ and weights it by Qi; seed and none use the plain LQR gain
    (seed with the K_I given).
    """
    names = ['Q', 'R', 'Qi', 'integral', 'K_I', 'control_rate', 'cart_mass', 'link_masses',
             'link_lengths', 'link_com', 'link_inertias', 'cart_friction', 'model']
    v = params.get('controller', names)
    A, B = model_from_params(v).linearize()
    n, period = A.shape[0], 1.0 / v['control_rate']
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * period)
    Ad, Bd = M[:n, :n], M[:n, n:]
    Q = np.diag(v['Q']) if len(v['Q']) == n else np.reshape(v['Q'], (n, n))
    R = np.atleast_2d(v['R'])
    if v['integral'] == 'lqi':
        Aa = np.block([[Ad, np.zeros((n, 1))], [period * np.eye(1, n), np.ones((1, 1))]])
        Ba = np.vstack([Bd, np.zeros((1, 1))])
        Ka, _, _ = control.dlqr(Aa, Ba, scipy.linalg.block_diag(Q, v['Qi']), R)
        return SimpleNamespace(K=Ka[0, :n], k_z=float(Ka[0, n]), K_I=np.zeros(n),
                               integral='lqi')
    K, _, _ = control.dlqr(Ad, Bd, Q, R)
    K_I = np.asarray(v['K_I'], dtype=float) if v['integral'] == 'seed' else np.zeros(n)
    return SimpleNamespace(K=np.ravel(K), k_z=0.0, K_I=K_I, integral=v['integral'])


def _floats(text):
    return np.array([float(v) for v in text.split()])


def settle(run, window=100, timeout=90.0):
    """Spin until the last ``window`` true states (1 s at 100 Hz) are quiet at the upright."""
    def quiet():
        x = run.x()[-window:]
        return (len(x) == window and np.abs(x[:, 2]).max() < 5e-3
                and np.abs(x[:, 1]).max() < 0.02 and np.abs(x[:, 3]).max() < 0.02)
    assert run.spin_until(quiet, timeout), ('the loop did not settle', run.states[-1])


def restore(run, params):
    """Set the baseline parameters this module's tests start from, then let the loop settle."""
    for node, values in BASELINE.items():
        results = params.set(node, [Parameter(k, value=v) for k, v in values])
        assert all(r.successful for r in results), (node, results)
    settle(run)


@pytest.fixture(scope='module')
def loop(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('params')
    run = LoopRun([CONFIG / 'single_full_state.yaml', lockstep_layer(tmp)], tmp, 'lockstep')
    run.wait_started()
    settle(run)
    yield run, Params(run)
    codes = run.stop(signal.SIGINT)
    assert_clean_exit(codes)  # (e) SIGINT in lockstep


def test_invalid_and_read_only_changes_are_refused_and_change_nothing(loop):
    run, params = loop
    restore(run, params)
    changes = {}
    for node in ('plant', 'estimator', 'controller'):   # reports sent after the restore
        entry = run.wait_diag(node, lambda *e: True, 10.0)
        assert entry, node
        changes[node] = float(entry[2]['config_changes'])
    steps = run.value('plant', 'step')
    for node, name, value in INVALID + READ_ONLY:
        before = params.get(node, [name])[name]
        (result,) = params.set(node, [Parameter(name, value=value)])
        assert not result.successful, (node, name, value)
        if (node, name, value) in READ_ONLY:
            assert result.reason == f'Trying to set a read-only parameter: {name}.', result
        else:
            assert result.reason.startswith((f'{name}: ', f'{name}[')), (name, result.reason)
        after = params.get(node, [name])[name]
        assert plain(after, False) == plain(before, False), (node, name, before, after)
    # a wrongly typed value is refused by rclpy before any callback
    (result,) = params.set('controller', [Parameter('Q', value='big')])
    assert not result.successful and 'Wrong parameter type' in result.reason, result
    # a refusal that comes from the design names the parameter that was changed
    (ok,) = params.set('controller', [Parameter('K_I', value=[10.0, 10.0, 10.0, 10.0])])
    assert ok.successful, ok.reason  # unused while integral is lqi
    (result,) = params.set('controller', [Parameter('integral', value='seed')])
    assert not result.successful, result
    assert result.reason.startswith('integral: K_I: the designed closed loop is unstable'), \
        result.reason
    assert params.get('controller', ['integral'])['integral'] == 'lqi'
    # no swap anywhere, and the loop went on stepping
    t = run.states[-1][-1]
    for node in ('plant', 'estimator', 'controller'):
        entry = run.wait_diag(node, lambda *e: True, 5.0, after=t)
        expected = changes[node] + (1 if node == 'controller' else 0)  # the K_I change
        assert float(entry[2]['config_changes']) == expected, (node, entry)
    assert run.value('plant', 'step') > steps
    assert run.diag['plant'][1] == 'running'


def _wait_gain(run, design, after):
    """Wait for controller diagnostics that carry exactly the designed gains."""
    def match(level, message, values):
        return (np.allclose(_floats(values['K']), design.K, rtol=1e-5)
                and math.isclose(float(values['k_z']), design.k_z, rel_tol=1e-5, abs_tol=1e-9)
                and np.allclose(_floats(values['K_I']), design.K_I, rtol=1e-5)
                and values['integral'] == design.integral)
    return run.wait_diag('controller', match, 20.0, after=after)


@pytest.mark.parametrize('changes', [
    [('Q', [10.0, 100.0, 10.0, 100.0])],
    [('R', [0.1])],
    [('Qi', 50.0)],
    [('integral', 'none')],
    [('K_I', [-0.2, -0.2, -0.2, -0.2]), ('integral', 'seed')],
    [('integral', 'lqi'), ('Q', [1.0, 10.0, 10.0, 100.0]), ('R', [1.0]), ('Qi', 10.0)],
], ids=['Q', 'R', 'Qi', 'integral_none', 'K_I_seed', 'back'])
def test_valid_controller_change_redesigns(loop, changes):
    run, params = loop
    restore(run, params)
    t = run.states[-1][-1]
    for name, value in changes:
        (result,) = params.set('controller', [Parameter(name, value=value)])
        assert result.successful, (name, result.reason)
        assert plain(params.get('controller', [name])[name]) == plain(value)
    design = expected_gains(params)
    assert _wait_gain(run, design, t), (changes, design, run.diag['controller'])
    assert np.abs(run.x(t)[:, 2]).max() < 0.05  # still balancing


def test_setpoint_and_force_limits_take_effect_at_one_step(loop):
    run, params = loop
    restore(run, params)
    t = run.states[-1][-1]
    n0 = float(run.wait_diag('controller', lambda *e: True, 5.0)[2]['config_changes'])
    k0 = len(run.forces)
    (result,) = params.set('plant', [Parameter('force_limit', value=1.0)])
    assert result.successful, result.reason
    results = params.set('controller', [Parameter('setpoint', value=0.15),
                                        Parameter('force_limit', value=1.2)], atomically=True)
    assert [r.successful for r in results] == [True], results
    # the cart moves to the new setpoint under both limits
    assert run.spin_until(lambda: abs(run.states[-1][1] - 0.15) < 0.02 and
                          abs(run.states[-1][3]) < 0.01, 30.0), run.states[-1]
    entry = run.wait_diag('controller', lambda *e: True, 5.0)
    assert float(entry[2]['config_changes']) == n0 + 1  # both values in one swap
    assert float(entry[2]['setpoint']) == 0.15 and float(entry[2]['force_limit']) == 1.2
    assert float(entry[2]['saturated']) > 0
    u = np.array([f[1] for f in run.forces[k0:]])
    assert np.abs(u).max() == 1.2, 'the controller limit was not reached or exceeded'
    effort = run.x(t)[:, 5]
    assert np.abs(effort).max() == 1.0, 'the plant limit was not applied'
    assert float(run.wait_diag('plant', lambda *e: True, 5.0)[2]['saturation_share']) > 0
    for node, name, value in (('controller', 'setpoint', 0.0),
                              ('controller', 'force_limit', 0.0),
                              ('plant', 'force_limit', 0.0)):
        (result,) = params.set(node, [Parameter(name, value=value)])
        assert result.successful, result.reason


def test_estimator_noise_change_retunes_the_filter(loop):
    run, params = loop
    restore(run, params)
    entry = run.wait_diag('estimator', lambda *e: True, 5.0)
    n0, trace0 = float(entry[2]['config_changes']), float(entry[2]['trace_P'])
    (result,) = params.set('estimator', [Parameter('Vn', value=[1e-2] * 4)])
    assert result.successful, result.reason
    entry = run.wait_diag('estimator', lambda lv, m, v: float(v['config_changes']) == n0 + 1,
                          10.0)
    assert entry, 'the new Vn was not swapped in'
    grown = run.wait_diag('estimator', lambda lv, m, v: float(v['trace_P']) > 100 * trace0,
                          10.0)
    assert grown, (trace0, run.diag['estimator'])  # P grows towards the new noise level
    results = params.set('estimator', [Parameter('Vn', value=[1e-6] * 4),
                                       Parameter('Vd', value=[1e-3] * 4)])
    assert all(r.successful for r in results), results
    assert run.wait_diag('estimator', lambda lv, m, v: float(v['config_changes']) >= n0 + 2,
                         10.0)
    assert params.get('estimator', ['Vd'])['Vd'].tolist() == [1e-3] * 4
