"""
Run metrics computed from plain numpy arrays (no ROS).

Conventions: ``t`` is simulated time in s from the first recorded step, one entry per control
step; a state array has one row per step and the columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]`` (the
model's state order); missing samples are NaN.

Definitions (the defaults are the fields of :class:`Thresholds`):

* **fell** — some ``|θi|`` reached ``fall_angle`` (the plant's ``fall_angle`` when it is set,
  else π/2) at any recorded step, or the plant reported a failure (fall, track limit,
  non-finite state) in its diagnostics.
* **stabilised** — did not fall, the recorded run covers at least ``final_window`` (2 s) and,
  over the final ``final_window`` seconds, every ``|θi| < final_angle`` (0.05 rad) and
  ``|x − setpoint| < final_position`` (0.1 m).
* **settling time** — the time (from the first step) of the last step at which any
  ``|θi| > settle_angle`` (0.02 rad); 0 if that never happens; ``None`` (not settled) if it
  still happens at the final step.
* **time to upright** (swing-up runs, controller ``mode: swingup``, where the angles are
  taken wrapped to (−π, π] and no angle counts as a fall) — the time of the first step with
  every wrapped ``|θi| < final_angle``.
* **peak |θ|**, **peak |force|** — maxima of the absolute values over the run (all links).
* **RMS estimation error** — per state, ``sqrt(mean((x̂ − x)²))`` over the steps where both the
  estimate and the true state (joined by stamp) exist; angle errors wrapped to (−π, π].
* **latency p50 / p99** — percentiles (:func:`invpend_ros.analysis.stats.percentiles`) of the
  per-step
  latencies in ms.
* **real-time factor** — simulated seconds covered / wall seconds it took.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from invpend_ros.physics.angles import wrap_angle
from invpend_ros.analysis.stats import percentiles


@dataclass(frozen=True)
class Thresholds:
    """
    Tolerances behind the *stabilised*, *settling time* and *fell* verdicts.

    Parameters
    ----------
    final_window : float, optional
        Length in s of the final window a stabilised run must cover and stay balanced in
        (2 s).
    final_angle : float, optional
        Bound in rad on every ``|θi|`` over the final window (0.05 rad); also the angle of
        *time to upright*.
    final_position : float, optional
        Bound in m on ``|x − setpoint|`` over the final window (0.1 m).
    settle_angle : float, optional
        Angle in rad above which a step counts against the settling time (0.02 rad).
    fall_angle : float, optional
        Angle in rad at which some ``|θi|`` counts as a fall (π/2; the plant's ``fall_angle``
        when it is set, ``inf`` in swing-up runs).
    """

    final_window: float = 2.0
    final_angle: float = 0.05
    final_position: float = 0.1
    settle_angle: float = 0.02
    fall_angle: float = math.pi / 2


def n_links_of(n_x: int) -> int:
    """
    Return the number of links N for a state of dimension 2(N + 1).

    Parameters
    ----------
    n_x : int
        State dimension, ``2(N + 1)`` with N >= 1 (columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]``).

    Returns
    -------
    int
        The number of links N, ``n_x // 2 − 1``.

    Raises
    ------
    ValueError
        If ``n_x`` is odd or smaller than 4.
    """
    if n_x < 4 or n_x % 2:
        raise ValueError(f"state dimension {n_x} is not 2(N + 1) with N >= 1")
    return n_x // 2 - 1


def angles(states: np.ndarray) -> np.ndarray:
    """
    Return the link angle columns θ1..θN of a state array, shape ``(steps, N)``.

    Parameters
    ----------
    states : array_like
        State array, one row per step, columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]``; a 1-D array is
        one step.

    Returns
    -------
    numpy.ndarray
        The angles θ1..θN in rad as given (not wrapped), shape ``(steps, N)``.
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    n = n_links_of(states.shape[1])
    return states[:, 1:n + 1]


def wrap_states(states: np.ndarray) -> np.ndarray:
    """
    Copy of a state array with the angle columns wrapped to (−π, π] (swing-up runs).

    Parameters
    ----------
    states : array_like
        State array, one row per step, columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]``; a 1-D array is
        one step.

    Returns
    -------
    numpy.ndarray
        A new float array of shape ``(steps, 2(N + 1))``: θ1..θN wrapped to (−π, π] rad, the
        other columns as given.
    """
    out = np.array(np.atleast_2d(states), dtype=float)
    n = n_links_of(out.shape[1])
    out[:, 1:n + 1] = wrap_angle(out[:, 1:n + 1])
    return out


def time_to_upright(t: np.ndarray, states: np.ndarray, angle: float = 0.05) -> float | None:
    """
    Time from the first step of the first step with every wrapped ``|θi| < angle``.

    Parameters
    ----------
    t : array_like
        Simulated time in s, one entry per step.
    states : array_like
        State array, one row per entry of ``t``, columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]``; the
        angles are wrapped to (−π, π] here.
    angle : float, optional
        Bound in rad on every wrapped ``|θi|`` (``final_angle``, 0.05 rad); a step with a NaN
        angle does not count as upright.

    Returns
    -------
    float or None
        ``t`` of that step minus ``t[0]``, in s; ``None`` when no step is upright (or there
        are no steps).
    """
    t = np.asarray(t, dtype=float)
    theta = np.abs(wrap_angle(angles(states))) if t.size else np.zeros((0, 1))
    up = np.flatnonzero((theta < angle).all(axis=1))
    return float(t[up[0]] - t[0]) if up.size else None


def fall_step(theta: np.ndarray, fall_angle: float) -> int | None:
    """
    Index of the first step at which some ``|θi| >= fall_angle``, else ``None``.

    Parameters
    ----------
    theta : array_like
        Link angles in rad, shape ``(steps, N)`` (a 1-D array is one step); NaN samples are
        ignored.
    fall_angle : float
        Fall angle in rad (:attr:`Thresholds.fall_angle`, π/2 by default; ``inf`` never falls).

    Returns
    -------
    int or None
        Row index of the first step with some ``|θi| >= fall_angle``; ``None`` if there is
        none or ``theta`` is empty.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if theta.size == 0:
        return None
    over = np.nanmax(np.abs(theta), axis=1, initial=0.0) >= fall_angle
    return int(np.argmax(over)) if over.any() else None


def stabilised(t: np.ndarray, theta: np.ndarray, x: np.ndarray, setpoint: np.ndarray | float,
               thresholds: Thresholds = Thresholds(), fell: bool = False) -> tuple[bool, str]:
    """
    Whether the run ended balanced, and a one-line reason.

    The run is stabilised when it did not fall, covers at least ``final_window`` s and, over
    the steps with ``t >= t[-1] − final_window``, every ``|θi| < final_angle`` and
    ``|x − setpoint| < final_position`` with every sample finite (2 s, 0.05 rad, 0.1 m by
    default).

    Parameters
    ----------
    t : array_like
        Simulated time in s, one entry per step.
    theta : array_like
        Link angles in rad, shape ``(steps, N)``.
    x : array_like
        Cart position in m, one entry per step.
    setpoint : array_like or float
        Cart position setpoint in m, one value or one per step.
    thresholds : Thresholds, optional
        Its ``final_window``, ``final_angle`` and ``final_position`` are used.
    fell : bool, optional
        Whether the run fell (:func:`fall_step` or a plant failure); then it is not
        stabilised.

    Returns
    -------
    ok : bool
        True when the run is stabilised.
    reason : str
        One line: that it fell, that the run is shorter than the final window, that the
        window holds non-finite states, which bound was reached, or (when ``ok``) the peak
        ``|θ|`` in rad and ``|x − setpoint|`` in m over the window.
    """
    t = np.asarray(t, dtype=float)
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    err = np.asarray(x, dtype=float) - np.broadcast_to(np.asarray(setpoint, float), t.shape)
    if fell:
        return False, "the pendulum fell"
    if t.size == 0 or t[-1] - t[0] < thresholds.final_window - 1e-9:
        span = 0.0 if t.size == 0 else t[-1] - t[0]
        return False, (f"run covers {span:.3g} s, shorter than the {thresholds.final_window:g} "
                       "s final window")
    last = t >= t[-1] - thresholds.final_window
    peak_theta = float(np.max(np.abs(theta[last])))
    peak_err = float(np.max(np.abs(err[last])))
    if not np.isfinite(peak_theta) or not np.isfinite(peak_err):
        return False, "final window contains non-finite states"
    if peak_theta >= thresholds.final_angle:
        return False, (f"final {thresholds.final_window:g} s: max |θ| {peak_theta:.3g} rad "
                       f">= {thresholds.final_angle:g}")
    if peak_err >= thresholds.final_position:
        return False, (f"final {thresholds.final_window:g} s: max |x − setpoint| "
                       f"{peak_err:.3g} m >= {thresholds.final_position:g}")
    return True, (f"final {thresholds.final_window:g} s: max |θ| {peak_theta:.3g} rad, "
                  f"max |x − setpoint| {peak_err:.3g} m")


def settling_time(t: np.ndarray, theta: np.ndarray, tol: float = 0.02) -> float | None:
    """
    Time from the first step of the last step with some ``|θi| > tol`` (see module doc).

    Parameters
    ----------
    t : array_like
        Simulated time in s, one entry per step.
    theta : array_like
        Link angles in rad, shape ``(steps, N)``; a NaN angle counts as ``> tol``.
    tol : float, optional
        Settling bound in rad (``settle_angle``, 0.02 rad).

    Returns
    -------
    float or None
        ``t`` of that step minus ``t[0]``, in s; 0.0 when no step exceeds ``tol``; ``None``
        (not settled) when the final step still does, or there are no steps.
    """
    t = np.asarray(t, dtype=float)
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if t.size == 0:
        return None
    bad = ~(np.abs(theta) <= tol).all(axis=1)  # NaN counts as a violation
    if not bad.any():
        return 0.0
    last = int(np.flatnonzero(bad)[-1])
    if last == t.size - 1:
        return None
    return float(t[last] - t[0])


def peak_abs(values: np.ndarray) -> float | None:
    """
    Largest finite ``|value|``, ``None`` when there is none.

    Parameters
    ----------
    values : array_like
        Samples of any shape (angles in rad, forces in N, …); NaN and ±inf are skipped.

    Returns
    -------
    float or None
        The maximum of the finite absolute values, in the unit of ``values``; ``None`` when
        no value is finite.
    """
    a = np.abs(np.asarray(values, dtype=float))
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def rms_error(estimate: np.ndarray, true: np.ndarray) -> np.ndarray:
    """
    Per-state RMS of ``estimate − true`` over the rows where both are finite.

    Angle errors are wrapped to (−π, π]; a state with no such row gives NaN.  Rows are
    counted per state: a row where only some states are finite still counts for those.

    Parameters
    ----------
    estimate : array_like
        Estimated states, shape ``(steps, 2(N + 1))``, columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]``.
    true : array_like
        True states joined to the estimate (by stamp), the same shape.

    Returns
    -------
    numpy.ndarray
        ``sqrt(mean((x̂ − x)²))`` per state, shape ``(2(N + 1),)``, in the state's unit (m,
        rad, m/s, rad/s); NaN for a state without a finite row.

    Raises
    ------
    ValueError
        If the shapes differ or the state dimension is not 2(N + 1).
    """
    est = np.atleast_2d(np.asarray(estimate, dtype=float))
    tru = np.atleast_2d(np.asarray(true, dtype=float))
    if est.shape != tru.shape:
        raise ValueError(f"estimate shape {est.shape} != true state shape {tru.shape}")
    err = est - tru
    n = n_links_of(err.shape[1])
    err[:, 1:n + 1] = wrap_angle(err[:, 1:n + 1])
    ok = np.isfinite(err)
    count = ok.sum(axis=0)
    sq = np.where(ok, err, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(sq.sum(axis=0) / np.maximum(count, 1)), np.nan)


def real_time_factor(sim_t: np.ndarray, wall_t: np.ndarray) -> float | None:
    """
    Return simulated s per wall s between the first and last step (``None`` if < 2).

    Parameters
    ----------
    sim_t : array_like
        Simulated time in s, one entry per step.
    wall_t : array_like
        Wall-clock time in s of the same steps; steps where either time is non-finite are
        dropped.

    Returns
    -------
    float or None
        ``(sim_t[-1] − sim_t[0]) / (wall_t[-1] − wall_t[0])`` over the kept steps; ``None``
        when fewer than 2 remain or the wall time does not advance.
    """
    sim_t = np.asarray(sim_t, dtype=float)
    wall_t = np.asarray(wall_t, dtype=float)
    ok = np.isfinite(sim_t) & np.isfinite(wall_t)
    sim_t, wall_t = sim_t[ok], wall_t[ok]
    if sim_t.size < 2 or wall_t[-1] <= wall_t[0]:
        return None
    return float((sim_t[-1] - sim_t[0]) / (wall_t[-1] - wall_t[0]))


def json_ready(value: Any) -> Any:
    """
    JSON-friendly: NaN/inf → None, numpy scalars → Python numbers.

    Parameters
    ----------
    value : Any
        A value, dict, list or tuple (nested to any depth).

    Returns
    -------
    Any
        Dicts with their values converted (keys kept), lists and tuples as lists; a float or
        numpy float as a float, NaN and ±inf as ``None``; a numpy integer as an int, a numpy
        bool as a bool; anything else as it is.
    """
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def summarize(t: np.ndarray, true: np.ndarray, estimate: np.ndarray, force: np.ndarray,
              setpoint: np.ndarray | float = 0.0, latency_ms: np.ndarray | None = None,
              wall_t: np.ndarray | None = None, state_names: Sequence[str] | None = None,
              thresholds: Thresholds = Thresholds(), plant_failure: str = "") -> dict:
    """
    All metrics of a run as a JSON-ready dict (see the module docstring).

    Parameters
    ----------
    t : array_like
        Simulated time in s from the first recorded step, one entry per control step.
    true : array_like
        True states, one row per entry of ``t``, columns ``[x, θ1..θN, ẋ, θ̇1..θ̇N]`` (angles
        wrapped by the caller in swing-up runs, :func:`wrap_states`).
    estimate : array_like
        Estimated states joined to ``true`` by stamp, reshaped to its shape; NaN where
        missing.
    force : array_like
        Applied cart force in N per step.
    setpoint : array_like or float, optional
        Cart position setpoint in m, one value or one per step.
    latency_ms : array_like or None, optional
        Per-step latencies in ms; None: no latency percentiles.
    wall_t : array_like or None, optional
        Wall-clock time in s of each step; None: no real-time factor.
    state_names : sequence of str or None, optional
        Names of the states, keys of ``rms_estimation_error``; None: ``x0``, ``x1``, ….
    thresholds : Thresholds, optional
        Tolerances of the verdicts (``fall_angle`` ``inf`` in swing-up runs).
    plant_failure : str, optional
        Failure the plant reported in its diagnostics (fall, track limit, non-finite state);
        non-empty counts as a fall.

    Returns
    -------
    dict
        JSON-ready (:func:`json_ready`): ``stabilised`` (bool), ``stabilised_reason`` (str),
        ``fell`` (bool), ``steps`` (int), ``sim_duration_s``, ``settling_time_s``,
        ``peak_abs_theta_rad``, ``peak_abs_force_N``, ``rms_estimation_error`` (state name →
        RMS), ``latency_ms`` (``{"p50", "p99"}``), ``real_time_factor`` and ``thresholds``
        (the fields of ``thresholds``); a metric that cannot be computed is ``None``.

    Raises
    ------
    ValueError
        If ``true`` does not have one row per step, its dimension is not 2(N + 1), or
        ``estimate`` does not have as many values.
    """
    t = np.asarray(t, dtype=float)
    true = np.atleast_2d(np.asarray(true, dtype=float))
    if true.shape[0] != t.size:
        raise ValueError(f"true state has {true.shape[0]} rows for {t.size} steps")
    n_x = true.shape[1]
    names = list(state_names) if state_names is not None else [f"x{i}" for i in range(n_x)]
    theta = angles(true) if t.size else np.zeros((0, n_links_of(n_x)))
    first_fall = fall_step(theta, thresholds.fall_angle)
    fell = bool(plant_failure) or first_fall is not None
    ok, reason = stabilised(t, theta, true[:, 0], setpoint, thresholds, fell)
    if first_fall is not None:
        reason = (f"the pendulum fell: |θ| reached {thresholds.fall_angle:.3g} rad "
                  f"at t = {t[first_fall] - t[0]:.3f} s")
    elif plant_failure:
        reason = f"the plant reported a failure: {plant_failure}"
    rms = rms_error(np.asarray(estimate, dtype=float).reshape(true.shape), true)
    p50, p99 = (percentiles(latency_ms) if latency_ms is not None else [None, None])
    return json_ready({
        "stabilised": ok,
        "stabilised_reason": reason,
        "fell": fell,
        "steps": int(t.size),
        "sim_duration_s": float(t[-1] - t[0]) if t.size else 0.0,
        "settling_time_s": settling_time(t, theta, thresholds.settle_angle),
        "peak_abs_theta_rad": peak_abs(theta),
        "peak_abs_force_N": peak_abs(force),
        "rms_estimation_error": dict(zip(names, rms.tolist())),
        "latency_ms": {"p50": p50, "p99": p99},
        "real_time_factor": None if wall_t is None else real_time_factor(t, wall_t),
        "thresholds": asdict(thresholds),
    })
