"""Validated configurations of the estimator and the controller, built from parameter values.

Each ``build_*`` takes the plain parameter mapping of one node (names of
:mod:`invpend_ros.params`; ``None`` for unset) and returns one frozen value, or raises
:class:`~invpend_ros.config_checks.ConfigError` naming the parameter.  Beyond the
per-parameter checks of :mod:`invpend_ros.config` they check the whole: the measured
channels make the model observable (estimator), the designed closed loop is stable and, in
swing-up mode, the catch set is swept (controller).  The plant's counterpart is
:func:`invpend_ros.simulation.build_plant`.

Both design for the delay the loop has (:func:`loop_delay`): ``actuation_delay`` of ``/**``
(known to every node) plus the time mode's own (realtime ``next_tick``: one period).  The
controller's LQR/LQI gain is designed on the past-input augmented model and the estimator
predicts with the forces in effect (:mod:`invpend_ros.delay`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from invpend_ros.config import (ControllerSettings, EstimatorSettings, Timing,
                                controller_from_params, estimator_from_params,
                                initial_estimate_from_params, timing_from_params)
from invpend_ros.config_checks import ConfigError, choice, gap_threshold
from invpend_ros.config_model import model_from_params
from invpend_ros.delay import design_delay
from invpend_ros.design import check_observable, Design, design_controller
from invpend_ros.feedback import Controller
from invpend_ros.model import CartPendulum
from invpend_ros.params import default
from invpend_ros.swingup import (MODES, resolve_catch, SwingUpController, SwingUpSettings,
                                 swingup_from_params)


def loop_delay(values: Mapping[str, Any], timing: Timing) -> float:
    """Input delay the design compensates, s (:func:`invpend_ros.delay.design_delay`).

    ``actuation_delay`` (finite, ≥ 0) plus one period for realtime ``actuation: next_tick``;
    a ConfigError names ``actuation_delay`` or ``actuation``.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain parameter values (``actuation_delay``, ``actuation``; missing: default).
    timing : Timing
        Time mode and control period of the node.

    Returns
    -------
    float
        Total input delay (s) for the delayed ZOH of Åström & Wittenmark eq 2.12.
    """
    return design_delay(values.get("actuation_delay", default("actuation_delay")),
                        timing.time_mode, values.get("actuation", default("actuation")),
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
        Plain values of the estimator's rows of :mod:`invpend_ros.params` (``None``: unset).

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
        Gains designed from ``settings`` (:func:`invpend_ros.design.design_controller`).
    reset_gap_ns : int
        Estimate gap (ns) after which the controller resets (``reset_gap``).
    model : CartPendulum or None, optional
        Plant model, needed for swing-up.
    swingup : SwingUpSettings or None, optional
        Swing-up settings with the catch set resolved; None: balance only.
    """

    timing: Timing
    settings: ControllerSettings
    design: Design
    reset_gap_ns: int      # ``reset_gap``
    model: CartPendulum | None = None
    swingup: SwingUpSettings | None = None   # mode swingup, with the catch set resolved


def build_controller(values: Mapping[str, Any]) -> ControllerConfig:
    """Validate the weights and design the gains; an unstable loop is a ConfigError.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain values of the controller's rows of :mod:`invpend_ros.params` (``None``: unset).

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
        ``design: continuous`` with an input delay (:func:`loop_delay` > 0), swing-up with one.
    """
    model = model_from_params(values)
    timing = timing_from_params(values)
    settings = controller_from_params(model, values)
    design = design_controller(model, settings, timing.period, loop_delay(values, timing))
    if not design.stable:
        name = "K_I" if settings.integral == "seed" else "Q"
        raise ConfigError(f"{name}: the designed closed loop is unstable "
                          f"(eigenvalues {design.eigenvalues.round(4).tolist()})")
    swingup = None
    if choice("mode", values.get("mode", default("mode")), MODES) == "swingup":
        if model.n_links != 1:
            raise ConfigError(f"mode: swingup needs model single (no reliable catch for more "
                              f"links), got {values.get('model')!r}")
        if design.delay > 0.0:
            raise ConfigError(f"mode: swingup does not compensate an input delay "
                              f"({design.delay:g} s); use actuation_delay 0")
        swingup = resolve_catch(model, design, settings.force_limit, swingup_from_params(values))
    gap = gap_threshold("reset_gap", values["reset_gap"], timing.period)
    return ControllerConfig(timing, settings, design, round(1e9 * gap), model, swingup)


def make_controller(c: ControllerConfig) -> Controller | SwingUpController:
    """Balance law, or swing-up then balance when ``c.swingup`` is set.

    Parameters
    ----------
    c : ControllerConfig
        Validated controller configuration (:func:`build_controller`).

    Returns
    -------
    Controller or SwingUpController
        A fresh controller with zero integrator state.
    """
    s = c.settings
    if c.swingup is None:
        return Controller(c.design, s.setpoint, s.force_limit)
    return SwingUpController(c.model, c.design, s.setpoint, s.force_limit, c.swingup)
