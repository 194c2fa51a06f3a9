"""Delay-aware design through the nodes (lockstep): gains, margins in /diagnostics, live Vd/Vn.

The expected gains come from an augmented model built here by hand (past inputs as states,
Åström & Wittenmark §2.3) and ``control.dlqr``, not from :mod:`invpend_ros.design.delay`.
"""

import math

import control
from invpend_ros.analysis import monte_carlo as cs
from invpend_ros.assembly import design_margins as dm
from invpend_ros.params import files as paramfile
from invpend_ros.analysis.monte_carlo import truth_from_params
from invpend_ros.params.settings import controller_from_params
from invpend_ros.params.settings import model_from_params
from invpend_ros.assembly.designed_loop import build_belief, build_controller
from invpend_ros.params.schema import for_node
from invpend_ros.params.files import loop_params
import numpy as np
import pytest
from rclpy.parameter import Parameter

from support.loops import assert_clean_exit, LoopRun
from support.nodes import CONFIG, lockstep_layer

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _layer(tmp_path, shared):
    path = tmp_path / 'shared.yaml'
    body = ''.join(f'    {k}: {v}\n' for k, v in shared.items())
    path.write_text(f'/**:\n  ros__parameters:\n{body}')
    return path


def expected_gains(config, d):
    """LQI on [x; u[k-1..k-d]; z] from c2d and a hand-built shift register, dlqr."""
    values = {**loop_params(str(CONFIG / config))['controller'], 'time_mode': 'lockstep'}
    model = model_from_params(values)
    s = controller_from_params(model, values)
    A, B = model.linearize()
    T = 1.0 / values['control_rate']
    sysd = control.c2d(control.ss(A, B, np.eye(A.shape[0]), 0), T, 'zoh')
    Phi, G = np.asarray(sysd.A), np.asarray(sysd.B)
    n = A.shape[0]
    N = n + d + 1
    Aa, Ba = np.zeros((N, N)), np.zeros((N, 1))
    Aa[:n, :n] = Phi
    Aa[:n, n + d - 1:n + d] = G            # x⁺ = Φx + Γ u[k−d]
    Ba[n, 0] = 1.0                          # u[k−1]⁺ = u[k]
    for j in range(1, d):
        Aa[n + j, n + j - 1] = 1.0          # u[k−j−1]⁺ = u[k−j]
    Aa[N - 1, 0], Aa[N - 1, N - 1] = T, 1.0  # z⁺ = z + T x_cart
    Qa = np.zeros((N, N))
    Qa[:n, :n], Qa[N - 1, N - 1] = s.Q, s.Qi
    K, _, _ = control.dlqr(Aa, Ba, Qa, s.R)
    K = np.asarray(K)[0]
    return K[:n], K[n:n + d], K[N - 1]


def _from_estimator(_level, _message, values):
    return values['margins_noise'] == dm.FROM_ESTIMATOR


def _floats(text):
    return np.array([float(v) for v in text.split()]) if text.strip() else np.zeros(0)


@pytest.mark.parametrize('config, periods', [('single_full_state.yaml', 2),
                                             ('double.yaml', 1)])
def test_a_known_delay_is_designed_for_by_the_nodes(tmp_path, start_loop, config, periods):
    """/** actuation_delay = d periods: K, K_u, k_z = the hand-built augmented dlqr."""
    delay = 0.01 * periods
    shared = _layer(tmp_path, {'actuation_delay': delay})
    params = [CONFIG / config, lockstep_layer(tmp_path), shared]
    run = start_loop(params, 'lockstep')
    run.wait_started()
    entry = run.wait_diag('controller', _from_estimator, timeout=30.0, after=0.0)
    codes = run.stop()
    assert_clean_exit(codes)
    assert entry is not None, 'no margins from the estimator in the controller diagnostics'
    v = entry[2]
    K, K_u, k_z = expected_gains(config, periods)
    assert np.allclose(_floats(v['K']), K, rtol=1e-5)
    assert np.allclose(_floats(v['K_u']), K_u, rtol=1e-5) and K_u.size == periods
    assert math.isclose(float(v['k_z']), k_z, rel_tol=1e-5)
    assert math.isclose(float(v['design_delay_s']), delay)
    dmargin, ms = float(v['delay_margin_s']), float(v['sensitivity_peak'])
    assert 0 < dmargin < math.inf and 1 <= ms < math.inf
    assert float(v['gain_margin_lower']) < 1 < float(v['gain_margin_upper'])
    assert 'margins (design delay' in codes['loop' if 'loop' in codes else 'controller'][1]


def _peak_is(want):
    def match(_level, _message, values):
        return math.isclose(float(values['sensitivity_peak']), want, rel_tol=1e-5)
    return match


def test_live_estimator_noise_updates_the_controller_margins(tmp_path, start_loop):
    """A live Vd change on the estimator, then a live Q: the controller's Ms follows both."""
    params = [CONFIG / 'single.yaml', lockstep_layer(tmp_path)]
    run = start_loop(params, 'lockstep')
    new_vd = [1e-4, 1e-2, 1e-4, 1e-2]
    run.wait_started()
    first = run.wait_diag('controller', _from_estimator, timeout=30.0, after=0.0)
    (res,) = run.probe.set(f'{run.ns}/estimator', [Parameter('Vd', value=new_vd)])
    assert res.successful, res.reason
    values = {**{p.name: p.default for p in for_node('controller')},
              **loop_params(str(CONFIG / 'single.yaml'))['controller'],
              'time_mode': 'lockstep'}
    est = loop_params(str(CONFIG / 'single.yaml'))['estimator']
    want = dm.design_margins(values, build_controller(values).design,
                             {'Vd': new_vd, 'Vn': est['Vn']}).robustness.sensitivity_peak
    later = run.wait_diag('controller', _peak_is(want), timeout=20.0)
    new_q = [10.0, 100.0, 10.0, 100.0]
    (res,) = run.probe.set(f'{run.ns}/controller', [Parameter('Q', value=new_q)])
    assert res.successful, res.reason
    values['Q'] = new_q
    want_q = dm.design_margins(values, build_controller(values).design,
                               {'Vd': new_vd, 'Vn': est['Vn']}).robustness.sensitivity_peak
    redesigned = run.wait_diag('controller', _peak_is(want_q), timeout=20.0)
    codes = run.stop()
    assert_clean_exit(codes)
    assert first is not None and later is not None and redesigned is not None
    assert not math.isclose(want, want_q, rel_tol=1e-3)
    assert not math.isclose(float(first[2]['sensitivity_peak']), want, rel_tol=1e-3)
    assert first[0] == 1 and 'Ms ' in first[1]      # single.yaml: WARN, Ms ≈ 150 > 6


@pytest.fixture(scope='module', params=[('single_full_state.yaml', 2), ('double.yaml', 1)],
                ids=['single_full_state-2T', 'double-1T'])
def known_delay_run(request, tmp_path_factory):
    """10 s through the nodes with /** actuation_delay = d periods (plant, estimator, controller).

    Returns (config, layers, states, forces, exit codes); ``states`` rows are LoopRun's
    (stamp s, x, θ…, ẋ, θ̇…, effort, wall), ``forces`` rows (stamp s, u, wall).
    """
    config, periods = request.param
    tmp_path = tmp_path_factory.mktemp(config.split('.')[0])
    params = [CONFIG / config, lockstep_layer(tmp_path),
              _layer(tmp_path, {'actuation_delay': 0.01 * periods})]
    with LoopRun(params, tmp_path, 'lockstep') as run:
        run.wait_started()
        assert run.spin_until(lambda: run.x()[-1, 0] >= 10.0, 120.0)
        x, u = run.x(), np.array(run.forces)
        codes = run.stop()
    return config, params, x, u, codes


def test_known_delay_balances_through_the_nodes(known_delay_run):
    """The poles stay up and settle: |θ| < 0.5 rad throughout, < 0.02 rad from 9 s on."""
    config, _, x, _, codes = known_delay_run
    assert_clean_exit(codes)
    n_links = 1 if config.startswith('single') else 2
    angles = x[:, 2:2 + n_links]          # column 1 is the cart position
    assert np.all(np.abs(angles) < 0.5) and np.abs(angles[x[:, 0] >= 9.0]).max() < 0.02


def test_known_delay_through_the_nodes_equals_the_batch(known_delay_run):
    """Nodes = analysis.monte_carlo on the same layers (delay-aware filter and gain): |Δ| < 1e-9.

    True states and forces matched by stamp over the whole 10 s; the batch reads the same
    parameter files with :mod:`invpend_ros.params.files`, not through ROS.
    """
    _, params, x, u, codes = known_delay_run
    assert_clean_exit(codes)
    docs = [paramfile.load(p) for p in params]
    est, ctl, plant = (paramfile.node_params(docs, n)
                       for n in ('estimator', 'controller', 'plant'))
    k = np.round(x[:, 0] / 0.01).astype(int)
    assert len(k) > 0.5 * (k[-1] + 1), 'too many steps lost by the probe'
    steps = int(k[-1])
    batch = cs.simulate(build_belief(est, ctl, steps), [truth_from_params(plant, {})], steps)
    n = batch.x.shape[2]
    assert np.abs(x[:, 1:1 + n] - batch.x[k, 0]).max() < 1e-9
    ku = np.round(u[:, 0] / 0.01).astype(int)
    sent = ku < steps
    assert sent.sum() > 0.5 * steps
    assert np.abs(u[sent, 1] - batch.u[ku[sent], 0]).max() < 1e-9


def test_unknown_delay_fails_single_through_the_nodes(tmp_path, start_loop):
    """Plant-only actuation_delay 2T on single.yaml (delay margin 7.8 ms): it falls."""
    plant = tmp_path / 'plant.yaml'
    plant.write_text('/**/plant:\n  ros__parameters:\n    actuation_delay: 0.02\n')
    run = start_loop([CONFIG / 'single.yaml', lockstep_layer(tmp_path), plant], 'lockstep')
    run.wait_started()

    def done():
        failure = run.value('plant', 'failure', str)
        return run.x()[-1, 0] >= 10.0 or failure not in (None, '', 'none')
    run.spin_until(done, 120.0)
    x = run.x()
    codes = run.stop()
    assert_clean_exit(codes)
    assert np.abs(x[:, 2]).max() > 0.5, 'single.yaml stayed up with 2T of unknown delay'   # θ1
