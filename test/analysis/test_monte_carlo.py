"""Batch simulation: per-sample agreement with the plant Simulation + core filter/controller."""

from pathlib import Path

import numpy as np
import pytest

from invpend_ros.analysis import monte_carlo as cs
from invpend_ros.plant.actuation import Disturbance
from invpend_ros.analysis.monte_carlo import truth_from_params
from invpend_ros.assembly.designed_loop import build_belief
from invpend_ros.design.lqr import design_controller
from invpend_ros.params.settings import (controller_from_params, estimator_from_params,
                                         initial_estimate_from_params)
from invpend_ros.params.checks import ConfigError
from invpend_ros.params.settings import model_from_params
from invpend_ros.estimation.filters import make_estimator
from invpend_ros.laws.feedback import Controller
from invpend_ros.physics.model import default_double, default_single
from invpend_ros.plant.simulation import Simulation, build_plant
from invpend_ros.analysis import run_metrics as summary
from invpend_ros.tools.harness import Scenario

ROOT = Path(__file__).resolve().parents[2]
STEPS = 600


@pytest.fixture(scope="module")
def params():
    """Effective per-node parameters of config/single.yaml in lockstep."""
    return Scenario(params_file=ROOT / "config" / "single.yaml", time_mode="lockstep").params()


@pytest.fixture(scope="module")
def belief(params):
    """Build the nominal belief of config/single.yaml."""
    return build_belief(params["estimator"], params["controller"], STEPS)


def reference(params, case, steps, lag=0, gain=1.0, push=lambda k: 0.0, known=0.0):
    """One sample the slow way: the plant's Simulation, the core filter and controller.

    ``lag``: the plant applies the command of ``lag`` periods before (a transport delay);
    ``push(k)``: a force added to the plant's in period k, unknown to the filter;
    ``known``: the input delay (s) the filter and the gain are designed for.
    """
    plant = {"watchdog_timeout": 0.2, "lockstep_timeout": 1.0, "fall_policy": "stop",
             **params["plant"], **case}
    sim = Simulation(build_plant(plant))
    est = params["estimator"]
    emodel = model_from_params(est)
    kf = make_estimator(emodel, estimator_from_params(emodel, est), sim.cfg.timing.period,
                        delay=known)
    design = design_controller(model_from_params(params["controller"]),
                               controller_from_params(model_from_params(params["controller"]),
                                                      params["controller"]),
                               sim.cfg.timing.period, known)
    ctl = Controller(design, 0.0, 0.0)
    kf.reset(sim.sample(), x0=initial_estimate_from_params(emodel, est))
    xs, sent = [sim.x.copy()], [0.0] * int(lag)
    for k in range(steps):
        u = ctl.step(kf.x)
        sent.append(u)
        sim.step(gain * sent.pop(0) + push(k))
        y = sim.sample()
        kf.predict(u)
        kf.update(y)
        xs.append(sim.x.copy())
    return np.array(xs), sim.failure


CASES = [{"seed": 2}, {"link_masses": [0.9], "seed": 5}, {"link_masses": [1.15], "seed": 9},
         {"cart_mass": 4.0, "link_lengths": [2.2], "Vd": [1e-6] * 4, "Vn": [4e-6], "seed": 3},
         {"link_masses": [0.6], "seed": 1}]


def test_each_sample_agrees_with_the_single_sample_loop(params, belief):
    """Same seeds, same draws: trajectories agree to 1e-9, failures too (one falls)."""
    truths = [truth_from_params(params["plant"], c) for c in CASES]
    batch = cs.simulate(belief, truths, STEPS)
    assert batch.x.shape == (STEPS + 1, len(CASES), 4)
    failures = []
    for i, case in enumerate(CASES):
        ref, failure = reference(params, case, STEPS)
        assert np.abs(ref - batch.x[:, i]).max() < 1e-9, (i, case)
        failures.append(failure)
    assert batch.failure == failures and "fell" in failures and "" in failures


def test_a_known_two_period_delay_agrees_with_the_delay_aware_filter_and_gain(params):
    """A known 2T delay: the batch is the delay-aware filter and gain, sample by sample.

    ``actuation_delay`` 2T in ``/**``: the nodes' KalmanEstimator(delay) and
    Controller(u_past) with the gain of the augmented design.
    """
    known = {"actuation_delay": 0.02}
    belief = build_belief({**params["estimator"], **known},
                          {**params["controller"], **known}, STEPS)
    assert belief.design.K_u.size == 2 and belief.delayed.d == 2
    truths = [truth_from_params(params["plant"], {**known, **c}) for c in CASES[:3]]
    batch = cs.simulate(belief, truths, STEPS)
    for i, case in enumerate(CASES[:3]):
        ref, failure = reference(params, case, STEPS, lag=2, known=0.02)
        assert np.abs(ref - batch.x[:, i]).max() < 1e-9, (i, case)
        assert failure == batch.failure[i]


def test_a_one_period_delay_and_a_gain_agree_with_the_lagged_loop(params, belief):
    """actuation_delay = T (plant only) is the plant applying the previous command; gain 1.1."""
    case = {"actuation_delay": 0.01, "actuator_gain": 1.1, "seed": 4}
    batch = cs.simulate(belief, [truth_from_params(params["plant"], case)], STEPS)
    ref, _ = reference(params, {"seed": 4}, STEPS, lag=1, gain=1.1)
    assert np.abs(ref - batch.x[:, 0]).max() < 1e-9
    undelayed = cs.simulate(belief, [truth_from_params(params["plant"], {"seed": 4})], STEPS)
    assert np.abs(undelayed.x - batch.x).max() > 1e-4   # the delay is not a no-op


def test_a_cart_push_is_a_force_the_filter_does_not_know(params, belief):
    """A 3 N push over periods 100–109 equals adding 3 N to the plant's force there."""
    push = Disturbance(force=3.0, start=1.0, duration=0.1)
    truth = truth_from_params(params["plant"], {"seed": 6})
    batch = cs.simulate(belief, [truth], STEPS, disturbance=push)
    ref, _ = reference(params, {"seed": 6}, STEPS, push=lambda k: 3.0 if 100 <= k < 110 else 0.0)
    assert np.abs(ref - batch.x[:, 0]).max() < 1e-9
    assert np.abs(ref[111] - reference(params, {"seed": 6}, 111)[0][111]).max() > 1e-4


def test_realtime_next_tick_is_one_period_of_delay(params):
    """The time mode's own delay: realtime next_tick equals lockstep with a known 1-period delay.

    Both designs know the delay (the belief's ``actuation_delay`` of ``/**`` = T), so the
    gains, the filter and the plant's schedule are the same.
    """
    realtime = Scenario(params_file=ROOT / "config" / "single.yaml",
                        time_mode="realtime").params()
    rt = build_belief(realtime["estimator"], realtime["controller"], STEPS, "next_tick")
    assert rt.mode_delay == 0.01 and rt.design_delay == 0.01
    known = {"actuation_delay": 0.01}
    lock = build_belief({**params["estimator"], **known}, {**params["controller"], **known},
                        STEPS)
    assert lock.mode_delay == 0.0 and lock.design_delay == 0.01
    assert np.array_equal(rt.design.K, lock.design.K) and rt.design.K_u.size == 1
    a = cs.simulate(rt, [truth_from_params(params["plant"], {"seed": 4})], STEPS)
    delayed = truth_from_params(params["plant"], {"seed": 4, **known})
    b = cs.simulate(lock, [delayed], STEPS)
    assert np.array_equal(a.x, b.x)


def test_verdicts_are_the_harness_summary(params, belief):
    """The verdicts equal summary.summarize on the same states."""
    truths = [truth_from_params(params["plant"], c) for c in CASES]
    batch = cs.simulate(belief, truths, STEPS)
    got = cs.verdicts(batch, belief, truths)
    for i, t in enumerate(truths):
        s = summary.summarize(batch.t, batch.x[:, i], batch.x[:, i], np.zeros(STEPS + 1),
                              thresholds=summary.Thresholds(fall_angle=t.settings.fall_angle),
                              plant_failure=batch.failure[i])
        assert got[i] == {"stabilised": s["stabilised"], "fell": s["fell"]}
    assert {v["fell"] for v in got} == {True, False}


def test_the_belief_refuses_what_it_cannot_batch(params):
    """An EKF or the swing-up mode: a ConfigError naming the parameter."""
    with pytest.raises(ConfigError, match="filter"):
        build_belief({**params["estimator"], "filter": "ekf"}, params["controller"], 10)
    with pytest.raises(ConfigError, match="mode"):
        build_belief(params["estimator"], {**params["controller"], "mode": "swingup"}, 10)


def test_stacked_models_need_one_size():
    """Coefficients stack over models with the same number of links only."""
    c = cs.stack_coefficients([default_single(), default_single().with_parameters(
        cart_mass=3.0)])
    assert c.total_mass.tolist() == [6.0, 4.0]
    with pytest.raises(ValueError, match="same number of links"):
        cs.stack_coefficients([default_single(), default_double()])


def test_law_mpc_samples_are_the_lqr_where_nothing_binds():
    """config/single_mpc.yaml: each sample its own MPC; no bound binds: the LQI's forces."""
    mpc_params = Scenario(params_file=ROOT / "config" / "single_mpc.yaml",
                          time_mode="lockstep").params()
    steps = 150
    lqr = build_belief(mpc_params["estimator"], {**mpc_params["controller"], "law": "lqr"}, steps)
    mpc = build_belief(mpc_params["estimator"], {**mpc_params["controller"],
                                                 "mpc_horizon": 30}, steps)
    assert lqr.law is None and mpc.law is not None and mpc.law().qp.H == 30
    truths = [truth_from_params(mpc_params["plant"], c) for c in CASES[:2]]
    a, b = cs.simulate(lqr, truths, steps), cs.simulate(mpc, truths, steps)
    assert np.abs(a.u).max() < 10.0                                  # far from 20 N
    assert np.allclose(b.u, a.u, rtol=1e-6, atol=1e-9)
    assert np.allclose(b.x, a.x, rtol=1e-6, atol=1e-9)
