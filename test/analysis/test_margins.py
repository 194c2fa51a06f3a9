"""Margins and limits against independent computations.

The reference loop here is built from the runtime objects the nodes run (``KalmanEstimator``
in steady state, ``feedback.Controller``) and a plant written in this file (matrix
exponentials over the two parts of each period), stepped once per basis vector to get its
closed-loop matrix.  The margins ``analysis`` reports must be where that matrix's spectral
radius crosses 1.
"""

import copy
import math
import os

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import yaml

from invpend_ros.analysis.margins import analyse, fundamental_bound, lqg_cost, loop_response
from invpend_ros.params.settings import controller_from_params, estimator_from_params
from invpend_ros.params.settings import measurement_matrix, model_from_params
from invpend_ros.design.lqr import design_controller
from invpend_ros.estimation.filters import make_estimator
from invpend_ros.design.kalman import discrete_process_noise
from invpend_ros.laws.feedback import Controller
from invpend_ros.analysis.sampled_loop import sampled_loop

T = 0.01
CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                      "config")


def _values(name):
    with open(os.path.join(CONFIG, f"{name}.yaml"), encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    shared = data["/**"]["ros__parameters"]
    return ({**shared, **data["/**/estimator"]["ros__parameters"]},
            {**shared, **data["/**/controller"]["ros__parameters"]})


class ReferenceLoop:
    """Runtime estimator + controller + an independent delayed linear plant."""

    def __init__(self, name, design_delay=0.0):
        est, ctl = _values(name)
        self.model = model_from_params(ctl)
        A, B = self.model.linearize()
        self.A, self.B = A, B.reshape(-1, 1)
        self.settings = estimator_from_params(self.model, est)
        self.design = design_controller(self.model, controller_from_params(self.model, ctl), T,
                                        design_delay)
        kf = make_estimator(self.model, self.settings, T, delay=design_delay)
        kf.reset(np.zeros(len(self.settings.channels)))
        for _ in range(4000):                      # the covariance converges (data-free)
            kf.predict(0.0)
            kf.update(np.zeros(len(self.settings.channels)))
        self.kf = kf
        self.ctl = Controller(self.design)

    def _segment(self, x, f, t):
        n = self.A.shape[0]
        E = scipy.linalg.expm(np.block([[self.A, self.B], [np.zeros((1, n + 1))]]) * t)
        return E[:n, :n] @ x + E[:n, n] * f

    def matrix(self, gain=1.0, delay=0.0, noise=None):
        """Closed-loop matrix of the state [x; plant forces; x̂; filter forces; u_prev; z; p].

        ``noise`` "w" or "v": instead, the matrix from process noise (added to x after the
        period) or measurement noise (added to y) to the next state.
        """
        d = int(math.floor(delay / T + 1e-9))
        tf = delay - d * T
        if tf < 1e-12:
            tf = 0.0
        n, N = self.A.shape[0], self.kf.u_past.size
        sizes = [n, d + 1, n, N, 1, 1, self.ctl.u_past.size]
        m = len(self.settings.channels)
        cols = []
        for i in range({None: sum(sizes), "w": n, "v": m}[noise]):
            e = np.zeros(sum(sizes))
            w, v = np.zeros(n), np.zeros(m)
            {None: e, "w": w, "v": v}[noise][i] = 1.0
            cols.append(self._step(np.split(e, np.cumsum(sizes)[:-1]), gain, d, tf, w, v))
        return np.array(cols).T

    def _step(self, parts, gain, d, tf, w, v):
        x, hist, xh, kpast, u_prev, z, cpast = parts
        kf, ctl = copy.deepcopy(self.kf), copy.deepcopy(self.ctl)
        kf._kf.x = xh.reshape(-1, 1).copy()
        kf.u_past = kpast.copy()
        ctl.z, ctl.u_past = float(z[0]), cpast.copy()
        xhat = kf.step(self.settings.C @ x + v, float(u_prev[0]))
        u = ctl.step(xhat)
        forces = np.concatenate([[gain * u], hist])          # v[k], v[k−1], …
        x = self._segment(x, forces[d + 1], tf) if tf else x
        x = self._segment(x, forces[d], T - tf) + w
        return np.concatenate([x, forces[:-1], kf.x, kf.u_past, [u], [ctl.z], ctl.u_past])

    def rho(self, gain=1.0, delay=0.0):
        return float(np.abs(np.linalg.eigvals(self.matrix(gain, delay))).max())


def _crossing(f, lo, hi):
    """Root of f(v) = ρ − 1 between lo (stable) and hi (unstable)."""
    return scipy.optimize.brentq(f, lo, hi, xtol=1e-9)


@pytest.fixture(scope="module")
def single_ref():
    return ReferenceLoop("single")


def _loop(ref, plant_delay=None):
    return sampled_loop(ref.model, ref.settings, ref.design, plant_delay)


def test_cart_only_bound_of_single_yaml():
    est, _ = _values("single")
    model = model_from_params(est)
    A, B = model.linearize()
    p = max(np.linalg.eigvals(A).real)
    g, l_ = model.gravity, model.link_lengths[0]
    z = math.sqrt(g / l_)                      # point mass bob: x/F vanishes at s² = g/l
    assert p == pytest.approx(2.411, abs=1e-3) and z == pytest.approx(2.215, abs=1e-3)
    bound = fundamental_bound(A, B, measurement_matrix(["cart_position"], 1))
    assert bound == pytest.approx((p + z) / (p - z), rel=1e-6)
    assert bound == pytest.approx(23.6, rel=0.02)
    for channels in (["cart_position", "pole1_angle"], ["pole1_angle"],
                     ["cart_position", "pole1_angle", "cart_velocity", "pole1_velocity"]):
        assert fundamental_bound(A, B, measurement_matrix(channels, 1)) == 1.0


def test_reference_loop_is_the_analysed_loop(single_ref):
    loop = _loop(single_ref)
    assert loop.spectral_radius() == pytest.approx(single_ref.rho(), abs=1e-9)


@pytest.mark.parametrize("name, delay", [("single", 0.0), ("double", 0.0),
                                         ("single_full_state", 0.0), ("double", 0.0137)])
def test_gain_and_delay_margins_are_where_the_spectral_radius_crosses_1(name, delay,
                                                                        single_ref):
    """Delay known (the plant has the design's delay); the margins are on top of it."""
    ref = single_ref if name == "single" else ReferenceLoop(name, delay)
    r = analyse(_loop(ref))
    assert ref.rho(delay=delay) < 1.0
    lo, hi = r.gain_margin
    g_hi = _crossing(lambda g: ref.rho(gain=g, delay=delay) - 1.0, 1.0, hi * 1.05)
    g_lo = _crossing(lambda g: ref.rho(gain=g, delay=delay) - 1.0, 1.0, lo * 0.95)
    assert hi == pytest.approx(g_hi, rel=1e-5)
    assert lo == pytest.approx(g_lo, rel=1e-5)
    tau = _crossing(lambda t: ref.rho(delay=delay + t) - 1.0, 0.0, r.delay_margin_s * 1.2)
    assert r.delay_margin_s == pytest.approx(tau, rel=1e-3, abs=2e-6)


def test_single_yaml_has_only_one_percent_of_gain_margin(single_ref):
    """The LQI loop of single.yaml sits far above the fundamental Ms ≥ 23.6."""
    r = analyse(_loop(single_ref))
    assert r.sensitivity_peak > r.fundamental_sensitivity_bound
    assert 0.97 < r.gain_margin[0] < 1.0 < r.gain_margin[1] < 1.03


def test_one_period_unknown_delay_destabilises_single_yaml_and_knowing_it_does_not(single_ref):
    assert single_ref.rho(delay=T) > 1.0
    known = ReferenceLoop("single", design_delay=T)
    assert known.rho(delay=T) < 1.0
    assert _loop(known).spectral_radius() == pytest.approx(known.rho(delay=T), abs=1e-9)
    assert analyse(_loop(single_ref, plant_delay=T)).spectral_radius > 1.0


def test_delay_known_buys_delay_margin_on_the_double():
    unknown = analyse(_loop(ReferenceLoop("double"), plant_delay=T))
    known = analyse(_loop(ReferenceLoop("double", design_delay=T)))
    assert known.delay_margin_s > 1.3 * unknown.delay_margin_s


def test_loop_response_equals_python_control(single_ref):
    loop = _loop(single_ref)
    w = np.array([0.01, 0.5, 2.0, 30.0, 300.0])
    ref = control.frequency_response(loop.loop_gain, w).complex
    np.testing.assert_allclose(loop_response(loop, w), np.asarray(ref).ravel(), rtol=1e-9)


def test_sensitivity_peaks_are_grid_independent(single_ref):
    loop = _loop(single_ref)
    r = analyse(loop)
    w = np.linspace(0.01, math.pi / T, 200001)
    L = loop_response(loop, w)
    assert r.sensitivity_peak == pytest.approx(np.abs(1 / (1 + L)).max(), rel=1e-4)
    assert r.complementary_sensitivity_peak == pytest.approx(np.abs(L / (1 + L)).max(),
                                                             rel=1e-4)


def _reference_cost(ref, Q, R, Qd, Vn):
    """Plant delay = the design's (a whole number of periods here)."""
    tau = ref.design.delay
    M, Gw, Gv = (ref.matrix(delay=tau, noise=kind) for kind in (None, "w", "v"))
    X = scipy.linalg.solve_discrete_lyapunov(M, Gw @ Qd @ Gw.T + Gv @ Vn @ Gv.T)
    n, d = ref.A.shape[0], round(tau / T)
    iu = n + (d + 1) + n + ref.kf.u_past.size          # the u_prev slot holds u[k]
    Cu, Du = M[iu], Gv[iu]
    return float(np.trace(Q @ X[:n, :n]) + R[0, 0] * (Cu @ X @ Cu + Du @ Vn @ Du))


@pytest.mark.parametrize("name, design_delay", [("double", 0.0), ("double", T)])
def test_lqg_cost_matches_the_reference_loop(name, design_delay):
    ref = ReferenceLoop(name, design_delay)
    s = controller_from_params(ref.model, _values(name)[1])
    Qd = discrete_process_noise(ref.A, ref.settings.Vd, T)
    expected = _reference_cost(ref, s.Q, s.R, Qd, ref.settings.Vn)
    got = lqg_cost(_loop(ref), s.Q, s.R, Qd, ref.settings.Vn)
    assert got == pytest.approx(expected, rel=1e-6)


def test_delay_known_lowers_the_lqg_cost_of_a_one_period_delay():
    ref = ReferenceLoop("double")
    s = controller_from_params(ref.model, _values("double")[1])
    Qd, Vn = discrete_process_noise(ref.A, ref.settings.Vd, T), ref.settings.Vn
    unknown = lqg_cost(_loop(ref, plant_delay=T), s.Q, s.R, Qd, Vn)
    known = lqg_cost(_loop(ReferenceLoop("double", design_delay=T)), s.Q, s.R, Qd, Vn)
    assert known < unknown


def _nonlinear_run(name, gain=1.0, periods_late=0, seconds=30.0):
    """Runtime filter and controller on the nonlinear plant (RK4) from θ = 0.05 rad.

    The plant applies gain × the force sent ``periods_late`` periods earlier; returns the
    largest |θ1| of the last 5 s (or inf once a pole passes 1 rad).
    """
    from invpend_ros.physics.integrate import zoh_step

    ref = ReferenceLoop(name)
    kf, ctl, model = ref.kf, ref.ctl, ref.model
    x = np.zeros(model.n_x)
    x[1] = 0.05
    kf.reset(ref.settings.C @ x)
    sent = [0.0] * (periods_late + 1)
    u_prev, tail = 0.0, []
    steps = int(seconds / T)
    for k in range(steps):
        u_prev = ctl.step(kf.step(ref.settings.C @ x, u_prev) if k else kf.x)
        sent.insert(0, u_prev)
        x = zoh_step(model.dynamics, x, gain * sent.pop(periods_late + 1), T, 4)
        if abs(x[1]) > 1.0:
            return math.inf
        if k >= steps - 500:
            tail.append(abs(x[1]))
    return max(tail)


def test_margins_predict_the_nonlinear_loop():
    """single_full_state: gain 0.491 .. 58.8 and 172 ms (table in docs/robustness.md)."""
    r = analyse(_loop(ReferenceLoop("single_full_state")))
    lo, _ = r.gain_margin
    assert _nonlinear_run("single_full_state", gain=1.15 * lo) < 1e-3
    assert _nonlinear_run("single_full_state", gain=0.85 * lo) == math.inf
    inside, outside = (int(f * r.delay_margin_s / T) for f in (0.8, 1.3))
    assert _nonlinear_run("single_full_state", periods_late=inside) < 1e-2
    assert _nonlinear_run("single_full_state", periods_late=outside, seconds=60.0) == math.inf
