"""The plant's stepping: the float RK4 hot path is rk4_step to the bit, the noise is N(0, Vd·h).

Expected values come from the numpy :func:`~invpend_ros.physics.integrate.rk4_step` /
:func:`~invpend_ros.physics.integrate.zoh_step` on ``model.dynamics`` and from matrix exponentials
computed here, never from the simulation under test.
"""

import control
import numpy as np
import pytest
import scipy.linalg
from scipy.stats import chi2, norm

from invpend_ros.physics.integrate import rk4_step, rk4_step_floats, zoh_step
from invpend_ros.plant.simulation import build_plant as build, Simulation

MODELS = ('single', 'double', 'triple')
T = 0.01


def plant(model, physics_rate=400.0, Vd=None, seed=3, **extra):
    """Return a validated plant config: no fall or track checks, no limit, noise-free."""
    n = {'single': 4, 'double': 6, 'triple': 8}[model]
    values = {'model': model, 'control_rate': 100.0, 'physics_rate': physics_rate,
              'time_mode': 'lockstep', 'initial_state': [0.0] * n,
              'Vd': [0.0] * n if Vd is None else Vd, 'Vn': [0.0], 'measured': ['cart_position'],
              'seed': seed, 'fall_angle': 0.0, 'track_limit': 0.0, 'force_limit': 0.0,
              'fall_policy': 'continue', 'watchdog_timeout': 0.2, 'lockstep_timeout': 1.0}
    return build({**values, **extra})


@pytest.mark.parametrize('name', MODELS)
def test_float_rk4_is_bit_identical_to_numpy_rk4(name):
    """rk4_step_floats on model.accelerations equals rk4_step on model.dynamics, every bit."""
    model = plant(name).model
    n = model.n_q
    rng = np.random.default_rng(11)

    def acc(q, qd, u):
        return model.accelerations(np.array(q), np.array(qd), u).tolist()
    for _ in range(200):
        x = rng.normal(scale=0.5, size=2 * n)
        u, h = float(rng.normal(scale=5.0)), float(rng.choice([1e-3, 2.5e-3, 1e-2]))
        floats = rk4_step_floats(acc, x.tolist(), u, h)
        np.testing.assert_array_equal(np.array(floats), rk4_step(model.dynamics, x, u, h))


@pytest.mark.parametrize('name', MODELS)
def test_noise_free_plant_steps_exactly_like_zoh_rk4(name):
    """Vd = 0: Simulation.step (the float hot path, 4 substeps) is zoh_step to the last bit."""
    cfg = plant(name)
    sim = Simulation(cfg)
    x = np.zeros(cfg.model.n_x)
    x[1] = sim.x[1] = 0.05
    rng = np.random.default_rng(5)
    for _ in range(300):
        u = float(rng.normal(scale=2.0))
        sim.step(u)
        x = zoh_step(cfg.model.dynamics, x, u, T, 4)
        np.testing.assert_array_equal(sim.x, x)


def _residuals(cfg, steps, K):
    """Per-period noise: x_{k+1} minus the noise-free zoh_step from x_k, under u = −K x."""
    sim = Simulation(cfg)
    e = np.empty((steps, cfg.model.n_x))
    for k in range(steps):
        x, u = sim.x.copy(), float(-K @ sim.x)
        sim.step(u)
        e[k] = sim.x - zoh_step(cfg.model.dynamics, x, u, T, cfg.timing.substeps)
    return e


@pytest.mark.parametrize('substeps', [1, 4])
def test_process_noise_covariance_per_period_is_vd_times_period(substeps):
    """Sample covariance of the per-period noise against Σ = Σᵢ Mⁱ (Vd h) Mⁱᵀ, M = e^{Ah}.

    Each substep h = T/s adds N(0, Vd h) and the following substeps carry it on by (to first
    order in the tiny noise) M = e^{Ah}; for s = 1 this is Vd·T exactly.  Whitened with
    Σ = L Lᵀ, the N residuals wₖ = L⁻¹eₖ are iid N(0, I) under the hypothesis, so N·S (S their
    sample covariance about 0) is Wishart(I, N): each diagonal entry is χ²(N), the trace χ²(nN),
    and each off-diagonal entry a sum of N products of independent standard normals (mean 0,
    variance N; ≈ normal by the CLT at N = 4000).  Bounds at α = 1e-6 each (two-sided): the
    seed is fixed, so the test is deterministic, and a correct plant fails it with probability
    < 1e-4 over all the checks for any seed.  A wrong factor (Sdᵀ for Sd, Vd for Sd), a missing
    √h or noise once per period instead of per substep moves S by ≥ 2× on some entry, far
    outside the ≈ ±10 % that N = 4000 allows.
    """
    n, N, alpha = 4, 4000, 1e-6
    G = np.random.default_rng(1).normal(size=(n, n))
    Vd = 1e-6 * (G @ G.T + 0.1 * np.eye(n))            # full, not diagonal: tests the factor
    cfg = plant('single', physics_rate=100.0 * substeps, Vd=Vd.ravel().tolist())
    A, B = cfg.model.linearize()
    M = scipy.linalg.expm(A * T / substeps)
    Mi = [np.linalg.matrix_power(M, i) for i in range(substeps)]
    Sigma = sum(m @ Vd @ m.T for m in Mi) * (T / substeps)
    zoh = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * T)
    K, _, _ = control.dlqr(zoh[:n, :n], zoh[:n, n:], np.diag([1.0, 10.0, 10.0, 100.0]), 1.0)
    e = _residuals(cfg, N, np.asarray(K).ravel())
    w = np.linalg.solve(np.linalg.cholesky(Sigma), e.T).T
    S = w.T @ w                                          # N·(sample covariance), Wishart(I, N)
    lo, hi = chi2.ppf([alpha / 2, 1 - alpha / 2], N)
    assert np.all((np.diag(S) > lo) & (np.diag(S) < hi)), (np.diag(S) / N, lo / N, hi / N)
    lo_t, hi_t = chi2.ppf([alpha / 2, 1 - alpha / 2], n * N)
    assert lo_t < np.trace(S) < hi_t, (np.trace(S) / (n * N))
    z = norm.ppf(1 - alpha / 2)
    off = S[~np.eye(n, dtype=bool)]
    assert np.abs(off).max() < z * np.sqrt(N), (np.abs(off).max() / N, z / np.sqrt(N))


def test_reconfigure_keeps_state_and_random_stream():
    """reconfigure(cfg): the run goes on (state, noise draws) on the new limits and noise."""
    cfg = plant('single', Vd=[0.0, 0.0, 1e-3, 1e-3])
    a, b = Simulation(cfg), Simulation(cfg)
    for _ in range(5):
        a.step(1.0)
        b.step(1.0)
    b.reconfigure(plant('single', Vd=[0.0, 0.0, 1e-3, 1e-3]))   # equal values: same run
    for _ in range(5):
        a.step(1.0)
        b.step(1.0)
    np.testing.assert_array_equal(a.x, b.x)
    limited = plant('single', Vd=[0.0, 0.0, 1e-3, 1e-3], force_limit=0.5)
    b.reconfigure(limited)
    assert b.cfg is limited and b.t_ns == a.t_ns
    assert b.command(1.0, b.effect_ns(b.t_ns)) == 0.5 and b.saturated


def test_skip_to_moves_the_next_period_without_integrating():
    """Realtime before the first force: time moves on, the state and the stream stay."""
    cfg = plant('single', Vd=[0.0, 0.0, 1e-3, 1e-3])
    sim, ref = Simulation(cfg), Simulation(cfg)
    t0 = 1_700_000_000_000_000_000
    sim.start(t0)
    ref.start(t0 + 3 * 10_000_000)
    sim.skip_to(t0 + 3 * 10_000_000)
    assert sim.t_ns == ref.t_ns and sim.origin_ns == t0
    np.testing.assert_array_equal(sim.x, cfg.settings.initial_state)
    sim.advance()
    ref.advance()
    np.testing.assert_array_equal(sim.x, ref.x)
    assert sim.t_ns == t0 + 4 * 10_000_000
