"""Region of attraction of the balancing loop by batched closed-loop simulation.

A whole grid of initial states is run at once through the nonlinear model (eq 2.7 of seed
000) closed by the configured law, by :func:`invpend_ros.batch_sim.simulate_batch` (re-exported
here with the loop and criteria types), either on the true state or on the estimate of a
batched steady-state Kalman filter (:class:`~invpend_ros.batch_sim.BatchKalman`).

A run is *stabilised* when, after ``horizon`` seconds, every |θ_i| < ``settle_angle`` and it
never left the admissible set: |θ_i| ≤ ``fall_angle`` throughout and, with a
``track_limit`` > 0, |x_cart| ≤ track_limit throughout (the cart would hit its end stops).
Runs that leave the set are dropped from the batch at once, so failing regions cost little.

Planes swept (everything else starts at 0): single link θ1–θ̇1 (cart at rest at 0); two or
more links θ1–θ2 with all rates zero (θ3 = 0 for the triple).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from invpend_ros.batch_sim import (BatchKalman, BatchResult, ClosedLoop, Criteria, Progress,
                                   run_chunked, simulate_batch)
from invpend_ros.model import CartPendulum

__all__ = ["BatchKalman", "BatchResult", "ClosedLoop", "Criteria", "Progress", "RoaGrid",
           "default_ranges", "largest_angles", "largest_stabilised", "plane_indices",
           "region_of_attraction", "run_chunked", "simulate_batch", "sweep_plane"]


def plane_indices(model: CartPendulum) -> tuple[int, int, str, str]:
    """Return the state indices and labels of the swept plane.

    Parameters
    ----------
    model : CartPendulum
        The model swept.

    Returns
    -------
    tuple of (int, int, str, str)
        Indices and labels of the two axes: θ1–θ̇1 for one link, else θ1–θ2.
    """
    if model.n_links == 1:
        return 1, model.n_q + 1, "theta1", "theta1_dot"
    return 1, 2, "theta1", "theta2"


def default_ranges(model: CartPendulum) -> tuple[float, float]:
    """Return the half-widths of the default grid.

    Parameters
    ----------
    model : CartPendulum
        The model swept.

    Returns
    -------
    tuple of float
        (θ1 span, second-axis span) in rad or rad/s.
    """
    return {1: (1.5, 6.0), 2: (0.6, 0.6), 3: (0.3, 0.3)}.get(model.n_links, (0.3, 0.3))


@dataclass
class RoaGrid:
    """A swept plane: axis values, the stabilised grid and derived numbers.

    Parameters
    ----------
    labels : tuple of str
        Names of the two axes (:func:`plane_indices`).
    axis1, axis2 : ndarray
        Initial values along each axis.
    stabilised : ndarray of bool
        Stabilised flags indexed ``[i2, i1]``.
    largest : dict of str to float
        Largest stabilised angles (:func:`largest_angles`).
    """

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
        """JSON-ready numbers of the sweep.

        Returns
        -------
        dict
            ``plane`` (the axis labels), ``grid`` (points per axis), ``range`` (first and last
            value of each axis, rad or rad/s), ``stabilised_fraction`` (:attr:`fraction`) and
            ``largest_angle`` (a copy of :attr:`largest`).
        """
        return {"plane": list(self.labels), "grid": [int(self.axis1.size), int(self.axis2.size)],
                "range": [[float(self.axis1[0]), float(self.axis1[-1])],
                          [float(self.axis2[0]), float(self.axis2[-1])]],
                "stabilised_fraction": self.fraction, "largest_angle": dict(self.largest)}


def sweep_plane(loop: ClosedLoop, criteria: Criteria, grid: int = 101,
                spans: tuple[float, float] | None = None,
                progress: Progress | None = None, chunk: int = 4096) -> RoaGrid:
    """Sweep the model's plane on ``grid`` × ``grid`` initial states over ±spans.

    Parameters
    ----------
    loop : ClosedLoop
        The loop simulated.
    criteria : Criteria
        What counts as stabilised.
    grid : int
        Points per axis.
    spans : tuple of float, optional
        Half-widths of the axes; :func:`default_ranges` if None.
    progress : callable, optional
        Called as ``progress(done, total)`` after each chunk.
    chunk : int
        States per batch.

    Returns
    -------
    RoaGrid
        The swept plane.
    """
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

    Parameters
    ----------
    loop : ClosedLoop
        The loop simulated.
    criteria : Criteria
        What counts as stabilised.
    direction : ndarray
        Initial-state direction, shape ``(n_x,)``.
    span : float
        Largest t tried.
    points : int
        Number of t evaluated.

    Returns
    -------
    float
        The largest stabilised s.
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

    Parameters
    ----------
    loop : ClosedLoop
        The loop simulated.
    criteria : Criteria
        What counts as stabilised.
    span : float
        Largest angle tried in rad.
    points : int
        Angles evaluated per direction.

    Returns
    -------
    dict of str to float
        Largest stabilised angle per direction.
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
    """Run :func:`sweep_plane` plus :func:`largest_angles` on the same θ1 span.

    Parameters
    ----------
    loop : ClosedLoop
        The loop simulated.
    criteria : Criteria
        What counts as stabilised.
    grid : int
        Points per axis.
    spans : tuple of float, optional
        Half-widths of the axes; :func:`default_ranges` if None.
    progress : callable, optional
        Called as ``progress(done, total)`` after each chunk.
    chunk : int
        States per batch.

    Returns
    -------
    RoaGrid
        The swept plane with ``largest`` filled in.
    """
    spans = spans or default_ranges(loop.model)
    result = sweep_plane(loop, criteria, grid, spans, progress, chunk)
    result.largest = largest_angles(loop, criteria, spans[0])
    return result
