"""Parameter values → the designed loop: the one builder every caller uses.

Each ``build_*`` takes the plain parameter mapping of one node (names of
:mod:`invpend_ros.params.schema`; ``None`` for unset; a missing name takes its schema default)
and returns one frozen value, or raises :class:`~invpend_ros.params.checks.ConfigError`
naming the parameter.  Beyond the per-parameter checks of :mod:`invpend_ros.params.settings`
they check the whole: the measured channels make the model observable (estimator), the
designed closed loop is stable and, in swing-up mode, the catch set is resolved (controller).
The plant's counterpart is :func:`invpend_ros.plant.simulation.build_plant`.

Callers: the controller and estimator nodes (:func:`build_controller`, :func:`build_estimator`,
:func:`make_controller`), the controller's margins (:mod:`invpend_ros.assembly.design_margins`),
``robustness`` and the benchmark (:func:`configured_loop`), ``campaign``
(:func:`build_belief`).

Every design is for the delay the loop has (:func:`loop_delay`, the one reading of the rule
:func:`invpend_ros.design.delay.design_delay`): ``actuation_delay`` of ``/**`` (known to every
node) plus the time mode's own (realtime ``next_tick``: one period).  The controller's LQR/LQI
gain is designed on the past-input augmented model and the estimator predicts with the
forces in effect (:mod:`invpend_ros.design.delay`).

A control law is chosen in one place, :data:`LAWS`, by :func:`choice_of_law`: ``mode``
(balance or swing-up) and, for balance, ``law`` (``lqr``: the saturated LQR/LQI, ``mpc``: the
constrained MPC of :mod:`invpend_ros.laws.mpc` on the same design).  A new law is one module
in :mod:`invpend_ros.laws` and one entry there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Callable, Mapping

import numpy as np

from invpend_ros.analysis import monte_carlo
from invpend_ros.analysis.attraction import resolve_catch
from invpend_ros.analysis.sampled_loop import sampled_loop, SampledLoop
from invpend_ros.design.delay import design_delay, mode_delay
from invpend_ros.design.lqr import check_observable, Design, design_controller
from invpend_ros.estimation.filters import make_estimator
from invpend_ros.interface import LOCKSTEP
from invpend_ros.laws.feedback import Controller
from invpend_ros.laws.law import Law
from invpend_ros.laws.mpc import check_mpc_design, MpcController, mpc_from_params, MpcSettings
from invpend_ros.laws.swingup import SwingUpController, SwingUpSettings, swingup_from_params
from invpend_ros.params.checks import ConfigError, gap_threshold
from invpend_ros.params.schema import with_defaults
from invpend_ros.params.settings import (controller_from_params, ControllerSettings,
                                         estimator_from_params, EstimatorSettings,
                                         initial_estimate_from_params, model_from_params, Timing,
                                         timing_from_params)
from invpend_ros.physics.model import CartPendulum
from invpend_ros.plant.truth import differing


def loop_delay(values: Mapping[str, Any], timing: Timing) -> float:
    """Input delay the design compensates, s (:func:`invpend_ros.design.delay.design_delay`).

    ``actuation_delay`` (finite, ≥ 0) plus one period for realtime ``actuation: next_tick``;
    a ConfigError names ``actuation_delay`` or ``actuation``.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain parameter values with ``actuation_delay`` and ``actuation``.
    timing : Timing
        Time mode and control period of the node.

    Returns
    -------
    float
        Total input delay (s) for the delayed ZOH of Åström & Wittenmark eq 2.12.
    """
    return design_delay(values["actuation_delay"], timing.time_mode, values["actuation"],
                        timing.period)


@dataclass(frozen=True)
class EstimatorConfig:
    """Model, timing and validated noise settings of the estimator.

    Parameters
    ----------
    model : CartPendulum
        Plant model (seed 000 eqs 2.3–2.7).
    timing : Timing
        Time mode, physics and control rates.
    settings : EstimatorSettings
        Filter kind, C, Vd and Vn (seed 002 §5).
    reinit_gap_ns : int
        Measurement gap (ns) after which the filter re-initialises (``reinit_gap``).
    prior : numpy.ndarray or None, optional
        Initial estimate of the unmeasured states; None: zero.
    delay : float, optional
        Input delay (s) the filter predicts with (:func:`loop_delay`).
    """

    model: CartPendulum
    timing: Timing
    settings: EstimatorSettings
    reinit_gap_ns: int      # ``reinit_gap``
    prior: np.ndarray | None = None
    delay: float = 0.0      # the input delay the filter predicts with, s (:func:`loop_delay`)


def build_estimator(values: Mapping[str, Any]) -> EstimatorConfig:
    """Validate the estimator's parameters, including observability of ``measured``.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain values of the estimator's rows of :mod:`invpend_ros.params.schema` (``None``: unset).

    Returns
    -------
    EstimatorConfig
        The model, timing, noise settings (Vd, Vn, C), the re-initialisation gap in ns and
        the input delay of :func:`loop_delay`.

    Raises
    ------
    ConfigError
        Naming the first invalid parameter, e.g. ``measured`` when (A, C) of the upright
        linearisation (physics.md eq 2.8) is not observable.
    """
    values = with_defaults("estimator", values)
    model = model_from_params(values)
    timing = timing_from_params(values)
    settings = estimator_from_params(model, values)
    A, _ = model.linearize()
    check_observable(A, settings.C, settings.channels)
    gap = gap_threshold("reinit_gap", values["reinit_gap"], timing.period)
    return EstimatorConfig(model, timing, settings, round(1e9 * gap),
                           initial_estimate_from_params(model, values), loop_delay(values, timing))


@dataclass(frozen=True)
class ControllerConfig:
    """Validated settings of the controller and the gains designed from them.

    Parameters
    ----------
    timing : Timing
        Time mode, physics and control rates.
    settings : ControllerSettings
        Weights Q, R (seed 002 LQR), integral mode, set-point and force limit.
    design : Design
        Gains designed from ``settings`` (:func:`invpend_ros.design.lqr.design_controller`).
    reset_gap_ns : int
        Estimate gap (ns) after which the controller resets (``reset_gap``).
    model : CartPendulum or None, optional
        Plant model, needed for swing-up.
    swingup : SwingUpSettings or None, optional
        Swing-up settings with the catch set resolved; None: balance only.
    law : str, optional
        The control law, a key of :data:`LAWS` (:func:`choice_of_law`).
    mpc : MpcSettings or None, optional
        The MPC's settings (``law: mpc``); None otherwise.
    """

    timing: Timing
    settings: ControllerSettings
    design: Design
    reset_gap_ns: int      # ``reset_gap``
    model: CartPendulum | None = None
    swingup: SwingUpSettings | None = None   # mode swingup, with the catch set resolved
    law: str = "balance"                     # the key of :data:`LAWS`
    mpc: MpcSettings | None = None           # law mpc

    @property
    def law_settings(self) -> SwingUpSettings | MpcSettings | None:
        """Return the law's own settings, as its ``retune`` takes them (None: the LQR law)."""
        return self.mpc if self.law == "mpc" else self.swingup


def build_controller(values: Mapping[str, Any]) -> ControllerConfig:
    """Validate the weights and design the gains; an unstable loop is a ConfigError.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain values of the controller's rows of :mod:`invpend_ros.params.schema` (``None``:
        unset).

    Returns
    -------
    ControllerConfig
        Settings, the design (K of seed 002 §4, k_z for LQI) and, in ``mode: swingup``, the
        swing-up settings with the catch set of eq S3 resolved.

    Raises
    ------
    ConfigError
        Naming the parameter: an invalid value, a closed loop with an eigenvalue outside the
        unit circle (discrete) or the left half-plane (continuous), swing-up on more links,
        ``design: continuous`` with an input delay (:func:`loop_delay` > 0), swing-up with one,
        ``law: mpc`` with the seed integral form, a continuous design, swing-up, or an invalid
        ``mpc_*`` value.
    """
    values = with_defaults("controller", values)
    model = model_from_params(values)
    timing = timing_from_params(values)
    settings = controller_from_params(model, values)
    law = choice_of_law(values)
    design = design_controller(model, settings, timing.period, loop_delay(values, timing))
    if not design.stable:
        name = "K_I" if settings.integral == "seed" else "Q"
        raise ConfigError(f"{name}: the designed closed loop is unstable "
                          f"(eigenvalues {design.eigenvalues.round(4).tolist()})")
    swingup = None
    if law == "swingup":
        if model.n_links != 1:
            raise ConfigError(f"mode: swingup needs model single (no reliable catch for more "
                              f"links), got {values['model']!r}")
        if design.delay > 0.0:
            raise ConfigError(f"mode: swingup does not compensate an input delay "
                              f"({design.delay:g} s); use actuation_delay 0")
        swingup = resolve_catch(model, design, settings.force_limit, swingup_from_params(values))
    mpc = None
    if law == "mpc":
        check_mpc_design(design)
        mpc = mpc_from_params(values, timing.period, timing.time_mode == LOCKSTEP)
    gap = gap_threshold("reset_gap", values["reset_gap"], timing.period)
    return ControllerConfig(timing, settings, design, round(1e9 * gap), model, swingup, law,
                            mpc)


def _balance(c: ControllerConfig) -> Controller:
    return Controller(c.design, c.settings.setpoint, c.settings.force_limit)


def _swingup(c: ControllerConfig) -> SwingUpController:
    return SwingUpController(c.model, c.design, c.settings.setpoint, c.settings.force_limit,
                             c.swingup)


def _mpc(c: ControllerConfig) -> MpcController:
    return MpcController(c.design, c.settings.setpoint, c.settings.force_limit, c.mpc)


#: The control laws: the one place a law is chosen (keys: :func:`choice_of_law`).
LAWS: dict[str, Callable[[ControllerConfig], Law]] = {"balance": _balance, "swingup": _swingup,
                                                      "mpc": _mpc}
#: The ``mode`` row's options, and the ``law`` row's (the balance law).
MODES = ("balance", "swingup")
BALANCE_LAWS = ("lqr", "mpc")


def choice_of_law(values: Mapping[str, Any]) -> str:
    """Return the key of :data:`LAWS` that ``mode`` and ``law`` select.

    ``mode: balance`` with ``law: lqr`` is ``balance``, with ``law: mpc`` is ``mpc``;
    ``mode: swingup`` is ``swingup`` and balances with the LQR (``law: mpc`` is refused).

    Parameters
    ----------
    values : Mapping[str, Any]
        The controller's parameter values with ``mode`` and ``law``.

    Returns
    -------
    str
        A key of :data:`LAWS`.

    Raises
    ------
    ConfigError
        Naming ``mode`` or ``law`` for an unknown value or swing-up with law mpc.
    """
    mode, law = values["mode"], values["law"]
    if mode not in MODES:
        raise ConfigError(f"mode: must be one of {', '.join(MODES)}; got {mode!r}")
    if law not in BALANCE_LAWS:
        raise ConfigError(f"law: must be one of {', '.join(BALANCE_LAWS)}; got {law!r}")
    if mode == "swingup" and law != "lqr":
        raise ConfigError("law: mpc is a balance law; mode swingup balances with law lqr")
    return "mpc" if law == "mpc" else mode


def make_controller(c: ControllerConfig) -> Law:
    """Build the law ``c.law`` selects, fresh (zero integrator state).

    Parameters
    ----------
    c : ControllerConfig
        Validated controller configuration (:func:`build_controller`).

    Returns
    -------
    Law
        The balance law, or swing-up then balance.
    """
    return LAWS[c.law](c)


# ------------------------------------------------------------------ the whole loop
@dataclass(frozen=True)
class ConfiguredLoop:
    """The loop a configuration describes: the believed design and the true plant around it.

    Parameters
    ----------
    controller : ControllerConfig
        The controller as its node builds it.
    estimator : EstimatorConfig
        The estimator as its node builds it.
    loop : SampledLoop
        The linear sampled loop, broken at the plant input: the true plant (its model, input
        delay and ``actuator_gain``) and the believed compensator.
    truth_differs : tuple of str
        The physical parameters where the plant is not the belief
        (:func:`invpend_ros.plant.truth.differing`).
    """

    controller: ControllerConfig
    estimator: EstimatorConfig
    loop: SampledLoop
    truth_differs: tuple[str, ...] = ()


def configured_loop(controller: Mapping[str, Any], estimator: Mapping[str, Any],
                    plant: Mapping[str, Any] | None = None) -> ConfiguredLoop:
    """Build the loop the three nodes' values describe (ConfigError for an invalid one).

    The estimator and the controller are built as their nodes build them; the plant's values
    (``/**`` + its section) are the truth: a physical parameter, ``actuation_delay`` or
    ``actuation`` set only there is a truth the design does not know, and the loop analysed
    is the true one.  A ``mode: swingup`` controller is analysed by its balance law, a
    ``filter: ekf`` estimator as its upright linearisation (the KF).

    Parameters
    ----------
    controller, estimator : Mapping[str, Any]
        The two nodes' parameter values.
    plant : Mapping[str, Any] or None, optional
        The plant's parameter values; None: the plant is the belief.

    Returns
    -------
    ConfiguredLoop
        The configurations and the sampled loop.
    """
    ctl = build_controller({**controller, "mode": "balance"})
    est = build_estimator(estimator)
    if plant is None:
        return ConfiguredLoop(ctl, est, sampled_loop(ctl.model, est.settings, ctl.design))
    truth = with_defaults("plant", plant)
    timing = timing_from_params(truth)
    loop = sampled_loop(ctl.model, est.settings, ctl.design, loop_delay(truth, timing),
                        model_from_params(truth), truth["actuator_gain"])
    return ConfiguredLoop(ctl, est, loop, tuple(differing(plant, controller)))


def build_belief(estimator: Mapping[str, Any], controller: Mapping[str, Any],
                 steps: int, actuation: str | None = None) -> monte_carlo.Belief:
    """Build the campaign's nominal estimator and controller as the nodes build them.

    The filter is the linear Kalman filter of seed 002 §5.2 (eq 23) on the ZOH model with the
    known delay (:func:`invpend_ros.estimation.filters.make_estimator`); its gains are
    computed once, as they do not depend on the data.  ``law: mpc`` gives every sample its
    own MPC (:attr:`monte_carlo.Belief.law`, stepped one by one, without the realtime time
    budget).  Refused, as the batch cannot reproduce them: ``filter: ekf``, a controller
    ``mode`` other than balance, and whatever the nodes refuse.

    Parameters
    ----------
    estimator, controller : Mapping[str, Any]
        The two nodes' effective parameter values.
    steps : int
        Number of control periods to simulate (one Kalman gain per period).
    actuation : str or None, optional
        ``/**`` ``actuation`` (realtime ``next_tick``: one period's delay); None: the
        nodes' own.

    Returns
    -------
    monte_carlo.Belief
        The nominal belief every sample runs.
    """
    extra = {} if actuation is None else {"actuation": actuation}
    controller = with_defaults("controller", {**controller, **extra})
    if controller["mode"] != "balance":
        raise ConfigError("mode: the campaign simulates the balance law only")
    ctl = build_controller(controller)
    law = None
    if ctl.law == "mpc":     # per sample, no time budget: the batch is deterministic
        law = partial(make_controller, replace(ctl, mpc=replace(ctl.mpc, time_budget=0.0)))
    est = build_estimator({**estimator, **extra})
    if est.settings.filter != "kf":
        raise ConfigError("filter: the campaign simulates the linear Kalman filter (kf) only")
    kf = make_estimator(est.model, est.settings, ctl.timing.period, delay=est.delay)
    own = mode_delay(ctl.timing.time_mode, controller["actuation"], ctl.timing.period)
    return monte_carlo.belief(ctl.timing, ctl.design, ctl.settings, kf, est.prior, own, steps,
                              law)
