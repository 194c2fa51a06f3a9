"""Validated configuration value objects for the model, plant, estimator and controller.

Every check raises :class:`ConfigError` with a one-line message ``"<parameter>: <reason>"``.
The ROS nodes turn their parameters into plain mappings and call the ``*_from_params``
builders; a live change builds a *candidate* from current + new values, and only a candidate
that validates is swapped in.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.interface import TIME_MODES
from invpend_ros.model import CartPendulum, default_model
from invpend_ros.params import default

MODELS = {"single": 1, "double": 2, "triple": 3}
FILTERS = ("kf", "ekf")
INTEGRAL_MODES = ("none", "seed", "lqi")
DESIGNS = ("discrete", "continuous")
_CHANNEL = re.compile(r"^(cart|pole([1-9]\d*))_(position|angle|velocity)$")


class ConfigError(ValueError):
    """A parameter value is invalid; the message names the parameter and the reason."""


# ---------------------------------------------------------------- matrices
def as_matrix(name: str, values: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    """Read an n×n matrix given as a diagonal (n numbers) or row-major (n² numbers)."""
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):     # ragged nesting or text
        raise ConfigError(f"{name}: expected a list of numbers") from None
    if a.ndim == 2:
        a = a.ravel()
    if a.ndim != 1:
        raise ConfigError(f"{name}: expected a list of numbers")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: contains NaN or inf")
    if a.size == n:
        return np.diag(a)
    if a.size == n * n:
        return a.reshape(n, n).copy()
    if n == 1:
        raise ConfigError(f"{name}: expected 1 number, got {a.size}")
    raise ConfigError(f"{name}: expected {n} numbers (diagonal) or {n * n} (full {n}x{n} "
                      f"row-major matrix), got {a.size}")


def check_symmetric(name: str, M: np.ndarray) -> None:
    """Symmetric to a relative tolerance of 1e-9."""
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(M).max()))):
        raise ConfigError(f"{name}: must be symmetric")


def check_psd(name: str, M: np.ndarray) -> None:
    """Symmetric positive semidefinite."""
    check_symmetric(name, M)
    lam = np.linalg.eigvalsh(M)
    if lam.min() < -1e-10 * max(1.0, float(np.abs(lam).max())):
        raise ConfigError(f"{name}: must be positive semidefinite "
                          f"(smallest eigenvalue {lam.min():.3g})")


def check_pd(name: str, M: np.ndarray) -> None:
    """Symmetric positive definite."""
    check_symmetric(name, M)
    lam = np.linalg.eigvalsh(M)
    if lam.min() <= 1e-12 * max(1.0, float(np.abs(lam).max())):
        raise ConfigError(f"{name}: must be positive definite (smallest eigenvalue "
                          f"{lam.min():.3g})")


def _finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name}: must be finite, got {v}")
    return v


def positive(name: str, value: Any) -> float:
    """Return value as a finite number > 0."""
    v = _finite(name, value)
    if v <= 0:
        raise ConfigError(f"{name}: must be positive, got {v:g}")
    return v


def gap_threshold(name: str, value: Any, period: float) -> float:
    """Return a stream-gap threshold in s: finite and at least two control periods."""
    gap = positive(name, value)
    if gap < 2 * period:
        raise ConfigError(f"{name}: {gap:g} s is shorter than two control periods "
                          f"({2 * period:g} s)")
    return gap


def non_negative(name: str, value: Any) -> float:
    """Return value as a finite number >= 0."""
    v = _finite(name, value)
    if v < 0:
        raise ConfigError(f"{name}: must be non-negative, got {v:g}")
    return v


def _vector(name: str, values: Any, n: int, check: Any) -> tuple[float, ...]:
    seq = list(np.atleast_1d(np.asarray(values, dtype=object)))
    if len(seq) != n:
        raise ConfigError(f"{name}: expected {n} values (one per link), got {len(seq)}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(seq))


def choice(name: str, value: Any, options: Sequence[str]) -> str:
    """Check that value is one of options (ConfigError otherwise)."""
    if value not in options:
        raise ConfigError(f"{name}: must be one of {', '.join(options)}; got {value!r}")
    return str(value)


def _given(params: Mapping[str, Any], key: str) -> bool:
    v = params.get(key)
    return v is not None and not (isinstance(v, (list, tuple, np.ndarray)) and len(v) == 0)


# ------------------------------------------------------------------ model
def model_from_params(params: Mapping[str, Any]) -> CartPendulum:
    """Build the plant model from ``model`` and the physical parameters (defaults per model).

    Link parameters that are not given fall back to the model's defaults; ``link_com`` and
    ``link_inertias`` not given fall back to uniform rods (l = L/2, I = mL²/12) of the
    given masses and lengths.
    """
    n = MODELS.get(params.get("model", default("model")))
    if n is None:
        raise ConfigError(f"model: must be one of {', '.join(MODELS)}; "
                          f"got {params.get('model')!r}")
    base = default_model(n)
    get = {k: (params[k] if _given(params, k) else None) for k in (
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
    """State index of a measured channel such as ``cart_position`` or ``pole2_velocity``."""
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
    """C with one row per measured channel (seed 002 eq 16: ``[cart_position]``)."""
    if len(channels) == 0:
        raise ConfigError("measured: at least one channel must be measured")
    idx = [channel_index(c, n_links) for c in channels]
    if len(set(idx)) != len(idx):
        raise ConfigError("measured: a channel is listed twice")
    C = np.zeros((len(idx), 2 * (n_links + 1)))
    C[np.arange(len(idx)), idx] = 1.0
    return C


# ----------------------------------------------------------------- timing
@dataclass(frozen=True)
class Timing:
    """Control period T = 1/control_rate and physics substeps per period."""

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
    """LQR weights, integral action and limits (seed 002 §4)."""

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
    """Assumed noise (seed 002 eq 23) and the measured channels."""

    Vd: np.ndarray
    Vn: np.ndarray
    channels: tuple[str, ...]
    C: np.ndarray
    filter: str = default("filter")


@dataclass(frozen=True)
class PlantSettings:
    """True noise, initial state, limits and fall detection of the simulated plant."""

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
    """Validate Q (PSD), R (PD), integral mode and gains, setpoint and force limit."""
    n = model.n_x
    Q = as_matrix("Q", params["Q"] if _given(params, "Q") else DEFAULT_Q[model.n_links], n)
    check_psd("Q", Q)
    R = as_matrix("R", params["R"] if _given(params, "R") else [1.0], 1)
    check_pd("R", R)
    integral = choice("integral", params.get("integral", default("integral")), INTEGRAL_MODES)
    K_I = np.zeros(n)
    if _given(params, "K_I"):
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
        setpoint=_finite("setpoint", params.get("setpoint", default("setpoint"))),
        force_limit=non_negative("force_limit", params.get("force_limit", default("force_limit"))),
        design=choice("design", params.get("design", default("design")), DESIGNS))


def estimator_from_params(model: CartPendulum, params: Mapping[str, Any]) -> EstimatorSettings:
    """Validate Vd (PSD), Vn (PD) against the measured channels, and the filter kind."""
    channels, C = _channels(params, model.n_links)
    Vd = as_matrix("Vd", params["Vd"] if _given(params, "Vd") else [1e-4] * model.n_x, model.n_x)
    check_psd("Vd", Vd)
    Vn = as_matrix("Vn", params["Vn"] if _given(params, "Vn") else [1e-4] * len(channels),
                   len(channels))
    check_pd("Vn", Vn)
    kind = choice("filter", params.get("filter", default("filter")), FILTERS)
    return EstimatorSettings(Vd=Vd, Vn=Vn, channels=channels, C=C, filter=kind)


def initial_estimate_from_params(model: CartPendulum,
                                 params: Mapping[str, Any]) -> np.ndarray | None:
    """Prior x̂ for the estimator's (re)initialisation: n finite values, unset → None (zeros).

    The measured channels are then taken from the first measurement, the others from this
    prior (e.g. θ1 = π for a pendulum known to start hanging).
    """
    if not _given(params, "initial_estimate"):
        return None
    x0 = np.asarray(params["initial_estimate"], dtype=float).ravel()
    if x0.size != model.n_x:
        raise ConfigError(f"initial_estimate: expected {model.n_x} values "
                          f"[x, θ1..θ{model.n_links}, ẋ, θ̇1..] or none, got {x0.size}")
    if not np.all(np.isfinite(x0)):
        raise ConfigError("initial_estimate: contains NaN or inf")
    return x0


def plant_from_params(model: CartPendulum, params: Mapping[str, Any]) -> PlantSettings:
    """Validate the initial state, true noise levels (zero allowed) and limits."""
    channels, C = _channels(params, model.n_links)
    n = model.n_x
    x0 = np.asarray(params["initial_state"] if _given(params, "initial_state") else np.zeros(n),
                    dtype=float).ravel()
    if x0.size != n:
        raise ConfigError(f"initial_state: expected {n} values "
                          f"[x, θ1..θ{model.n_links}, ẋ, θ̇1..], got {x0.size}")
    if not np.all(np.isfinite(x0)):
        raise ConfigError("initial_state: contains NaN or inf")
    Vd = as_matrix("Vd", params["Vd"] if _given(params, "Vd") else [0.0] * n, n)
    check_psd("Vd", Vd)
    Vn = as_matrix("Vn", params["Vn"] if _given(params, "Vn") else [0.0] * len(channels),
                   len(channels))
    check_psd("Vn", Vn)
    seed = int(_finite("seed", params.get("seed", default("seed"))))
    if seed < 0:
        raise ConfigError(f"seed: must be non-negative, got {seed}")
    fall = non_negative("fall_angle", params.get("fall_angle", default("fall_angle")))
    return PlantSettings(
        initial_state=x0, Vd=Vd, Vn=Vn, channels=channels, C=C, seed=seed,
        force_limit=non_negative("force_limit", params.get("force_limit", default("force_limit"))),
        track_limit=non_negative("track_limit", params.get("track_limit", default("track_limit"))),
        fall_angle=fall)


def timing_from_params(params: Mapping[str, Any]) -> Timing:
    """Control and physics rates (physics defaults to the control rate) and the time mode."""
    control = positive("control_rate", params.get("control_rate", default("control_rate")))
    physics = params.get("physics_rate")
    if physics is None or (isinstance(physics, float) and math.isnan(physics)):
        physics = control
    return Timing(control, positive("physics_rate", physics),
                  choice("time_mode", params.get("time_mode", default("time_mode")), TIME_MODES))
