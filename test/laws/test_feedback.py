"""The runtime LQR/LQI law: integral action, saturation, anti-windup, retune, batched law."""

import numpy as np
import pytest

from invpend_ros.design.lqr import design_controller
from invpend_ros.laws.feedback import Controller, step_batch
from invpend_ros.params.settings import controller_from_params
from invpend_ros.physics.integrate import zoh_step
from invpend_ros.physics.model import default_double, default_single

MODELS = {"single": default_single, "double": default_double}
T = 0.01


def run_with_bias(model, integral, bias=1.0, seconds=60.0, setpoint=0.5):
    d = design_controller(model, controller_from_params(model, {"integral": integral}), T)
    ctl = Controller(d, setpoint=setpoint)
    x = np.zeros(model.n_x)
    x[1] = 0.05
    for _ in range(int(seconds / T)):
        x = zoh_step(model.dynamics, x, ctl.step(x) + bias, T, 2)
    return x


@pytest.mark.parametrize("name", ["single", "double"])
def test_integral_action_removes_steady_cart_error_under_force_bias(name):
    model = MODELS[name]()
    plain = run_with_bias(model, "none")
    lqi = run_with_bias(model, "lqi")
    assert abs(plain[0] - 0.5) > 0.2          # plain LQR settles off the setpoint
    assert abs(lqi[0] - 0.5) < 1e-3           # LQI removes it
    assert np.abs(lqi[1:model.n_q]).max() < 1e-4


def test_seed_integral_form_removes_cart_error_for_double():
    x = run_with_bias(default_double(), "seed", seconds=120.0)
    assert abs(x[0] - 0.5) < 0.05


def test_saturation_and_anti_windup():
    model = default_single()
    d = design_controller(model, controller_from_params(model, {"integral": "lqi"}), T)
    ctl = Controller(d, setpoint=5.0, force_limit=2.0)
    x = np.zeros(4)
    for _ in range(200):
        u = ctl.step(x)
        assert abs(u) <= 2.0
    assert ctl.saturated
    assert ctl.z == 0.0                       # the integrator did not wind up while saturated
    free = Controller(d, setpoint=5.0, force_limit=0.0)
    for _ in range(200):
        free.step(x)
    assert abs(free.z) > 1.0


def test_large_step_with_saturation_recovers():
    model = default_single()
    d = design_controller(model, controller_from_params(model, {"integral": "lqi"}), T)
    ctl = Controller(d, setpoint=1.0, force_limit=20.0)
    x = np.zeros(4)
    x[1] = 0.2
    peak = 0.0
    for _ in range(3000):
        u = ctl.step(x)
        peak = max(peak, abs(u))
        x = zoh_step(model.dynamics, x, u, T, 2)
    assert peak == pytest.approx(20.0)
    assert abs(x[0] - 1.0) < 1e-3 and abs(x[1]) < 1e-4


def test_retune_and_reset():
    model = default_single()
    d1 = design_controller(model, controller_from_params(model, {"integral": "lqi"}), T)
    d2 = design_controller(model, controller_from_params(
        model, {"integral": "lqi", "Q": [10.0, 10.0, 10.0, 100.0]}), T)
    ctl = Controller(d1, setpoint=1.0)
    for _ in range(10):
        ctl.step(np.zeros(4))
    z = ctl.z
    ctl.retune(d2, setpoint=1.0, force_limit=0.0)
    assert ctl.z == z and ctl.design is d2
    ctl.reset()
    assert ctl.z == 0.0


@pytest.mark.parametrize("integral", ["none", "lqi", "seed"])
def test_batched_law_equals_scalar_controller(integral):
    model = default_single()
    d = design_controller(model, controller_from_params(model, {"integral": integral}), T)
    rng = np.random.default_rng(3)
    states = rng.normal(scale=[0.5, 0.3, 1.0, 1.0], size=(40, 16, 4))  # steps × batch × n
    ctls = [Controller(d, setpoint=0.2, force_limit=20.0) for _ in range(16)]
    w, z = np.zeros((16, 4)), np.zeros(16)
    saturated_any = False
    for x in states:
        u, sat, w, z = step_batch(d, x, w, z, setpoint=0.2, force_limit=20.0)
        ref = np.array([c.step(xi) for c, xi in zip(ctls, x)])
        np.testing.assert_allclose(u, ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(sat, [c.saturated for c in ctls])
        np.testing.assert_allclose(z, [c.z for c in ctls], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(w, [c.w for c in ctls], rtol=1e-12, atol=1e-15)
        saturated_any |= bool(sat.any()) and not bool(sat.all())
    assert saturated_any                      # both branches of the anti-windup exercised
