"""Catch set of the swing-up (eq S3 of :mod:`invpend_ros.swingup`) from the region of attraction.

The balance loop's θ1–θ̇1 region of attraction is swept (:mod:`invpend_ros.roa`) and the
largest box |θ| ≤ θ_c, |θ̇ + λ θ| ≤ ω_c inside it is the set where swing-up hands over;
:func:`resolve_catch` does that once per configuration (cached).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from invpend_ros.config import ConfigError
from invpend_ros.design import Design
from invpend_ros.model import CartPendulum
from invpend_ros.roa import ClosedLoop, Criteria, RoaGrid, sweep_plane

if TYPE_CHECKING:  # swingup imports this module
    from invpend_ros.swingup import SwingUpSettings


def upright_rate(model: CartPendulum) -> float:
    """Return ω₀ = √(g h₁ / D₁₁), the free bottom link's divergence rate at the upright.

    Near the top the homoclinic orbit E_p = E_up of a single link is θ̇ = −ω₀ θ, the
    direction along which a pumped pendulum arrives, and along which the region of
    attraction of the balance loop is elongated (eq S3 uses it as the catch-box slope).

    Parameters
    ----------
    model : CartPendulum
        The model; D and h of eq 2.6.

    Returns
    -------
    float
        ω₀ in 1/s.
    """
    D = model.mass_matrix(np.zeros(model.n_q))
    return math.sqrt(model.gravity * D[0, 1] / D[1, 1])


def catch_box(grid: RoaGrid, slope: float, margin: float = 0.8) -> tuple[float, float]:
    """Return the largest-area catch set of eq S3 free of unstabilised grid points.

    The set is |θ| ≤ θ_c, |θ̇ + slope·θ| ≤ ω_c.
    ``grid`` is a single-link θ1–θ̇1 sweep (:func:`invpend_ros.roa.sweep_plane`).  For each
    θ_c on the grid, ω_c is the distance in ν = θ̇ + slope·θ to the nearest unstabilised grid
    point with |θ| ≤ θ_c (and the set must stay inside the swept θ̇ range); the pair with
    the largest θ_c·ω_c is returned, both scaled by ``margin`` (grid resolution, cart not
    at rest at the catch).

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
