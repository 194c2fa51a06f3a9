"""Every validation path of the configuration builders: one line naming parameter and reason."""

import numpy as np
import pytest

from invpend_ros.params.settings import (controller_from_params, estimator_from_params,
                                         initial_estimate_from_params, plant_from_params, Timing,
                                         timing_from_params)
from invpend_ros.params.checks import ConfigError
from invpend_ros.params.settings import channel_index, measurement_matrix, model_from_params
from invpend_ros.physics.model import default_double, default_single

SINGLE = default_single()


def rejects(match, builder, *args):
    with pytest.raises(ConfigError, match=match) as info:
        builder(*args)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("Q, match", [
    ([1.0, 2.0, 3.0], r"^Q: expected 4 numbers \(diagonal\) or 16 .* got 3$"),
    ([1.0, np.nan, 1.0, 1.0], r"^Q: contains NaN or inf$"),
    ([1.0, np.inf, 1.0, 1.0], r"^Q: contains NaN or inf$"),
    ([1.0, -1.0, 1.0, 1.0], r"^Q: must be positive semidefinite"),
    ([1, 2, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], r"^Q: must be symmetric$"),
])
def test_bad_Q(Q, match):
    rejects(match, controller_from_params, SINGLE, {"Q": Q})


@pytest.mark.parametrize("R, match", [
    ([0.0], r"^R: must be positive definite"),
    ([-1.0], r"^R: must be positive definite"),
    ([1.0, 2.0], r"^R: expected 1 number, got 2"),
])
def test_bad_R(R, match):
    rejects(match, controller_from_params, SINGLE, {"R": R})


@pytest.mark.parametrize("params, match", [
    ({"integral": "pid"}, r"^integral: must be one of none, seed, lqi; got 'pid'$"),
    ({"design": "fast"}, r"^design: must be one of discrete, continuous"),
    ({"K_I": [0.1, 0.1]}, r"^K_I: expected 4 gains"),
    ({"K_I": [0.1, 0.1, np.nan, 0.1]}, r"^K_I: contains NaN"),
    ({"Qi": 0.0}, r"^Qi: must be positive"),
    ({"force_limit": -1.0}, r"^force_limit: must be non-negative"),
    ({"setpoint": float("nan")}, r"^setpoint: must be finite"),
])
def test_bad_controller_settings(params, match):
    rejects(match, controller_from_params, SINGLE, params)


@pytest.mark.parametrize("params, match", [
    ({"Vd": [1.0, 1.0, -1.0, 1.0]}, r"^Vd: must be positive semidefinite"),
    ({"Vn": [0.0]}, r"^Vn: must be positive definite"),
    ({"Vn": [1.0, 1.0]}, r"^Vn: expected 1 number, got 2"),
    ({"filter": "ukf"}, r"^filter: must be one of kf, ekf"),
    ({"measured": ["cart_accel"]}, r"^measured: unknown channel 'cart_accel'"),
    ({"measured": ["pole2_angle"]}, r"^measured: unknown channel 'pole2_angle' for a 1-link"),
    ({"measured": ["cart_angle"]}, r"^measured: unknown channel 'cart_angle'"),
    ({"measured": ["cart_position", "cart_position"]}, r"^measured: a channel is listed twice"),
    ({"measured": []}, r"^measured: at least one channel must be measured$"),
    ({"measured": ["poleK_position"]}, r"^measured: unknown channel 'poleK_position' \(use "),
    ({"measured": ["pole1_position"]}, r"^measured: unknown channel 'pole1_position' for a "),
    ({"measured": ["cart_velocity "]}, r"^measured: unknown channel 'cart_velocity '"),
    ({"initial_estimate": [0.0, np.nan, 0.0, 0.0]}, r"^initial_estimate: contains NaN or inf$"),
    ({"initial_estimate": [0.0, np.inf, 0.0, 0.0]}, r"^initial_estimate: contains NaN or inf$"),
    ({"initial_estimate": [0.0, 3.1]}, r"^initial_estimate: expected 4 values .* got 2$"),
])
def test_bad_estimator_settings(params, match):
    if "initial_estimate" in params:
        rejects(match, initial_estimate_from_params, SINGLE, params)
    else:
        rejects(match, estimator_from_params, SINGLE, params)


def test_measured_unset_is_the_seed_cart_position():
    """Unset (None) means the seed's [cart_position]; an empty list is refused (above)."""
    for params in ({}, {"measured": None}):
        s = estimator_from_params(SINGLE, params)
        assert s.channels == ("cart_position",)
        np.testing.assert_array_equal(s.C, [[1.0, 0.0, 0.0, 0.0]])
    assert initial_estimate_from_params(SINGLE, {}) is None


@pytest.mark.parametrize("params, match", [
    ({"initial_state": [0.0, 0.1]}, r"^initial_state: expected 4 values"),
    ({"initial_state": [0.0, np.nan, 0.0, 0.0]}, r"^initial_state: contains NaN"),
    ({"Vn": [-1e-6]}, r"^Vn: must be positive semidefinite"),
    ({"seed": -3}, r"^seed: must be non-negative"),
    ({"fall_angle": -0.1}, r"^fall_angle: must be non-negative"),
    ({"track_limit": float("inf")}, r"^track_limit: must be finite"),
])
def test_bad_plant_settings(params, match):
    rejects(match, plant_from_params, SINGLE, params)


def test_zero_true_noise_allowed():
    s = plant_from_params(SINGLE, {"Vd": [0.0] * 4, "Vn": [0.0]})
    assert not s.Vd.any() and not s.Vn.any()


@pytest.mark.parametrize("params, match", [
    ({"model": "quadruple"}, r"^model: must be one of single, double, triple"),
    ({"cart_mass": -1.0}, r"^cart_mass: must be positive, got -1$"),
    ({"cart_mass": "heavy"}, r"^cart_mass: expected a number"),
    ({"link_masses": [0.0]}, r"^link_masses\[0\]: must be positive"),
    ({"link_lengths": [1.0, 2.0]}, r"^link_lengths: expected 1 values"),
    ({"link_inertias": [-0.1]}, r"^link_inertias\[0\]: must be non-negative"),
    ({"link_com": [0.0]}, r"^link_com\[0\]: must be positive"),
    ({"cart_friction": -1.0}, r"^cart_friction: must be non-negative"),
    ({"joint_friction": [-0.1]}, r"^joint_friction\[0\]: must be non-negative"),
    ({"gravity": float("nan")}, r"^gravity: must be finite"),
])
def test_bad_model(params, match):
    rejects(match, model_from_params, params)


def test_centre_of_mass_beyond_next_joint_rejected():
    rejects(r"^link_com\[0\]: centre of mass 0.6 m lies beyond", model_from_params,
            {"model": "double", "link_com": [0.6, 0.3]})


def test_model_defaults_and_overrides():
    assert model_from_params({"model": "double"}) == default_double()
    m = model_from_params({"model": "single", "link_lengths": [1.0], "link_masses": [2.0]})
    assert m.link_com == (0.5,) and m.link_inertias == pytest.approx((2.0 / 12,))
    bob = model_from_params({"link_com": [2.0], "link_inertias": [0.0]})
    assert bob.link_inertias == (0.0,)                     # a point mass has no inertia


@pytest.mark.parametrize("params, match", [
    ({"control_rate": 0.0}, r"^control_rate: must be positive"),
    ({"control_rate": 100.0, "physics_rate": 250.0}, r"^physics_rate: 250 Hz must be a whole"),
    ({"control_rate": 100.0, "physics_rate": 50.0}, r"^physics_rate: 50 Hz must be a whole"),
    ({"time_mode": "fast"}, r"^time_mode: must be one of realtime, lockstep"),
    ({"physics_rate": 0.0}, r"^physics_rate: must be positive, got 0$"),
    ({"physics_rate": -400.0}, r"^physics_rate: must be positive, got -400$"),
    ({"physics_rate": float("inf")}, r"^physics_rate: must be finite"),
    ({"control_rate": float("inf")}, r"^control_rate: must be finite"),
])
def test_bad_timing(params, match):
    rejects(match, timing_from_params, params)


@pytest.mark.parametrize("args, match", [
    ((0.0, 100.0), r"^control_rate: must be positive"),
    ((100.0, -1.0), r"^physics_rate: must be positive"),
    ((100.0, float("nan")), r"^physics_rate: must be finite"),
    ((100.0, 400.0, "fast"), r"^time_mode: must be one of realtime, lockstep"),
    ((100.0, 150.0), r"^physics_rate: 150 Hz must be a whole multiple of control_rate 100 Hz$"),
    ((100.0, 99.0), r"^physics_rate: 99 Hz must be a whole multiple"),
])
def test_timing_checks_itself(args, match):
    """Timing validates when built directly, not only through timing_from_params."""
    rejects(match, Timing, *args)


def test_timing():
    t = timing_from_params({"control_rate": 200.0, "physics_rate": 1000.0})
    assert t.period == 0.005 and t.substeps == 5 and t.time_mode == "realtime"


def test_channels():
    assert channel_index("pole2_velocity", 2) == 5
    C = measurement_matrix(["cart_position", "pole1_angle", "pole2_angle"], 2)
    np.testing.assert_array_equal(C, np.eye(6)[:3])
    rejects(r"^measured: at least one channel", measurement_matrix, [], 1)
