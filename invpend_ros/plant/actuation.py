"""Actuation between the commanded and the applied force: gain, transport delay, disturbances.

The force the cart feels from command ``u_k`` (sampled at t_k) is (eq A1)

    u_applied(t) = g_a · sat(u_k)   from t_k + d until the next command takes effect,

``g_a`` = ``actuator_gain`` applied after the force limit, ``d`` the delay before a force takes
effect: ``actuation_delay`` plus the time mode's own (:func:`invpend_ros.design.delay.mode_delay`):
none in lockstep; realtime ``next_tick`` one period T (the force of sample k applies from tick
k+1); realtime ``on_arrival`` the arrival latency (the force takes effect when the plant receives
it).

**On the physics step.**  The plant integrates a period in ``substeps`` RK4 steps of
h = T/substeps.  In lockstep (deterministic) the delay is rounded to whole physics steps,
D = round(d/h) (:func:`delay_steps`): physics step s, over [s·h, (s+1)·h), applies command
⌊(s − D)/substeps⌋, zero force before the first one.  A delay of exactly one period is
D = substeps, i.e. ``next_tick``.  In realtime ``on_arrival`` an effect time falls anywhere:
:meth:`ForceSchedule.steps` splits the physics step it falls in, so the period is integrated
piecewise at the exact instant.

**Disturbances** (:class:`Disturbance`): a force F on the cart (N) and a torque τ about pole
1's pivot (N·m, positive like θ1: δW = τ δθ1, :func:`pivot_torque`), held over
[start, start + duration); on the physics step they act on the steps that start inside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from invpend_ros.params.checks import ConfigError, non_negative
from invpend_ros.params.schema import default
from invpend_ros.design.delay import ACTUATIONS

ACTUATION_MODES = ACTUATIONS


@dataclass(frozen=True)
class Actuator:
    """``actuator_gain`` g_a (applied = g_a × saturated command) and ``actuation_delay`` d (s).

    Parameters
    ----------
    gain : float, optional
        Actuator gain g_a of eq A1, finite and > 0.
    delay : float, optional
        Transport delay d (s) of eq A1, finite and ≥ 0.
    """

    gain: float = 1.0
    delay: float = 0.0

    def __post_init__(self) -> None:
        """Validate: g_a finite and > 0, d finite and >= 0 (one-line ConfigError)."""
        g = float(self.gain)
        if not math.isfinite(g) or g <= 0.0:
            raise ConfigError(f"actuator_gain: must be a finite number > 0, got {self.gain!r}")
        object.__setattr__(self, "gain", g)
        object.__setattr__(self, "delay", non_negative("actuation_delay", self.delay))


def actuator_from_params(params: Mapping[str, Any]) -> Actuator:
    """Read ``actuator_gain`` and ``actuation_delay`` (unset: the schema defaults, 1 and 0 s).

    Parameters
    ----------
    params : Mapping[str, Any]
        Plain parameter values.

    Returns
    -------
    Actuator
        The validated actuator of eq A1.
    """
    return Actuator(params.get("actuator_gain", default("actuator_gain")),
                    params.get("actuation_delay", default("actuation_delay")))


def delay_steps(delay: float, h: float) -> int:
    """Delay D in whole physics steps of h s: round(d/h) (halves round to even).

    Parameters
    ----------
    delay : float
        Delay d (s).
    h : float
        Physics step (s).

    Returns
    -------
    int
        D = round(d/h).
    """
    return int(round(delay / h))


def command_index(step: int, D: int, substeps: int) -> int:
    """Index of the command in effect over physics step ``step`` (< 0: none yet, zero force).

    Parameters
    ----------
    step : int
        Physics step index s from the start of the run.
    D : int
        Delay in physics steps (:func:`delay_steps`).
    substeps : int
        Physics steps per control period.

    Returns
    -------
    int
        ⌊(s − D)/substeps⌋.
    """
    return (step - D) // substeps


class ForceSchedule:
    """Applied forces by effect time (integer ns), cut into the RK4 steps of a period.

    :meth:`push` records that ``u`` takes effect at ``t_ns`` (effect times in order); before
    the first one the force is zero.  :meth:`steps` returns the (h, u) pieces of one period:
    the physics grid, a step split where a force takes effect inside it.
    """

    def __init__(self) -> None:
        """Start with zero force and nothing scheduled."""
        self.u = 0.0
        self._pending: list[tuple[int, float]] = []

    def push(self, t_ns: int, u: float) -> None:
        """Schedule ``u`` (already scaled by the gain) to take effect at ``t_ns``.

        Parameters
        ----------
        t_ns : int
            Effect time (ns), not before the last one pushed.
        u : float
            Applied force g_a · sat(u_k) of eq A1 (N).

        Raises
        ------
        ValueError
            If ``t_ns`` is earlier than the last effect time pushed.
        """
        if self._pending and t_ns < self._pending[-1][0]:
            raise ValueError("ForceSchedule.push: effect times must not go backwards")
        self._pending.append((int(t_ns), float(u)))

    def steps(self, t0_ns: int, period_ns: int, substeps: int,
              h: float) -> list[tuple[float, float]]:
        """(duration in s, u) pieces covering [t0, t0 + period) on the physics grid.

        ``h`` is the plant's physics step (period / substeps, s): an unsplit step lasts
        exactly h, so with nothing taking effect inside a step the plant integrates the
        same steps as without a schedule; a step split at an effect time t becomes
        (t − a)/(b − a)·h and the rest.  Forces due by a step's end are consumed.

        Parameters
        ----------
        t0_ns : int
            Start of the period (ns).
        period_ns : int
            Control period T (ns); step i covers [a, b) with a = t0 + ⌊i·T/substeps⌋.
        substeps : int
            RK4 steps per period.
        h : float
            Physics step T/substeps (s).

        Returns
        -------
        list of tuple of float
            (duration (s), applied force u (N)) in time order, durations summing to
            substeps · h.
        """
        out: list[tuple[float, float]] = []
        for i in range(substeps):
            a = t0_ns + (i * period_ns) // substeps
            b = t0_ns + ((i + 1) * period_ns) // substeps
            while self._pending and self._pending[0][0] <= a:
                self.u = self._pending.pop(0)[1]
            done = 0.0
            while self._pending and self._pending[0][0] < b:
                t, u = self._pending.pop(0)
                part = (t - a) / (b - a) * h - done
                out.append((part, self.u))
                done, self.u = done + part, u
            out.append((h - done, self.u))
        return out


def lockstep_effect_ns(stamp_ns: int, delay: float, period_ns: int, substeps: int) -> int:
    """Effect time of a command stamped ``stamp_ns`` with the delay on the physics grid.

    Parameters
    ----------
    stamp_ns : int
        Sample time of the command (ns).
    delay : float
        Delay d (s), rounded to whole physics steps.
    period_ns : int
        Control period (ns).
    substeps : int
        Physics steps per control period.

    Returns
    -------
    int
        Time (ns) the force takes effect.
    """
    D = delay_steps(delay, period_ns * 1e-9 / substeps)
    return stamp_ns + (D // substeps) * period_ns + ((D % substeps) * period_ns) // substeps


@dataclass(frozen=True)
class Disturbance:
    """A push: ``force`` N on the cart, ``torque`` N·m about pole 1's pivot, held a while.

    Parameters
    ----------
    force : float, optional
        Force F on the cart (N), |F| ≤ 1e6.
    torque : float, optional
        Torque τ about pole 1's pivot (N·m, positive like θ1), |τ| ≤ 1e6.
    start : float, optional
        Start time (s), ≥ 0.
    duration : float, optional
        Time (s) the push is held, ≥ 0.
    """

    force: float = 0.0
    torque: float = 0.0
    start: float = 0.0
    duration: float = 0.1

    def __post_init__(self) -> None:
        """Validate like a force: finite, |F|, |τ| <= 1e6; start, duration >= 0."""
        for name in ("force", "torque"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or abs(v) > 1e6:
                raise ConfigError(f"disturbance {name}: must be finite with |value| <= 1e6, "
                                  f"got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "start", non_negative("disturbance start", self.start))
        object.__setattr__(self, "duration",
                           non_negative("disturbance_duration", self.duration))

    def active(self, t: float, eps: float = 1e-12) -> bool:
        """Whether a physics step starting at ``t`` s lies in [start, start + duration).

        Parameters
        ----------
        t : float
            Start time of the physics step (s).
        eps : float, optional
            Tolerance (s) taken off both ends, so a step starting on an edge (up to
            rounding) counts as the later side.

        Returns
        -------
        bool
            ``start − eps ≤ t < start + duration − eps``.
        """
        return self.start - eps <= t < self.start + self.duration - eps

    def generalized_force(self, n_q: int, t: float) -> list[float] | None:
        """Qe = H F + [0, τ, 0…] over a step starting at t, None outside the push.

        Parameters
        ----------
        n_q : int
            Number of generalised coordinates N + 1.
        t : float
            Start time of the physics step (s), tested with :meth:`active`.

        Returns
        -------
        list of float or None
            Generalised force [F (N), τ (N·m), 0, …] of length ``n_q`` added to H u in
            eq 2.6, or None when the push is not active.
        """
        if not self.active(t):
            return None
        Qe = pivot_torque(n_q, self.torque)
        Qe[0] = self.force
        return Qe


def pivot_torque(n_q: int, tau: Any) -> list:
    """Generalised force of a torque τ on link 1 about its pivot (positive like θ1): [0, τ, 0…].

    Virtual work δW = τ δθ1 with absolute angles; the cart does not rotate, so a reaction on it
    does no work.

    Parameters
    ----------
    n_q : int
        Number of generalised coordinates (cart + links).
    tau : Any
        Torque τ (N·m); a float or a symbolic expression.

    Returns
    -------
    list
        Generalised force [0, τ, 0, …] of length ``n_q``.
    """
    return [0.0, tau] + [0.0] * (n_q - 2)
