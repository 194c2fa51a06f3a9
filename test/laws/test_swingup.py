"""Energy swing-up: eq S1 energy rate, catch set from the ROA, nonlinear loops to upright."""

import math

import numpy as np
import pytest

from invpend_ros.params.settings import controller_from_params, estimator_from_params
from invpend_ros.params.checks import ConfigError
from invpend_ros.design.lqr import design_controller
from invpend_ros.estimation.filters import make_estimator
from invpend_ros.physics.integrate import zoh_step
from invpend_ros.physics.model import default_double, default_single
from invpend_ros.analysis.attraction import catch_box, resolve_catch, sweep_plane
from invpend_ros.analysis.batch import ClosedLoop, Criteria, simulate_batch
from invpend_ros.laws.swingup import (force_for_acceleration, pivot_energy, pumping_direction,
                                      swingup_from_params, SwingUpController, SwingUpSettings,
                                      upright_rate)
from invpend_ros.physics.angles import wrap_angle

T, SUBSTEPS, FORCE, TRACK = 0.01, 4, 20.0, 1.5
BALANCE = {"Q": [10.0, 100.0, 10.0, 10.0], "integral": "lqi", "Qi": 1.0}


@pytest.fixture(scope="module")
def pic():
    model = default_single()
    return model, design_controller(model, controller_from_params(model, BALANCE), T)


@pytest.mark.parametrize("make", [default_single, default_double])
def test_pivot_energy_rate_is_eq_s1(make):
    """dE_p/dt = −ẍ Σ h_i θ̇_i cos θ_i − θ̇ᵀF_θθθ̇; the total energy's rate is not that."""
    model = make().with_parameters(cart_friction=0.7,
                                   joint_friction=(0.05,) * make().n_links)
    rng = np.random.default_rng(4)
    x = rng.normal(scale=2.0, size=(20, model.n_x))
    u = rng.normal(scale=10.0, size=20)
    f = model.dynamics(x, u)
    eps = 1e-6
    rate = (pivot_energy(model, x + eps * f) - pivot_energy(model, x - eps * f)) / (2 * eps)
    n = model.n_q
    Fjj = model.friction_matrix[1:, 1:]
    joint = np.einsum("bi,ij,bj->b", x[:, n + 1:], Fjj, x[:, n + 1:])
    np.testing.assert_allclose(rate, -f[:, n] * pumping_direction(model, x) - joint,
                               rtol=1e-6, atol=1e-6)
    total = (model.energy(x + eps * f) - model.energy(x - eps * f)) / (2 * eps)
    np.testing.assert_allclose(total, u * x[:, n] - 0.7 * x[:, n] ** 2 - joint, rtol=1e-6,
                               atol=1e-6)              # cart power, not the links' energy
    up, down = np.zeros(model.n_x), np.zeros(model.n_x)
    down[1:n] = math.pi
    assert pivot_energy(model, up) == pytest.approx(model.upright_energy())
    assert pivot_energy(model, down) == pytest.approx(-model.upright_energy())


def test_force_for_acceleration_realises_it():
    model = default_double()
    x = np.array([0.3, 2.0, -1.0, 0.5, 3.0, -2.0])
    u = force_for_acceleration(model, x, 1.7)
    assert model.dynamics(x, u)[model.n_q] == pytest.approx(1.7)


def test_catch_set_lies_in_the_region_of_attraction_and_beats_a_box(pic):
    model, design = pic
    loop = ClosedLoop(model, design, FORCE)
    crit = Criteria(horizon=8.0, settle_angle=0.05, track_limit=TRACK)
    grid = sweep_plane(loop, crit, 41, (1.0, 3.7))
    lam = upright_rate(model)
    assert lam == pytest.approx(math.sqrt(9.81 * 1.0 / (1.0 + 4.0 / 12.0)))
    th_c, om_c = catch_box(grid, lam)
    box_th, box_om = catch_box(grid, 0.0)
    assert th_c * om_c > 3 * box_th * box_om        # aligned with the band: far larger
    # an independent finer check: states of the catch set (edges and corners) are caught
    th = np.linspace(-th_c, th_c, 9)
    corners = np.concatenate([np.stack([th, -lam * th + s * om_c], 1) for s in (-1, 0, 1)])
    x0 = np.zeros((len(corners), 4))
    x0[:, 1], x0[:, 3] = corners[:, 0], corners[:, 1]
    assert simulate_batch(loop, x0, crit).stabilised.all()


def simulate(model, ctl, x0, seconds=30.0, measured=None, sigma=1e-3, hanging_prior=False,
             seed=0):
    """Run the closed loop (RK4 at 4× the control rate) until balanced and centred for 3 s."""
    est, C = None, None
    if measured:
        s = estimator_from_params(model, {"measured": measured, "filter": "ekf",
                                          "Vd": [1e-4] * model.n_x,
                                          "Vn": [sigma ** 2] * len(measured)})
        est, C = make_estimator(model, s, T, SUBSTEPS), s.C
    rng = np.random.default_rng(seed)
    x, u, good, log = np.array(x0, dtype=float), 0.0, 0, {"u": [], "x": [], "t_up": None}
    for k in range(int(round(seconds / T))):
        x_hat = x
        if est is not None:
            y = C @ x + sigma * rng.standard_normal(C.shape[0])
            first = not est.initialised
            x_hat = est.step(y, u)
            if first and hanging_prior:   # prior knowledge: it starts hanging
                prior = np.zeros(model.n_x)
                prior[1] = math.pi
                est.reset(y, x0=prior)
                x_hat = est.x
        u = ctl.step(x_hat)
        if ctl.mode == "balance" and log["t_up"] is None:
            log["t_up"] = k * T
        x = zoh_step(model.dynamics, x, u, T, SUBSTEPS)
        log["u"].append(u)
        log["x"].append(x)
        good = good + 1 if abs(wrap_angle(x[1])) < 0.01 and abs(x[0]) < 0.1 else 0
        if good * T >= 3.0:
            break
    log["t_end"] = (k + 1) * T
    log["u"], log["x"] = np.array(log["u"]), np.array(log["x"])
    return log


def check_swung_up(ctl, log):
    assert ctl.mode == "balance" and ctl.switches == 1   # one hand-over, no chattering
    assert log["t_end"] < 30.0                           # balanced and centred for 3 s by then
    x = log["x"][-1]
    assert abs(wrap_angle(x[1])) < 0.01 and abs(x[0]) < 0.1
    assert np.abs(log["u"]).max() <= FORCE
    assert np.abs(log["x"][:, 0]).max() < TRACK


def test_swingup_from_hanging_full_state(pic):
    model, design = pic
    settings = resolve_catch(model, design, FORCE, SwingUpSettings(track_limit=TRACK))
    ctl = SwingUpController(model, design, 0.0, FORCE, settings)
    log = simulate(model, ctl, [0.0, math.pi - 0.05, 0.0, 0.0])
    check_swung_up(ctl, log)
    # Regression band, not a derived bound: the noise-free run is deterministic and measured
    # 9.0 s; the band catches a swing-up that stalls or a hand-over that comes far too early.
    assert 5.0 < log["t_up"] < 15.0
    assert np.abs(log["u"]).max() == pytest.approx(FORCE)  # the limit is used, not exceeded


def test_swingup_with_ekf_on_cart_and_angle(pic):
    model, design = pic
    settings = resolve_catch(model, design, FORCE, SwingUpSettings(track_limit=TRACK))
    ctl = SwingUpController(model, design, 0.0, FORCE, settings)
    log = simulate(model, ctl, [0.0, math.pi - 0.05, 0.0, 0.0],
                   measured=["cart_position", "pole1_angle"], seed=1)
    check_swung_up(ctl, log)


def test_swingup_with_ekf_on_cart_only_needs_the_hanging_prior(pic):
    model, design = pic
    settings = resolve_catch(model, design, FORCE, SwingUpSettings(track_limit=TRACK))
    ctl = SwingUpController(model, design, 0.0, FORCE, settings)
    log = simulate(model, ctl, [0.0, math.pi - 0.05, 0.0, 0.0], measured=["cart_position"],
                   sigma=1e-4, hanging_prior=True)
    check_swung_up(ctl, log)
    blind = SwingUpController(model, design, 0.0, FORCE, settings)
    log = simulate(model, blind, [0.0, math.pi - 0.05, 0.0, 0.0], seconds=4.0,
                   measured=["cart_position"], sigma=1e-4)
    assert blind.switches > 1          # believes it is upright from the start: it is not


def test_hysteresis_reset_retune_and_settings(pic):
    model, design = pic
    ctl = SwingUpController(model, design, 0.0, FORCE, SwingUpSettings(
        catch_angle=0.2, catch_rate=0.3, catch_slope=2.0, release_factor=2.0))
    assert ctl.catch == (0.2, 0.3) and ctl.slope == 2.0 and ctl.mode == "swingup"
    ctl.step(np.array([0.0, 0.1 + 2 * math.pi, 0.0, -0.1]))  # ν = −0.1 + 0.2: inside
    assert ctl.mode == "balance" and ctl.switches == 1
    ctl.step(np.array([0.0, 0.3, 0.0, -0.5]))                # outside catch, inside release
    assert ctl.mode == "balance"
    ctl.step(np.array([0.0, 0.5, 0.0, 0.0]))                 # outside release
    assert ctl.mode == "swingup" and ctl.switches == 2
    ctl.retune(design, 0.5, 10.0)
    assert ctl.setpoint == 0.5 and ctl.force_limit == 10.0 and ctl.design is design
    assert abs(ctl.step(np.array([0.0, math.pi, 0.0, 1.0]))) <= 10.0
    ctl.reset()
    assert ctl.mode == "swingup" and ctl.z == 0.0 and not ctl.saturated
    s = swingup_from_params({"swingup_energy_gain": 2.0, "swingup_catch_angle": 0.1,
                             "swingup_catch_rate": 0.2})
    assert s.energy_gain == 2.0 and not s.auto_catch
    with pytest.raises(ConfigError, match="^swingup_catch_angle: set both"):
        SwingUpSettings(catch_angle=0.1)
    with pytest.raises(ConfigError, match="^swingup_release_factor"):
        SwingUpSettings(release_factor=0.5)
    with pytest.raises(ConfigError, match="^swingup_energy_gain"):
        swingup_from_params({"swingup_energy_gain": 0.0})


def test_double_pendulum_partial_result_energy_pumped_not_caught():
    """DPIC: eq S2 on the total pivot energy pumps E_p to about E_up; no reliable catch.

    Measured (these settings, 20 N, θ1,2 = π + small offsets): E_p first within 10 % of
    E_up = 7.66 J after 2.2-2.5 s, then median |E_p − E_up| 0.34-0.58 J but 90th percentile
    2.7-3.4 J over 5-30 s (energy sloshes between the links), cart within 2 m.  Of 20 runs
    × 60 s one was caught and balanced (after 17 s), one caught and lost again.
    """
    model = default_double()
    design = design_controller(model, controller_from_params(model, {
        "Q": [100.0, 1000.0, 1000.0, 10.0, 10.0, 10.0], "integral": "lqi", "Qi": 10.0}), T)
    settings = SwingUpSettings(energy_gain=10.0, accel_limit=8.0, centring_gain=4.0,
                               centring_damping=4.0, catch_angle=0.2, catch_rate=0.8,
                               catch_slope=0.0)
    ctl = SwingUpController(model, design, 0.0, FORCE, settings)
    x = np.array([0.0, math.pi + 0.03, math.pi - 0.04, 0.0, 0.0, 0.0])
    e_up, errors, us, carts = model.upright_energy(), [], [], []
    for _ in range(3000):
        u = ctl.step(x)
        x = zoh_step(model.dynamics, x, u, T, SUBSTEPS)
        errors.append(float(pivot_energy(model, x)) - e_up)
        us.append(u)
        carts.append(x[0])
    err = np.abs(errors)
    assert errors[0] < -0.9 * e_up                        # starts hanging: E_p ≈ −E_up
    assert np.argmax(err < 0.1 * e_up) * T < 5.0          # pumped up within seconds
    assert np.median(err[500:]) < 0.1 * e_up              # and kept about the upright value
    assert np.abs(us).max() <= FORCE and np.abs(carts).max() < 2.5


def test_resolve_catch_and_retune_with_settings(pic, monkeypatch):
    """The builder resolves the automatic catch set once (cached); the law needs it resolved."""
    from invpend_ros.analysis import attraction
    model, design = pic
    auto = SwingUpSettings(track_limit=TRACK)
    resolved = resolve_catch(model, design, FORCE, auto)
    assert not resolved.auto_catch and resolved.track_limit == TRACK
    with pytest.raises(ValueError, match="catch set must be explicit"):
        SwingUpController(model, design, 0.0, FORCE, auto)
    ctl = SwingUpController(model, design, 0.0, FORCE, resolved)
    assert (resolved.catch_angle, resolved.catch_rate) == pytest.approx(ctl.catch)
    with pytest.raises(ValueError, match="catch set must be explicit"):
        ctl.retune(design, 0.0, FORCE, auto)

    def sweep_again(*args):
        raise AssertionError("the catch set was swept again instead of taken from the cache")
    monkeypatch.setattr(attraction, "auto_catch_box", sweep_again)   # resolve_catch's
    assert resolve_catch(model, design, FORCE, auto) == resolved           # from the cache
    explicit = SwingUpSettings(catch_angle=0.2, catch_rate=0.3)
    assert resolve_catch(model, design, FORCE, explicit) is explicit
    ctl = SwingUpController(model, design, 0.0, FORCE, resolved)
    ctl.step(np.array([0.0, 0.01, 0.0, 0.0]))
    assert ctl.mode == "balance"
    ctl.retune(design, 0.0, FORCE, SwingUpSettings(catch_angle=0.2, catch_rate=0.3,
                                                   catch_slope=1.0, energy_gain=2.0))
    assert ctl.mode == "balance" and ctl.catch == (0.2, 0.3) and ctl.slope == 1.0
    assert ctl.settings.energy_gain == 2.0
    with pytest.raises(ConfigError, match="^swingup_catch_angle: no automatic catch set"):
        resolve_catch(default_double(), design, FORCE, auto)
