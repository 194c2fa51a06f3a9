"""The MPC balance law: the LQR/LQI where nothing binds, an independent QP where it does.

(a) Constraints inactive: every step of a closed-loop run on the nonlinear model (RK4), the
    MPC force equals the LQR/LQI force of the same design to 1e-6 relative — without and
    with a known input delay (the augmented model), with and without LQI.
(b) Constraints active: on random states the MPC plan matches a dense QP written here with
    cvxpy + Clarabel (states as variables, the cost written out term by term) to 1e-4, and
    it satisfies the bounds.
(c) A forced failure (iteration limit, time budget) applies the saturated LQR force, counted.
(d) The builder refuses bad values with one line naming the parameter.
"""

from dataclasses import replace

import cvxpy as cp
import numpy as np
import pytest

from invpend_ros.assembly.designed_loop import build_controller, LAWS, make_controller
from invpend_ros.laws.feedback import Controller
from invpend_ros.laws.mpc import MpcController
from invpend_ros.laws.mpc_qp import MpcQp
from invpend_ros.params.checks import ConfigError
from invpend_ros.params.settings import model_from_params
from invpend_ros.physics.integrate import zoh_step

SINGLE = {"model": "single", "cart_mass": 5.0, "link_masses": [1.0], "link_lengths": [2.0],
          "link_com": [2.0], "link_inertias": [0.0], "cart_friction": 1.0,
          "time_mode": "lockstep", "Q": [1.0, 10.0, 10.0, 100.0], "R": [1.0],
          "force_limit": 20.0, "track_limit": 0.5, "law": "mpc"}


def closed_loop(values, x0, seconds=3.0):
    """Run the MPC on the nonlinear model with the configured delay; step the LQR beside it.

    Returns the MPC law and the per-step (u_mpc, u_lqr).
    """
    c = build_controller(values)
    mpc, lqr = make_controller(c), Controller(c.design, c.settings.setpoint,
                                              c.settings.force_limit)
    model = model_from_params(values)
    T = c.timing.period
    d = round(c.design.delay / T)                     # whole periods in these tests
    sent = [0.0] * d
    x = np.array(x0, dtype=float)
    forces = []
    for _ in range(round(seconds / T)):
        u, u_lqr = mpc.step(x), lqr.step(x)
        forces.append((u, u_lqr))
        sent.append(u)
        x = zoh_step(model.dynamics, x, sent.pop(0), T, 4)
    return mpc, np.array(forces)


@pytest.mark.parametrize("extra", [{}, {"integral": "lqi", "Qi": 10.0},
                                   {"actuation_delay": 0.02},
                                   {"actuation_delay": 0.02, "integral": "lqi", "Qi": 10.0},
                                   {"model": "double", "cart_mass": 1.0,
                                    "link_masses": [0.5, 0.5], "link_lengths": [0.5, 0.5],
                                    "link_com": [0.25, 0.25], "link_inertias": [0.01, 0.01],
                                    "Q": None, "integral": "lqi", "track_limit": 2.0},
                                   {"actuation_delay": 0.02, "integral": "lqi", "Qi": 10.0,
                                    "mpc_solver": "proxsuite"}],
                         ids=["lqr", "lqi", "delay", "delay-lqi", "double-lqi",
                              "delay-lqi-proxsuite"])
def test_unconstrained_mpc_is_the_lqr_every_step(extra):
    values = {**SINGLE, **extra}
    n_q = 3 if values["model"] == "double" else 2
    x0 = np.zeros(2 * n_q)
    x0[1] = 0.02
    mpc, forces = closed_loop(values, x0)
    u, u_lqr = forces.T
    assert np.all(np.abs(u) < 0.5 * values["force_limit"])        # nothing binds ...
    assert mpc.fallbacks == 0 and mpc.active == 0
    rel = np.abs(u - u_lqr) / np.maximum(np.abs(u_lqr), 1e-9)
    assert rel.max() <= 1e-6, rel.max()                           # ... so it is the LQR
    assert mpc.solves == len(u)


def dense_qp(qp, design, xi0, setpoint, rho):
    """Solve the module's QP written independently: states as variables, cvxpy + Clarabel."""
    A, B, Q, P, R = design.A_loop, design.B_loop, design.Q_loop, design.P, design.R[0, 0]
    H, m = qp.H, A.shape[0]
    X, U, S = cp.Variable((H + 1, m)), cp.Variable(H), cp.Variable(H)
    P = 0.5 * (P + P.T)
    cost = sum(cp.quad_form(X[k], Q) for k in range(1, H)) + cp.quad_form(X[H], P) \
        + R * cp.sum_squares(U) + rho * cp.sum(S) + rho * cp.sum_squares(S)
    cons = [X[0] == xi0, S >= 0, cp.abs(U) <= qp.F,
            cp.abs(X[1:, 0] + setpoint) <= qp.L + S]
    cons += [X[k + 1] == A @ X[k] + B[:, 0] * U[k] for k in range(H)]
    cp.Problem(cp.Minimize(cost), cons).solve(solver=cp.CLARABEL, tol_gap_abs=1e-12,
                                              tol_gap_rel=1e-12, tol_feas=1e-12)
    return U.value


@pytest.mark.parametrize("solver", ["osqp", "proxsuite"])
def test_constrained_plan_matches_an_independent_qp(solver):
    values = {**SINGLE, "integral": "lqi", "Qi": 10.0, "actuation_delay": 0.02,
              "mpc_horizon": 15, "mpc_track_weight": 1e3}
    c = build_controller(values)
    qp = MpcQp(c.design, 15, 20.0, 0.5, 1e3, 4000, 0.0, solver)
    rng = np.random.default_rng(18)
    m = c.design.A_loop.shape[0]
    worst, active, n = 0.0, 0, 0
    while n < 100:
        xi0 = np.zeros(m)
        xi0[:4] = rng.uniform([-0.45, -0.15, -1.0, -0.5], [0.45, 0.15, 1.0, 0.5])
        xi0[4:6] = rng.uniform(-20.0, 20.0, 2)        # forces already sent
        xi0[6] = rng.uniform(-0.05, 0.05)              # LQI integrator
        setpoint = rng.uniform(-0.1, 0.1)
        qp.forget()
        res = qp.solve(xi0, setpoint)
        assert res.ok, res.status
        U, S = qp.plan[0], qp.plan[1]
        ref = dense_qp(qp, c.design, xi0, setpoint, 1e3)
        worst = max(worst, float(np.abs(U - ref).max()))
        assert np.abs(U).max() <= 20.0 + 1e-5              # ADMM tolerance
        cart = (qp.Phi @ xi0 + qp.Gamma @ U)[0::m] + setpoint
        assert np.all(np.abs(cart) <= 0.5 + S + 1e-5) and np.all(S >= -1e-5)
        active += res.active > 0
        n += 1
    assert active >= 50                                  # the bounds did bind
    print(f"max |U_mpc - U_cvxpy| = {worst:.2e} N over {n} states, {active} with active bounds")
    assert worst <= 1e-4, worst


@pytest.mark.parametrize("change", [{"max_iter": 1}, {"time_budget": 1e-9},
                                    {"time_budget": 1e-9, "solver": "proxsuite"}])
def test_a_failed_solve_applies_the_saturated_lqr_and_is_counted(change):
    c = build_controller({**SINGLE, "integral": "lqi", "time_mode": "realtime"})
    mpc = MpcController(c.design, 0.0, 20.0, replace(c.mpc, **change))
    lqr = Controller(c.design, 0.0, 20.0)
    for x in ([0.3, 0.2, 0.5, 0.3], [0.0, 0.01, 0.0, 0.0], [np.nan, 0.0, 0.0, 0.0]):
        u, u_lqr = mpc.step(np.array(x)), lqr.step(np.array(x))
        assert np.isfinite(u) and abs(u) <= 20.0
        if np.isfinite(u_lqr):
            assert u == u_lqr
    assert mpc.fallbacks == mpc.solves == 3


def test_lockstep_ignores_the_time_budget_and_retune_rebuilds_the_qp():
    c = build_controller({**SINGLE, "mpc_time_budget": 0.001})
    assert c.mpc.time_budget == 0.0 and c.law == "mpc" and "mpc" in LAWS
    rt = build_controller({**SINGLE, "time_mode": "realtime"})
    assert rt.mpc.time_budget == pytest.approx(0.005)         # unset: half the period
    mpc = make_controller(c)
    assert mpc.qp.H == 20 and mpc.mode == "mpc"
    assert mpc.qp.L == pytest.approx(0.49)             # track_limit less mpc_track_margin
    mpc.step(np.array([0.0, 0.05, 0.0, 0.0]))
    new = build_controller({**SINGLE, "mpc_horizon": 7, "track_limit": 0.0})
    mpc.retune(new.design, 0.0, 20.0, new.law_settings)
    assert mpc.qp.H == 7 and mpc.qp.ns == 0
    assert np.isfinite(mpc.step(np.array([0.0, 0.05, 0.0, 0.0])))
    assert make_controller(build_controller({**SINGLE, "law": "lqr"})).mode == "balance"


@pytest.mark.parametrize("change, name", [
    ({"law": "pid"}, "law"), ({"mpc_horizon": 0}, "mpc_horizon"),
    ({"mpc_horizon": 2.5}, "mpc_horizon"), ({"mpc_horizon": 501}, "mpc_horizon"),
    ({"mpc_track_weight": 0.0}, "mpc_track_weight"),
    ({"mpc_track_weight": float("nan")}, "mpc_track_weight"),
    ({"mpc_time_budget": -0.001}, "mpc_time_budget"),
    ({"mpc_time_budget": 0.5}, "mpc_time_budget"), ({"mpc_solver": "qpoases"}, "mpc_solver"),
    ({"track_limit": -1.0}, "track_limit"), ({"mpc_track_margin": 0.5}, "mpc_track_margin"),
    ({"mpc_track_margin": -0.01}, "mpc_track_margin"), ({"integral": "seed"}, "integral"),
    ({"design": "continuous"}, "design"), ({"mode": "swingup"}, "law")])
def test_bad_values_are_refused_naming_the_parameter(change, name):
    with pytest.raises(ConfigError) as err:
        build_controller({**SINGLE, **change})
    text = str(err.value)
    assert text.startswith(f"{name}: ") and "\n" not in text, text
