"""LQR/LQI design: closed-loop stability, discretisation, uncontrollable and unobservable named.

The runtime law (integral action, anti-windup, retune): test/laws/test_feedback.py.
"""

import control
import numpy as np
import pytest
import scipy.linalg

from invpend_ros.params.settings import controller_from_params
from invpend_ros.params.checks import ConfigError
from invpend_ros.design.lqr import (check_controllable, check_observable, design_controller,
                                    discretize)
from invpend_ros.physics.model import default_double, default_single, default_triple

MODELS = {"single": default_single, "double": default_double, "triple": default_triple}
T = 0.01


def zoh(A, B, period):
    """ZOH model by the block matrix exponential (independent of design.discretize)."""
    n = A.shape[0]
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * period)
    return M[:n, :n], M[:n, n:]


def closed_loop(A, B, d, sampled):
    """Loop matrix of u = −Kx − K_I w (seed) or −Kx − k_z z (LQI), written out here.

    Sampled: x⁺ = A x + B u with w⁺ = w + T x, z⁺ = z + T x₀ (A, B the ZOH model);
    continuous: ẋ = A x + B u, ẇ = x, ż = x₀.
    """
    n = A.shape[0]
    K = d.K.reshape(1, n)
    if d.integral == "seed":
        bottom = [T * np.eye(n), np.eye(n)] if sampled else [np.eye(n), np.zeros((n, n))]
        return np.block([[A - B @ K, -B @ d.K_I.reshape(1, n)], bottom])
    if d.integral == "lqi":
        e0 = np.eye(1, n)
        bottom = [T * e0, np.ones((1, 1))] if sampled else [e0, np.zeros((1, 1))]
        return np.block([[A - B @ K, -B * d.k_z], bottom])
    return A - B @ K


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("kind", ["discrete", "continuous"])
@pytest.mark.parametrize("integral", ["none", "seed", "lqi"])
def test_default_designs_are_stable(name, kind, integral):
    """Eigenvalues of the loop as it runs (sampled, ZOH) computed here, not by the design.

    The seed integral form integrates every state through one input, so n − 1 integrator
    directions are never fed back and sit on the boundary (z = 1, s = 0) to rounding: 1e-9.
    """
    model = MODELS[name]()
    settings = controller_from_params(model, {"design": kind, "integral": integral})
    d = design_controller(model, settings, T)
    A, B = model.linearize()
    Ad, Bd = zoh(A, B, T)
    tol = 1e-9 if integral == "seed" else 0.0
    if kind == "discrete":
        sampled = np.linalg.eigvals(closed_loop(Ad, Bd, d, True))
        assert np.abs(sampled).max() < 1.0 + tol, sampled
    else:
        continuous = np.linalg.eigvals(closed_loop(A, B, d, False))
        assert continuous.real.max() < tol, continuous
    assert d.stable


def test_seed_gains_literally_destabilise_in_this_convention():
    """K_I = [.1, .1, .1, .1] as written, with θ = 0 upright and u = −K_I w: unstable."""
    model = default_single()
    literal = design_controller(model, controller_from_params(
        model, {"integral": "seed", "K_I": [0.1] * 4}), T)
    Ad, Bd = zoh(*model.linearize(), T)
    assert np.abs(np.linalg.eigvals(closed_loop(Ad, Bd, literal, True))).max() > 1.0
    assert not literal.stable
    carried = design_controller(model, controller_from_params(model, {"integral": "seed"}), T)
    np.testing.assert_array_equal(carried.K_I, 0.1 * np.sign(carried.K.ravel()))
    assert np.abs(np.linalg.eigvals(closed_loop(Ad, Bd, carried, True))).max() < 1.0 + 1e-9
    assert carried.stable


def test_discrete_design_approaches_continuous_as_period_shrinks():
    model = default_single()
    s = controller_from_params(model, {"design": "continuous"})
    Kc = design_controller(model, s, T).K
    sd = controller_from_params(model, {"design": "discrete"})
    periods = (0.02, 0.005, 0.00125)
    errors = [np.abs(design_controller(model, sd, p).K - Kc).max() for p in periods]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.01 * np.abs(Kc).max()


def test_discretize_matches_matrix_exponential():
    A, B = default_double().linearize()
    Ad, Bd = discretize(A, B, T)
    import scipy.linalg
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, 7))]]) * T)
    np.testing.assert_allclose(Ad, M[:6, :6], rtol=1e-10)
    np.testing.assert_allclose(Bd, M[:6, 6:], rtol=1e-10, atol=1e-14)


def test_uncontrollable_and_unobservable_are_named():
    A = np.diag([1.0, 2.0])
    with pytest.raises(ConfigError, match=r"^model: .*not controllable.*rank 1 of 2"):
        check_controllable(A, np.array([[1.0], [0.0]]))
    A, _ = default_single().linearize()
    C = np.array([[0.0, 1.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match=r"^measured: \['pole1_angle'\] .*not enough"):
        check_observable(A, C, ["pole1_angle"])
    check_observable(A, np.array([[1.0, 0.0, 0.0, 0.0]]), ["cart_position"])  # seed 002 eq 17
    assert np.linalg.matrix_rank(control.ctrb(*default_triple().linearize())) == 8


def test_gravity_zero_is_named_as_the_uncontrollable_cause():
    from invpend_ros.params.settings import model_from_params
    model = model_from_params({"model": "single", "gravity": 0.0})
    settings = controller_from_params(model, {"Q": None, "R": None})
    with pytest.raises(ConfigError, match=r"^gravity: \(A, B\) is not controllable.*rank 2 of 4"):
        design_controller(model, settings, 0.01)
    A, _ = model.linearize()
    with pytest.raises(ConfigError, match=r"cart_position'\] .*; measure more channels"):
        check_observable(A, np.array([[1.0, 0.0, 0.0, 0.0]]), ["cart_position"])
