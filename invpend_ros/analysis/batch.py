"""Batched closed-loop simulation of the balancing loop, for the region of attraction.

A whole batch of initial states is run at once through the nonlinear model (eq 2.7 of seed
000; RK4, ZOH over the control period) closed by the configured law
:func:`invpend_ros.laws.feedback.step_batch` (the same code as
:class:`~invpend_ros.laws.feedback.Controller`; or a per-sample law such as the MPC,
``ClosedLoop.law``), either on the true state or on the estimate of a
batched steady-state Kalman filter (:class:`BatchKalman`).  What counts as stabilised is
described in :mod:`invpend_ros.analysis.attraction`; runs that leave the admissible set are dropped
from the batch at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from invpend_ros.params.settings import EstimatorSettings
from invpend_ros.design.lqr import Design, discretize
from invpend_ros.design.kalman import discrete_process_noise, steady_state_gain
from invpend_ros.laws.feedback import step_batch
from invpend_ros.laws.law import Law
from invpend_ros.physics.integrate import zoh_step
from invpend_ros.physics.model import CartPendulum

#: Progress callback ``progress(done, total)``.
Progress = Callable[[int, int], None]


class BatchKalman:
    """Linear Kalman filter with the fixed steady-state gain, for a batch of runs.

    Predict ``x̂⁻ = A_d x̂ + B_d u``, update ``x̂ = x̂⁻ + M (y − C x̂⁻)`` with the filter
    (current-estimate) gain ``M = P Cᵀ (C P Cᵀ + Vn)⁻¹``, P the steady prior covariance of
    :func:`~invpend_ros.design.kalman.steady_state_gain` — the gain that
    :class:`~invpend_ros.estimation.filters.KalmanEstimator` converges to.  Like that filter, the
    first sample initialises x̂ to the measured channels and zero elsewhere.

    Measurements are noise-free unless ``noise_seed`` is given; then each sample gets
    Gaussian noise of covariance Vn from ``numpy.random.default_rng(noise_seed)``.

    Parameters
    ----------
    model : CartPendulum
        Model whose upright linearisation (A, B) the filter uses.
    settings : EstimatorSettings
        C, Vd and Vn of the estimator.
    period : float
        Sample period in s.
    noise_seed : int, optional
        Seed of the measurement noise; None measures without noise.
    """

    def __init__(self, model: CartPendulum, settings: EstimatorSettings, period: float,
                 noise_seed: int | None = None) -> None:
        """Discretise the upright linearisation and solve for the steady gain."""
        A, B = model.linearize()
        Ad, Bd = discretize(A, B, period)
        Qd = discrete_process_noise(A, settings.Vd, period)
        C, Vn = settings.C, settings.Vn
        _, P = steady_state_gain(Ad, C, Qd, Vn)
        self.gain = P @ C.T @ np.linalg.inv(C @ P @ C.T + Vn)
        self.Ad, self.Bd, self.C = Ad, Bd[:, 0], C
        self._measured = np.argmax(C, axis=1)
        self._rng = None if noise_seed is None else np.random.default_rng(noise_seed)
        self._chol = np.linalg.cholesky(Vn)

    def measure(self, x: np.ndarray) -> np.ndarray:
        """Measure y = C x (+ v, v ~ N(0, Vn) when seeded), shape ``(..., n_y)``.

        C selects state channels (one 1 per row), so y picks them out of ``x``.

        Parameters
        ----------
        x : ndarray, shape (..., n_x)
            True states [q, q̇] (m, rad, m/s, rad/s).

        Returns
        -------
        ndarray, shape (..., n_y)
            Measurements y in the units of the channels measured.
        """
        y = x[..., self._measured]
        if self._rng is not None:
            y = y + self._rng.standard_normal(y.shape) @ self._chol.T
        return y

    def initial(self, y: np.ndarray) -> np.ndarray:
        """x̂₀: the measured channels, zero elsewhere.

        Parameters
        ----------
        y : ndarray, shape (..., n_y)
            First measurements.

        Returns
        -------
        ndarray, shape (..., n_x)
            Initial estimates x̂₀.
        """
        x_hat = np.zeros(y.shape[:-1] + (self.Ad.shape[0],))
        x_hat[..., self._measured] = y
        return x_hat

    def step(self, x_hat: np.ndarray, u_prev: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Predict with the force held since the last sample, then correct with y.

        x̂⁻ = A_d x̂ + B_d u_prev, x̂⁺ = x̂⁻ + M (y − C x̂⁻) with the fixed gain M.

        Parameters
        ----------
        x_hat : ndarray, shape (..., n_x)
            Estimates x̂ at the previous sample.
        u_prev : ndarray, shape (...)
            Force (N) held over the period since then.
        y : ndarray, shape (..., n_y)
            Measurements at this sample.

        Returns
        -------
        ndarray, shape (..., n_x)
            Updated estimates x̂⁺.
        """
        prior = x_hat @ self.Ad.T + u_prev[..., None] * self.Bd
        return prior + (y - prior[..., self._measured]) @ self.gain.T


@dataclass(frozen=True)
class ClosedLoop:
    """Plant model, control design and limits of the loop under test.

    Parameters
    ----------
    model : CartPendulum
        Nonlinear plant (eq 2.7) simulated.
    design : Design
        Control law and period.
    force_limit : float
        Saturation of |u| in N; 0 for none.
    setpoint : float
        Cart position setpoint in m.
    substeps : int
        RK4 substeps per control period.
    estimator : BatchKalman, optional
        Close the loop on its estimate; None feeds back the true state.
    law : callable, optional
        A factory of a fresh per-sample law (``law().step(x) -> u``, e.g. the MPC of
        :mod:`invpend_ros.laws.mpc`): each state of a batch gets its own and is stepped
        one by one; None: the saturated LQR/LQI of ``design``, vectorised.
    """

    model: CartPendulum
    design: Design
    force_limit: float = 0.0
    setpoint: float = 0.0
    substeps: int = 1
    estimator: BatchKalman | None = None
    law: Callable[[], Law] | None = None


@dataclass(frozen=True)
class Criteria:
    """What counts as stabilised (see the module docstring).

    Parameters
    ----------
    horizon : float
        Simulated time in s.
    settle_angle : float
        Bound on every |θ_i| at the horizon, rad.
    fall_angle : float
        Bound on every |θ_i| throughout, rad.
    track_limit : float
        Bound on |x_cart| throughout in m; 0 for none.
    """

    horizon: float = 5.0
    settle_angle: float = 0.01
    fall_angle: float = 0.5 * math.pi
    track_limit: float = 0.0


@dataclass
class BatchResult:
    """Outcome of :func:`simulate_batch` per initial state.

    Parameters
    ----------
    stabilised : ndarray of bool
        Whether each run is stabilised, shape ``(B,)``.
    failed_at : ndarray
        Time in s each run left the admissible set (inf if never).
    final : ndarray
        State at that time or at the horizon, shape ``(B, n_x)``.
    peak_force : ndarray
        Largest |u| applied in N.
    """

    stabilised: np.ndarray
    failed_at: np.ndarray
    final: np.ndarray
    peak_force: np.ndarray


def simulate_batch(loop: ClosedLoop, x0: np.ndarray, criteria: Criteria) -> BatchResult:
    """Run every initial state in ``x0`` (shape ``(B, n_x)``) for ``criteria.horizon``.

    ``failed_at`` is the time a run left the admissible set (inf if it never did); ``final``
    holds the state at that time or at the horizon.

    Parameters
    ----------
    loop : ClosedLoop
        The loop simulated.
    criteria : Criteria
        What counts as stabilised.
    x0 : ndarray
        Initial states, shape ``(B, n_x)``.

    Returns
    -------
    BatchResult
        The outcome per initial state.
    """
    model, d = loop.model, loop.design
    x = np.array(x0, dtype=float).reshape(-1, model.n_x)
    batch = x.shape[0]
    final = x.copy()
    failed_at = np.full(batch, np.inf)
    peak_all = np.zeros(batch)
    active = np.arange(batch)
    w, z = np.zeros_like(x), np.zeros(batch)
    est = loop.estimator
    x_hat = x if est is None else est.initial(est.measure(x))
    u = np.zeros(batch)
    peak = np.zeros(batch)
    steps = int(round(criteria.horizon / d.period))
    laws = None if loop.law is None else [loop.law() for _ in range(batch)]
    for k in range(steps):
        if est is not None and k > 0:
            x_hat = est.step(x_hat, u, est.measure(x))
        if laws is None:
            u, _, w, z = step_batch(d, x if est is None else x_hat, w, z, loop.setpoint,
                                    loop.force_limit)
        else:
            fed = x if est is None else x_hat
            u = np.array([laws[i].step(fed[j]) for j, i in enumerate(active)])
        x = zoh_step(model.dynamics, x, u, d.period, loop.substeps)
        peak = np.maximum(peak, np.abs(u))
        bad = _left_set(x, model.n_q, criteria)
        if bad.any():
            idx = active[bad]
            failed_at[idx], final[idx], peak_all[idx] = (k + 1) * d.period, x[bad], peak[bad]
            keep = ~bad
            active, x, w, z, u, peak = active[keep], x[keep], w[keep], z[keep], u[keep], \
                peak[keep]
            x_hat = x_hat[keep] if est is not None else x
            if active.size == 0:
                break
    final[active], peak_all[active] = x, peak
    settled = np.all(np.abs(final[:, 1:model.n_q]) < criteria.settle_angle, axis=1)
    return BatchResult(stabilised=settled & np.isinf(failed_at), failed_at=failed_at,
                       final=final, peak_force=peak_all)


def _left_set(x: np.ndarray, n_q: int, criteria: Criteria) -> np.ndarray:
    """Flag the runs outside the admissible set (fallen, off the track, or not finite)."""
    bad = ~np.all(np.abs(x[:, 1:n_q]) <= criteria.fall_angle, axis=1)
    if criteria.track_limit > 0.0:
        bad |= ~(np.abs(x[:, 0]) <= criteria.track_limit)
    return bad


def run_chunked(loop: ClosedLoop, x0: np.ndarray, criteria: Criteria, chunk: int = 4096,
                progress: Progress | None = None) -> np.ndarray:
    """Stabilised flags of :func:`simulate_batch` over ``x0`` in chunks of ``chunk`` states.

    ``progress(done, total)`` is called after each chunk.  A measurement-noise stream is
    shared by the chunks in order, so a seeded run is reproducible for the same ``chunk``.

    Parameters
    ----------
    loop : ClosedLoop
        The loop simulated.
    x0 : ndarray
        Initial states, shape ``(B, n_x)``.
    criteria : Criteria
        What counts as stabilised.
    chunk : int
        States per batch.
    progress : callable, optional
        Called as ``progress(done, total)`` after each chunk.

    Returns
    -------
    ndarray of bool
        Stabilised flag per initial state, shape ``(B,)``.
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1, loop.model.n_x)
    out = np.zeros(x0.shape[0], dtype=bool)
    for start in range(0, x0.shape[0], chunk):
        stop = min(start + chunk, x0.shape[0])
        out[start:stop] = simulate_batch(loop, x0[start:stop], criteria).stabilised
        if progress is not None:
            progress(stop, x0.shape[0])
    return out
