"""Physics of the N-link cart-pendulum: energy, eq 2.3-2.6 structure, equilibria, Jacobians."""

import numpy as np
import pytest

from invpend_ros.physics.integrate import rk4_step
from invpend_ros.physics.model import (CartPendulum, default_double, default_single,
                                       default_triple, point_masses, uniform_rods)

MODELS = {"single": default_single, "double": default_double, "triple": default_triple}


def frictionless(model: CartPendulum) -> CartPendulum:
    return model.with_parameters(cart_friction=0.0, joint_friction=(0.0,) * model.n_links)


def run(model, x0, seconds, h=1e-3, u=0.0, accel=None):
    f = model.dynamics if accel is None else accel
    x = np.array(x0, dtype=float)
    xs = [x]
    for _ in range(int(round(seconds / h))):
        x = rk4_step(f, x, u, h)
        xs.append(x)
    return np.array(xs)


def large_motion(model):
    n = model.n_q
    x0 = np.zeros(model.n_x)
    x0[1:n] = np.linspace(2.0, 2.6, n - 1)   # far from upright: chaotic for N >= 2
    x0[n] = 0.5
    x0[n + 1:] = 1.5
    return x0


@pytest.mark.parametrize("name", MODELS)
def test_energy_conserved_without_friction_and_force(name):
    model = frictionless(MODELS[name]())
    xs = run(model, large_motion(model), 8.0, h=5e-4)
    E = model.energy(xs)
    scale = model.upright_energy() + np.abs(model.kinetic_energy(xs)).max()
    assert np.abs(E - E[0]).max() / scale < 1e-8
    assert np.ptp(xs[:, 1]) > 1.0, "the motion must really be large-angle"


@pytest.mark.parametrize("name", MODELS)
def test_power_balance_with_friction_and_force(name):
    """dE/dt = u ẋ − q̇ᵀ F q̇: friction and force enter with the right signs."""
    base = MODELS[name]()
    model = base.with_parameters(cart_friction=0.7, joint_friction=(0.05,) * base.n_links)
    n, u, h = model.n_q, 2.0, 1e-4
    xs = run(model, large_motion(model), 0.5, h=h, u=u)
    E = model.energy(xs)
    dEdt = np.gradient(E, h)[5:-5]
    qd = xs[5:-5, n:]
    power = u * qd[:, 0] - np.einsum("bi,ij,bj->b", qd, model.friction_matrix, qd)
    assert np.abs(dEdt - power).max() < 1e-5 * np.abs(power).max()


def seed_000_literal_double(model: CartPendulum, G2_seed: bool):
    """Eqs 2.3-2.5 typed in from seed 000 (uniform rods), optionally with its simplified G₂."""
    m0, (m1, m2) = model.cart_mass, model.link_masses
    L1, L2 = model.link_lengths
    g = model.gravity

    def f(x, u):
        th1, th2, d1, d2 = x[1], x[2], x[4], x[5]
        D = np.array([
            [m0 + m1 + m2, (m1 / 2 + m2) * L1 * np.cos(th1), m2 * L2 / 2 * np.cos(th2)],
            [(m1 / 2 + m2) * L1 * np.cos(th1), (m1 / 3 + m2) * L1 ** 2,
             m2 * L1 * L2 / 2 * np.cos(th1 - th2)],
            [m2 * L2 / 2 * np.cos(th2), m2 * L1 * L2 / 2 * np.cos(th1 - th2), m2 * L2 ** 2 / 3]])
        C = np.array([
            [0, -(m1 / 2 + m2) * L1 * np.sin(th1) * d1, -m2 * L2 / 2 * np.sin(th2) * d2],
            [0, 0, m2 * L1 * L2 / 2 * np.sin(th1 - th2) * d2],
            [0, -m2 * L1 * L2 / 2 * np.sin(th1 - th2) * d1, 0]])
        k1 = 0.5 * (m1 + m2) if G2_seed else (0.5 * m1 + m2)
        G = np.array([0, -k1 * L1 * g * np.sin(th1), -m2 * g * L2 / 2 * np.sin(th2)])
        qdd = np.linalg.solve(D, np.array([u, 0, 0]) - C @ x[3:] - G)
        return np.concatenate([x[3:], qdd])
    return f


def test_double_matches_seed_equations_with_corrected_G():
    model = default_double()
    ref = seed_000_literal_double(model, G2_seed=False)
    rng = np.random.default_rng(3)
    for x in rng.normal(scale=2.0, size=(20, 6)):
        u = rng.normal()
        np.testing.assert_allclose(model.dynamics(x, u), ref(x, u), rtol=1e-10, atol=1e-10)


def test_seed_000_simplified_G_breaks_energy_conservation():
    """The seed's G₂ = −½(m₁+m₂)L₁g sinθ₁ contradicts its own eq 2.4: energy is not conserved."""
    model = default_double()
    x0 = large_motion(model)
    wrong = run(model, x0, 3.0, accel=seed_000_literal_double(model, G2_seed=True))
    right = run(model, x0, 3.0, accel=seed_000_literal_double(model, G2_seed=False))
    drift_wrong = np.abs(model.energy(wrong) - model.energy(x0)).max()
    drift_right = np.abs(model.energy(right) - model.energy(x0)).max()
    assert drift_right < 1e-7
    assert drift_wrong > 1e-2


def test_single_point_mass_matches_textbook_pic():
    """Point-mass PIC (seed 002's system, θ from upright) against the closed-form equations."""
    M, m, L, b, g = 5.0, 1.0, 2.0, 1.0, 9.81
    model = point_masses(M, [m], [L], cart_friction=b, gravity=g)
    rng = np.random.default_rng(0)
    for x in rng.normal(size=(20, 4)):
        u = rng.normal()
        _, th, xd, thd = x
        s, c = np.sin(th), np.cos(th)
        den = M + m * s ** 2
        xdd = (u - b * xd + m * s * (L * thd ** 2 - g * c)) / den
        thdd = (g * s - c * xdd) / L
        np.testing.assert_allclose(model.dynamics(x, u)[2:], [xdd, thdd], rtol=1e-10, atol=1e-10)


def _jacobians(model, x, u=0.0, eps=1e-6):
    """∂f/∂x and ∂f/∂u of the model's dynamics by central differences."""
    x = np.asarray(x, dtype=float)
    J = np.column_stack([(model.dynamics(x + e, u) - model.dynamics(x - e, u)) / (2 * eps)
                         for e in np.eye(x.size) * eps])
    Ju = ((model.dynamics(x, u + eps) - model.dynamics(x, u - eps)) / (2 * eps))[:, None]
    return J, Ju


def test_hanging_frequency_counts_inertia_once():
    """Cart held (huge mass): ω² = m g l / (I + m l²); seed 002's double count gives g/(2l)."""
    for inertia in (0.0, 0.3):
        model = CartPendulum(1e9, (1.0,), (2.0,), (1.5,), (inertia,), gravity=9.81)
        J, _ = _jacobians(model, np.array([0.0, np.pi, 0.0, 0.0]))
        omega2 = -np.min((np.linalg.eigvals(J) ** 2).real)    # eigenvalues ±iω
        assert omega2 == pytest.approx(9.81 * 1.5 / (inertia + 1.5 ** 2), rel=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_upright_unstable_hanging_stable(name):
    model = frictionless(MODELS[name]())
    A, _ = model.linearize()
    assert np.linalg.eigvals(A).real.max() > 1.0            # θ = 0 is the inverted equilibrium
    down = np.zeros(model.n_x)
    down[1:model.n_q] = np.pi
    J, _ = _jacobians(model, down)
    assert np.abs(np.linalg.eigvals(J).real).max() < 1e-4  # hanging: oscillatory, not unstable
    np.testing.assert_allclose(model.dynamics(down, 0.0), 0.0, atol=1e-12)
    up = np.zeros(model.n_x)
    up[0] = 3.0                                            # any cart position
    np.testing.assert_allclose(model.dynamics(up, 0.0), 0.0, atol=1e-12)


@pytest.mark.parametrize("name", MODELS)
def test_mass_matrix_symmetric_positive_definite(name):
    model = MODELS[name]()
    q = np.random.default_rng(1).normal(scale=3.0, size=(200, model.n_q))
    D = model.mass_matrix(q)
    np.testing.assert_allclose(D, np.swapaxes(D, -1, -2))
    assert np.linalg.eigvalsh(D).min() > 0


@pytest.mark.parametrize("name", MODELS)
def test_dynamics_satisfy_matrix_form_eq_2_6(name):
    base = MODELS[name]()
    model = base.with_parameters(cart_friction=0.3, joint_friction=(0.1,) * base.n_links)
    n = model.n_q
    rng = np.random.default_rng(2)
    X, U = rng.normal(size=(50, model.n_x)), rng.normal(size=50)
    qdd = model.dynamics(X, U)[:, n:]
    q, qd = X[:, :n], X[:, n:]
    residual = (np.einsum("bij,bj->bi", model.mass_matrix(q), qdd)
                + np.einsum("bij,bj->bi", model.coriolis_matrix(q, qd), qd)
                + model.gravity_vector(q) + qd @ model.friction_matrix.T
                - U[:, None] * model.input_vector)
    assert np.abs(residual).max() < 1e-12


@pytest.mark.parametrize("name", MODELS)
def test_analytic_linearization_matches_finite_differences(name):
    base = MODELS[name]()
    model = base.with_parameters(joint_friction=(0.05,) * base.n_links)
    A, B = model.linearize()
    J, Ju = _jacobians(model, np.zeros(model.n_x))
    np.testing.assert_allclose(A, J, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(B, Ju, atol=1e-8)


@pytest.mark.parametrize("name", MODELS)
def test_batch_equals_single(name):
    model = MODELS[name]()
    rng = np.random.default_rng(4)
    X, U = rng.normal(size=(7, model.n_x)), rng.normal(size=7)
    batch = model.dynamics(X, U)
    for x, u, row in zip(X, U, batch):
        np.testing.assert_array_equal(model.dynamics(x, u), row)
    grid = model.dynamics(X.reshape(7, 1, -1), U.reshape(7, 1))
    np.testing.assert_allclose(grid[:, 0], batch, rtol=1e-14)


def test_uniform_rod_defaults():
    model = uniform_rods(1.5, [0.5, 0.75], [0.5, 0.75])
    assert model.link_com == (0.25, 0.375)
    assert model.link_inertias == pytest.approx((0.5 * 0.25 / 12, 0.75 * 0.5625 / 12))
    assert default_double() == model
    assert model.joint_names() == ["cart", "pole1", "pole2"]


def test_mismatched_link_parameters_rejected():
    with pytest.raises(ValueError, match="same length"):
        CartPendulum(1.0, (1.0, 1.0), (1.0,), (0.5,), (0.1,))
