"""RK4 with zero-order hold: order of accuracy, substeps, batch runs."""

import numpy as np
import pytest

from invpend_ros.params.settings import Timing
from invpend_ros.params.checks import ConfigError
from invpend_ros.physics.integrate import rk4_step, zoh_step
from invpend_ros.physics.model import default_double


def test_rk4_is_fourth_order():
    f = lambda x, u: np.array([x[1], -x[0] + u])  # noqa: E731 - harmonic oscillator
    exact = np.array([np.cos(1.0), -np.sin(1.0)])
    errors = [np.abs(zoh_step(f, np.array([1.0, 0.0]), 0.0, 1.0, n) - exact).max()
              for n in (10, 20)]
    assert errors[0] / errors[1] == pytest.approx(16.0, rel=0.05)


def test_zoh_holds_force_over_the_period():
    f = lambda x, u: np.array([u])  # noqa: E731
    assert zoh_step(f, np.array([0.0]), 2.0, 0.5, 7)[0] == pytest.approx(1.0)
    assert rk4_step(f, np.array([0.0]), 2.0, 0.5)[0] == pytest.approx(1.0)


def test_substeps_must_divide():
    assert Timing(100.0, 400.0).substeps == 4
    with pytest.raises(ConfigError, match="physics_rate: 250 Hz must be a whole multiple"):
        Timing(100.0, 250.0)
    with pytest.raises(ValueError, match="substeps"):
        zoh_step(lambda x, u: x, np.zeros(1), 0.0, 0.1, 0)


def _run(f, x0, policy, period, steps, substeps):
    """Run the closed loop u_k = policy(x_k, k), held over each period by zoh_step."""
    xs, us, x = [np.asarray(x0, dtype=float)], [], np.asarray(x0, dtype=float)
    for k in range(steps):
        us.append(policy(x, k))
        x = zoh_step(f, x, us[-1], period, substeps)
        xs.append(x)
    return np.array(xs), np.array(us)


def test_batch_simulation_equals_individual_runs():
    model = default_double()
    rng = np.random.default_rng(0)
    x0 = rng.normal(scale=0.05, size=(5, 6))
    gain = rng.normal(size=6)
    policy = lambda x, k: -(x @ gain)  # noqa: E731
    xs, us = _run(model.dynamics, x0, policy, 0.01, 50, substeps=2)
    assert xs.shape == (51, 5, 6) and us.shape == (50, 5)
    for i in range(5):
        xi, ui = _run(model.dynamics, x0[i], policy, 0.01, 50, substeps=2)
        np.testing.assert_allclose(xs[:, i], xi, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(us[:, i], ui, rtol=1e-12, atol=1e-14)
