"""The simulated plant: its validated configuration, noisy RK4 stepping, failure checks.

Process noise: ``Vd`` is a continuous-time intensity, so each physics step h adds an
Euler–Maruyama increment ``N(0, Vd·h)``.  Measurement noise: ``Vn`` is the covariance of one
sample.  All draws come from one ``numpy.random.default_rng(seed)`` in a fixed order
(physics steps, then the sample), so a run is bit-identical for the same seed and forces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, Mapping

import numpy as np

from invpend_ros.plant.actuation import (ACTUATION_MODES, Actuator, Disturbance, ForceSchedule,
                                         actuator_from_params, lockstep_effect_ns)
from invpend_ros.params.settings import (PlantSettings, Timing, plant_from_params,
                                         timing_from_params)
from invpend_ros.params.checks import ConfigError, choice, non_negative, positive
from invpend_ros.params.settings import model_from_params
from invpend_ros.physics.integrate import rk4_step_floats
from invpend_ros.physics.model import CartPendulum
from invpend_ros.params.schema import default

FALL_POLICIES = ("stop", "continue")
#: Pushes the plant holds at once (a flood of stamped pushes is refused beyond this).
MAX_PUSHES = 64


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant runs on, validated as one value.

    Parameters
    ----------
    model : CartPendulum
        Plant model (seed 000 eqs 2.3–2.7), integrated by RK4.
    timing : Timing
        Time mode, physics and control rates.
    settings : PlantSettings
        True noise Vd, Vn, measured channels C, initial state, seed and limits.
    watchdog_timeout : float
        Seconds without a command before the plant zeroes the force.
    lockstep_timeout : float
        Seconds the lockstep plant waits for a command.
    fall_policy : str
        ``stop`` or ``continue`` after a failure.
    actuator : Actuator
        Actuator gain and transport delay (eq A1).
    actuation : str
        Realtime ``on_arrival`` or ``next_tick``.
    disturbance_duration : float
        Seconds a push is held.
    Sd : numpy.ndarray or None
        Factor of Vd (Sd Sdᵀ = Vd); None when Vd = 0.
    Sn : numpy.ndarray or None
        Factor of Vn (Sn Snᵀ = Vn); None when Vn = 0.
    """

    model: CartPendulum
    timing: Timing
    settings: PlantSettings
    watchdog_timeout: float
    lockstep_timeout: float
    fall_policy: str
    actuator: Actuator          # actuator_gain, actuation_delay (eq A1)
    actuation: str              # realtime: on_arrival or next_tick
    disturbance_duration: float  # s a push is held
    Sd: np.ndarray | None   # factor of Vd (Sd Sdᵀ = Vd); None when Vd = 0
    Sn: np.ndarray | None   # factor of Vn


def noise_factor(M: np.ndarray) -> np.ndarray | None:
    """Return S with S Sᵀ = M (eigendecomposition; M PSD), or None when M = 0.

    Parameters
    ----------
    M : numpy.ndarray
        Symmetric positive semi-definite covariance or intensity, n × n.

    Returns
    -------
    numpy.ndarray or None
        Factor S, n × n, or None when M has no positive eigenvalue.
    """
    w, V = np.linalg.eigh(M)
    return None if not np.any(w > 0) else V * np.sqrt(np.clip(w, 0.0, None))


def build_plant(values: Mapping[str, Any]) -> PlantConfig:
    """Validate the plant's parameters into a PlantConfig.

    Parameters
    ----------
    values : Mapping[str, Any]
        Plain values of the plant's rows of :mod:`invpend_ros.params.schema` (``None``: unset).

    Returns
    -------
    PlantConfig
        Model, timing, settings, timeouts, the actuator (``actuator_gain``,
        ``actuation_delay``), ``actuation``, ``disturbance_duration`` and the factors Sd, Sn
        of the true noise (Sd Sdᵀ = Vd, Sn Snᵀ = Vn).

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
                       actuator_from_params(values),
                       choice("actuation", values.get("actuation", default("actuation")),
                              ACTUATION_MODES),
                       non_negative("disturbance_duration",
                                    values.get("disturbance_duration",
                                               default("disturbance_duration"))),
                       noise_factor(s.Vd), noise_factor(s.Vn))


class Simulation:
    """State, random stream, scheduled forces, pushes and failure flag of the cart-pendulum.

    Time is integer ns on the plant's timeline (lockstep: k·T from 0; realtime: the plant's
    clock from :meth:`start`).  :meth:`command` schedules a force (limit, then gain) at its
    effect time; :meth:`advance` integrates the next period [t, t + T) with the forces in
    effect (:class:`~invpend_ros.plant.actuation.ForceSchedule`, a physics step split where a force
    takes effect inside it) and the pushes (:meth:`push`, on the physics steps that start
    inside them); :meth:`step` is both in lockstep.

    Parameters
    ----------
    cfg : PlantConfig
        Validated plant configuration (:func:`build_plant`).
    """

    def __init__(self, cfg: PlantConfig) -> None:
        """Start at the initial state, at time 0."""
        self.cfg = cfg
        self.index = np.array([int(np.argmax(row)) for row in cfg.settings.C])
        self.t_ns = self.origin_ns = 0
        self.reset()

    def start(self, origin_ns: int) -> None:
        """Put the start of the next period (and the pushes' time origin) at ``origin_ns``.

        Parameters
        ----------
        origin_ns : int
            Plant time (ns) of sample 0: 0 in lockstep, the plant's clock in realtime.
        """
        self.t_ns = self.origin_ns = int(origin_ns)

    def skip_to(self, t_ns: int) -> None:
        """Realtime, before the first force: the next period starts at ``t_ns``, none integrated.

        The state stays (x0 is published meanwhile), and so do the random stream, the pushes
        and their time origin.

        Parameters
        ----------
        t_ns : int
            Plant time (ns) of the start of the next period: the stamp of the last sample.
        """
        self.t_ns = t_ns

    def reconfigure(self, cfg: PlantConfig) -> None:
        """Run on ``cfg`` from now on (a live parameter change, at a step boundary).

        The state, random stream, scheduled forces, pushes and failure stay: the new noise,
        limits and fall policy act from the next :meth:`advance` (the force limit from the
        next :meth:`command`), a new initial state at the next :meth:`reset`.  The measured
        channels stay those of construction (C is a read-only parameter).

        Parameters
        ----------
        cfg : PlantConfig
            The new validated configuration (:func:`build_plant`), of the same model, timing
            and measured channels.
        """
        self.cfg = cfg

    def reset(self) -> None:
        """Restore the initial state, re-seed, clear the failure, the forces and the pushes."""
        s = self.cfg.settings
        self.x = s.initial_state.astype(float).copy()
        self.rng = np.random.default_rng(s.seed)
        self.failure = ""
        self.schedule = ForceSchedule()
        self.pushes: list[Disturbance] = []
        self.u = 0.0                # applied force in effect at the end of the last period
        self.saturated = False      # whether the last command was limited
        self.push_mean = (0.0, 0.0)  # mean push (F N, τ N·m) over the last period
        self._last_effect = -(1 << 62)

    @property
    def period_ns(self) -> int:
        """Return the control period T in integer ns."""
        return int(round(1e9 * self.cfg.timing.period))

    def effect_ns(self, stamp_ns: int) -> int:
        """Lockstep: when a command stamped ``stamp_ns`` takes effect (``actuation_delay``).

        Parameters
        ----------
        stamp_ns : int
            Sample time t_k of the command (ns).

        Returns
        -------
        int
            t_k + d on the physics grid (:func:`~invpend_ros.plant.actuation.lockstep_effect_ns`).
        """
        return lockstep_effect_ns(stamp_ns, self.cfg.actuator.delay, self.period_ns,
                                  self.cfg.timing.substeps)

    def command(self, u: float, effect_ns: int) -> float:
        """Schedule command ``u`` at ``effect_ns`` as g_a·sat(u) (eq A1); return that force.

        An effect time before the previous one (a clock step back) is taken as the previous.

        Parameters
        ----------
        u : float
            Commanded force u_k in N, limited to ±force_limit, then scaled by g_a.
        effect_ns : int
            Plant time (ns) the force takes effect.

        Returns
        -------
        float
            The applied force g_a·sat(u_k) in N.
        """
        lim = self.cfg.settings.force_limit
        sat = math.copysign(lim, u) if lim > 0.0 and abs(u) > lim else u
        self.saturated = sat != u
        applied = self.cfg.actuator.gain * sat
        self._last_effect = max(int(effect_ns), self._last_effect)
        self.schedule.push(self._last_effect, applied)
        return applied

    def push(self, force: float, torque: float, start_ns: int, now_ns: int) -> Disturbance:
        """Hold F on the cart and τ about pole 1's pivot from ``start_ns``; return the push.

        The push lasts ``disturbance_duration``; it acts on the physics steps starting in it.

        Parameters
        ----------
        force : float
            Force F on the cart in N.
        torque : float
            Torque τ about pole 1's pivot in N·m (positive like θ1).
        start_ns : int
            Plant time (ns) the push starts.
        now_ns : int
            The plant's time now (ns).

        Returns
        -------
        Disturbance
            The push held, its start in s from the time origin.

        Raises
        ------
        ConfigError
            Refused like a force (non-finite, beyond 1e6), and when it starts before the time
            origin, ends before ``now_ns`` or :data:`MAX_PUSHES` are pending.
        """
        d = Disturbance(force, torque, (start_ns - self.origin_ns) * 1e-9,
                        self.cfg.disturbance_duration)
        if start_ns + d.duration * 1e9 <= now_ns:
            raise ConfigError(f"disturbance: over at {(start_ns * 1e-9 + d.duration):.3f} s, "
                              f"before the plant's time {now_ns * 1e-9:.3f} s")
        if len(self.pushes) >= MAX_PUSHES:
            raise ConfigError(f"disturbance: {MAX_PUSHES} pushes already pending")
        self.pushes.append(d)
        return d

    def step(self, u: float) -> str:
        """Lockstep: command ``u`` for the period starting now, then :meth:`advance`.

        Parameters
        ----------
        u : float
            Commanded force in N, stamped with the current time t_k.

        Returns
        -------
        str
            A new failure (``fell``, ``track limit``, ``non-finite state``) or ''.
        """
        self.command(u, self.effect_ns(self.t_ns))
        return self.advance()

    def advance(self) -> str:
        """Integrate the next control period; return a *new* failure or ''.

        After a failure with ``fall_policy: stop`` the state is frozen and no force applies.
        A non-finite result is refused (the state freezes) and reported as a failure.
        RK4 over the schedule's pieces, each adding N(0, Vd·duration) process noise.

        Returns
        -------
        str
            ``fell``, ``track limit`` or ``non-finite state`` the first time it happens, else ''.
        """
        c = self.cfg
        sub, T_ns = c.timing.substeps, self.period_ns
        pieces = self.schedule.steps(self.t_ns, T_ns, sub, c.timing.period / sub)
        t0 = (self.t_ns - self.origin_ns) * 1e-9
        self.t_ns += T_ns
        if self.failure and c.fall_policy == "stop":
            self.u, self.push_mean = 0.0, (0.0, 0.0)
            return ""
        x = self._integrate(self.x, pieces, t0)
        self.u = self.schedule.u
        end = t0 + c.timing.period
        self.pushes = [d for d in self.pushes if d.start + d.duration > end]
        why = self._failure(x)
        if why != "non-finite state":
            self.x = x
        new = why if why and not self.failure else ""
        self.failure = self.failure or why
        return new

    def _integrate(self, x: np.ndarray, pieces: list[tuple[float, float]],
                   t0: float) -> np.ndarray:
        """RK4 over the (duration, force) pieces, each followed by N(0, Vd·duration)."""
        m, Sd = self.cfg.model, self.cfg.Sd
        acc = m.accelerations_floats   # rk4_step's arithmetic, ~2x faster on floats
        t, F, tau = t0, 0.0, 0.0
        for dt, u in pieces:
            Qe = None
            for d in self.pushes:
                q = d.generalized_force(m.n_q, t)
                if q is not None:
                    Qe = q if Qe is None else [a + b for a, b in zip(Qe, q)]
            f = acc
            if Qe is not None:
                F, tau = F + dt * Qe[0], tau + dt * Qe[1]
                f = partial(m.accelerations_floats, Qe=Qe)
            x = np.array(rk4_step_floats(f, x.tolist(), float(u), dt))
            if Sd is not None:
                x = x + Sd @ self.rng.standard_normal(x.size) * math.sqrt(dt)
            t += dt
        T = self.cfg.timing.period
        self.push_mean = (F / T, tau / T)
        return x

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
        """Measure y = C x + v with v ~ N(0, Vn).

        Returns
        -------
        numpy.ndarray
            y, shape ``(m,)``: the measured channels of x plus noise drawn from the run's
            random stream (none when Vn = 0).
        """
        y = self.x[self.index]
        Sn = self.cfg.Sn
        return y if Sn is None else y + Sn @ self.rng.standard_normal(y.size)
