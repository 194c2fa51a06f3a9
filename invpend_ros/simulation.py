"""The simulated plant: its validated configuration, noisy RK4 stepping, failure checks.

Process noise: ``Vd`` is a continuous-time intensity, so each physics step h adds an
Euler–Maruyama increment ``N(0, Vd·h)``.  Measurement noise: ``Vn`` is the covariance of one
sample.  All draws come from one ``numpy.random.default_rng(seed)`` in a fixed order
(physics steps, then the sample), so a run is bit-identical for the same seed and forces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from invpend_ros.config import (PlantSettings, Timing, choice, model_from_params,
                                plant_from_params, positive, timing_from_params)
from invpend_ros.integrate import rk4_step_floats
from invpend_ros.model import CartPendulum

FALL_POLICIES = ("stop", "continue")


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant runs on, validated as one value."""

    model: CartPendulum
    timing: Timing
    settings: PlantSettings
    watchdog_timeout: float
    lockstep_timeout: float
    fall_policy: str
    Sd: np.ndarray | None   # factor of Vd (Sd Sdᵀ = Vd); None when Vd = 0
    Sn: np.ndarray | None   # factor of Vn


def noise_factor(M: np.ndarray) -> np.ndarray | None:
    """Return S with S Sᵀ = M (eigendecomposition; M PSD), or None when M = 0."""
    w, V = np.linalg.eigh(M)
    return None if not np.any(w > 0) else V * np.sqrt(np.clip(w, 0.0, None))


def build_plant(values: Mapping[str, Any]) -> PlantConfig:
    """Validate the plant's parameters into a PlantConfig.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain values of the plant's rows of :mod:`invpend_ros.params` (``None``: unset).

    Returns
    -------
    PlantConfig
        Model, timing, settings, timeouts and the factors Sd, Sn of the true noise
        (Sd Sdᵀ = Vd, Sn Snᵀ = Vn).

    Raises
    ------
    ConfigError
        Naming the first invalid parameter.
    """
    model = model_from_params(values)
    s = plant_from_params(model, values)
    return PlantConfig(model, timing_from_params(values), s,
                       positive("watchdog_timeout", values["watchdog_timeout"]),
                       positive("lockstep_timeout", values["lockstep_timeout"]),
                       choice("fall_policy", values["fall_policy"], FALL_POLICIES),
                       noise_factor(s.Vd), noise_factor(s.Vn))


class Simulation:
    """State, random stream and failure flag of the simulated cart-pendulum."""

    def __init__(self, cfg: PlantConfig) -> None:
        """Start at the initial state."""
        self.cfg = cfg
        self.index = np.array([int(np.argmax(row)) for row in cfg.settings.C])
        self.reset()

    def reset(self) -> None:
        """Restore the initial state, re-seed the random stream, clear the failure."""
        s = self.cfg.settings
        self.x = s.initial_state.astype(float).copy()
        self.rng = np.random.default_rng(s.seed)
        self.failure = ""
        self.u = 0.0

    def step(self, u: float) -> str:
        """Integrate one control period with u held (saturated); return a *new* failure or ''.

        After a failure with ``fall_policy: stop`` the state is frozen and no force applies.
        A non-finite result is refused (the state freezes) and reported as a failure.
        """
        c = self.cfg
        lim = c.settings.force_limit
        if lim > 0.0 and abs(u) > lim:
            u = math.copysign(lim, u)
        if self.failure and c.fall_policy == "stop":
            self.u = 0.0
            return ""
        self.u = u
        sub = c.timing.substeps
        h = c.timing.period / sub
        x, Sd = self.x, c.Sd
        acc = c.model.accelerations_floats   # rk4_step's arithmetic, ~2x faster on floats
        for _ in range(sub):
            x = np.array(rk4_step_floats(acc, x.tolist(), float(u), h))
            if Sd is not None:
                x = x + Sd @ self.rng.standard_normal(x.size) * math.sqrt(h)
        why = self._failure(x)
        if why != "non-finite state":
            self.x = x
        new = why if why and not self.failure else ""
        self.failure = self.failure or why
        return new

    def _failure(self, x: np.ndarray) -> str:
        s = self.cfg.settings
        if not np.all(np.isfinite(x)):
            return "non-finite state"
        if s.fall_angle > 0 and np.abs(x[1:self.cfg.model.n_q]).max() > s.fall_angle:
            return "fell"
        if s.track_limit > 0 and abs(x[0]) > s.track_limit:
            return "track limit"
        return ""

    def sample(self) -> np.ndarray:
        """Measure y = C x + v with v ~ N(0, Vn)."""
        y = self.x[self.index]
        Sn = self.cfg.Sn
        return y if Sn is None else y + Sn @ self.rng.standard_normal(y.size)
