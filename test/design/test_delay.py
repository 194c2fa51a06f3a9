"""Input delay: the sampled model against fine-step simulation, the delay-aware filter and LQR."""

import numpy as np
import pytest
import scipy.linalg

from invpend_ros.params.settings import controller_from_params, estimator_from_params
from invpend_ros.params.checks import ConfigError
from invpend_ros.design.delay import delayed_zoh, design_delay, mode_delay, split_delay
from invpend_ros.design.lqr import design_controller, discretize
from invpend_ros.estimation.filters import KalmanEstimator, make_estimator
from invpend_ros.laws.feedback import Controller
from invpend_ros.physics.model import default_double, default_single

T = 0.01


def _ab(model=None):
    A, B = (model or default_single()).linearize()
    return A, B.reshape(-1, 1)


def _fine_simulation(A, B, u, delay, h):
    """x[k] of ẋ = Ax + B u(t − τ), u the ZOH of the sequence u, RK4 with step h."""
    steps = int(round(T / h))
    shift = int(round(delay / h))
    x = np.zeros(A.shape[0])
    out = [x]
    for i in range(len(u) * steps):
        j = (i - shift) // steps                      # sample whose force acts on step i
        f = float(u[j]) if 0 <= j < len(u) else 0.0
        k1 = A @ x + B[:, 0] * f
        k2 = A @ (x + 0.5 * h * k1) + B[:, 0] * f
        k3 = A @ (x + 0.5 * h * k2) + B[:, 0] * f
        k4 = A @ (x + h * k3) + B[:, 0] * f
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (i + 1) % steps == 0:
            out.append(x)
    return np.array(out)


def _augmented_simulation(dm, u):
    Aa, Ba = dm.augmented()
    xi = np.zeros(Aa.shape[0])
    out = [xi[:dm.Phi.shape[0]]]
    for uk in u:
        xi = Aa @ xi + Ba[:, 0] * uk
        out.append(xi[:dm.Phi.shape[0]])
    return np.array(out)


def test_zero_delay_is_the_plain_zoh_model():
    A, B = _ab()
    dm = delayed_zoh(A, B, T, 0.0)
    Ad, Bd = discretize(A, B, T)
    Aa, Ba = dm.augmented()
    np.testing.assert_array_equal(Aa, Ad)
    np.testing.assert_array_equal(Ba, Bd)
    assert dm.n_past == 0
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, 5))]]) * T)   # independent ZOH
    np.testing.assert_allclose(Aa, E[:4, :4], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Ba, E[:4, 4:], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("delay", [0.0037, 0.01, 0.0137, 0.03])
def test_delayed_model_matches_fine_step_integration(delay):
    A, B = _ab()
    u = np.random.default_rng(1).normal(size=40)
    fine = _fine_simulation(A, B, u, delay, h=T / 1000)
    sampled = _augmented_simulation(delayed_zoh(A, B, T, delay), u)
    np.testing.assert_allclose(sampled, fine, rtol=1e-9, atol=1e-10)
    undelayed = _augmented_simulation(delayed_zoh(A, B, T, 0.0), u)
    assert np.abs(undelayed - fine).max() > 1e-3 * np.abs(fine).max()   # the test can fail


def test_split_and_design_delay():
    assert split_delay(0.03, T) == (3, 0.0)           # 0.03/0.01 = 2.9999999999999996
    d, frac = split_delay(0.0137, T)
    assert d == 1 and frac == pytest.approx(0.0037, abs=1e-15)
    assert design_delay(0.0, "realtime", "next_tick", T) == T
    assert design_delay(0.004, "realtime", "next_tick", T) == pytest.approx(0.014)
    assert design_delay(0.004, "realtime", "on_arrival", T) == 0.004
    assert design_delay(0.004, "lockstep", "next_tick", T) == 0.004
    for args, name in [((-1.0, "lockstep", "on_arrival", T), "actuation_delay"),
                       ((0.0, "sim", "on_arrival", T), "time_mode"),
                       ((0.0, "realtime", "later", T), "actuation")]:
        with pytest.raises(ConfigError, match=f"^{name}:"):
            design_delay(*args)


def test_continuous_design_refuses_a_delay():
    model = default_single()
    s = controller_from_params(model, {"design": "continuous"})
    with pytest.raises(ConfigError, match="^design:"):
        design_controller(model, s, T, delay=T)


@pytest.mark.parametrize("delay", [0.01, 0.0137])
@pytest.mark.parametrize("filter_", ["kf", "ekf"])
def test_filter_predicts_with_the_forces_in_effect(delay, filter_):
    """Noise-free delayed plant from a known start: the delay-aware filter stays on it."""
    model = default_single()
    A, B = _ab(model)
    settings = estimator_from_params(model, {"measured": ["cart_position"], "filter": filter_})
    u = 0.05 * np.random.default_rng(2).normal(size=60)
    truth = _fine_simulation(A, B, u, delay, h=T / 100)
    errors = {}
    for d in (delay, 0.0):
        kf = make_estimator(model, settings, T, substeps=4, delay=d)
        kf.reset(truth[0][:1])
        for k in range(1, len(truth)):
            kf.step(truth[k][:1], u[k - 1])
        errors[d] = np.abs(kf.x - truth[-1]).max()
    # the EKF integrates the nonlinear model: it agrees with the linear truth to ~1e-6 here
    assert errors[delay] < (1e-9 if filter_ == "kf" else 1e-5)
    assert errors[0.0] > 100 * max(errors[delay], 1e-9)


def test_delay_zero_filter_unchanged():
    model = default_double()
    s = estimator_from_params(model, {"measured": ["cart_position", "pole1_angle"]})
    a, b = KalmanEstimator(model, s, T), KalmanEstimator(model, s, T, delay=0.0)
    y = np.random.default_rng(3).normal(size=(20, 2))
    for k in range(20):
        np.testing.assert_array_equal(a.step(y[k], 0.1 * k), b.step(y[k], 0.1 * k))


def _lqr_cost(Aa, Ba, Ka, Q_a, X0):
    """Σ ξᵀ Q ξ + uᵀ R u from ξ₀ ~ (0, X0) under u = −Ka ξ (discrete Lyapunov, R = 1)."""
    Acl = Aa - Ba @ Ka
    if np.abs(np.linalg.eigvals(Acl)).max() >= 1:
        return np.inf
    P = scipy.linalg.solve_discrete_lyapunov(Acl.T, Q_a + Ka.T @ Ka)
    return float(np.trace(P @ X0))


def test_delay_known_design_beats_delay_unknown_for_one_period():
    """Same plant with one period of input delay: LQR designed for it vs designed without."""
    model = default_single()
    A, B = _ab(model)
    s = controller_from_params(model, {"integral": "none"})
    known = design_controller(model, s, T, delay=T)
    unknown = design_controller(model, s, T)
    Aa, Ba = delayed_zoh(A, B, T, T).augmented()      # plant state [x; u[k−1]]
    Q_a = scipy.linalg.block_diag(s.Q, 0.0)
    X0 = scipy.linalg.block_diag(np.eye(4), 0.0)
    K_known = np.hstack([known.K, known.K_u.reshape(1, -1)])
    K_unknown = np.hstack([unknown.K, np.zeros((1, 1))])
    J_known, J_unknown = (_lqr_cost(Aa, Ba, K, Q_a, X0) for K in (K_known, K_unknown))
    # optimal on the augmented model, so never worse; for this slow loop 0.13 % better
    assert J_known < (1 - 1e-3) * J_unknown
    rho_known = np.abs(np.linalg.eigvals(Aa - Ba @ K_known)).max()
    np.testing.assert_allclose(np.sort(np.abs(known.eigenvalues)),
                               np.sort(np.abs(np.linalg.eigvals(Aa - Ba @ K_known))),
                               rtol=1e-9)
    assert rho_known < np.abs(np.linalg.eigvals(Aa - Ba @ K_unknown)).max()


def test_runtime_controller_applies_the_past_input_gain():
    model = default_single()
    d = design_controller(model, controller_from_params(model, {"integral": "lqi"}), T,
                          delay=0.015)
    assert d.K_u.shape == (2,)
    ctl = Controller(d)
    x = np.array([0.1, 0.05, 0.0, 0.0])
    u0 = ctl.step(x)
    u1 = ctl.step(x)
    z1 = T * 0.1
    expected = -(d.K[0] @ x) - d.k_z * z1 - d.K_u @ np.array([u0, 0.0])
    assert u1 == pytest.approx(expected, rel=1e-12)
    ctl.reset()
    assert ctl.u_past.tolist() == [0.0, 0.0]


@pytest.mark.parametrize("model", [default_single(), default_double()])
@pytest.mark.parametrize("integral", ["none", "seed", "lqi"])
def test_delayed_designs_are_stable_and_report_their_closed_loop(model, integral):
    """Eigenvalues = those of [x; u[k−1..k−N]; integrator] under the law, built here."""
    delay = 0.0237
    d = design_controller(model, controller_from_params(model, {"integral": integral}), T,
                          delay)
    assert d.stable and d.K_u.shape == (3,)
    A, B = _ab(model)
    Aa, Ba = delayed_zoh(A, B, T, delay).augmented()
    n, na = A.shape[0], Aa.shape[0]
    K = np.hstack([d.K, d.K_u.reshape(1, -1)])
    sel = np.eye(n, na)
    if integral == "lqi":
        Acl = np.block([[Aa - Ba @ K, -Ba * d.k_z], [T * sel[:1], np.ones((1, 1))]])
    elif integral == "seed":
        Acl = np.block([[Aa - Ba @ K, -Ba @ d.K_I.reshape(1, n)], [T * sel, np.eye(n)]])
    else:
        Acl = Aa - Ba @ K
    np.testing.assert_allclose(np.sort(np.abs(d.eigenvalues)),
                               np.sort(np.abs(np.linalg.eigvals(Acl))), atol=1e-8)


def test_mode_delay():
    """Lockstep none; realtime next_tick one period; on_arrival none (+ the latency)."""
    assert mode_delay("lockstep", "next_tick", 0.01) == 0.0
    assert mode_delay("realtime", "next_tick", 0.01) == 0.01
    assert mode_delay("realtime", "on_arrival", 0.01) == 0.0
    with pytest.raises(ConfigError, match="actuation"):
        mode_delay("realtime", "later", 0.01)
