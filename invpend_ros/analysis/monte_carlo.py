"""Batch Monte-Carlo simulation of the closed loop: S true plants, one nominal belief.

Reproduces, sample by sample, the loop the ``plant``, ``estimator`` and ``controller`` nodes
run in lockstep, vectorised over the samples with numpy:

* sample 0: y₀ = C x₀ + v₀; the filter starts from the prior with the measured channels
  from y₀; u₀ = controller(x̂₀);
* period k: the plant applies g_a·sat(u) with the delay resolved on the physics grid
  (:mod:`invpend_ros.plant.actuation`), ``substeps`` RK4 steps each followed by an Euler–Maruyama
  increment N(0, Vd h); then the failure check (a failed sample freezes), y_{k+1}; the filter
  predicts with the forces it heard that are in effect over period k for the delay the
  belief knows (``actuation_delay`` of ``/**`` plus the time mode's own,
  :func:`invpend_ros.design.delay.DelayedModel.forces_in_effect`; it knows no actuator gain) and
  updates; the controller computes u_{k+1} from x̂ and the past forces
  (:func:`invpend_ros.laws.feedback.step_batch`), its gain designed on the delay-augmented model.

Each sample draws from ``default_rng(seed)`` in the plant's order (y₀, then per period the
physics steps' n-vectors and the next sample's m-vector), so a sample equals the single plant
run with that seed to rounding.  The filter is the nominal linear KF: its gain sequence does
not depend on the data and is computed once, with the belief (:func:`belief`, built from
parameter values by :func:`invpend_ros.assembly.designed_loop.build_belief`, as the nodes
build theirs; the truths: :func:`truth_from_params`).  The verdict is the harness's:
:func:`invpend_ros.analysis.run_metrics.fall_step` and
:func:`~invpend_ros.analysis.run_metrics.stabilised` on the states at t = kT, k = 0..duration/T
(docs/robustness-campaign.md, "What the batch simulation reproduces").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from invpend_ros.analysis import run_metrics as summary
from invpend_ros.design.delay import DelayedModel
from invpend_ros.design.lqr import Design
from invpend_ros.estimation.filters import KalmanEstimator
from invpend_ros.laws.feedback import step_batch
from invpend_ros.laws.law import Law
from invpend_ros.params.settings import (ControllerSettings, model_from_params, plant_from_params,
                                         PlantSettings, Timing, timing_from_params)
from invpend_ros.physics.integrate import rk4_step_floats
from invpend_ros.physics.kernel import accelerations_from, Coefficients
from invpend_ros.physics.model import CartPendulum
from invpend_ros.plant.actuation import (Actuator, actuator_from_params, command_index,
                                         delay_steps, Disturbance)
from invpend_ros.plant.simulation import noise_factor


# ------------------------------------------------------------------ belief and truths
@dataclass(frozen=True)
class Belief:
    """The nominal estimator and controller every sample runs, built as the nodes build them.

    Parameters
    ----------
    timing : Timing
        The controller's control period and time mode.
    design : Design
        The controller's gains (:func:`invpend_ros.design.lqr.design_controller`).
    settings : ControllerSettings
        The controller's settings (setpoint, force limit, integral mode).
    Ad : numpy.ndarray
        The filter's sampled state matrix Φ = e^{AT}, n × n.
    Bd : numpy.ndarray
        The filter's sampled input vector Γ0, length n.
    C : numpy.ndarray
        Measurement matrix of the measured channels (seed 002 eq 16), m × n.
    gains : numpy.ndarray
        Kalman gain of the update at sample k + 1, for k = 0..steps−1, (steps, n, m).
    prior : numpy.ndarray
        The filter's initial estimate (``initial_estimate``, zeros when unset), length n.
    design_delay : float
        The delay the loop knows, s (``actuation_delay`` of ``/**`` + the time mode's own).
    mode_delay : float
        The time mode's own delay, s, applied to every truth.
    delayed : DelayedModel
        The filter's sampled model with the known delay (x⁺ = Φ x + Γ0 u[k−d] + Γ1 u[k−d−1]).
    law : callable or None, optional
        A factory of a fresh per-sample law (``law().step(x̂) -> u``: the MPC of
        :mod:`invpend_ros.laws.mpc`), stepped sample by sample; None: the saturated LQR/LQI
        of ``design``, vectorised.
    """

    timing: Timing
    design: Design
    settings: ControllerSettings
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    gains: np.ndarray          # (steps, n, m): the Kalman gain of the update at sample k + 1
    prior: np.ndarray
    design_delay: float
    mode_delay: float          # the time mode's own delay, applied to every truth
    delayed: DelayedModel      # the filter's sampled model with the known delay
    law: Callable[[], Law] | None = None   # per-sample law (MPC); None: step_batch

    @property
    def measured(self) -> np.ndarray:
        """State index of each measured channel."""
        return np.argmax(self.C, axis=1)


def _kalman_gains(kf: KalmanEstimator, steps: int) -> np.ndarray:
    """Gain K_k = P⁻Cᵀ(CP⁻Cᵀ + Vn)⁻¹ of each update (P does not depend on the data)."""
    m = kf.C.shape[0]
    kf.reset(np.zeros(m))
    out = np.empty((steps, kf.model.n_x, m))
    for k in range(steps):
        kf.predict(0.0)
        PHT = kf.P @ kf.C.T
        out[k] = PHT @ np.linalg.inv(kf.C @ PHT + kf.Vn)
        kf.update(np.zeros(m))
    return out


def belief(timing: Timing, design: Design, settings: ControllerSettings, kf: KalmanEstimator,
           prior: np.ndarray | None, mode_delay: float, steps: int,
           law: Callable[[], Law] | None = None) -> Belief:
    """Return the belief of a designed controller and its Kalman filter (gains for ``steps``).

    Parameters
    ----------
    timing : Timing
        The controller's control period and time mode.
    design : Design
        The controller's gains, designed for ``kf.delayed.delay`` (the delay the loop knows).
    settings : ControllerSettings
        The controller's settings (setpoint, force limit, integral mode).
    kf : KalmanEstimator
        The linear Kalman filter of seed 002 §5.2 on the delay-aware ZOH model.
    prior : numpy.ndarray or None
        The filter's initial estimate (None: zeros).
    mode_delay : float
        The time mode's own delay, s (:func:`invpend_ros.design.delay.mode_delay`).
    steps : int
        Number of control periods to simulate (one Kalman gain per period).
    law : callable or None, optional
        A per-sample law factory (:attr:`Belief.law`); None: the LQR/LQI of ``design``.

    Returns
    -------
    Belief
        The nominal belief every sample runs.
    """
    return Belief(timing, design, settings, kf.Ad, kf.Bd, kf.C, _kalman_gains(kf, steps),
                  np.zeros(kf.model.n_x) if prior is None else prior, kf.delayed.delay,
                  mode_delay, kf.delayed, law)


@dataclass(frozen=True)
class Truth:
    """One sample's plant: physical model, settings, actuator and noise factors.

    Parameters
    ----------
    model : CartPendulum
        The sample's physical model.
    settings : PlantSettings
        Initial state, true noise, seed, limits and fall detection.
    actuator : Actuator
        Actuator gain g_a and delay d (eq A1 of :mod:`invpend_ros.plant.actuation`).
    Sd : numpy.ndarray or None
        Factor of Vd (Sd Sdᵀ = Vd, :func:`invpend_ros.plant.simulation.noise_factor`); None when
        Vd = 0.
    Sn : numpy.ndarray or None
        Factor of Vn; None when Vn = 0.
    timing : Timing
        The plant's control and physics rates.
    """

    model: CartPendulum
    settings: PlantSettings
    actuator: Actuator
    Sd: np.ndarray | None
    Sn: np.ndarray | None
    timing: Timing


def truth_from_params(plant: Mapping[str, Any], overrides: Mapping[str, Any]) -> Truth:
    """Build the plant that ``plant`` updated by ``overrides`` describes.

    Parameters
    ----------
    plant : Mapping[str, Any]
        The plant's effective parameter values (the nominal truth).
    overrides : Mapping[str, Any]
        The sample's values, e.g. one case of :mod:`invpend_ros.analysis.variation`.

    Returns
    -------
    Truth
        The sample's plant (ConfigError if a value is refused).
    """
    values = {**plant, **overrides}
    model = model_from_params(values)
    s = plant_from_params(model, values)
    return Truth(model, s, actuator_from_params(values), noise_factor(s.Vd), noise_factor(s.Vn),
                 timing_from_params(values))


# ------------------------------------------------------------------ batch simulation
def stack_coefficients(models: Sequence[CartPendulum]) -> Coefficients:
    """Coefficients of S models with the same N as arrays of shape ``(S,)``.

    Parameters
    ----------
    models : Sequence[CartPendulum]
        S models with the same number of links N.

    Returns
    -------
    Coefficients
        Each coefficient of eq 2.7 (seed 000) as an array over the models, for
        :func:`invpend_ros.physics.kernel.accelerations_from` on all S at once.
    """
    cs = [m.coefficients for m in models]
    N = cs[0].n_links
    if any(c.n_links != N for c in cs):
        raise ValueError("stack_coefficients: the models must have the same number of links")
    col = np.array
    pairs = sorted({(i, j) for c in cs for i, j, _ in c.friction})
    F = [{(i, j): f for i, j, f in c.friction} for c in cs]
    return Coefficients(
        N, col([c.total_mass for c in cs]), col([c.gravity for c in cs]),
        [col([c.h[i] for c in cs]) for i in range(N)],
        [col([c.diag[i] for c in cs]) for i in range(N)],
        [[col([c.coupling[i][j] for c in cs]) for j in range(N)] for i in range(N)],
        [(i, j, col([f.get((i, j), 0.0) for f in F])) for i, j in pairs])


class _Draws:
    """Each sample's noise in the plant's order, drawn and scaled a chunk of periods at a time.

    Process increments Sd z √h (one n-vector per physics step), measurement noise Sn z.
    """

    def __init__(self, truths: Sequence[Truth], substeps: int, h: float,
                 chunk: int = 100) -> None:
        self.rngs = [np.random.default_rng(t.settings.seed) for t in truths]
        self.has_d = [t.Sd is not None for t in truths]
        self.has_n = [t.Sn is not None for t in truths]
        n, m = truths[0].settings.C.shape[1], truths[0].settings.C.shape[0]
        self.Sd = _stack([t.Sd for t in truths], (n, n))
        self.Sn = _stack([t.Sn for t in truths], (m, m))
        self.shape, self.chunk, self.root_h = (substeps, n, m), chunk, math.sqrt(h)
        self._dx = self._dy = np.zeros(0)

    def first(self) -> np.ndarray:
        """Draw sample 0's measurement noise, (S, m)."""
        m = self.shape[2]
        z = np.array([r.standard_normal(m) if hn else np.zeros(m)
                      for r, hn in zip(self.rngs, self.has_n)])
        return np.einsum("sij,sj->si", self.Sn, z)

    def period(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Process increments (S, substeps, n) of period k and sample k+1's noise (S, m)."""
        sub, n, m = self.shape
        j = k % self.chunk
        if j == 0:
            S = len(self.rngs)
            w, v = np.zeros((S, self.chunk, sub, n)), np.zeros((S, self.chunk, m))
            for i, (r, hd, hn) in enumerate(zip(self.rngs, self.has_d, self.has_n)):
                z = r.standard_normal((self.chunk, sub * n * hd + m * hn))
                if hd:
                    w[i] = z[:, :sub * n].reshape(self.chunk, sub, n)
                if hn:
                    v[i] = z[:, sub * n * hd:]
            self._dx = np.einsum("sij,scpj->scpi", self.Sd, w) * self.root_h
            self._dy = np.einsum("sij,scj->sci", self.Sn, v)
        return self._dx[:, j], self._dy[:, j]


@dataclass
class Batch:
    """Trajectories of a batch: states (steps+1, S, n), commands (steps, S), failures.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times kT in s, k = 0..steps.
    x : numpy.ndarray
        True states at t, (steps + 1, S, n).
    u : numpy.ndarray
        Commanded forces u_k in N, (steps, S).
    failure : list[str]
        Each sample's failure (``fell``, ``track limit``, ``non-finite state``) or "".
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    failure: list[str]


def _stack(mats: Sequence[np.ndarray | None], shape: tuple[int, int]) -> np.ndarray:
    return np.array([np.zeros(shape) if M is None else M for M in mats])


def simulate(belief: Belief, truths: Sequence[Truth], steps: int,
             disturbance: Disturbance | None = None) -> Batch:
    """Run every truth against the nominal belief for ``steps`` periods (see module doc).

    Parameters
    ----------
    belief : Belief
        The nominal estimator and controller
        (:func:`invpend_ros.assembly.designed_loop.build_belief`).
    truths : Sequence[Truth]
        The S plants, all with the belief's control rate and one physics rate.
    steps : int
        Number of control periods.
    disturbance : Disturbance or None, optional
        A push applied to every sample (:class:`invpend_ros.plant.actuation.Disturbance`).

    Returns
    -------
    Batch
        The S trajectories and failures.
    """
    S, n, tm = len(truths), belief.Ad.shape[0], truths[0].timing
    if any(t.timing != tm for t in truths) or tm.period != belief.timing.period:
        raise ValueError("simulate: every truth needs the belief's control rate and one "
                         "physics rate")
    sub = tm.substeps
    h = tm.period / sub
    coef = stack_coefficients([t.model for t in truths])
    gain = np.array([t.actuator.gain for t in truths])
    D = np.array([delay_steps(t.actuator.delay + belief.mode_delay, h) for t in truths])
    limit = np.array([t.settings.force_limit for t in truths])
    limits = np.array([[t.settings.fall_angle, t.settings.track_limit] for t in truths])
    draws = _Draws(truths, sub, h)
    idx, lanes = belief.measured, np.arange(S)
    x = np.array([t.settings.initial_state for t in truths], dtype=float)
    X, U = np.empty((steps + 1, S, n)), np.empty((steps, S))
    applied = np.zeros((steps, S))
    X[0] = x
    y = x[:, idx] + draws.first()
    xh = np.repeat(belief.prior[None], S, axis=0)
    xh[:, idx] = y
    w, z = np.zeros((S, n)), np.zeros(S)
    past = np.zeros((S, belief.delayed.n_past))   # forces sent, newest first
    failure = [""] * S
    failed = np.zeros(S, dtype=bool)
    qe = None
    laws = None if belief.law is None else [belief.law() for _ in range(S)]
    for k in range(steps):
        if laws is None:
            u, _, w, z = step_batch(belief.design, xh, w, z, belief.settings.setpoint,
                                    belief.settings.force_limit, past)
        else:
            u = np.array([law.step(xh[i]) for i, law in enumerate(laws)])
        U[k] = u
        applied[k] = gain * np.where(limit > 0, np.clip(u, -limit, limit), u)
        dx, dy = draws.period(k)
        xs = [x[:, j].copy() for j in range(n)]
        for i in range(sub):
            s = k * sub + i
            c = command_index(s, D, sub)
            ua = np.where((c >= 0) & ~failed, applied[np.maximum(c, 0), lanes], 0.0)
            if disturbance is not None:
                qe = disturbance.generalized_force(coef.n_links + 1, s * h)
            xs = rk4_step_floats(lambda q, qd, uu: accelerations_from(
                coef, q, qd, uu, np.sin, np.cos, qe), xs, ua, h)
            xs = [a + dx[:, i, j] for j, a in enumerate(xs)]
        x = _check(np.stack(xs, axis=1), x, failed, failure, limits)
        X[k + 1] = x
        y = x[:, idx] + dy
        xh, past = _predict(belief.delayed, xh, u, past)
        xh = xh + (y - xh @ belief.C.T) @ belief.gains[k].T
    stamps = np.arange(steps + 1) * int(round(1e9 * tm.period))
    return Batch(stamps / 1e9, X, U, failure)


def _predict(dm: DelayedModel, xh: np.ndarray, u: np.ndarray,
             past: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time update x̂⁺ = Φ x̂ + Γ0 u[k−d] + Γ1 u[k−d−1] of a batch; the past forces shifted.

    ``u`` (S,) is u[k], ``past`` (S, N) = [u[k−1], …, u[k−N]] (the filter's
    :meth:`~invpend_ros.estimation.filters.KalmanEstimator.predict` on each sample).
    """
    seq = np.concatenate([u[:, None], past, np.zeros((u.size, 1))], axis=1)
    xh = xh @ dm.Phi.T + seq[:, dm.d, None] * dm.Gamma0[:, 0]
    if dm.tau_f > 0.0:
        xh = xh + seq[:, dm.d + 1, None] * dm.Gamma1[:, 0]
    return xh, seq[:, :past.shape[1]]


def _check(x_new: np.ndarray, x_old: np.ndarray, failed: np.ndarray, failure: list[str],
           limits: np.ndarray) -> np.ndarray:
    """Check failures as the plant does after a period; failed (and non-finite) samples freeze.

    ``limits`` is (S, 2): each plant's ``fall_angle`` and ``track_limit`` (0: none).
    """
    n_q = x_new.shape[1] // 2
    finite = np.isfinite(x_new).all(axis=1)
    with np.errstate(invalid="ignore"):
        fall = (limits[:, 0] > 0) & (np.abs(x_new[:, 1:n_q]).max(axis=1) > limits[:, 0])
        track = (limits[:, 1] > 0) & (np.abs(x_new[:, 0]) > limits[:, 1])
    new = ~failed & (~finite | fall | track)
    for i in np.flatnonzero(new):
        failure[i] = ("non-finite state" if not finite[i] else "fell" if fall[i]
                      else "track limit")
    out = np.where((failed | ~finite)[:, None], x_old, x_new)
    failed |= new
    return out


def verdicts(batch: Batch, belief: Belief, truths: Sequence[Truth]) -> list[dict[str, Any]]:
    """Return the harness's ``stabilised`` and ``fell`` for every sample.

    Parameters
    ----------
    batch : Batch
        The trajectories of :func:`simulate`.
    belief : Belief
        The belief they ran (its setpoint).
    truths : Sequence[Truth]
        The plants they ran (each one's ``fall_angle``: π/2 when 0).

    Returns
    -------
    list[dict[str, Any]]
        ``{"stabilised": bool, "fell": bool}`` per sample, as ``harness analyse`` judges.
    """
    out = []
    n_q = batch.x.shape[2] // 2
    for i, t in enumerate(truths):
        fall = t.settings.fall_angle
        th = summary.Thresholds(fall_angle=fall if fall > 0 else math.pi / 2)
        theta = batch.x[:, i, 1:n_q]
        fell = bool(batch.failure[i]) or summary.fall_step(theta, th.fall_angle) is not None
        ok, _ = summary.stabilised(batch.t, theta, batch.x[:, i, 0], belief.settings.setpoint,
                                   th, fell)
        out.append({"stabilised": bool(ok), "fell": fell})
    return out


def simulate_cases(belief: Belief, plant: Mapping[str, Any], cases: Sequence[Mapping[str, Any]],
                   steps: int) -> list[dict[str, Any]]:
    """Verdicts of the samples ``plant`` updated by each case (one task of a campaign).

    Parameters
    ----------
    belief : Belief
        The nominal estimator and controller.
    plant : Mapping[str, Any]
        The plant's effective parameter values.
    cases : Sequence[Mapping[str, Any]]
        Each sample's values over ``plant``
        (:func:`~invpend_ros.analysis.monte_carlo.truth_from_params`).
    steps : int
        Number of control periods.

    Returns
    -------
    list[dict[str, Any]]
        The :func:`verdicts` of the samples, in the order of ``cases``.
    """
    truths = [truth_from_params(plant, c) for c in cases]
    return verdicts(simulate(belief, truths, steps), belief, truths)
