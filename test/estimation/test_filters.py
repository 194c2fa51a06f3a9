"""Kalman filter, EKF and the seed's continuous gain: consistency, equivalence, closed loop."""

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from scipy.stats import chi2

from invpend_ros.params.settings import controller_from_params, estimator_from_params
from invpend_ros.design.lqr import design_controller
from invpend_ros.estimation.filters import ExtendedKalmanEstimator, KalmanEstimator, make_estimator
from invpend_ros.design.kalman import continuous_gain, discrete_process_noise, steady_state_gain
from invpend_ros.laws.feedback import Controller
from invpend_ros.physics.integrate import zoh_step
from invpend_ros.physics.model import default_double, default_single

T = 0.01


def settings(model, measured=("cart_position",), Vd=1e-3, Vn=1e-4, filt="kf"):
    return estimator_from_params(model, {"measured": list(measured), "Vd": [Vd] * model.n_x,
                                         "Vn": [Vn] * len(measured), "filter": filt})


def test_van_loan_against_quadrature():
    A, _ = default_single().linearize()
    Vd = np.diag([1e-3, 2e-3, 3e-3, 4e-3])
    Qd = discrete_process_noise(A, Vd, 0.05)
    ref, _ = scipy.integrate.quad_vec(
        lambda t: scipy.linalg.expm(A * t) @ Vd @ scipy.linalg.expm(A.T * t), 0, 0.05)
    np.testing.assert_allclose(Qd, ref, rtol=1e-8, atol=1e-14)


def test_seed_continuous_gain_is_lqe():
    model = default_single()
    A, _ = model.linearize()
    C = np.array([[1.0, 0, 0, 0]])
    Vd, Vn = 0.1 * np.eye(4), np.array([[1.0]])
    Kf = continuous_gain(A, C, Vd, Vn)               # seed eq 24: lqr(A', C', Vd, Vn)'
    L, _, _ = control.lqe(A, np.eye(4), C, Vd, Vn)
    np.testing.assert_allclose(Kf, L, rtol=1e-8)
    assert np.linalg.eigvals(A - Kf @ C).real.max() < 0


def test_discrete_gain_over_period_tends_to_continuous_gain():
    """Sampling at T with per-sample variance Vn ≡ continuous intensity Vn·T: L_d / T → Kf."""
    model = default_single()
    A, B = model.linearize()
    C = np.array([[1.0, 0, 0, 0]])
    Vd, Vn_c = 0.1 * np.eye(4), np.array([[1e-2]])
    Kf = continuous_gain(A, C, Vd, Vn_c)
    errors = []
    for period in (0.01, 0.001, 0.0001):
        Ad = scipy.linalg.expm(A * period)
        Ld, _ = steady_state_gain(Ad, C, discrete_process_noise(A, Vd, period), Vn_c / period)
        errors.append(np.abs(Ld / period - Kf).max() / np.abs(Kf).max())
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-2


def test_wrapper_equals_textbook_equations():
    """The filterpy-backed estimator against the Kalman equations written out in numpy."""
    model = default_double()
    s = settings(model, ("cart_position", "pole1_angle", "pole2_angle"))
    kf = KalmanEstimator(model, s, T)
    rng = np.random.default_rng(0)
    y0 = rng.normal(scale=0.01, size=3)
    kf.step(y0, 0.0)
    x, P = kf.x.copy(), kf.P.copy()
    C, R = s.C, s.Vn
    for k in range(200):
        y, u = rng.normal(scale=0.01, size=3), rng.normal()
        x = kf.Ad @ x + kf.Bd * u
        P = kf.Ad @ P @ kf.Ad.T + kf.Qd
        S = C @ P @ C.T + R
        K = P @ C.T @ np.linalg.inv(S)
        nis = (y - C @ x) @ np.linalg.solve(S, y - C @ x)
        x = x + K @ (y - C @ x)
        P = (np.eye(6) - K @ C) @ P @ (np.eye(6) - K @ C).T + K @ R @ K.T
        np.testing.assert_allclose(kf.step(y, u), x, rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(kf.P, P, rtol=1e-9, atol=1e-15)
        assert kf.nis == pytest.approx(nis, rel=1e-7)


def test_wrongly_shaped_settings_rejected():
    model = default_single()
    kf = KalmanEstimator(model, settings(model), T)
    with pytest.raises(ValueError, match="do not fit a 4-state model"):
        kf.retune(settings(default_double()))


def test_filter_converges_to_steady_state_gain():
    model = default_single()
    s = settings(model)
    kf = KalmanEstimator(model, s, T)
    for _ in range(3000):
        kf.step(np.zeros(1), 0.0)
    _, P_prior = steady_state_gain(kf.Ad, s.C, kf.Qd, s.Vn)
    kf.predict(0.0)
    np.testing.assert_allclose(kf.P, P_prior, rtol=1e-6)


def nees_sum_variance(Ad, C, Qd, Vn, P0, steps):
    """Var(Σₖ NEESₖ) of one run of a consistent filter, from the Riccati recursion written here.

    The posterior errors follow eₖ = Φₖ eₖ₋₁ + (noise after k−1), Φₖ = (I − LₖC)A_d, so
    Cov(eₖ, eⱼ) = Φₖ…Φⱼ₊₁ Pⱼ = Φₖⱼ Pⱼ (k > j).  For zero-mean Gaussian vectors
    Cov(aᵀAa, bᵀBb) = 2 tr(A Σab B Σba), hence Var(NEESₖ) = 2n and
    Cov(NEESⱼ, NEESₖ) = 2 tr(Φₖⱼᵀ Pₖ⁻¹ Φₖⱼ Pⱼ).
    """
    n = Ad.shape[0]
    P, Ps, Phis = P0, [], []
    for k in range(steps):
        if k:
            P = Ad @ P @ Ad.T + Qd
        L = P @ C.T @ np.linalg.inv(C @ P @ C.T + Vn)
        M = np.eye(n) - L @ C
        P = M @ P @ M.T + L @ Vn @ L.T
        Ps.append(P)
        Phis.append(M @ Ad)
    Pinv = [np.linalg.inv(p) for p in Ps]
    var = 2.0 * n * steps
    for j in range(steps):
        Phi = np.eye(n)
        for k in range(j + 1, steps):
            Phi = Phis[k] @ Phi
            var += 4.0 * np.trace(Phi.T @ Pinv[k] @ Phi @ Ps[j])
    return var


def test_nees_within_chi2_bounds_over_noisy_runs():
    """Linear ZOH plant with the filter's own noise model: the error matches P (NEES ~ χ²_n).

    R = 100 independent runs of S = 300 steps (n = 4 states, m = 1 measurement); the inverted
    plant is open-loop unstable, so the loop is closed by LQR on the estimate.  Bounds, all at
    α = 1e-3 (two-sided) under the hypothesis that the filter is consistent:

    - each step: the run average of NEESₖ is χ²(nR)/R (runs independent); 99 % interval, met
      by at least 95 % of the steps;
    - NIS: the innovations of a consistent filter are white, so the R·S values NISₖ are iid
      χ²(m) and their sum is χ²(m·R·S) = χ²(30 000): ANIS within about ±2.7 % of m;
    - ANEES over all R·S samples: they are *not* independent in time (ρ(Φ) ≈ 0.99, so errors
      stay correlated for ~100 steps), so χ²(n·R·S) would be far too tight.  The variance of a
      run's sum is computed exactly (:func:`nees_sum_variance`, ≈ 51× the iid 2nS), and the sum
      over the R iid runs is matched by a scaled χ²(ν) with the same mean nRS and variance
      (ν = 2(nRS)²/(R·Var) ≈ 2 360 ≪ n·R·S = 120 000): ANEES within about ±9.6 % of n.
    """
    model = default_single()
    K = design_controller(model, controller_from_params(model, {}), T).K[0]
    s = settings(model, Vd=1e-3, Vn=1e-4)
    rng = np.random.default_rng(7)
    runs, steps, n, m, alpha = 100, 300, 4, 1, 1e-3
    nees = np.empty((runs, steps))
    nis = np.empty((runs, steps))
    P0 = KalmanEstimator(model, s, T, unmeasured_variance=1e-3).P.copy()
    for r in range(runs):
        kf = KalmanEstimator(model, s, T, unmeasured_variance=1e-3)
        Lq = np.linalg.cholesky(kf.Qd)
        x = rng.multivariate_normal(np.zeros(4), kf.P)
        kf.initialised = True
        u = 0.0
        for k in range(steps):
            if k:
                kf.predict(u)
            kf.update(s.C @ x + rng.normal(scale=1e-2, size=1))
            e = x - kf.x
            nees[r, k] = e @ np.linalg.solve(kf.P, e)
            nis[r, k] = kf.nis
            u = -K @ kf.x + np.sin(0.05 * k)
            x = kf.Ad @ x + kf.Bd * u + Lq @ rng.normal(size=4)
    anees = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.005, 0.995], n * runs) / runs
    inside = np.mean((anees > lo) & (anees < hi))
    assert inside >= 0.95, inside
    lo, hi = chi2.ppf([alpha / 2, 1 - alpha / 2], m * runs * steps) / (runs * steps)
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)
    var = nees_sum_variance(kf.Ad, s.C, kf.Qd, s.Vn, P0, steps)
    nu = 2.0 * (n * runs * steps) ** 2 / (runs * var)
    lo, hi = n * chi2.ppf([alpha / 2, 1 - alpha / 2], nu) / nu
    assert hi - lo < 0.2 * n, (nu, lo, hi)      # the bound is no looser than the old ±10 %
    assert lo < nees.mean() < hi, (nees.mean(), lo, hi, nu)


def test_non_finite_measurement_is_skipped():
    model = default_single()
    kf = KalmanEstimator(model, settings(model), T)
    kf.step(np.array([0.1]), 0.0)
    P = kf.P.copy()
    kf.predict(1.0)
    x_pred = kf.x.copy()
    assert not kf.update(np.array([np.nan]))
    np.testing.assert_array_equal(kf.x, x_pred)
    assert np.trace(kf.P) > np.trace(P)


def test_retune_keeps_estimate():
    model = default_single()
    kf = KalmanEstimator(model, settings(model), T)
    kf.step(np.array([0.3]), 0.0)
    x = kf.x.copy()
    kf.retune(settings(model, Vd=1e-2))
    np.testing.assert_array_equal(kf.x, x)
    # Van Loan written out: exp([[−A, Vd], [0, Aᵀ]]T) = [[·, Φ⁻¹Qd], [0, Φᵀ]], Φ = e^{AT}
    A, _ = model.linearize()
    E = scipy.linalg.expm(np.block([[-A, 1e-2 * np.eye(4)], [np.zeros((4, 4)), A.T]]) * T)
    Qd = E[4:, 4:].T @ E[:4, 4:]
    np.testing.assert_allclose(kf.Qd, Qd, rtol=1e-9, atol=1e-18)


def nonlinear_estimation_error(filt):
    """Open-loop large swing (hanging pendulum released at 60°): mean |θ error| after 1 s."""
    model = default_single()
    s = settings(model, ("cart_position", "pole1_angle"), Vd=1e-4, Vn=1e-6, filt=filt)
    est = make_estimator(model, s, T, substeps=2)
    x = np.array([0.0, np.pi - 1.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    errors = []
    y = s.C @ x
    est.reset(y)
    est.x[3 if filt == "kf" else 3] = 0.0
    for k in range(300):
        u = 0.0
        x = zoh_step(model.dynamics, x, u, T, 4)
        y = s.C @ x + rng.normal(scale=1e-3, size=2)
        est.step(y, u)
        errors.append(abs(x[3] - est.x[3]))
    return float(np.mean(errors[100:]))


def test_ekf_beats_kf_far_from_upright():
    assert nonlinear_estimation_error("ekf") < 0.2 * nonlinear_estimation_error("kf")
    assert isinstance(make_estimator(default_single(), settings(default_single(), filt="ekf"),
                                     T), ExtendedKalmanEstimator)


@pytest.mark.parametrize("filt", ["kf", "ekf"])
def test_nonlinear_closed_loop_with_cart_only_noisy_measurement_recovers(filt):
    """PIC from θ = 0.1 rad, only the cart position measured (σ = 1 mm), LQR + LQI."""
    model = default_single()
    s = settings(model, ("cart_position",), Vd=1e-4, Vn=1e-6, filt=filt)
    est = make_estimator(model, s, T, substeps=2)
    d = design_controller(model, controller_from_params(model, {"integral": "lqi"}), T)
    ctl = Controller(d)
    rng = np.random.default_rng(2)
    x = np.array([0.0, 0.1, 0.0, 0.0])
    u = 0.0
    for _ in range(1500):
        y = s.C @ x + rng.normal(scale=1e-3, size=1)
        u = ctl.step(est.step(y, u))
        x = zoh_step(model.dynamics, x, u, T, 4)
    assert abs(x[1]) < 5e-3 and abs(x[0]) < 0.05
    assert np.abs(x - est.x).max() < 0.02
