"""Actuation: gain, delay on the physics grid, piecewise on-arrival steps, pushes, pivot torque."""

import math

import numpy as np
import pytest

from invpend_ros.plant.actuation import (Actuator, Disturbance, ForceSchedule,
                                         actuator_from_params, command_index, delay_steps,
                                         lockstep_effect_ns, pivot_torque)
from invpend_ros.params.checks import ConfigError
from invpend_ros.physics.integrate import rk4_step_floats
from invpend_ros.physics.model import default_single, uniform_rods
from invpend_ros.plant.simulation import Simulation, build_plant

PERIOD_NS, SUB = 10_000_000, 4
H = 0.01 / SUB


def _schedule_run(commands, delay):
    """Pieces of every period for commands stamped t_k taking effect after ``delay``."""
    sched, out = ForceSchedule(), []
    for k, u in enumerate(commands):
        sched.push(lockstep_effect_ns(k * PERIOD_NS, delay, PERIOD_NS, SUB), u)
        out.append(sched.steps(k * PERIOD_NS, PERIOD_NS, SUB, H))
    return out


def test_a_pure_delay_of_one_period_is_next_tick():
    """Delay T: period k applies command k−1 (zero in period 0), every step exactly h."""
    commands = [1.0, -2.0, 3.5, 0.25, 7.0]
    periods = _schedule_run(commands, 0.01)
    for k, pieces in enumerate(periods):
        assert pieces == [(H, commands[k - 1] if k else 0.0)] * SUB
    assert delay_steps(0.01, H) == SUB
    assert [command_index(s, SUB, SUB) for s in range(12)] == [-1] * 4 + [0] * 4 + [1] * 4


def test_no_delay_applies_each_command_over_its_own_period():
    """Delay 0: period k applies command k; a delay of 1.4 steps rounds to 1 step."""
    commands = [1.0, -2.0, 3.5]
    assert [p[0][1] for p in _schedule_run(commands, 0.0)] == commands
    periods = _schedule_run(commands, 1.4 * H)
    assert [u for _, u in periods[1]] == [1.0, -2.0, -2.0, -2.0]
    assert command_index(5, 1, SUB) == 1 and command_index(4, 1, SUB) == 0


def test_on_arrival_splits_the_physics_step_at_the_arrival():
    """A force arriving 3.3 ms into a period: step 2 is cut at 0.8 ms, the sum stays T."""
    sched = ForceSchedule()
    sched.push(3_300_000, 5.0)
    pieces = sched.steps(0, PERIOD_NS, SUB, H)
    durations = [d for d, _ in pieces]
    assert [u for _, u in pieces] == [0.0, 0.0, 5.0, 5.0, 5.0]
    assert durations == pytest.approx([H, 0.0008, 0.0017, H, H], abs=1e-15)
    assert sum(durations) == pytest.approx(0.01, abs=1e-15)


def test_piecewise_integration_matches_a_fine_reference():
    """Integrated piecewise, a mid-step force switch matches 1 µs RK4 steps with it."""
    model = default_single()

    def acc(q, qd, u):
        return list(model.accelerations(np.array(q), np.array(qd), u))

    x0 = [0.0, 0.1, 0.0, 0.0]
    sched = ForceSchedule()
    sched.push(3_300_000, 20.0)
    x = x0
    for dt, u in sched.steps(0, PERIOD_NS, SUB, H):
        x = rk4_step_floats(acc, x, u, dt)
    ref = x0
    for i in range(10_000):
        ref = rk4_step_floats(acc, ref, 20.0 if i >= 3300 else 0.0, 1e-6)
    assert np.allclose(x, ref, atol=1e-10, rtol=0)
    ragged = x0
    for _ in range(SUB):  # the switch rounded to the grid (step 1) is visibly different
        ragged = rk4_step_floats(acc, ragged, 20.0 if _ >= 1 else 0.0, H)
    assert np.abs(np.array(ragged) - ref).max() > 1e-5


def _plant_values(**extra):
    return {"model": "single", "control_rate": 100.0, "physics_rate": 400.0,
            "initial_state": [0.0, 0.1, 0.0, 0.0], "Vd": [1e-6] * 4, "Vn": [1e-6], "seed": 4,
            "measured": ["cart_position"], "watchdog_timeout": 0.2, "lockstep_timeout": 1.0,
            "fall_policy": "stop", **extra}


def test_gain_one_and_no_delay_reproduce_the_plant_bit_for_bit():
    """Through the actuator (g 1, d 0) the plant's steps, draws and states are unchanged."""
    cfg = build_plant(_plant_values())
    sim, act = Simulation(cfg), actuator_from_params({})
    assert act == Actuator(1.0, 0.0)
    rng = np.random.default_rng(cfg.settings.seed)
    acc = cfg.model.accelerations_floats
    sched, x = ForceSchedule(), cfg.settings.initial_state.tolist()
    forces = [3.0 * math.sin(0.3 * k) for k in range(60)]
    sim.sample()
    rng.standard_normal(1)
    for k, u in enumerate(forces):
        sim.step(u)
        sched.push(lockstep_effect_ns(k * PERIOD_NS, act.delay, PERIOD_NS, SUB), act.gain * u)
        for dt, ua in sched.steps(k * PERIOD_NS, PERIOD_NS, SUB, cfg.timing.period / SUB):
            x = rk4_step_floats(acc, x, ua, dt)
            x = np.array(x) + cfg.Sd @ rng.standard_normal(4) * math.sqrt(dt)
            x = x.tolist()
        sim.sample()
        rng.standard_normal(1)
        assert np.array_equal(np.array(x), sim.x), k


def test_pivot_torque_matches_the_lagrangian_by_hand():
    """Single pendulum: [M, h c; h c, J][ẍ; θ̈] = [u + h s θ̇² − b ẋ; g h s + τ − c θ̇]."""
    m0, m, L, b, c = 2.0, 0.7, 1.3, 0.4, 0.05
    model = uniform_rods(m0, [m], [L], cart_friction=b, joint_friction=[c])
    lc, inertia, g = L / 2, m * L * L / 12, model.gravity
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, th, xd, thd, u, tau = rng.normal(size=6)
        s, co = math.sin(th), math.cos(th)
        Mm = np.array([[m0 + m, m * lc * co], [m * lc * co, inertia + m * lc * lc]])
        rhs = np.array([u + m * lc * s * thd ** 2 - b * xd, g * m * lc * s + tau - c * thd])
        expected = np.linalg.solve(Mm, rhs)
        got = model.accelerations(np.array([x, th]), np.array([xd, thd]), u,
                                  pivot_torque(2, tau))
        assert np.allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_pivot_torque_does_work_tau_theta_dot():
    """dE/dt = u ẋ + τ θ̇1 − friction (a double pendulum, torque on link 1 only)."""
    model = uniform_rods(1.5, [0.5, 0.75], [0.5, 0.75], cart_friction=0.3,
                         joint_friction=[0.02, 0.01])
    xs = np.array([0.1, 0.3, -0.2, 0.4, -1.1, 0.7])
    u, tau = 1.7, -0.9
    f = model.dynamics(xs, u, pivot_torque(3, tau))
    eps = 1e-6
    dE = (model.energy(xs + eps * f) - model.energy(xs - eps * f)) / (2 * eps)
    qd = xs[3:]
    power = u * qd[0] + tau * qd[1] - qd @ model.friction_matrix @ qd
    assert dE == pytest.approx(power, rel=1e-7)


def test_generalised_force_none_keeps_the_batch_and_float_paths():
    """Qe = None and Qe = 0 give the model's own accelerations (floats and batch)."""
    model = default_single()
    q, qd = np.array([0.2, 0.4]), np.array([0.1, -0.3])
    a0 = model.accelerations(q, qd, 2.0)
    assert np.array_equal(model.accelerations(q, qd, 2.0, [0.0, 0.0]), a0)
    batch = model.accelerations(np.stack([q, q]), np.stack([qd, qd]), np.array([2.0, 2.0]),
                                np.zeros((2, 2)))
    assert np.allclose(batch, a0, rtol=1e-15, atol=0)


def test_disturbance_window_on_the_physics_grid():
    """A push from 1.0 s for 0.1 s acts on the physics steps starting in [1.0, 1.1)."""
    d = Disturbance(force=2.0, torque=-0.5, start=1.0, duration=0.1)
    starts = [s * H for s in range(380, 460)]
    on = [t for t in starts if d.active(t)]
    assert on[0] == pytest.approx(1.0) and on[-1] == pytest.approx(1.1 - H) and len(on) == 40
    assert d.generalized_force(3, 1.05) == [2.0, -0.5, 0.0]
    assert d.generalized_force(3, 1.1) is None


@pytest.mark.parametrize("kwargs, message", [
    ({"force": float("nan")}, "disturbance force"),
    ({"torque": 2e6}, "disturbance torque"),
    ({"duration": -1.0}, "disturbance_duration"),
])
def test_disturbance_is_validated_like_a_force(kwargs, message):
    """A NaN or absurd push is refused with a message that names it."""
    with pytest.raises(ConfigError, match=message):
        Disturbance(**kwargs)


@pytest.mark.parametrize("params, message", [
    ({"actuator_gain": 0.0}, "actuator_gain"),
    ({"actuator_gain": float("inf")}, "actuator_gain"),
    ({"actuation_delay": -0.01}, "actuation_delay"),
    ({"actuation_delay": "x"}, "actuation_delay"),
])
def test_actuator_is_validated(params, message):
    """Gain finite > 0, delay finite >= 0."""
    with pytest.raises(ConfigError, match=message):
        actuator_from_params(params)


def _quiet_plant(**extra):
    return build_plant(_plant_values(Vd=[0.0] * 4, Vn=[0.0], **extra))


def test_simulation_applies_a_mid_period_force_at_its_instant():
    """Realtime timeline: a force effective 3.3 ms into a period matches 1 µs RK4 steps."""
    sim = Simulation(_quiet_plant())
    t0 = 1_700_000_000_000_000_000
    sim.start(t0)
    assert sim.command(50.0, t0 + 3_300_000) == 50.0
    sim.advance()
    model = sim.cfg.model
    ref = [0.0, 0.1, 0.0, 0.0]
    for i in range(10_000):
        ref = rk4_step_floats(model.accelerations_floats, ref, 50.0 if i >= 3300 else 0.0, 1e-6)
    assert np.allclose(sim.x, ref, atol=1e-10, rtol=0) and sim.u == 50.0
    assert sim.t_ns == t0 + PERIOD_NS


def test_simulation_gain_limit_and_lockstep_delay():
    """g_a·sat(u); with actuation_delay = 1.5 periods command k acts from t_k + 15 ms."""
    sim = Simulation(_quiet_plant(force_limit=10.0, actuator_gain=0.5, actuation_delay=0.015))
    assert sim.command(25.0, sim.effect_ns(0)) == 5.0 and sim.saturated
    assert sim.effect_ns(2 * PERIOD_NS) == 2 * PERIOD_NS + 15_000_000
    sim.advance()
    assert sim.u == 0.0   # nothing in effect yet over [0, 10 ms)
    sim.advance()
    assert sim.u == 5.0   # from 15 ms


def test_simulation_pushes_are_refused_when_over_or_too_many():
    """A push over before now is refused; so is the 65th pending one; one acts as Qe."""
    sim = Simulation(_quiet_plant(disturbance_duration=0.05))
    with pytest.raises(ConfigError, match="before the plant's time"):
        sim.push(1.0, 0.0, 0, 60_000_000)
    with pytest.raises(ConfigError, match="disturbance force"):
        sim.push(float("inf"), 0.0, 0, 0)
    d = sim.push(3.0, -0.5, 20_000_000, 0)
    assert (d.force, d.torque, d.start, d.duration) == (3.0, -0.5, 0.02, 0.05)
    for _ in range(63):
        sim.push(1.0, 0.0, 10 ** 10, 0)
    with pytest.raises(ConfigError, match="64 pushes"):
        sim.push(1.0, 0.0, 10 ** 10, 0)
    for _ in range(3):
        sim.advance()
    assert sim.push_mean == pytest.approx((3.0, -0.5))   # period [20, 30) ms: inside the push
