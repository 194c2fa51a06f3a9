"""Region of attraction of the balancing loop by batched closed-loop simulation.

A whole grid of initial states is run at once through the nonlinear model (RK4, ZOH over the
control period) closed by the configured law :func:`invpend_ros.feedback.step_batch` (the
same code as :class:`~invpend_ros.feedback.Controller`), either on the true state or on the
estimate of a batched steady-state Kalman filter (:class:`BatchKalman`).

A run is *stabilised* when, after ``horizon`` seconds, every |θ_i| < ``settle_angle`` and it
never left the admissible set: |θ_i| ≤ ``fall_angle`` throughout and, with a
``track_limit`` > 0, |x_cart| ≤ track_limit throughout (the cart would hit its end stops).
Runs that leave the set are dropped from the batch at once, so failing regions cost little.

Planes swept (everything else starts at 0): single link θ1–θ̇1 (cart at rest at 0); two or
more links θ1–θ2 with all rates zero (θ3 = 0 for the triple).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from invpend_ros.config import EstimatorSettings
from invpend_ros.design import Design, discretize
from invpend_ros.estimation import discrete_process_noise, steady_state_gain
from invpend_ros.feedback import step_batch
from invpend_ros.integrate import zoh_step
from invpend_ros.model import CartPendulum

Progress = Callable[[int, int], None]


class BatchKalman:
    """Linear Kalman filter with the fixed steady-state gain, for a batch of runs.

    Predict ``x̂⁻ = A_d x̂ + B_d u``, update ``x̂ = x̂⁻ + M (y − C x̂⁻)`` with the filter
    (current-estimate) gain ``M = P Cᵀ (C P Cᵀ + Vn)⁻¹``, P the steady prior covariance of
    :func:`~invpend_ros.estimation.steady_state_gain` — the gain that
    :class:`~invpend_ros.estimation.KalmanEstimator` converges to.  Like that filter, the
    first sample initialises x̂ to the measured channels and zero elsewhere.

    Measurements are noise-free unless ``noise_seed`` is given; then each sample gets
    Gaussian noise of covariance Vn from ``numpy.random.default_rng(noise_seed)``.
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
        """Measure y = C x (+ v, v ~ N(0, Vn) when seeded), shape ``(..., n_y)``."""
        y = x[..., self._measured]
        if self._rng is not None:
            y = y + self._rng.standard_normal(y.shape) @ self._chol.T
        return y

    def initial(self, y: np.ndarray) -> np.ndarray:
        """x̂₀: the measured channels, zero elsewhere."""
        x_hat = np.zeros(y.shape[:-1] + (self.Ad.shape[0],))
        x_hat[..., self._measured] = y
        return x_hat

    def step(self, x_hat: np.ndarray, u_prev: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Predict with the force held since the last sample, then correct with y."""
        prior = x_hat @ self.Ad.T + u_prev[..., None] * self.Bd
        return prior + (y - prior[..., self._measured]) @ self.gain.T


@dataclass(frozen=True)
class ClosedLoop:
    """Plant model, control design and limits of the loop under test."""

    model: CartPendulum
    design: Design
    force_limit: float = 0.0
    setpoint: float = 0.0
    substeps: int = 1
    estimator: BatchKalman | None = None


@dataclass(frozen=True)
class Criteria:
    """What counts as stabilised (see the module docstring)."""

    horizon: float = 5.0
    settle_angle: float = 0.01
    fall_angle: float = 0.5 * math.pi
    track_limit: float = 0.0


@dataclass
class BatchResult:
    """Outcome of :func:`simulate_batch` per initial state."""

    stabilised: np.ndarray
    failed_at: np.ndarray
    final: np.ndarray
    peak_force: np.ndarray


def simulate_batch(loop: ClosedLoop, x0: np.ndarray, criteria: Criteria) -> BatchResult:
    """Run every initial state in ``x0`` (shape ``(B, n_x)``) for ``criteria.horizon``.

    ``failed_at`` is the time a run left the admissible set (inf if it never did); ``final``
    holds the state at that time or at the horizon.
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
    for k in range(steps):
        if est is not None and k > 0:
            x_hat = est.step(x_hat, u, est.measure(x))
        u, _, w, z = step_batch(d, x if est is None else x_hat, w, z, loop.setpoint,
                                loop.force_limit)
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
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1, loop.model.n_x)
    out = np.zeros(x0.shape[0], dtype=bool)
    for start in range(0, x0.shape[0], chunk):
        stop = min(start + chunk, x0.shape[0])
        out[start:stop] = simulate_batch(loop, x0[start:stop], criteria).stabilised
        if progress is not None:
            progress(stop, x0.shape[0])
    return out


# ------------------------------------------------------------------ sweeps
def plane_indices(model: CartPendulum) -> tuple[int, int, str, str]:
    """State indices and labels of the swept plane (θ1–θ̇1 for one link, else θ1–θ2)."""
    if model.n_links == 1:
        return 1, model.n_q + 1, "theta1", "theta1_dot"
    return 1, 2, "theta1", "theta2"


def default_ranges(model: CartPendulum) -> tuple[float, float]:
    """Half-widths of the default grid: (θ1 span, second-axis span) in rad or rad/s."""
    return {1: (1.5, 6.0), 2: (0.6, 0.6), 3: (0.3, 0.3)}.get(model.n_links, (0.3, 0.3))


@dataclass
class RoaGrid:
    """A swept plane: axis values, the stabilised grid ``[i2, i1]`` and derived numbers."""

    labels: tuple[str, str]
    axis1: np.ndarray
    axis2: np.ndarray
    stabilised: np.ndarray
    largest: dict[str, float] = field(default_factory=dict)

    @property
    def fraction(self) -> float:
        """Share of the grid that is stabilised."""
        return float(np.mean(self.stabilised))

    def summary(self) -> dict:
        """JSON-ready numbers of the sweep."""
        return {"plane": list(self.labels), "grid": [int(self.axis1.size), int(self.axis2.size)],
                "range": [[float(self.axis1[0]), float(self.axis1[-1])],
                          [float(self.axis2[0]), float(self.axis2[-1])]],
                "stabilised_fraction": self.fraction, "largest_angle": dict(self.largest)}


def sweep_plane(loop: ClosedLoop, criteria: Criteria, grid: int = 101,
                spans: tuple[float, float] | None = None,
                progress: Progress | None = None, chunk: int = 4096) -> RoaGrid:
    """Stabilised grid over the model's plane, ``grid`` × ``grid`` points on ±spans."""
    model = loop.model
    i1, i2, l1, l2 = plane_indices(model)
    s1, s2 = spans or default_ranges(model)
    a1, a2 = np.linspace(-s1, s1, grid), np.linspace(-s2, s2, grid)
    x0 = np.zeros((grid, grid, model.n_x))
    x0[..., i1] = a1[None, :]
    x0[..., i2] = a2[:, None]
    ok = run_chunked(loop, x0.reshape(-1, model.n_x), criteria, chunk, progress)
    return RoaGrid((l1, l2), a1, a2, ok.reshape(grid, grid))


def largest_stabilised(loop: ClosedLoop, criteria: Criteria, direction: np.ndarray,
                       span: float, points: int = 201) -> float:
    """Largest s ≤ span with every initial state t·direction, 0 ≤ t ≤ s, stabilised.

    Evaluated on ``points`` evenly spaced t (resolution span / (points − 1)); returns 0 if
    the first non-zero point already fails.
    """
    t = np.linspace(0.0, span, points)
    ok = run_chunked(loop, t[:, None] * np.asarray(direction, dtype=float), criteria)
    bad = np.flatnonzero(~ok)
    return float(t[-1] if bad.size == 0 else t[max(bad[0] - 1, 0)])


def largest_angles(loop: ClosedLoop, criteria: Criteria, span: float,
                   points: int = 201) -> dict[str, float]:
    """Largest stabilised initial angles along the reference directions (rad).

    One link: θ1 with θ̇1 = 0 on both sides (``theta1``, the smaller of ±).  More links:
    ``symmetric`` θ1 = θ2 = s and ``antisymmetric`` θ1 = −θ2 = s (the smaller of ±s).
    """
    n = loop.model.n_x
    dirs: dict[str, np.ndarray] = {}
    if loop.model.n_links == 1:
        dirs["theta1"] = np.eye(n)[1]
    else:
        dirs["symmetric"] = np.eye(n)[1] + np.eye(n)[2]
        dirs["antisymmetric"] = np.eye(n)[1] - np.eye(n)[2]
    return {name: min(largest_stabilised(loop, criteria, sign * v, span, points)
                      for sign in (1.0, -1.0)) for name, v in dirs.items()}


def region_of_attraction(loop: ClosedLoop, criteria: Criteria, grid: int = 101,
                         spans: tuple[float, float] | None = None,
                         progress: Progress | None = None, chunk: int = 4096) -> RoaGrid:
    """:func:`sweep_plane` plus :func:`largest_angles` on the same θ1 span."""
    spans = spans or default_ranges(loop.model)
    result = sweep_plane(loop, criteria, grid, spans, progress, chunk)
    result.largest = largest_angles(loop, criteria, spans[0])
    return result
