"""Validated configuration value objects for the timing, plant, estimator and controller.

The ROS nodes turn their parameters into plain mappings (names of :mod:`invpend_ros.params.schema`,
``None`` for unset) and call the ``*_from_params`` builders; a live change builds a
*candidate* from current + new values, and only a candidate that validates is swapped in.
A refused value raises :class:`~invpend_ros.params.checks.ConfigError` with a one-line
message ``"<parameter>: <reason>"`` (the checks of single values:
:mod:`invpend_ros.params.checks`).

First, the model every node builds: :func:`model_from_params` gives the
:class:`~invpend_ros.physics.model.CartPendulum` of seed 000 (eqs 2.1–2.7, docs/physics.md)
from ``model`` and the physical parameters, :func:`measurement_matrix` the output matrix C of
y = Cx (seed 002 eq 16) from the ``measured`` channel names.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.interface import TIME_MODES
from invpend_ros.params.checks import (as_matrix, check_pd, check_psd, choice, ConfigError, finite,
                                       is_set, non_negative, positive)
from invpend_ros.params.schema import default
from invpend_ros.physics.model import CartPendulum, default_model

MODELS = {"single": 1, "double": 2, "triple": 3}
_CHANNEL = re.compile(r"^(cart|pole([1-9]\d*))_(position|angle|velocity)$")


def _vector(name: str, values: Any, n: int, check: Any) -> tuple[float, ...]:
    seq = list(np.atleast_1d(np.asarray(values, dtype=object)))
    if len(seq) != n:
        raise ConfigError(f"{name}: expected {n} values (one per link), got {len(seq)}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(seq))


# ------------------------------------------------------------------ model
def model_from_params(params: Mapping[str, Any]) -> CartPendulum:
    """Build the plant model from ``model`` and the physical parameters (defaults per model).

    Link parameters that are not given fall back to the model's defaults; ``link_com`` and
    ``link_inertias`` not given fall back to uniform rods (l = L/2, I = mL²/12, seed 000 §2.1)
    of the given masses and lengths.

    Parameters
    ----------
    params : Mapping[str, Any]
        Parameter values: ``model`` (single, double, triple), ``cart_mass``, ``link_masses``,
        ``link_lengths``, ``link_com``, ``link_inertias``, ``cart_friction``,
        ``joint_friction``, ``gravity``; unset (None or []) takes the default.

    Returns
    -------
    CartPendulum
        The N-link model of seed 000 eqs 2.1–2.7 (docs/physics.md, "Equations of motion").
    """
    n = MODELS.get(params.get("model", default("model")))
    if n is None:
        raise ConfigError(f"model: must be one of {', '.join(MODELS)}; "
                          f"got {params.get('model')!r}")
    base = default_model(n)
    get = {k: (params[k] if is_set(params, k) else None) for k in (
        "cart_mass", "link_masses", "link_lengths", "link_com", "link_inertias",
        "cart_friction", "joint_friction", "gravity")}
    m0 = positive("cart_mass", base.cart_mass if get["cart_mass"] is None else get["cart_mass"])
    m = _vector("link_masses", get["link_masses"] or base.link_masses, n, positive)
    L = _vector("link_lengths", get["link_lengths"] or base.link_lengths, n, positive)
    lc = (_vector("link_com", get["link_com"], n, positive) if get["link_com"] is not None
          else tuple(x / 2 for x in L))
    inertia = (_vector("link_inertias", get["link_inertias"], n, non_negative)
               if get["link_inertias"] is not None
               else tuple(mi * Li ** 2 / 12 for mi, Li in zip(m, L)))
    for i in range(n - 1):
        if lc[i] > L[i]:
            raise ConfigError(f"link_com[{i}]: centre of mass {lc[i]:g} m lies beyond the next "
                              f"joint (link_lengths[{i}] = {L[i]:g} m)")
    b0 = non_negative("cart_friction",
                      base.cart_friction if get["cart_friction"] is None else get["cart_friction"])
    c = (_vector("joint_friction", get["joint_friction"], n, non_negative)
         if get["joint_friction"] is not None else (0.0,) * n)
    g = non_negative("gravity", base.gravity if get["gravity"] is None else get["gravity"])
    return CartPendulum(m0, m, L, lc, inertia, b0, c, g)


# ---------------------------------------------------------------- channels
def channel_index(name: str, n_links: int) -> int:
    """State index of a measured channel such as ``cart_position`` or ``pole2_velocity``.

    Parameters
    ----------
    name : str
        Channel name: ``cart_position``, ``poleK_angle``, ``cart_velocity`` or
        ``poleK_velocity`` with 1 ≤ K ≤ ``n_links``.
    n_links : int
        Number of links N of the model.

    Returns
    -------
    int
        Index into the state [x, θ1..θN, ẋ, θ̇1..θ̇N].
    """
    match = _CHANNEL.match(str(name))
    if not match:
        raise ConfigError(f"measured: unknown channel {name!r} (use cart_position, "
                          f"poleK_angle, cart_velocity, poleK_velocity)")
    body, k, kind = match.group(1), match.group(2), match.group(3)
    j = 0 if body == "cart" else int(k)
    valid_kinds = ("position", "velocity") if body == "cart" else ("angle", "velocity")
    if kind not in valid_kinds or j > n_links:
        raise ConfigError(f"measured: unknown channel {name!r} for a {n_links}-link model")
    n_q = n_links + 1
    return j + (n_q if kind == "velocity" else 0)


def measurement_matrix(channels: Sequence[str], n_links: int) -> np.ndarray:
    """C with one row per measured channel (seed 002 eq 16: ``[cart_position]``).

    Parameters
    ----------
    channels : Sequence[str]
        Measured channels (:func:`channel_index`), at least one, none twice.
    n_links : int
        Number of links N of the model.

    Returns
    -------
    numpy.ndarray
        Measurement matrix C of y = Cx (seed 002 eqs 16, 23), m × 2(N + 1), one 1 per row.
    """
    if len(channels) == 0:
        raise ConfigError("measured: at least one channel must be measured")
    idx = [channel_index(c, n_links) for c in channels]
    if len(set(idx)) != len(idx):
        raise ConfigError("measured: a channel is listed twice")
    C = np.zeros((len(idx), 2 * (n_links + 1)))
    C[np.arange(len(idx)), idx] = 1.0
    return C


FILTERS = ("kf", "ekf")
INTEGRAL_MODES = ("none", "seed", "lqi")
DESIGNS = ("discrete", "continuous")


# ----------------------------------------------------------------- timing
@dataclass(frozen=True)
class Timing:
    """Control period T = 1/control_rate and physics substeps per period.

    Parameters
    ----------
    control_rate : float
        Control rate 1/T in Hz, > 0.
    physics_rate : float
        RK4 rate in Hz, a whole multiple of ``control_rate``.
    time_mode : str, optional
        ``realtime`` or ``lockstep`` (docs/interface.md, "Time modes").
    """

    control_rate: float
    physics_rate: float
    time_mode: str = default("time_mode")

    def __post_init__(self) -> None:
        """Validate the rates and the time mode."""
        positive("control_rate", self.control_rate)
        positive("physics_rate", self.physics_rate)
        choice("time_mode", self.time_mode, TIME_MODES)
        ratio = self.physics_rate / self.control_rate
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ConfigError(f"physics_rate: {self.physics_rate:g} Hz must be a whole multiple "
                              f"of control_rate {self.control_rate:g} Hz")

    @property
    def period(self) -> float:
        """Control period T in s."""
        return 1.0 / self.control_rate

    @property
    def substeps(self) -> int:
        """RK4 steps per control period."""
        return int(round(self.physics_rate / self.control_rate))


# ------------------------------------------------------------- settings
@dataclass(frozen=True)
class ControllerSettings:
    """LQR weights, integral action and limits (seed 002 §4).

    Parameters
    ----------
    Q : numpy.ndarray
        State weight of the LQR cost (seed 002 eq 19), n × n, PSD.
    R : numpy.ndarray
        Input weight (seed 002 eq 19), 1 × 1, PD.
    integral : str, optional
        Integral action: ``none``, ``seed`` (K_I of seed 002 eq 20) or ``lqi``.
    K_I : numpy.ndarray, optional
        Integral gains, one per state; NaN for the seed's magnitudes (signs from the LQR gain).
    Qi : float, optional
        LQI weight of the cart-position error integral, > 0.
    setpoint : float, optional
        Cart position setpoint x̄ in m.
    force_limit : float, optional
        Saturation ±force_limit of the commanded u in N, with anti-windup (0: none).
    design : str, optional
        ``discrete`` (dlqr on the ZOH model) or ``continuous`` (lqr).
    """

    Q: np.ndarray
    R: np.ndarray
    integral: str = default("integral")
    K_I: np.ndarray = field(default_factory=lambda: np.zeros(0))
    Qi: float = default("Qi")
    setpoint: float = default("setpoint")
    force_limit: float = default("force_limit")
    design: str = default("design")


@dataclass(frozen=True)
class EstimatorSettings:
    """Assumed noise (seed 002 eq 23) and the measured channels.

    Parameters
    ----------
    Vd : numpy.ndarray
        Assumed process-noise intensity of w_d (seed 002 eq 23), n × n, PSD.
    Vn : numpy.ndarray
        Assumed measurement-noise covariance of w_n (seed 002 eq 23), m × m, PD.
    channels : tuple[str, ...]
        Measured channels, in the order of y.
    C : numpy.ndarray
        Measurement matrix of ``channels`` (:func:`measurement_matrix`), m × n.
    filter : str, optional
        ``kf`` (linear Kalman filter, seed 002 §5.2) or ``ekf``.
    """

    Vd: np.ndarray
    Vn: np.ndarray
    channels: tuple[str, ...]
    C: np.ndarray
    filter: str = default("filter")


@dataclass(frozen=True)
class PlantSettings:
    """True noise, initial state, limits and fall detection of the simulated plant.

    Parameters
    ----------
    initial_state : numpy.ndarray
        State x₀ [x, θ1..θN, ẋ, θ̇1..θ̇N] at t = 0.
    Vd : numpy.ndarray
        True process-noise intensity (seed 002 eq 23), n × n, PSD (zero: none).
    Vn : numpy.ndarray
        True measurement-noise covariance, m × m, PSD (zero: none).
    channels : tuple[str, ...]
        Measured channels, in the order of y.
    C : numpy.ndarray
        Measurement matrix of ``channels`` (:func:`measurement_matrix`), m × n.
    seed : int, optional
        Seed of the noise generator, ≥ 0.
    force_limit : float, optional
        The actuator's limit on |u| in N, before the actuator gain (0: none).
    track_limit : float, optional
        |x| in m beyond which the run is a failure (0: none).
    fall_angle : float, optional
        |θi| in rad beyond which the run is a fall (0: none).
    """

    initial_state: np.ndarray
    Vd: np.ndarray
    Vn: np.ndarray
    channels: tuple[str, ...]
    C: np.ndarray
    seed: int = default("seed")
    force_limit: float = default("force_limit")
    track_limit: float = default("track_limit")
    fall_angle: float = default("fall_angle")


DEFAULT_Q = {1: [1.0, 10.0, 10.0, 100.0],
             2: [10.0, 100.0, 100.0, 1.0, 1.0, 1.0],
             3: [10.0, 100.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1.0]}


def _channels(params: Mapping[str, Any], n_links: int) -> tuple[tuple[str, ...], np.ndarray]:
    given = params.get("measured")   # unset: the default (cart_position); [] is refused
    channels = tuple(default("measured") if given is None else given)
    return channels, measurement_matrix(channels, n_links)


def controller_from_params(model: CartPendulum, params: Mapping[str, Any]) -> ControllerSettings:
    """Validate Q (PSD), R (PD), integral mode and gains, setpoint and force limit.

    Parameters
    ----------
    model : CartPendulum
        The controller's model; it sets n and the default Q.
    params : Mapping[str, Any]
        Parameter values: ``Q``, ``R``, ``integral``, ``K_I``, ``Qi``, ``setpoint``,
        ``force_limit``, ``design``; unset takes the default (Q, R of seed 002 eq 19).

    Returns
    -------
    ControllerSettings
        The validated settings of the LQR/LQI design (seed 002 §4).
    """
    n = model.n_x
    Q = as_matrix("Q", params["Q"] if is_set(params, "Q") else DEFAULT_Q[model.n_links], n)
    check_psd("Q", Q)
    R = as_matrix("R", params["R"] if is_set(params, "R") else [1.0], 1)
    check_pd("R", R)
    integral = choice("integral", params.get("integral", default("integral")), INTEGRAL_MODES)
    K_I = np.zeros(n)
    if is_set(params, "K_I"):
        K_I = np.asarray(params["K_I"], dtype=float).ravel()
        if K_I.size != n:
            raise ConfigError(f"K_I: expected {n} gains (one per state), got {K_I.size}")
        if not np.all(np.isfinite(K_I)):
            raise ConfigError("K_I: contains NaN or inf")
    elif integral == "seed":
        K_I = np.full(n, np.nan)  # design.py fills in seed magnitudes with the LQR gain's signs
    Qi = positive("Qi", params.get("Qi", default("Qi")))
    return ControllerSettings(
        Q=Q, R=R, integral=integral, K_I=K_I, Qi=Qi,
        setpoint=finite("setpoint", params.get("setpoint", default("setpoint"))),
        force_limit=non_negative("force_limit", params.get("force_limit", default("force_limit"))),
        design=choice("design", params.get("design", default("design")), DESIGNS))


def estimator_from_params(model: CartPendulum, params: Mapping[str, Any]) -> EstimatorSettings:
    """Validate Vd (PSD), Vn (PD) against the measured channels, and the filter kind.

    Parameters
    ----------
    model : CartPendulum
        The estimator's model; it sets n and the channels' indices.
    params : Mapping[str, Any]
        Parameter values: ``measured``, ``Vd``, ``Vn``, ``filter``; unset takes the default.

    Returns
    -------
    EstimatorSettings
        The noise and C of the Kalman filter (seed 002 §5.2, eq 23).
    """
    channels, C = _channels(params, model.n_links)
    Vd = as_matrix("Vd", params["Vd"] if is_set(params, "Vd") else [1e-4] * model.n_x, model.n_x)
    check_psd("Vd", Vd)
    Vn = as_matrix("Vn", params["Vn"] if is_set(params, "Vn") else [1e-4] * len(channels),
                   len(channels))
    check_pd("Vn", Vn)
    kind = choice("filter", params.get("filter", default("filter")), FILTERS)
    return EstimatorSettings(Vd=Vd, Vn=Vn, channels=channels, C=C, filter=kind)


def initial_estimate_from_params(model: CartPendulum,
                                 params: Mapping[str, Any]) -> np.ndarray | None:
    """Prior x̂ for the estimator's (re)initialisation: n finite values, unset → None (zeros).

    The measured channels are then taken from the first measurement, the others from this
    prior (e.g. θ1 = π for a pendulum known to start hanging).

    Parameters
    ----------
    model : CartPendulum
        The estimator's model; it sets n.
    params : Mapping[str, Any]
        Parameter values; ``initial_estimate`` is read.

    Returns
    -------
    numpy.ndarray or None
        The prior x̂ (n values), or None when unset.
    """
    if not is_set(params, "initial_estimate"):
        return None
    x0 = np.asarray(params["initial_estimate"], dtype=float).ravel()
    if x0.size != model.n_x:
        raise ConfigError(f"initial_estimate: expected {model.n_x} values "
                          f"[x, θ1..θ{model.n_links}, ẋ, θ̇1..] or none, got {x0.size}")
    if not np.all(np.isfinite(x0)):
        raise ConfigError("initial_estimate: contains NaN or inf")
    return x0


def plant_from_params(model: CartPendulum, params: Mapping[str, Any]) -> PlantSettings:
    """Validate the initial state, true noise levels (zero allowed) and limits.

    Parameters
    ----------
    model : CartPendulum
        The plant's model; it sets n and the channels' indices.
    params : Mapping[str, Any]
        Parameter values: ``measured``, ``initial_state``, ``Vd``, ``Vn``, ``seed``,
        ``force_limit``, ``track_limit``, ``fall_angle``; unset takes the default.

    Returns
    -------
    PlantSettings
        The validated settings of the simulated plant.
    """
    channels, C = _channels(params, model.n_links)
    n = model.n_x
    x0 = np.asarray(params["initial_state"] if is_set(params, "initial_state") else np.zeros(n),
                    dtype=float).ravel()
    if x0.size != n:
        raise ConfigError(f"initial_state: expected {n} values "
                          f"[x, θ1..θ{model.n_links}, ẋ, θ̇1..], got {x0.size}")
    if not np.all(np.isfinite(x0)):
        raise ConfigError("initial_state: contains NaN or inf")
    Vd = as_matrix("Vd", params["Vd"] if is_set(params, "Vd") else [0.0] * n, n)
    check_psd("Vd", Vd)
    Vn = as_matrix("Vn", params["Vn"] if is_set(params, "Vn") else [0.0] * len(channels),
                   len(channels))
    check_psd("Vn", Vn)
    seed = int(finite("seed", params.get("seed", default("seed"))))
    if seed < 0:
        raise ConfigError(f"seed: must be non-negative, got {seed}")
    fall = non_negative("fall_angle", params.get("fall_angle", default("fall_angle")))
    return PlantSettings(
        initial_state=x0, Vd=Vd, Vn=Vn, channels=channels, C=C, seed=seed,
        force_limit=non_negative("force_limit", params.get("force_limit", default("force_limit"))),
        track_limit=non_negative("track_limit", params.get("track_limit", default("track_limit"))),
        fall_angle=fall)


def timing_from_params(params: Mapping[str, Any]) -> Timing:
    """Control and physics rates (physics defaults to the control rate) and the time mode.

    Parameters
    ----------
    params : Mapping[str, Any]
        Parameter values: ``control_rate``, ``physics_rate`` (None or NaN: the control rate),
        ``time_mode``; unset takes the default.

    Returns
    -------
    Timing
        The validated rates and time mode.
    """
    control = positive("control_rate", params.get("control_rate", default("control_rate")))
    physics = params.get("physics_rate")
    if physics is None or (isinstance(physics, float) and math.isnan(physics)):
        physics = control
    return Timing(control, positive("physics_rate", physics),
                  choice("time_mode", params.get("time_mode", default("time_mode")), TIME_MODES))
