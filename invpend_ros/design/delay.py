"""Input delay in the sampled model: the ZOH split and the past-input augmentation.

A continuous plant ẋ = A x + B u(t − τ) driven by a zero-order hold of period T, with the
total input delay τ = d·T + τf (d whole periods, 0 ≤ τf < T), samples to (Åström &
Wittenmark, *Computer-Controlled Systems*, 3rd ed., §2.3, eq 2.12)::

    x[k+1] = Φ x[k] + Γ0 u[k−d] + Γ1 u[k−d−1]
    Φ  = e^{AT}
    Γ0 = ∫₀^{T−τf} e^{As} ds B
    Γ1 = e^{A(T−τf)} ∫₀^{τf} e^{As} ds B

The past inputs are states of the augmented model ξ = [x; u[k−1]; …; u[k−N]],
N = d + (1 if τf > 0 else 0).  They are known to the controller and the estimator (they
sent them), so the Kalman filter keeps estimating x only and predicts with the forces in
effect; the LQR sees the whole ξ.

:func:`design_delay` says which delay the loop has: the configured ``actuation_delay`` plus
what the time mode itself adds (realtime ``next_tick``: the force of sample k takes effect at
tick k+1, one period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from invpend_ros.params.checks import ConfigError, non_negative, positive
from invpend_ros.interface import TIME_MODES

#: Realtime actuation modes: the force takes effect when the plant receives it, or at the
#: plant's next tick (one period after the sample it answers).
ACTUATIONS = ("on_arrival", "next_tick")

#: Delays within this fraction of a period of a whole number of periods are whole.
_WHOLE_TOL = 1e-9


def mode_delay(time_mode: str, actuation: str, period: float) -> float:
    """Return the time mode's own actuation delay in s (on_arrival: 0 + the arrival latency).

    Parameters
    ----------
    time_mode : str
        ``realtime`` or ``lockstep``.
    actuation : str
        Realtime ``on_arrival`` or ``next_tick``; ignored in lockstep.
    period : float
        Control period T, s.

    Returns
    -------
    float
        T for realtime ``next_tick``, else 0.
    """
    T = positive("control period", period)
    if time_mode not in TIME_MODES:
        raise ConfigError(f"time_mode: must be one of {', '.join(TIME_MODES)}; "
                          f"got {time_mode!r}")
    if actuation not in ACTUATIONS:
        raise ConfigError(f"actuation: must be one of {', '.join(ACTUATIONS)}; "
                          f"got {actuation!r}")
    return T if (time_mode == "realtime" and actuation == "next_tick") else 0.0


def design_delay(actuation_delay: float, time_mode: str, actuation: str,
                 period: float) -> float:
    """Total input delay the design must compensate, s: the one rule every caller uses.

    Parameters
    ----------
    actuation_delay : float
        Transport delay before a force takes effect (``actuation_delay``, s, ≥ 0).
    time_mode : str
        ``realtime`` or ``lockstep``.
    actuation : str
        Realtime ``on_arrival`` or ``next_tick``; ignored in lockstep.
    period : float
        Control period T, s.

    Returns
    -------
    float
        ``actuation_delay`` + :func:`mode_delay` (``actuation_delay + T`` for realtime
        ``next_tick``, else ``actuation_delay``).
    """
    return non_negative("actuation_delay", actuation_delay) + mode_delay(time_mode, actuation,
                                                                         period)


def split_delay(delay: float, period: float) -> tuple[int, float]:
    """Return (d, τf) with τ = d·T + τf, 0 ≤ τf < T (near-whole multiples snap to whole).

    Parameters
    ----------
    delay : float
        Total input delay τ ≥ 0 (s).
    period : float
        Sampling period T (s).

    Returns
    -------
    d : int
        Whole periods of delay.
    tau_f : float
        Fractional remainder τf (s), 0 ≤ τf < T.
    """
    tau = non_negative("delay", delay)
    ratio = tau / period
    d = int(math.floor(ratio))
    if ratio - d > 1.0 - _WHOLE_TOL:
        d += 1
    frac = (ratio - d) * period
    if abs(frac) <= _WHOLE_TOL * period:
        frac = 0.0
    return d, frac


def discretize(A: np.ndarray, B: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation A_d = e^{AT}, B_d = ∫₀ᵀ e^{Aτ} dτ B (``control.c2d``).

    Parameters
    ----------
    A : numpy.ndarray
        Continuous state matrix, n × n.
    B : numpy.ndarray
        Continuous input matrix, n × m.
    period : float
        Sampling period T (s).

    Returns
    -------
    Ad : numpy.ndarray
        e^{AT}, n × n.
    Bd : numpy.ndarray
        ∫₀ᵀ e^{Aτ} dτ B, n × m (A&W eq 2.12 with τ = 0).
    """
    import control  # here, not at the top: a plant, which never designs, then starts
    # without python-control's ~1 s import (it loads scipy.signal and matplotlib.pyplot)
    n = A.shape[0]
    sys = control.c2d(control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1]))), period, "zoh")
    return np.asarray(sys.A), np.asarray(sys.B)


def _zoh_integral(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{At}, ∫₀ᵗ e^{As} ds B) from one matrix exponential of [[A, B], [0, 0]]·t."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * t)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class DelayedModel:
    """Sampled plant with input delay: x⁺ = Φ x + Γ0 u[k−d] + Γ1 u[k−d−1].

    Åström & Wittenmark eq 2.12 (module docstring).

    Parameters
    ----------
    Phi : numpy.ndarray
        Φ = e^{AT}, n × n.
    Gamma0 : numpy.ndarray
        Γ0 = ∫₀^{T−τf} e^{As} ds B, n × 1.
    Gamma1 : numpy.ndarray
        Γ1 = e^{A(T−τf)} ∫₀^{τf} e^{As} ds B, n × 1 (zero when τf = 0).
    d : int
        Whole periods of delay.
    tau_f : float
        Fractional delay τf (s), 0 ≤ τf < T.
    period : float
        Sampling period T (s).
    """

    Phi: np.ndarray
    Gamma0: np.ndarray   # n×1
    Gamma1: np.ndarray   # n×1 (zero when τf = 0)
    d: int
    tau_f: float
    period: float

    @property
    def delay(self) -> float:
        """Total delay τ = d·T + τf, s."""
        return self.d * self.period + self.tau_f

    @property
    def n_past(self) -> int:
        """Past inputs carried as states, N = d + (1 if τf > 0)."""
        return self.d + (1 if self.tau_f > 0.0 else 0)

    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_a, B_a) of ξ⁺ = A_a ξ + B_a u[k], ξ = [x; u[k−1]; …; u[k−N]].

        The x rows are A&W eq 2.12 (Γ0 on u[k−d], Γ1 on u[k−d−1]); the past-input rows shift
        u[k] into u[k−1], u[k−1] into u[k−2], and so on.  With N = 0 this is (Φ, Γ0).

        Returns
        -------
        A_a : numpy.ndarray
            (n + N) × (n + N).
        B_a : numpy.ndarray
            (n + N) × 1.
        """
        n, N = self.Phi.shape[0], self.n_past
        Aa = np.zeros((n + N, n + N))
        Ba = np.zeros((n + N, 1))
        Aa[:n, :n] = self.Phi
        if self.d == 0:
            Ba[:n] = self.Gamma0
        else:
            Aa[:n, n + self.d - 1:n + self.d] = self.Gamma0
        if self.tau_f > 0.0:
            Aa[:n, n + self.d:n + self.d + 1] = self.Gamma1
        if N:
            Ba[n, 0] = 1.0
            Aa[n + 1:, n:n + N - 1] = np.eye(N - 1)
        return Aa, Ba

    def forces_in_effect(self, u_new: float, past: np.ndarray) -> tuple[float, float]:
        """(u[k−d], u[k−d−1]) for the period after sample k.

        ``u_new`` is u[k] and ``past`` = [u[k−1], …, u[k−N]]; a missing entry counts as 0.

        Parameters
        ----------
        u_new : float
            u[k] (N).
        past : numpy.ndarray
            [u[k−1], …, u[k−N]] (N), shape (N,).

        Returns
        -------
        u_d : float
            u[k−d], the force on Γ0 of eq 2.12 (N).
        u_d1 : float
            u[k−d−1], the force on Γ1 (N); 0 when τf = 0.
        """
        seq = np.concatenate([[u_new], past, [0.0]])
        return float(seq[self.d]), float(seq[self.d + 1]) if self.tau_f > 0.0 else 0.0


def delayed_zoh(A: np.ndarray, B: np.ndarray, period: float, delay: float) -> DelayedModel:
    """Sample ẋ = A x + B u(t − τ) with a ZOH of period T (module docstring, A&W eq 2.12).

    Parameters
    ----------
    A, B : numpy.ndarray
        Continuous model, n×n and n×1.
    period : float
        Sampling period T, s.
    delay : float
        Total input delay τ ≥ 0, s.

    Returns
    -------
    DelayedModel
        Φ, Γ0, Γ1 and the split τ = d·T + τf.  With τf = 0, Φ and Γ0 are exactly
        the plain ZOH model of :func:`discretize`, so d = 0 is today's ZOH model.
    """
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    d, tau_f = split_delay(delay, period)
    if tau_f == 0.0:
        Phi, Gamma0 = discretize(A, B, period)
        return DelayedModel(Phi, Gamma0, np.zeros_like(Gamma0), d, 0.0, period)
    E_late, G_late = _zoh_integral(A, B, period - tau_f)
    E_full, _ = _zoh_integral(A, B, period)
    _, G_early = _zoh_integral(A, B, tau_f)
    return DelayedModel(E_full, G_late, E_late @ G_early, d, tau_f, period)
