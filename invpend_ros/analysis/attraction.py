"""Region of attraction of the balancing loop by batched closed-loop simulation.

A whole grid of initial states is run at once through the nonlinear model (eq 2.7 of seed
000) closed by the configured law, by :func:`invpend_ros.analysis.batch.simulate_batch`, either on
the true state or on the estimate of a batched steady-state Kalman filter
(:class:`~invpend_ros.analysis.batch.BatchKalman`).

A run is *stabilised* when, after ``horizon`` seconds, every |θ_i| < ``settle_angle`` and it
never left the admissible set: |θ_i| ≤ ``fall_angle`` throughout and, with a
``track_limit`` > 0, |x_cart| ≤ track_limit throughout (the cart would hit its end stops).
Runs that leave the set are dropped from the batch at once, so failing regions cost little.

Planes swept (everything else starts at 0): single link θ1–θ̇1 (cart at rest at 0); two or
more links θ1–θ2 with all rates zero (θ3 = 0 for the triple).

The swing-up's catch set (eq S3 of :mod:`invpend_ros.laws.swingup`) comes from this region:
the largest box |θ| ≤ θ_c, |θ̇ + λ θ| ≤ ω_c inside the balance loop's θ1–θ̇1 region of
attraction (:func:`catch_box`), resolved once per configuration by :func:`resolve_catch`
(cached), so the law itself only ever receives an explicit box.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from invpend_ros.analysis.batch import ClosedLoop, Criteria, Progress, run_chunked
from invpend_ros.design.lqr import Design
from invpend_ros.laws.swingup import SwingUpSettings, upright_rate
from invpend_ros.params.checks import ConfigError
from invpend_ros.physics.model import CartPendulum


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


# ------------------------------------------------------------------ swing-up catch set
def catch_box(grid: RoaGrid, slope: float, margin: float = 0.8) -> tuple[float, float]:
    """Return the largest-area catch set of eq S3 free of unstabilised grid points.

    The set is |θ| ≤ θ_c, |θ̇ + slope·θ| ≤ ω_c.
    ``grid`` is a single-link θ1–θ̇1 sweep (:func:`invpend_ros.analysis.attraction.sweep_plane`).
    For each θ_c on the grid, ω_c is the distance in ν = θ̇ + slope·θ to the nearest unstabilised
    grid point with |θ| ≤ θ_c (and the set must stay inside the swept θ̇ range); the pair with the
    largest θ_c·ω_c is returned, both scaled by ``margin`` (grid resolution, cart not at rest at
    the catch).

    Parameters
    ----------
    grid : RoaGrid
        θ1–θ̇1 sweep of the balance loop.
    slope : float
        λ of eq S3 in 1/s.
    margin : float
        Scale applied to both bounds.

    Returns
    -------
    tuple of float
        (θ_c in rad, ω_c in rad/s); (0, 0) if the origin is not stabilised.

    Raises
    ------
    ValueError
        If ``grid`` is not a θ1–θ̇1 grid.
    """
    if grid.labels != ("theta1", "theta1_dot"):
        raise ValueError("catch_box: needs a theta1-theta1_dot grid (single link)")
    th, om = np.meshgrid(grid.axis1, grid.axis2)
    nu = np.abs(om + slope * th)
    bad_th, bad_nu = np.abs(th[~grid.stabilised]), nu[~grid.stabilised]
    span = float(np.max(np.abs(grid.axis2)))
    best, box = 0.0, (0.0, 0.0)
    for theta_c in np.unique(np.abs(grid.axis1)):
        inside = bad_th <= theta_c
        omega_c = min(float(bad_nu[inside].min()) if inside.any() else np.inf,
                      span - abs(slope) * theta_c)
        if omega_c > 0.0 and theta_c * omega_c > best:
            best, box = theta_c * omega_c, (float(theta_c), omega_c)
    return margin * box[0], margin * box[1]


def auto_catch_box(model: CartPendulum, design: Design, force_limit: float, slope: float,
                   track_limit: float = 0.0, grid: int = 61,
                   margin: float = 0.8) -> tuple[float, float]:
    """Return :func:`catch_box` of the balance loop's θ1–θ̇1 region of attraction.

    The sweep: full-state feedback, the force limit, fall bound π/2, the track limit; a
    run counts if |θ1| < 0.05 rad after 8 s (attraction, not the settling time: with the
    ROA tool's default 5 s / 0.01 rad a slow cart mode makes the set look half as wide,
    and 20 s / 0.01 rad gives the same set as 8 s / 0.05 rad); θ1 ∈ ±1 rad and
    θ̇1 ∈ ±(slope + 1 rad/s), ``grid`` points per axis.

    Parameters
    ----------
    model : CartPendulum
        Single-link model.
    design : Design
        Balance loop design.
    force_limit : float
        Saturation of |u| in N; 0 for none.
    slope : float
        λ of eq S3 in 1/s.
    track_limit : float
        Bound on |x_cart| in m; 0 for none.
    grid : int
        Points per axis of the sweep.
    margin : float
        Scale applied to both bounds.

    Returns
    -------
    tuple of float
        (θ_c in rad, ω_c in rad/s).
    """
    if model.n_links != 1:
        raise ValueError("auto_catch_box: single link only; give catch_angle and catch_rate")
    loop = ClosedLoop(model, design, force_limit)
    criteria = Criteria(horizon=8.0, settle_angle=0.05, track_limit=track_limit)
    result = sweep_plane(loop, criteria, grid, (1.0, slope + 1.0))
    return catch_box(result, slope, margin)


_CATCH_CACHE: dict[tuple, tuple[float, float]] = {}


def resolve_catch(model: CartPendulum, design: Design, force_limit: float,
                  settings: SwingUpSettings) -> SwingUpSettings:
    """Return settings with an explicit catch set (the automatic one swept now, once).

    A ConfigError when the balance loop's region of attraction holds no catch set.  The
    sweep (a fraction of a second) is cached per model, gains, force limit and settings.

    Parameters
    ----------
    model : CartPendulum
        Single-link model for an automatic catch set.
    design : Design
        Balance design.
    force_limit : float
        Saturation of |u| in N; 0 for none.
    settings : SwingUpSettings
        Settings, possibly with an automatic catch set.

    Returns
    -------
    SwingUpSettings
        ``settings`` with θ_c, ω_c filled in.

    Raises
    ------
    ConfigError
        For an automatic catch set with more than one link, or none stabilised.
    """
    if not settings.auto_catch:
        return settings
    if model.n_links != 1:
        raise ConfigError("swingup_catch_angle: no automatic catch set for more than one "
                          "link; give swingup_catch_angle and swingup_catch_rate")
    key = (model, design.K.tobytes(), design.K_I.tobytes(), design.k_z, design.integral,
           design.period, force_limit, settings)
    if key not in _CATCH_CACHE:   # a live setpoint change must not sweep again
        slope = upright_rate(model) if settings.catch_slope < 0 else settings.catch_slope
        if len(_CATCH_CACHE) >= 8:
            _CATCH_CACHE.clear()
        _CATCH_CACHE[key] = auto_catch_box(model, design, force_limit, slope,
                                           settings.track_limit)
    angle, rate = _CATCH_CACHE[key]
    if not (angle > 0.0 and rate > 0.0):
        raise ConfigError("swingup_catch_angle: the balance loop stabilises no catch set "
                          "under this force limit (raise force_limit or change Q/R)")
    return replace(settings, catch_angle=angle, catch_rate=rate)
