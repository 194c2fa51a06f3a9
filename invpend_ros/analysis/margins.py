"""Robustness of a configured loop: margins, sensitivity peaks and the fundamental limit.

Everything is computed on :class:`invpend_ros.analysis.sampled_loop.SampledLoop`, the loop broken
at the plant input (one force, so L(z) is SISO whatever is measured):

* gain margins [g₋, g₊]: the actuator-gain factors where the closed loop loses stability.
  The characteristic equation with v = g·u is 1 + g L(z) = 0, so stability can change only
  where L(e^{jωT}) is real and negative, at g = −1/L; the nearest such factors below and above
  1 are the margins (None where there is none: that side never destabilises);
* phase margin: min over the gain crossovers |L| = 1 of |∠L + 180°|;
* delay margin: the smallest extra plant delay (s) that makes the sampled closed loop
  unstable, found on the closed-loop matrix with the delay in the plant's ZOH model (exact
  for fractional delays, where e^{−jωτ} is not); ∠L/ω_c at the crossovers gives the start;
* Ms = max |S|, Mt = max |T| over 0 ≤ ω ≤ π/T;
* the fundamental bound: for any controller that stabilises the plant, S(p) = 0 at each
  unstable pole p and S(z) = 1 at each RHP transmission zero z of the measured channels,
  so by the maximum modulus principle ‖S‖∞ ≥ max_z ∏_p |z + p̄| / |z − p| (Skogestad &
  Postlethwaite, *Multivariable Feedback Control*, 2nd ed., Thm 5.3; one pole and one zero:
  |(p + z)/(p − z)|).  With one force and several outputs a transmission zero is a zero of
  every measured channel; without one in the RHP the bound is 1.  It is computed on the
  continuous plant without delay (a delay only adds to the difficulty).

python-control's ``stability_margins`` is not used for the margins: its polynomial method
on a loop of 15-25 states near z = 1 is ill-conditioned (it falls back to a frequency grid
with a warning) and it reports one gain margin where an unstable plant has two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Sequence

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from invpend_ros.analysis.sampled_loop import SampledLoop

#: Frequency points per decade and on the linear part of the grid.
_GRID_LOG, _GRID_LIN = 400, 2000


def frequency_grid(period: float) -> np.ndarray:
    """
    Frequency grid for the loop's response.

    Parameters
    ----------
    period : float
        Sample period T (s).

    Returns
    -------
    numpy.ndarray
        ω (rad/s) from 1e-3 to the Nyquist frequency π/T, increasing (log and linear parts).
    """
    w_n = math.pi / period
    log = np.logspace(-3, math.log10(w_n), int(_GRID_LOG * (math.log10(w_n) + 3)))
    return np.unique(np.concatenate([log, np.linspace(w_n / _GRID_LIN, w_n, _GRID_LIN)]))


def loop_response(loop: SampledLoop, w: np.ndarray) -> np.ndarray:
    """
    L(e^{jωT}) = C_L (zI − A_L)⁻¹ B_L + D_L on the frequencies w.

    One batched LAPACK solve for the whole grid: the same values as python-control's
    ``frequency_response`` (a test checks), which solves point by point (~50× slower).

    Parameters
    ----------
    loop : SampledLoop
        The loop broken at the plant input.
    w : array_like
        Frequencies ω (rad/s).

    Returns
    -------
    numpy.ndarray
        Complex L(e^{jωT}), one per ω.
    """
    Lg = loop.loop_gain
    z = np.exp(1j * np.asarray(w, dtype=float) * loop.period)
    n = Lg.A.shape[0]
    M = z[:, None, None] * np.eye(n) - Lg.A
    X = np.linalg.solve(M, np.broadcast_to(Lg.B, (z.size, n, 1)))
    return (Lg.C @ X)[:, 0, 0] + Lg.D[0, 0]


def _roots(f: callable, w: np.ndarray, values: np.ndarray) -> list[float]:
    """Frequencies where the sampled ``values`` of f change sign, refined by brentq."""
    idx = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    return [scipy.optimize.brentq(f, w[i], w[i + 1], xtol=1e-12) for i in idx]


def _loop_at(loop: SampledLoop, om: float) -> complex:
    """L(e^{jωT}) at one frequency ω (rad/s)."""
    return complex(loop_response(loop, np.array([om]))[0])


def gain_margins(loop: SampledLoop, w: np.ndarray, Lw: np.ndarray
                 ) -> tuple[float | None, float | None]:
    """
    Gain margins [g₋, g₊]: where 1 + g L(z) = 0 nearest below and above g = 1.

    Parameters
    ----------
    loop : SampledLoop
        The loop broken at the plant input.
    w : numpy.ndarray
        Frequencies ω (rad/s), increasing (:func:`frequency_grid`).
    Lw : numpy.ndarray
        L(e^{jωT}) on ``w`` (:func:`loop_response`).

    Returns
    -------
    tuple of (float or None)
        g₋ < 1 < g₊ at the real-negative crossings of L (g = −1/L, module docstring); None
        on a side that never destabilises.
    """
    T = loop.period
    L = partial(_loop_at, loop)
    crossings = _roots(lambda om: L(om).imag, w, Lw.imag)
    crossings.append(math.pi / T)       # L is real at z = −1; at z = 1 the free cart's pole
    k = [-1.0 / L(om).real for om in crossings if L(om).real < 0.0]
    lower = max((g for g in k if g < 1.0), default=None)
    upper = min((g for g in k if g > 1.0), default=None)
    return lower, upper


def gain_crossovers(loop: SampledLoop, w: np.ndarray, Lw: np.ndarray
                    ) -> list[tuple[float, float]]:
    """
    Gain crossovers |L(e^{jωT})| = 1 and the phase margin at each.

    Parameters
    ----------
    loop : SampledLoop
        The loop broken at the plant input.
    w : numpy.ndarray
        Frequencies ω (rad/s), increasing (:func:`frequency_grid`).
    Lw : numpy.ndarray
        L(e^{jωT}) on ``w`` (:func:`loop_response`).

    Returns
    -------
    list of tuple of float
        (ω_c, ∠L(ω_c) + π wrapped to (−π, π]) per crossover.
    """
    L = partial(_loop_at, loop)
    out = []
    for om in _roots(lambda om: abs(L(om)) - 1.0, w, np.abs(Lw) - 1.0):
        pm = math.remainder(np.angle(L(om)) + math.pi, 2 * math.pi)
        out.append((om, pm))
    return out


def delay_margin(loop: SampledLoop, crossovers: Sequence[tuple[float, float]],
                 tol: float = 1e-6) -> float | None:
    """
    Smallest extra plant delay (s) with spectral radius ≥ 1, by scan and bisection.

    The scan runs in steps of T/4 from 0 to three times the frequency-domain estimate
    min (pm mod 2π)/ω_c (exact for whole periods), at least 4 T.

    Parameters
    ----------
    loop : SampledLoop
        The loop broken at the plant input.
    crossovers : sequence of tuple of float
        (ω_c, phase margin) from :func:`gain_crossovers`.
    tol : float
        Bisection tolerance (s).

    Returns
    -------
    float or None
        The delay margin (s); None if the loop stays stable over the whole scan.
    """
    T = loop.period
    guesses = [(pm % (2 * math.pi)) / om for om, pm in crossovers if om > 0]
    top = max(3.0 * min(guesses, default=0.0), 4 * T)
    lo, tau = 0.0, T / 4
    while tau <= top:
        if loop.spectral_radius(extra_delay=tau) >= 1.0:
            hi = tau
            while hi - lo > tol:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if loop.spectral_radius(extra_delay=mid) < 1.0 else (lo, mid)
            return 0.5 * (lo + hi)
        lo, tau = tau, tau + T / 4
    return None


def sensitivity_peaks(loop: SampledLoop, w: np.ndarray, Lw: np.ndarray
                      ) -> tuple[float, float]:
    """
    Peaks of the sensitivity S = 1/(1 + L) and of T = L/(1 + L) at the plant input.

    Parameters
    ----------
    loop : SampledLoop
        The loop broken at the plant input.
    w : numpy.ndarray
        Frequencies ω (rad/s), increasing (:func:`frequency_grid`).
    Lw : numpy.ndarray
        L(e^{jωT}) on ``w`` (:func:`loop_response`).

    Returns
    -------
    tuple of float
        (Ms, Mt) = (max |S|, max |T|), grid maxima refined between their neighbours.
    """
    def peak(f: callable, values: np.ndarray) -> float:
        i = int(np.argmax(values))
        lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
        res = scipy.optimize.minimize_scalar(lambda om: -f(loop_response(loop, [om])[0]),
                                             bounds=(lo, hi), method="bounded",
                                             options={"xatol": 1e-9})
        return max(float(values[i]), -float(res.fun))

    def s_mag(L: complex) -> float:
        return abs(1.0 / (1.0 + L))

    def t_mag(L: complex) -> float:
        return abs(L / (1.0 + L))

    return peak(s_mag, np.abs(1.0 / (1.0 + Lw))), peak(t_mag, np.abs(Lw / (1.0 + Lw)))


def transmission_zeros(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """
    Zeros of the one-input plant C(sI − A)⁻¹B common to every output channel.

    The candidates are the zeros of the first channel (``control.ss(...).zeros()``); a
    candidate z is kept when the Rosenbrock matrix [[A − zI, B], [C, 0]] loses rank.

    Parameters
    ----------
    A, B : numpy.ndarray
        Continuous upright linearisation ẋ = A x + B u (one input).
    C : numpy.ndarray
        Measurement matrix of the measured channels.

    Returns
    -------
    numpy.ndarray
        The transmission zeros (complex).
    """
    n = A.shape[0]
    cand = control.ss(A, B, C[:1], np.zeros((1, 1))).zeros()
    keep = []
    for z in np.atleast_1d(cand):
        R = np.block([[A - z * np.eye(n), B], [C, np.zeros((C.shape[0], 1))]])
        s = np.linalg.svd(R, compute_uv=False)
        if s[-1] <= 1e-8 * s[0]:
            keep.append(z)
    return np.asarray(keep, dtype=complex)


def fundamental_bound(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> float:
    """
    Lower bound on ‖S‖∞ of any stabilising controller (module docstring; S&P Thm 5.3).

    Parameters
    ----------
    A, B : numpy.ndarray
        Continuous upright linearisation ẋ = A x + B u (one input).
    C : numpy.ndarray
        Measurement matrix of the measured channels.

    Returns
    -------
    float
        max over RHP transmission zeros z of ∏ over RHP poles p of |z + p̄|/|z − p|; 1 when
        the measured channels have no RHP zero.
    """
    poles = [p for p in np.linalg.eigvals(A) if p.real > 1e-9]
    zeros = [z for z in transmission_zeros(A, B, C) if z.real > 1e-9]
    bound = 1.0
    for z in zeros:
        bound = max(bound, float(np.prod([abs(z + np.conj(p)) / abs(z - p) for p in poles])))
    return bound


def lqg_cost(loop: SampledLoop, Q: np.ndarray, R: np.ndarray, Qd: np.ndarray,
             Vn: np.ndarray) -> float:
    """Stationary E[xᵀQx + uᵀRu] per sample under process noise Qd and sensor noise Vn.

    Parameters
    ----------
    loop : SampledLoop
        The loop; w (covariance ``Qd`` per period, on x) enters the plant after each period,
        v (``Vn``) adds to y.
    Q, R : numpy.ndarray
        State (n×n) and force (1×1) weights.
    Qd, Vn : numpy.ndarray
        Discrete process noise (n×n) and measurement noise (m×m) covariances.

    Returns
    -------
    float
        trace(Q X_xx) + R (C_u X C_uᵀ + D_c Vn D_cᵀ), X the stationary covariance of the
        closed loop, X = A_cl X A_clᵀ + G_w Qd G_wᵀ + G_v Vn G_vᵀ; inf if unstable.
    """
    if loop.spectral_radius() >= 1.0:
        return math.inf
    P, K = loop.plant, loop.compensator
    n = Q.shape[0]
    Acl = loop.closed_loop_matrix()
    Gw = np.zeros((Acl.shape[0], n))
    Gw[:n] = np.eye(n)
    Gv = np.vstack([P.B @ K.D, K.B])
    X = scipy.linalg.solve_discrete_lyapunov(Acl, Gw @ Qd @ Gw.T + Gv @ Vn @ Gv.T)
    Cu = np.hstack([K.D @ P.C, K.C])
    u_var = Cu @ X @ Cu.T + K.D @ Vn @ K.D.T
    return float(np.trace(Q @ X[:n, :n]) + (R @ u_var)[0, 0])


@dataclass(frozen=True)
class Robustness:
    """
    Margins of one loop (None where a margin is infinite).

    Parameters
    ----------
    spectral_radius : float
        Largest |eigenvalue| of the closed loop (< 1: stable).
    gain_margin : tuple of (float or None)
        [g₋, g₊] (:func:`gain_margins`).
    phase_margin_deg : float
        Smallest phase margin over the crossovers (degrees).
    delay_margin_s : float or None
        :func:`delay_margin` (s).
    sensitivity_peak, complementary_sensitivity_peak : float
        Ms and Mt (:func:`sensitivity_peaks`).
    fundamental_sensitivity_bound : float
        :func:`fundamental_bound`.
    """

    spectral_radius: float
    gain_margin: tuple[float | None, float | None]
    phase_margin_deg: float
    delay_margin_s: float | None
    sensitivity_peak: float
    complementary_sensitivity_peak: float
    fundamental_sensitivity_bound: float


def analyse(loop: SampledLoop) -> Robustness:
    """
    All margins of the loop.

    Parameters
    ----------
    loop : SampledLoop
        The loop broken at the plant input.

    Returns
    -------
    Robustness
        The margins; an unstable loop gets none (gain factors 1, 0°, 0 s).
    """
    bound = fundamental_bound(loop.A, loop.B, loop.C)
    rho = loop.spectral_radius()
    w = frequency_grid(loop.period)
    Lw = loop_response(loop, w)
    Ms, Mt = sensitivity_peaks(loop, w, Lw)
    if rho >= 1.0:
        return Robustness(rho, (1.0, 1.0), 0.0, 0.0, Ms, Mt, bound)
    crossovers = gain_crossovers(loop, w, Lw)
    pm = min((abs(p) for _, p in crossovers), default=math.pi)
    return Robustness(rho, gain_margins(loop, w, Lw), math.degrees(pm),
                      delay_margin(loop, crossovers), Ms, Mt, bound)
