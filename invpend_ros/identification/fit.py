"""The prediction-error fit: least squares on the innovations, Newey–West covariance.

The unknowns are the scaled physical deviations p = (θ − θ_belief)/s
(:mod:`~invpend_ros.identification.unknowns`) and the predictor's prior state x̂⁻_0
(:mod:`~invpend_ros.identification.predictor`).  The predictor's gain is the steady-state
Kalman gain K(θ, q) of the set's upright ZOH model (DARE; process noise q·Vd, measurement
noise Vn, the shapes of the belief's estimator).  The noise level q is chosen in a step of
its own (:func:`fit`): θ first with the estimator's own level (q = 1: its gain, robust),
then q minimising the one-step prediction error at that θ (the optimal predictor of the
noise the data hold, so that the innovations are white when the structure is right), then θ
again with that q fixed.  Fitting θ and q together is worse: a predictor of too low a gain
lets θ absorb the slow drift the process noise leaves (measured: 75 % coverage of the 95 %
intervals instead of 95 %).
:func:`scipy.optimize.least_squares` (trust-region reflective, bounds) minimises the weighted
innovations; its Jacobian is a central difference over all the unknowns, evaluated as one
batch of 2P + 1 predictor runs.  The covariance of the estimate is the Newey–West sandwich
(:func:`covariance`), not the Gauss–Newton σ̂² (JᵀJ)⁻¹ (Ljung 1999 eq 9.18), which holds
for the optimal predictor only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares

from invpend_ros.analysis.sampled_loop import filter_gain
from invpend_ros.identification.unknowns import apply, model_of, Slot
from invpend_ros.identification.predictor import Batch, predict
from invpend_ros.identification.recording import Recording
from invpend_ros.physics.model import CartPendulum

#: Central-difference step in the scaled unknowns.
STEP = 1e-5
VERBOSE = 0
#: Range of log10 q: the process-noise level relative to the belief's estimator Vd.
LOG_Q_RANGE = (-8.0, 2.0)


@dataclass
class Problem:
    """One identification problem: data, belief, slots and the predictor's starting point.

    Parameters
    ----------
    rec : Recording
        The data.
    model : CartPendulum
        The believed model.
    values : Mapping[str, Any]
        Belief values of every parameter
        (:func:`~invpend_ros.identification.unknowns.belief_values`).
    slots : Sequence[Slot]
        The slots to identify.
    state_index : numpy.ndarray
        State index of each measured channel.
    weights : numpy.ndarray
        Residual weight per channel (1/σ).
    Vd : numpy.ndarray
        Shape of the process-noise intensity (the belief's estimator ``Vd``), n_x × n_x.
    Vn : numpy.ndarray
        Measurement-noise covariance (the belief's estimator ``Vn``), m × m.
    x0 : numpy.ndarray
        Starting prior state, n_x.
    log_q : float
        log10 of the process-noise level q (relative to ``Vd``) of the predictor's gain.
    evaluations : int
        Predictor runs so far (counted).
    iterations : int
        Jacobians evaluated so far (counted).
    """

    rec: Recording
    model: CartPendulum
    values: Mapping[str, Any]
    slots: Sequence[Slot]
    state_index: np.ndarray
    weights: np.ndarray
    Vd: np.ndarray
    Vn: np.ndarray
    x0: np.ndarray
    log_q: float = 0.0
    evaluations: int = 0
    iterations: int = 0
    _gains: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _noise: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def n_phys(self) -> int:
        """Return the number of physical unknowns."""
        return len(self.slots)

    @property
    def n_unknowns(self) -> int:
        """Return the number of unknowns P (physical, then x̂⁻_0)."""
        return self.n_phys + self.x0.size

    def theta(self, p: np.ndarray) -> np.ndarray:
        """Return the physical values θ of the scaled unknowns p.

        Parameters
        ----------
        p : numpy.ndarray
            Unknowns, shape ``(..., P)``.

        Returns
        -------
        numpy.ndarray
            θ per slot, shape ``(..., n_phys)``.
        """
        b = np.array([s.belief for s in self.slots])
        s = np.array([s.scale for s in self.slots])
        return b + np.asarray(p)[..., :self.n_phys] * s

    def gain(self, model: CartPendulum, log_q: float) -> np.ndarray:
        """Return the steady-state Kalman gain K(θ, q) of one set, n_x × m (cached).

        K depends on θ only through the upright A (not on g_a, which scales B only), and the
        discrete process noise is linear in q: one matrix exponential per A (Van Loan's, which
        also gives A_d), one Riccati equation per (A, q).

        Parameters
        ----------
        model : CartPendulum
            The set's model.
        log_q : float
            log10 q, clipped to :data:`LOG_Q_RANGE` (the Riccati equation stays solvable, and
            a level below the range, which the data cannot tell from it, ends the search).

        Returns
        -------
        numpy.ndarray
            L = P⁻Cᵀ(CP⁻Cᵀ + Vn)⁻¹ of the upright ZOH model.
        """
        A, _ = model.linearize()
        level = 10.0 ** float(np.clip(log_q, LOG_Q_RANGE[0], LOG_Q_RANGE[1]))
        key = (A.tobytes(), level)
        if key in self._gains:
            return self._gains[key]
        if len(self._gains) > 512:
            self._gains.clear()
        if key[0] not in self._noise:
            n = A.shape[0]
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n], M[:n, n:], M[n:, n:] = -A, self.Vd, A.T
            E = expm(M * self.rec.period)
            Qd = E[n:, n:].T @ E[:n, n:]      # discrete_process_noise, Ad = E[n:, n:]ᵀ
            self._noise[key[0]] = (E[n:, n:].T, 0.5 * (Qd + Qd.T))
        Ad, Qd = self._noise[key[0]]
        C = np.zeros((len(self.state_index), A.shape[0]))
        C[np.arange(len(self.state_index)), self.state_index] = 1.0
        try:
            K = filter_gain(Ad, C, Qd * level, self.Vn)
        except (np.linalg.LinAlgError, ValueError):
            K = np.full((A.shape[0], len(self.state_index)), np.nan)
        self._gains[key] = K
        return K

    def batch(self, P: np.ndarray, log_q: np.ndarray | None = None) -> Batch:
        """Build the predictor batch of the unknowns P (one row per set).

        Parameters
        ----------
        P : numpy.ndarray
            Unknowns, shape ``(S, P)``.
        log_q : numpy.ndarray or None, optional
            log10 q per row; None: :attr:`log_q` for all.

        Returns
        -------
        Batch
            Models, gains, delays, K and x̂⁻_0 of the S sets.
        """
        models, gains, delays, K = [], [], [], []
        levels = np.full(len(P), self.log_q) if log_q is None else log_q
        for th, lq in zip(self.theta(P), levels):
            v = apply(self.values, self.slots, th)
            models.append(model_of(self.model, v))
            gains.append(v["actuator_gain"])
            delays.append(v["actuation_delay"])
            K.append(self.gain(models[-1], lq))
        x0 = self.x0 + P[:, self.n_phys:] * 1e-2
        return Batch(models, np.array(gains), np.array(delays), np.array(K), x0)

    def residuals(self, P: np.ndarray, keep: bool = False,
                  log_q: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        """Return the weighted innovations of each row of P (and the priors when ``keep``).

        Parameters
        ----------
        P : numpy.ndarray
            Unknowns, shape ``(S, P)``.
        keep : bool, optional
            Also return the prior states.
        log_q : numpy.ndarray or None, optional
            log10 q per row (None: :attr:`log_q`).

        Returns
        -------
        residuals : numpy.ndarray
            Shape ``(S, N)``.
        priors : numpy.ndarray or None
            Prior states, shape ``(K, S, n_x)``, when ``keep``.
        """
        self.evaluations += len(P)
        return predict(self.rec, self.state_index, self.batch(P, log_q), self.weights, keep)

    def jacobian(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the residuals at p and their central-difference Jacobian (one batch).

        Parameters
        ----------
        p : numpy.ndarray
            Unknowns, shape ``(P,)``.

        Returns
        -------
        r : numpy.ndarray
            Residuals at p, shape ``(N,)``.
        J : numpy.ndarray
            ∂r/∂p, shape ``(N, P)``.
        """
        n = len(p)
        E = np.eye(n) * STEP
        R, _ = self.residuals(np.vstack([p[None, :], p + E, p - E]))
        return R[0], ((R[1:n + 1] - R[n + 1:]) / (2 * STEP)).T


@dataclass(frozen=True)
class Fit:
    """Result of :func:`fit`.

    Parameters
    ----------
    p : numpy.ndarray
        Scaled unknowns at the minimum.
    theta : numpy.ndarray
        Physical estimates per slot.
    std : numpy.ndarray
        Standard errors per slot.
    residuals : numpy.ndarray
        Weighted innovations at the minimum, shape ``(K_valid, m)``.
    jacobian : numpy.ndarray
        ∂r/∂p at the minimum.
    sigma2 : float
        Residual variance SSR/(N − P).
    iterations : int
        Jacobian evaluations of the optimiser.
    evaluations : int
        Predictor runs (parameter sets) in all.
    """

    p: np.ndarray
    theta: np.ndarray
    std: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray
    sigma2: float
    iterations: int
    evaluations: int


def fit(problem: Problem, max_iterations: int = 40) -> Fit:
    """Fit θ, choose the noise level q, fit θ again; Newey–West standard errors.

    Parameters
    ----------
    problem : Problem
        The data, belief and slots; its :attr:`~Problem.log_q` is set to the chosen level.
    max_iterations : int, optional
        Limit on the optimiser's residual evaluations per fit.

    Returns
    -------
    Fit
        Estimates, standard errors, residuals and the Jacobian at the minimum.
    """
    problem.log_q = 0.0
    p = _least_squares(problem, np.zeros(problem.n_unknowns), max_iterations)
    grid = np.arange(LOG_Q_RANGE[0], LOG_Q_RANGE[1] + 1e-9, 0.5)
    R, _ = problem.residuals(np.repeat(p[None, :], len(grid), axis=0), log_q=grid)
    cost = np.where(np.all(np.isfinite(R), axis=1), np.sum(R ** 2, axis=1), np.inf)
    problem.log_q = float(grid[int(np.argmin(cost))])
    p = _least_squares(problem, p, max_iterations)
    r, J = problem.jacobian(p)
    n = problem.n_unknowns
    sigma2 = float(r @ r) / max(r.size - n, 1)
    m = len(problem.weights)
    scale = np.array([s.scale for s in problem.slots])
    cov = covariance(r.reshape(-1, m), J.reshape(-1, m, n))
    std = np.sqrt(np.clip(np.diag(cov)[:problem.n_phys], 0.0, None)) * scale
    return Fit(p, problem.theta(p), std, r.reshape(-1, m), J, sigma2, problem.iterations,
               problem.evaluations)


def covariance(r: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Return the Newey–West covariance of the unknowns (Bartlett kernel, plug-in bandwidth).

    The predictor's gain is that of the chosen noise level, not the true one, so the
    innovations are not quite white (lags 1–3: about −0.05); σ̂²(JᵀJ)⁻¹ then overstates the
    variance (40 seeds: 100 % coverage, spread of the z 0.83).  The sandwich
    (JᵀJ)⁻¹ Ω (JᵀJ)⁻¹ with Ω = Σ_|τ|≤L (1 − |τ|/(L + 1)) Σ_k s_k s_{k+τ}ᵀ, s_k = J_kᵀ r_k the
    score of sample k, is Ljung's (1999 eq 9.39) for a predictor that is not the optimal one;
    L = ⌊4 (N/100)^{2/9}⌋ (Newey & West 1994), N/(N − P) for the degrees of freedom.

    Parameters
    ----------
    r : numpy.ndarray
        Weighted innovations, shape ``(N, m)``.
    J : numpy.ndarray
        Their Jacobian, shape ``(N, m, P)``.

    Returns
    -------
    numpy.ndarray
        Covariance of the unknowns, P × P.
    """
    N, _, P = J.shape
    A = np.linalg.pinv(J.reshape(-1, P).T @ J.reshape(-1, P))
    s = np.einsum("kcp,kc->kp", J, r)
    omega = s.T @ s
    lags = int(4.0 * (N / 100.0) ** (2.0 / 9.0))
    for t in range(1, min(lags, N - 1) + 1):
        G = s[:-t].T @ s[t:]
        omega += (1.0 - t / (lags + 1.0)) * (G + G.T)
    return A @ omega @ A * (N / max(N - P, 1))


def _least_squares(problem: Problem, p0: np.ndarray, max_iterations: int) -> np.ndarray:
    """Run Levenberg–Marquardt from p0 with the batched central-difference Jacobian."""
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def jac_at(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = p.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = problem.jacobian(p)
            problem.iterations += 1
        return cache[key]

    def fun(p: np.ndarray) -> np.ndarray:
        key = p.tobytes()
        if key in cache:
            return cache[key][0]
        r = problem.residuals(p[None, :])[0][0]
        return np.where(np.isfinite(r), r, 1e6)   # a diverged trial: a large residual

    res = least_squares(fun, p0, jac=lambda p: jac_at(p)[1], method="lm", x_scale=1.0,
                        ftol=1e-6, xtol=1e-6, gtol=1e-8, max_nfev=max_iterations,
                        verbose=VERBOSE)
    return res.x


def starting_point(rec: Recording, state_index: np.ndarray, n_x: int) -> np.ndarray:
    """Return x̂⁻_0: the first finite measurement on its channels, zero elsewhere.

    Parameters
    ----------
    rec : Recording
        The data.
    state_index : numpy.ndarray
        State index of each channel.
    n_x : int
        State dimension.

    Returns
    -------
    numpy.ndarray
        The starting prior state.
    """
    x0 = np.zeros(n_x)
    y0 = rec.y[np.all(np.isfinite(rec.y), axis=1)]
    if len(y0):
        x0[state_index] = y0[0]
    return x0


def names_of(slots: Sequence[Slot]) -> list[str]:
    """Return the slots' labels.

    Parameters
    ----------
    slots : Sequence[Slot]
        Slots.

    Returns
    -------
    list of str
        ``name`` or ``name[i]`` each.
    """
    return [s.label for s in slots]
