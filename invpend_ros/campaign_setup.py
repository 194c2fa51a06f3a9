"""What a campaign simulates: one nominal belief, and the truth of each sample.

The belief (:class:`Belief`) is the estimator and the controller every sample runs, built
from their effective parameters as the nodes build them: the gain designed for the delay
the loop knows, the linear Kalman filter on the delay-aware sampled model, with its gain
sequence computed once.  A truth (:class:`Truth`) is one sample's plant: the plant's
parameters updated by the sample's values.  :mod:`invpend_ros.campaign_sim` runs every
truth against the belief (docs/robustness-campaign.md, "What the batch simulation
reproduces").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from invpend_ros.actuation import Actuator, actuator_from_params, mode_delay
from invpend_ros.config import (controller_from_params, ControllerSettings, estimator_from_params,
                                initial_estimate_from_params, plant_from_params, PlantSettings,
                                Timing, timing_from_params)
from invpend_ros.config_checks import ConfigError
from invpend_ros.config_model import model_from_params
from invpend_ros.delay import DelayedModel
from invpend_ros.design import Design, design_controller
from invpend_ros.estimation import KalmanEstimator, make_estimator
from invpend_ros.model import CartPendulum
from invpend_ros.simulation import noise_factor


def belief_design(model: CartPendulum, settings: ControllerSettings, period: float,
                  design_delay: float) -> Design:
    """Design the controller's gain as the controller node does.

    ``design_delay`` (s) is the delay the loop knows, ``actuation_delay`` of ``/**`` plus the
    time mode's own (:func:`invpend_ros.node_configs.loop_delay`); > 0 designs on the
    past-input augmented model (:func:`invpend_ros.design.design_controller`).

    Parameters
    ----------
    model : CartPendulum
        The controller's model.
    settings : ControllerSettings
        Weights Q, R (seed 002 eq 19), integral mode and limits.
    period : float
        Control period T in s.
    design_delay : float
        Input delay the design compensates, s (≥ 0).

    Returns
    -------
    Design
        The LQR/LQI gains of seed 002 §4 (docs/physics.md, "Linearisation and design").
    """
    return design_controller(model, settings, period, design_delay)


@dataclass(frozen=True)
class Belief:
    """The nominal estimator and controller every sample runs, built as the nodes build them.

    Parameters
    ----------
    timing : Timing
        The controller's control period and time mode.
    design : Design
        The controller's gains (:func:`belief_design`).
    settings : ControllerSettings
        The controller's settings (setpoint, force limit, integral mode).
    Ad : numpy.ndarray
        The filter's sampled state matrix Φ = e^{AT}, n × n.
    Bd : numpy.ndarray
        The filter's sampled input vector Γ0, length n.
    C : numpy.ndarray
        Measurement matrix of the measured channels (seed 002 eq 16), m × n.
    gains : numpy.ndarray
        Kalman gain of the update at sample k + 1, for k = 0..steps−1, (steps, n, m).
    prior : numpy.ndarray
        The filter's initial estimate (``initial_estimate``, zeros when unset), length n.
    design_delay : float
        The delay the loop knows, s (``actuation_delay`` of ``/**`` + the time mode's own).
    mode_delay : float
        The time mode's own delay, s, applied to every truth.
    delayed : DelayedModel
        The filter's sampled model with the known delay (x⁺ = Φ x + Γ0 u[k−d] + Γ1 u[k−d−1]).
    """

    timing: Timing
    design: Design
    settings: ControllerSettings
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    gains: np.ndarray          # (steps, n, m): the Kalman gain of the update at sample k + 1
    prior: np.ndarray
    design_delay: float
    mode_delay: float          # the time mode's own delay, applied to every truth
    delayed: DelayedModel      # the filter's sampled model with the known delay

    @property
    def measured(self) -> np.ndarray:
        """State index of each measured channel."""
        return np.argmax(self.C, axis=1)


def _kalman_gains(kf: KalmanEstimator, steps: int) -> np.ndarray:
    """Gain K_k = P⁻Cᵀ(CP⁻Cᵀ + Vn)⁻¹ of each update (P does not depend on the data)."""
    m = kf.C.shape[0]
    kf.reset(np.zeros(m))
    out = np.empty((steps, kf.model.n_x, m))
    for k in range(steps):
        kf.predict(0.0)
        PHT = kf.P @ kf.C.T
        out[k] = PHT @ np.linalg.inv(kf.C @ PHT + kf.Vn)
        kf.update(np.zeros(m))
    return out


def build_belief(estimator: Mapping[str, Any], controller: Mapping[str, Any],
                 steps: int, actuation: str = "on_arrival") -> Belief:
    """Estimator and controller from their effective parameters (ConfigError if refused).

    The filter is the linear Kalman filter of seed 002 §5.2 (eq 23) on the ZOH model with the
    known delay (:func:`invpend_ros.estimation.make_estimator`); its gains are computed once,
    as they do not depend on the data.  Refused, as the batch cannot reproduce them:
    ``filter: ekf``, controller ``mode`` other than balance, an unstable designed loop.

    Parameters
    ----------
    estimator : Mapping[str, Any]
        The estimator's effective parameter values.
    controller : Mapping[str, Any]
        The controller's effective parameter values.
    steps : int
        Number of control periods to simulate (one Kalman gain per period).
    actuation : str, optional
        ``/**`` ``actuation``: ``on_arrival`` or ``next_tick`` (realtime: one period's delay).

    Returns
    -------
    Belief
        The nominal belief every sample runs.
    """
    timing = timing_from_params(controller)
    cmodel, emodel = model_from_params(controller), model_from_params(estimator)
    settings = controller_from_params(cmodel, controller)
    own = mode_delay(timing.time_mode, actuation, timing.period)
    known = own + actuator_from_params(controller).delay
    design = belief_design(cmodel, settings, timing.period, known)
    if not design.stable:
        raise ConfigError("Q: the designed closed loop is unstable")
    if controller.get("mode", "balance") != "balance":
        raise ConfigError("mode: the campaign simulates the balance law only")
    est = estimator_from_params(emodel, estimator)
    if est.filter != "kf":
        raise ConfigError("filter: the campaign simulates the linear Kalman filter (kf) only")
    kf = make_estimator(emodel, est, timing.period, delay=known)
    prior = initial_estimate_from_params(emodel, estimator)
    return Belief(timing, design, settings, kf.Ad, kf.Bd, kf.C, _kalman_gains(kf, steps),
                  np.zeros(emodel.n_x) if prior is None else prior, known, own, kf.delayed)


@dataclass(frozen=True)
class Truth:
    """One sample's plant: physical model, settings, actuator and noise factors.

    Parameters
    ----------
    model : CartPendulum
        The sample's physical model.
    settings : PlantSettings
        Initial state, true noise, seed, limits and fall detection.
    actuator : Actuator
        Actuator gain g_a and delay d (eq A1 of :mod:`invpend_ros.actuation`).
    Sd : numpy.ndarray or None
        Factor of Vd (Sd Sdᵀ = Vd, :func:`invpend_ros.simulation.noise_factor`); None when
        Vd = 0.
    Sn : numpy.ndarray or None
        Factor of Vn; None when Vn = 0.
    timing : Timing
        The plant's control and physics rates.
    """

    model: CartPendulum
    settings: PlantSettings
    actuator: Actuator
    Sd: np.ndarray | None
    Sn: np.ndarray | None
    timing: Timing


def truth_from_params(plant: Mapping[str, Any], overrides: Mapping[str, Any]) -> Truth:
    """Build the plant that ``plant`` updated by ``overrides`` describes.

    Parameters
    ----------
    plant : Mapping[str, Any]
        The plant's effective parameter values (the nominal truth).
    overrides : Mapping[str, Any]
        The sample's values, e.g. one case of :mod:`invpend_ros.variation`.

    Returns
    -------
    Truth
        The sample's plant (ConfigError if a value is refused).
    """
    values = {**plant, **overrides}
    model = model_from_params(values)
    s = plant_from_params(model, values)
    return Truth(model, s, actuator_from_params(values), noise_factor(s.Vd), noise_factor(s.Vn),
                 timing_from_params(values))
