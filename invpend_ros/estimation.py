"""State estimation: discrete Kalman filter, EKF, and the seed's continuous gain (seed 002 §5).

Noise conventions (seed 002 eq 23, ẋ = Ax + Bu + w_d, y = Cx + w_n):

* ``Vd`` is the continuous-time intensity of w_d (state units²/s).  Over a control period T
  it becomes ``Q_d = ∫₀ᵀ e^{Aτ} Vd e^{Aᵀτ} dτ`` (Van Loan), see :func:`discrete_process_noise`.
* ``Vn`` is the covariance of one measurement sample.  The continuous-time measurement
  intensity equivalent to sampling at period T is ``Vn·T``, which is what the seed's
  ``Kf = lqr(A', C', Vd, Vn)'`` (:func:`continuous_gain`) must be given to compare.

:class:`KalmanEstimator` runs the discrete filter on the ZOH model with the known force as
input, through filterpy's ``KalmanFilter``, used as is: at these sizes numpy's per-call
floor dominates, so a hand-written filter saves only ~10 % per step (docs/benchmarks.md);
``bench.core`` measures this wrapper against bare filterpy calls.
:class:`ExtendedKalmanEstimator` wraps filterpy's ``ExtendedKalmanFilter`` with the nonlinear
RK4 prediction.
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from invpend_ros.config import EstimatorSettings
from invpend_ros.design import discretize
from invpend_ros.integrate import zoh_step
from invpend_ros.model import CartPendulum


def discrete_process_noise(A: np.ndarray, Vd: np.ndarray, period: float) -> np.ndarray:
    """Q_d = ∫₀ᵀ e^{Aτ} Vd e^{Aᵀτ} dτ by Van Loan's matrix exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Vd
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * period)
    Ad_T = E[n:, n:]
    Qd = Ad_T.T @ E[:n, n:]
    return 0.5 * (Qd + Qd.T)


def continuous_gain(A: np.ndarray, C: np.ndarray, Vd: np.ndarray,
                    Vn_continuous: np.ndarray) -> np.ndarray:
    """Seed eq 24, Kf = lqr(A', C', Vd, Vn)' — identical to ``control.lqe(A, I, C, Vd, Vn)``."""
    K, _, _ = control.lqr(A.T, C.T, Vd, Vn_continuous)
    return np.asarray(K).T


def steady_state_gain(Ad: np.ndarray, C: np.ndarray, Qd: np.ndarray,
                      Vn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state discrete Kalman gain and prior covariance (``control.dlqe``)."""
    L, P, _ = control.dlqe(Ad, np.eye(Ad.shape[0]), C, Qd, Vn)
    return np.asarray(L), np.asarray(P)


def initial_covariance(C: np.ndarray, Vn: np.ndarray, unmeasured: float) -> np.ndarray:
    """P₀: Vn on the measured channels, ``unmeasured`` on the others."""
    P0 = np.eye(C.shape[1]) * unmeasured
    idx = np.argmax(C, axis=1)
    P0[np.ix_(idx, idx)] = Vn
    return P0


class KalmanEstimator:
    """Discrete Kalman filter x̂⁺ = A_d x̂ + B_d u, Joseph-form update on y = C x + v.

    A thin wrapper of filterpy's ``KalmanFilter``: the matrices are built here with fixed,
    checked shapes (filterpy accepts wrongly shaped ones silently, its issue #179), and the
    estimate is exposed as a 1-D vector.
    """

    def __init__(self, model: CartPendulum, settings: EstimatorSettings, period: float,
                 unmeasured_variance: float = 0.1) -> None:
        """Discretise the upright linearisation at the control period."""
        self.model = model
        self.period = period
        self.unmeasured_variance = unmeasured_variance
        A, B = model.linearize()
        self.A = A
        self.Ad, Bd = discretize(A, B, period)
        self.Bd = Bd[:, 0].copy()
        self.retune(settings)
        self.reset()

    # ---------------------------------------------------------------- set-up
    def _filter(self) -> KalmanFilter:
        kf = KalmanFilter(dim_x=self.model.n_x, dim_z=self.C.shape[0], dim_u=1)
        kf.F, kf.B, kf.H = self.Ad, self.Bd.reshape(-1, 1), self.C
        return kf

    def retune(self, settings: EstimatorSettings) -> None:
        """Swap in new Vd, Vn (the current estimate and covariance are kept)."""
        n, m = self.model.n_x, settings.C.shape[0]
        if settings.C.shape != (m, n) or settings.Vd.shape != (n, n) or \
                settings.Vn.shape != (m, m):
            raise ValueError(f"estimator settings: C {settings.C.shape}, Vd {settings.Vd.shape}"
                             f", Vn {settings.Vn.shape} do not fit a {n}-state model")
        self.settings = settings
        self.C = settings.C
        self.Vn = settings.Vn
        self.Qd = discrete_process_noise(self.A, settings.Vd, self.period)
        self._measured = np.argmax(self.C, axis=1)
        old = getattr(self, "_kf", None)
        kf = self._filter()
        kf.Q, kf.R = self.Qd, self.Vn
        if old is not None:
            kf.x, kf.P = old.x, old.P
        self._kf = kf

    def reset(self, y: np.ndarray | None = None, x0: np.ndarray | None = None) -> None:
        """Start afresh: x̂ = prior ``x0`` (default 0) with the measured channels from y, P = P₀.

        The filter counts as initialised only once a finite measurement was used.
        """
        x = np.zeros(self.model.n_x) if x0 is None else np.array(x0, dtype=float)
        finite = y is not None and bool(np.all(np.isfinite(y)))
        if finite:
            x[self._measured] = y
        self._kf.x = x.reshape(-1, 1)
        self._kf.P = initial_covariance(self.C, self.Vn, self.unmeasured_variance)
        self.initialised = finite
        self.innovation = np.zeros(self.C.shape[0])
        self.nis = 0.0

    @property
    def kalman_filter(self) -> Any:
        """Return the wrapped filterpy filter (its x, P, predict, update), e.g. for a baseline."""
        return self._kf

    @property
    def x(self) -> np.ndarray:
        """Return the current estimate x̂ (1-D view)."""
        return self._kf.x[:, 0]

    @property
    def P(self) -> np.ndarray:
        """Return the current covariance P."""
        return self._kf.P

    # ------------------------------------------------------------------ step
    def predict(self, u: float) -> None:
        """Time update over one control period with the force u held (ZOH)."""
        self._kf.predict(u=np.array([[u]]))

    def update(self, y: np.ndarray) -> bool:
        """Measurement update; a non-finite y is skipped (predict only) and returns False."""
        y = np.asarray(y, dtype=float)
        if not np.all(np.isfinite(y)):
            return False
        self._kf.update(y.reshape(-1, 1))
        self.innovation = self._kf.y[:, 0]
        self.nis = float(self.innovation @ self._kf.SI @ self.innovation)
        return True

    def step(self, y: np.ndarray, u_prev: float) -> np.ndarray:
        """Predict with the force applied since the last sample, then update with y."""
        if not self.initialised:
            self.reset(y)
        else:
            self.predict(u_prev)
            self.update(y)
        return self.x


class _NonlinearEKF(ExtendedKalmanFilter):
    """filterpy EKF whose prediction integrates the nonlinear model (RK4, ZOH)."""

    def __init__(self, model: CartPendulum, period: float, substeps: int, dim_z: int) -> None:
        super().__init__(dim_x=model.n_x, dim_z=dim_z, dim_u=1)
        self.model = model
        self.period = period
        self.substeps = substeps
        self._eps = 1e-6 * np.eye(model.n_x)

    def predict_x(self, u: float = 0) -> None:
        """x⁺ = φ(x, u); F = ∂φ/∂x by central differences, all 2n+1 states in one batch."""
        x = self.x[:, 0]
        batch = np.concatenate([x[None], x + self._eps, x - self._eps])
        out = zoh_step(self.model.dynamics, batch, float(u), self.period, self.substeps)
        n = self.model.n_x
        self.F = ((out[1:n + 1] - out[n + 1:]) / 2e-6).T
        self.x = out[0].reshape(-1, 1)


class ExtendedKalmanEstimator(KalmanEstimator):
    """EKF on the nonlinear model: same interface as :class:`KalmanEstimator`."""

    def __init__(self, model: CartPendulum, settings: EstimatorSettings, period: float,
                 substeps: int = 1, unmeasured_variance: float = 0.1) -> None:
        """Build the filterpy EKF; Q_d comes from the upright linearisation."""
        self.substeps = substeps
        super().__init__(model, settings, period, unmeasured_variance)

    def _filter(self) -> ExtendedKalmanFilter:
        return _NonlinearEKF(self.model, self.period, self.substeps, self.C.shape[0])

    def predict(self, u: float) -> None:
        """Nonlinear time update."""
        self._kf.predict(u=u)

    def update(self, y: np.ndarray) -> bool:
        """Linear measurement update y = C x + v (skipped for non-finite y)."""
        y = np.asarray(y, dtype=float)
        if not np.all(np.isfinite(y)):
            return False
        C = self.C
        self._kf.update(y.reshape(-1, 1), HJacobian=lambda _x: C, Hx=lambda x: C @ x)
        self.innovation = self._kf.y[:, 0]
        self.nis = float(self.innovation @ self._kf.SI @ self.innovation)
        return True


def make_estimator(model: CartPendulum, settings: EstimatorSettings, period: float,
                   substeps: int = 1) -> KalmanEstimator:
    """Build the filter named by ``settings.filter`` (``kf`` or ``ekf``)."""
    if settings.filter == "ekf":
        return ExtendedKalmanEstimator(model, settings, period, substeps)
    return KalmanEstimator(model, settings, period)
