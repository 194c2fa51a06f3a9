"""State estimation: discrete Kalman filter, EKF, and the seed's continuous gain (seed 002 §5).

Noise conventions (seed 002 eq 23, ẋ = Ax + Bu + w_d, y = Cx + w_n):

* ``Vd`` is the continuous-time intensity of w_d (state units²/s).  Over a control period T
  it becomes ``Q_d = ∫₀ᵀ e^{Aτ} Vd e^{Aᵀτ} dτ`` (Van Loan), see
  :func:`~invpend_ros.design.kalman.discrete_process_noise`.
* ``Vn`` is the covariance of one measurement sample.  The continuous-time measurement
  intensity equivalent to sampling at period T is ``Vn·T``, which is what the seed's
  ``Kf = lqr(A', C', Vd, Vn)'`` (:func:`~invpend_ros.design.kalman.continuous_gain`)
  must be given to compare.

:class:`KalmanEstimator` runs the discrete filter on the ZOH model with the known force as
input, through filterpy's ``KalmanFilter``, used as is: at these sizes numpy's per-call
floor dominates, so a hand-written filter saves only ~10 % per step (docs/benchmarks.md);
``bench.core`` measures this wrapper against bare filterpy calls.  With an input delay
(``delay`` > 0 s) the prediction uses the forces in effect over the period,
Γ0 u[k−d] + Γ1 u[k−d−1] (:mod:`invpend_ros.design.delay`), from the forces it was given; the past
forces are known, so the filter still estimates x only and its gain is the undelayed one.
:class:`ExtendedKalmanEstimator` wraps filterpy's ``ExtendedKalmanFilter`` with the nonlinear
RK4 prediction.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from invpend_ros.params.settings import EstimatorSettings
from invpend_ros.design.delay import delayed_zoh
from invpend_ros.design.kalman import discrete_process_noise, initial_covariance
from invpend_ros.physics.integrate import zoh_step
from invpend_ros.physics.model import CartPendulum


class KalmanEstimator:
    """Discrete Kalman filter x̂⁺ = A_d x̂ + B_d u, Joseph-form update on y = C x + v.

    A thin wrapper of filterpy's ``KalmanFilter``: the matrices are built here with fixed,
    checked shapes (filterpy accepts wrongly shaped ones silently, its issue #179), and the
    estimate is exposed as a 1-D vector.

    Parameters
    ----------
    model : CartPendulum
        Plant, linearised at the upright (seed 000 eqs 2.3–2.7).
    settings : EstimatorSettings
        C, Vd and Vn (seed 002 §5, eq 23).
    period : float
        Control period T (s).
    unmeasured_variance : float, optional
        Initial variance of the unmeasured states (:func:`initial_covariance`).
    delay : float, optional
        Input delay (s); the prediction uses the delayed ZOH of Åström & Wittenmark eq 2.12.
    """

    def __init__(self, model: CartPendulum, settings: EstimatorSettings, period: float,
                 unmeasured_variance: float = 0.1, delay: float = 0.0) -> None:
        """Discretise the upright linearisation at the control period, input delay ``delay``."""
        self.model = model
        self.period = period
        self.unmeasured_variance = unmeasured_variance
        A, B = model.linearize()
        self.A = A
        self.delayed = delayed_zoh(A, B, period, delay)
        self.Ad, Bd = self.delayed.Phi, self.delayed.Gamma0
        self.Bd = Bd[:, 0].copy()
        self.u_past = np.zeros(self.delayed.n_past)
        self.retune(settings)
        self.reset()

    # ---------------------------------------------------------------- set-up
    def _filter(self) -> KalmanFilter:
        dim_u = 2 if self.delayed.tau_f > 0.0 else 1
        kf = KalmanFilter(dim_x=self.model.n_x, dim_z=self.C.shape[0], dim_u=dim_u)
        B = self.Bd.reshape(-1, 1)
        kf.F, kf.H = self.Ad, self.C
        kf.B = B if dim_u == 1 else np.hstack([B, self.delayed.Gamma1])
        return kf

    def retune(self, settings: EstimatorSettings) -> None:
        """Swap in new Vd, Vn (the current estimate and covariance are kept).

        Q_d is discretised again over T; the filterpy filter is rebuilt with the new C and
        R = Vn.

        Parameters
        ----------
        settings : EstimatorSettings
            C (m × n_x), Vd (n_x × n_x) and Vn (m × m) of seed 002 eq 23.

        Raises
        ------
        ValueError
            If a matrix's shape does not fit the model.
        """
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

        The filter counts as initialised only once a finite measurement was used.  The past
        forces, the innovation and the NIS are cleared.

        Parameters
        ----------
        y : numpy.ndarray, optional
            Measurement, shape ``(m,)``; ignored unless every entry is finite.
        x0 : numpy.ndarray, optional
            Prior state, shape ``(n_x,)``.
        """
        x = np.zeros(self.model.n_x) if x0 is None else np.array(x0, dtype=float)
        finite = y is not None and bool(np.all(np.isfinite(y)))
        if finite:
            x[self._measured] = y
        self._kf.x = x.reshape(-1, 1)
        self._kf.P = initial_covariance(self.C, self.Vn, self.unmeasured_variance)
        self.initialised = finite
        self.u_past[:] = 0.0
        self.innovation = np.zeros(self.C.shape[0])
        self.nis = 0.0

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
        """Time update over one control period after the force u was sent (ZOH).

        Without delay u is the force of the period; with one, the forces in effect come
        from those sent before (``forces_in_effect``) and u joins them.  x̂⁻ = A_d x̂ + B_d u
        (with delay Φ x̂ + Γ0 u[k−d] + Γ1 u[k−d−1], A&W eq 2.12), P⁻ = A_d P A_dᵀ + Q_d.

        Parameters
        ----------
        u : float
            Force (N) sent at the start of the period.
        """
        if not self.u_past.size:
            self._kf.predict(u=np.array([[u]]))
            return
        u0, u1 = self._send(u)
        self._kf.predict(u=np.array([[u0], [u1]])[:self._kf.dim_u])

    def _send(self, u: float) -> tuple[float, float]:
        """Record the force u just sent; return (u[k−d], u[k−d−1]) in effect until the next."""
        in_effect = self.delayed.forces_in_effect(u, self.u_past)
        self.u_past = np.concatenate([[u], self.u_past[:-1]])
        return in_effect

    def update(self, y: np.ndarray) -> bool:
        """Measurement update; a non-finite y is skipped (predict only) and returns False.

        x̂ = x̂⁻ + L (y − C x̂⁻), L = P⁻Cᵀ(C P⁻ Cᵀ + Vn)⁻¹, Joseph-form P; the innovation
        y − C x̂⁻ and its NIS νᵀ S⁻¹ ν are kept.

        Parameters
        ----------
        y : numpy.ndarray
            Measurement, shape ``(m,)``.

        Returns
        -------
        bool
            Whether y was used.
        """
        y = np.asarray(y, dtype=float)
        if not np.all(np.isfinite(y)):
            return False
        self._kf.update(y.reshape(-1, 1))
        self.innovation = self._kf.y[:, 0]
        self.nis = float(self.innovation @ self._kf.SI @ self.innovation)
        return True

    def step(self, y: np.ndarray, u_prev: float) -> np.ndarray:
        """Predict with the force applied since the last sample, then update with y.

        Before the first finite measurement this initialises (:meth:`reset` with y) instead.

        Parameters
        ----------
        y : numpy.ndarray
            Measurement, shape ``(m,)``.
        u_prev : float
            Force (N) sent after the previous sample.

        Returns
        -------
        numpy.ndarray
            The estimate x̂, shape ``(n_x,)`` (a view: :attr:`x`).
        """
        if not self.initialised:
            self.reset(y)
        else:
            self.predict(u_prev)
            self.update(y)
        return self.x


class _NonlinearEKF(ExtendedKalmanFilter):
    """filterpy EKF whose prediction integrates the nonlinear model (RK4, ZOH)."""

    def __init__(self, model: CartPendulum, period: float, substeps: int, dim_z: int,
                 tau_f: float = 0.0) -> None:
        super().__init__(dim_x=model.n_x, dim_z=dim_z, dim_u=1)
        self.model = model
        self.period = period
        self.substeps = substeps
        self.tau_f = tau_f
        self._eps = 1e-6 * np.eye(model.n_x)

    def predict_x(self, u: float | tuple[float, float] = 0) -> None:
        """x⁺ = φ(x, u); F = ∂φ/∂x by central differences, all 2n+1 states in one batch.

        ``u`` = (u[k−d], u[k−d−1]) with a fractional delay τf: u[k−d−1] holds for the first
        τf of the period, u[k−d] for the rest.
        """
        x = self.x[:, 0]
        batch = np.concatenate([x[None], x + self._eps, x - self._eps])
        f = self.model.dynamics
        if isinstance(u, tuple):
            early = max(1, round(self.substeps * self.tau_f / self.period))
            batch = zoh_step(f, batch, u[1], self.tau_f, early)
            out = zoh_step(f, batch, u[0], self.period - self.tau_f, self.substeps)
        else:
            out = zoh_step(f, batch, float(u), self.period, self.substeps)
        n = self.model.n_x
        self.F = ((out[1:n + 1] - out[n + 1:]) / 2e-6).T
        self.x = out[0].reshape(-1, 1)


class ExtendedKalmanEstimator(KalmanEstimator):
    """EKF on the nonlinear model: same interface as :class:`KalmanEstimator`.

    Parameters
    ----------
    model : CartPendulum
        Plant (seed 000 eqs 2.3–2.7), integrated by RK4 in the prediction.
    settings : EstimatorSettings
        C, Vd and Vn (seed 002 §5, eq 23).
    period : float
        Control period T (s).
    substeps : int, optional
        RK4 steps per control period.
    unmeasured_variance : float, optional
        Initial variance of the unmeasured states (:func:`initial_covariance`).
    delay : float, optional
        Input delay (s), as for :class:`KalmanEstimator`.
    """

    def __init__(self, model: CartPendulum, settings: EstimatorSettings, period: float,
                 substeps: int = 1, unmeasured_variance: float = 0.1,
                 delay: float = 0.0) -> None:
        """Build the filterpy EKF; Q_d comes from the upright linearisation."""
        self.substeps = substeps
        super().__init__(model, settings, period, unmeasured_variance, delay)

    def _filter(self) -> ExtendedKalmanFilter:
        return _NonlinearEKF(self.model, self.period, self.substeps, self.C.shape[0],
                             self.delayed.tau_f)

    def predict(self, u: float) -> None:
        """Nonlinear time update with the force(s) in effect (see the base class).

        x̂⁻ = φ(x̂, u): RK4 of eq 2.7 over T; P⁻ = F P Fᵀ + Q_d, F = ∂φ/∂x.

        Parameters
        ----------
        u : float
            Force (N) sent at the start of the period.
        """
        if not self.u_past.size:
            self._kf.predict(u=u)
            return
        u0, u1 = self._send(u)
        self._kf.predict(u=(u0, u1) if self.delayed.tau_f > 0.0 else u0)

    def update(self, y: np.ndarray) -> bool:
        """Linear measurement update y = C x + v (skipped for non-finite y).

        Parameters
        ----------
        y : numpy.ndarray
            Measurement, shape ``(m,)``.

        Returns
        -------
        bool
            Whether y was used.
        """
        y = np.asarray(y, dtype=float)
        if not np.all(np.isfinite(y)):
            return False
        C = self.C
        self._kf.update(y.reshape(-1, 1), HJacobian=lambda _x: C, Hx=lambda x: C @ x)
        self.innovation = self._kf.y[:, 0]
        self.nis = float(self.innovation @ self._kf.SI @ self.innovation)
        return True


def make_estimator(model: CartPendulum, settings: EstimatorSettings, period: float,
                   substeps: int = 1, delay: float = 0.0) -> KalmanEstimator:
    """Build the filter named by ``settings.filter`` (``kf`` or ``ekf``), input delay in s.

    Parameters
    ----------
    model : CartPendulum
        Plant (seed 000 eqs 2.3–2.7).
    settings : EstimatorSettings
        Filter kind, C, Vd and Vn (seed 002 §5).
    period : float
        Control period T (s).
    substeps : int, optional
        RK4 steps per period of the EKF prediction (unused by ``kf``).
    delay : float, optional
        Input delay (s).

    Returns
    -------
    KalmanEstimator
        A :class:`KalmanEstimator` or :class:`ExtendedKalmanEstimator`.
    """
    if settings.filter == "ekf":
        return ExtendedKalmanEstimator(model, settings, period, substeps, delay=delay)
    return KalmanEstimator(model, settings, period, delay=delay)
