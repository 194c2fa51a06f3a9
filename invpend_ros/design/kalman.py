"""Kalman filter design: discretised process noise, gains, initial covariance (seed 002 §5).

The noise conventions are those of :mod:`invpend_ros.estimation.filters` (seed 002 eq 23): ``Vd``
the continuous-time intensity of w_d, ``Vn`` the covariance of one measurement sample.  The filters
there (:class:`~invpend_ros.estimation.filters.KalmanEstimator`) take Q_d and P₀ from here; the
batched filter of :mod:`invpend_ros.analysis.batch` and the sampled loop of
:mod:`invpend_ros.analysis.sampled_loop` take Q_d and the steady-state gain.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg


def discrete_process_noise(A: np.ndarray, Vd: np.ndarray, period: float) -> np.ndarray:
    """Q_d = ∫₀ᵀ e^{Aτ} Vd e^{Aᵀτ} dτ by Van Loan's matrix exponential.

    Parameters
    ----------
    A : numpy.ndarray
        Continuous state matrix, n × n.
    Vd : numpy.ndarray
        Continuous process-noise intensity of w_d (seed 002 eq 23), n × n.
    period : float
        Sampling period T (s).

    Returns
    -------
    numpy.ndarray
        Symmetric discrete process-noise covariance Q_d, n × n.
    """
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
    """Seed eq 24, Kf = lqr(A', C', Vd, Vn)' — identical to ``control.lqe(A, I, C, Vd, Vn)``.

    Parameters
    ----------
    A : numpy.ndarray
        Continuous state matrix, n × n.
    C : numpy.ndarray
        Output matrix, m × n (seed 002: C = [1 0 0 0]).
    Vd : numpy.ndarray
        Continuous process-noise intensity, n × n.
    Vn_continuous : numpy.ndarray
        Continuous measurement-noise intensity (Vn·T for samples of covariance Vn), m × m.

    Returns
    -------
    numpy.ndarray
        Kalman-Bucy gain Kf, n × m.
    """
    K, _, _ = control.lqr(A.T, C.T, Vd, Vn_continuous)
    return np.asarray(K).T


def steady_state_gain(Ad: np.ndarray, C: np.ndarray, Qd: np.ndarray,
                      Vn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state discrete Kalman gain and prior covariance (``control.dlqe``).

    Parameters
    ----------
    Ad : numpy.ndarray
        ZOH state matrix, n × n.
    C : numpy.ndarray
        Output matrix, m × n (seed 002: C = [1 0 0 0]).
    Qd : numpy.ndarray
        Discrete process-noise covariance (:func:`discrete_process_noise`), n × n.
    Vn : numpy.ndarray
        Covariance of one measurement sample, m × m.

    Returns
    -------
    L : numpy.ndarray
        Steady-state Kalman gain, n × m.
    P : numpy.ndarray
        Steady-state prior covariance, n × n.
    """
    L, P, _ = control.dlqe(Ad, np.eye(Ad.shape[0]), C, Qd, Vn)
    return np.asarray(L), np.asarray(P)


def initial_covariance(C: np.ndarray, Vn: np.ndarray, unmeasured: float) -> np.ndarray:
    """P₀: Vn on the measured channels, ``unmeasured`` on the others.

    Parameters
    ----------
    C : numpy.ndarray
        Selection output matrix, m × n (one 1 per row, e.g. seed 002's C = [1 0 0 0]).
    Vn : numpy.ndarray
        Covariance of one measurement sample, m × m.
    unmeasured : float
        Variance given to the states no channel measures.

    Returns
    -------
    numpy.ndarray
        Initial covariance P₀, n × n.
    """
    P0 = np.eye(C.shape[1]) * unmeasured
    idx = np.argmax(C, axis=1)
    P0[np.ix_(idx, idx)] = Vn
    return P0
