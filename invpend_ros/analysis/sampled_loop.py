"""The sampled LQG loop as linear systems, broken at the plant input.

Plant P (applied force v → measurement y) is the upright linearisation sampled with a ZOH and
its input delay (:func:`invpend_ros.design.delay.delayed_zoh`).  The compensator K (y → commanded
force u) is what the estimator and controller nodes run, in steady state (Franklin, Powell &
Workman, *Digital Control*, §8.3, current estimator)::

    x̂[k]    = x̂⁻[k] + L (y[k] − C x̂⁻[k])           L = P⁻Cᵀ(CP⁻Cᵀ + Vn)⁻¹ (steady P⁻)
    u[k]     = −K x̂[k] − K_u p[k] − K_ζ ζ[k]
    x̂⁻[k+1] = Φ x̂[k] + Γ0 u[k−d] + Γ1 u[k−d−1]     (the design's delay)
    p[k+1]   = [u[k], p[k][:-1]]                      p = [u[k−1], …, u[k−N]]
    ζ[k+1]   = ζ[k] + T E x̂[k]                        LQI: E = e_cart; seed: E = I

The loop closes with v = g·u (g the actuator gain, 1 nominally); the loop transfer function
in python-control's negative-feedback convention is L(z) = −K(z) P(z), S = 1/(1 + L),
T = L/(1 + L) at the plant input.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import control
import numpy as np

from invpend_ros.params.settings import EstimatorSettings
from invpend_ros.design.delay import DelayedModel, delayed_zoh
from invpend_ros.design.lqr import Design
from invpend_ros.design.kalman import discrete_process_noise, steady_state_gain
from invpend_ros.physics.model import CartPendulum


def filter_gain(Phi: np.ndarray, C: np.ndarray, Qd: np.ndarray, Vn: np.ndarray) -> np.ndarray:
    """
    Steady-state measurement-update gain L = P⁻Cᵀ(CP⁻Cᵀ + Vn)⁻¹.

    ``control.dlqe`` returns the predictor gain Φ P⁻Cᵀ(…)⁻¹ and the prior P⁻; the nodes'
    filter updates first and predicts after, so it needs the gain without Φ (the discrete
    form of seed 002's Kalman filter, eq 23).

    Parameters
    ----------
    Phi : numpy.ndarray
        Discrete state matrix Φ (n × n).
    C : numpy.ndarray
        Measurement matrix (m × n).
    Qd : numpy.ndarray
        Discrete process-noise covariance (n × n).
    Vn : numpy.ndarray
        Measurement-noise covariance (m × m).

    Returns
    -------
    numpy.ndarray
        L (n × m).
    """
    _, P = steady_state_gain(Phi, C, Qd, Vn)
    return P @ C.T @ np.linalg.inv(C @ P @ C.T + Vn)


def plant_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, period: float,
                   delay: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    State-space matrices of the sampled plant v → y with an input delay.

    Parameters
    ----------
    A, B : numpy.ndarray
        Continuous upright linearisation ẋ = A x + B v.
    C : numpy.ndarray
        Measurement matrix.
    period : float
        Sample period T (s).
    delay : float
        Input delay (s), :func:`invpend_ros.design.delay.delayed_zoh`.

    Returns
    -------
    tuple of numpy.ndarray
        (A_a, B_a, C_a) on the state [x; past forces].
    """
    Aa, Ba = delayed_zoh(A, B, period, delay).augmented()
    return Aa, Ba, np.hstack([C, np.zeros((C.shape[0], Aa.shape[0] - A.shape[0]))])


def plant_system(A: np.ndarray, B: np.ndarray, C: np.ndarray, period: float,
                 delay: float) -> control.StateSpace:
    """
    Return the sampled plant v → y with an input delay, state [x; past forces].

    Parameters
    ----------
    A, B : numpy.ndarray
        Continuous upright linearisation ẋ = A x + B v.
    C : numpy.ndarray
        Measurement matrix.
    period : float
        Sample period T (s).
    delay : float
        Input delay (s).

    Returns
    -------
    control.StateSpace
        The discrete system of :func:`plant_matrices`, no feedthrough.
    """
    Aa, Ba, Ca = plant_matrices(A, B, C, period, delay)
    return control.ss(Aa, Ba, Ca, np.zeros((C.shape[0], 1)), period)


def _integral_action(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """(E, K_ζ) of the integrator ζ⁺ = ζ + T E x̂, u ∋ −K_ζ ζ (empty for none)."""
    n = design.K.shape[1]
    if design.integral == "lqi":
        return np.eye(1, n), np.array([design.k_z])
    if design.integral == "seed" and np.any(design.K_I):
        return np.eye(n), np.asarray(design.K_I, dtype=float)
    return np.zeros((0, n)), np.zeros(0)


def _input_columns(dm: DelayedModel, n: int) -> list[tuple[int, np.ndarray]]:
    """(position, Γ) for each force in effect: −1 = u[k] itself, j ≥ 0 = p[j] (state n + j)."""
    cols = [(dm.d - 1, dm.Gamma0)]
    if dm.tau_f > 0.0:
        cols.append((dm.d, dm.Gamma1))
    return [(j if j < 0 else n + j, G) for j, G in cols]


def compensator_system(design: Design, Phi: np.ndarray, dm: DelayedModel, C: np.ndarray,
                       L: np.ndarray) -> control.StateSpace:
    """
    Estimator + controller y → u of the module docstring, state [x̂⁻; p; ζ].

    Parameters
    ----------
    design : Design
        The gains K, K_u and the integral action.
    Phi : numpy.ndarray
        Discrete state matrix of the belief.
    dm : DelayedModel
        The belief sampled with the design's delay (Γ0, Γ1, past forces).
    C : numpy.ndarray
        Measurement matrix.
    L : numpy.ndarray
        Measurement-update gain (:func:`filter_gain`).

    Returns
    -------
    control.StateSpace
        The compensator K(z), discrete with the design's period.
    """
    n, N, T = Phi.shape[0], dm.n_past, design.period
    E, K_zeta = _integral_action(design)
    nz = E.shape[0]
    ns = n + N + nz
    M = np.zeros((n, ns))
    M[:, :n] = np.eye(n) - L @ C                       # x̂ = M s + L y
    K = design.K.reshape(1, n)
    Cc = -K @ M
    Cc[0, n:n + N] -= design.K_u
    Cc[0, n + N:] -= K_zeta
    Dc = -K @ L
    F, G, H = np.zeros((ns, ns)), np.zeros((ns, C.shape[0])), np.zeros((ns, 1))
    F[:n], G[:n] = Phi @ M, Phi @ L
    for j, Gamma in _input_columns(dm, n):
        if j < 0:
            H[:n] += Gamma
        else:
            F[:n, j:j + 1] += Gamma
    if N:
        H[n, 0] = 1.0
        F[n + 1:n + N, n:n + N - 1] = np.eye(N - 1)
    F[n + N:], G[n + N:] = T * E @ M, T * E @ L
    F[n + N:, n + N:] += np.eye(nz)
    return control.ss(F + H @ Cc, G + H @ Dc, Cc, Dc, T)


@dataclass(frozen=True)
class SampledLoop:
    """
    Plant and compensator of one configured loop; the plant may differ from the design.

    Parameters
    ----------
    model : CartPendulum
        The plant's model (the truth); the compensator has its own belief.
    A, B : numpy.ndarray
        The plant's continuous upright linearisation (B includes its actuator gain).
    C : numpy.ndarray
        Measurement matrix.
    plant : control.StateSpace
        Sampled plant v → y (:func:`plant_system`).
    compensator : control.StateSpace
        Estimator + controller y → u (:func:`compensator_system`).
    period : float
        Sample period T (s).
    design_delay, plant_delay : float
        Input delay the compensator assumes, and the one the plant has (s).
    """

    model: CartPendulum
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    plant: control.StateSpace
    compensator: control.StateSpace
    period: float
    design_delay: float
    plant_delay: float

    @cached_property
    def loop_gain(self) -> control.StateSpace:
        """L(z) = −K(z) P(z), SISO, negative-feedback convention."""
        return -(self.compensator * self.plant)

    def closed_loop_matrix(self, gain: float = 1.0, extra_delay: float = 0.0) -> np.ndarray:
        """State matrix of the loop with v = gain·u and ``extra_delay`` s more plant delay.

        On the state [plant; compensator]: [[A_p + g B_p D_K C_p, g B_p C_K], [B_K C_p, A_K]],
        (A_p, B_p, C_p) the sampled plant (:func:`plant_matrices`), (A_K, B_K, C_K, D_K) the
        compensator K(z).

        Parameters
        ----------
        gain : float, optional
            Actuator gain g (applied v = g·u).
        extra_delay : float, optional
            Plant input delay (s) beyond ``plant_delay``; it resamples the plant.

        Returns
        -------
        numpy.ndarray
            Closed-loop state matrix, square, of order plant states + compensator states.
        """
        P = self.plant
        Ap, Bp, Cp = P.A, P.B, P.C
        if extra_delay:
            Ap, Bp, Cp = plant_matrices(self.A, self.B, self.C, self.period,
                                        self.plant_delay + extra_delay)
        K = self.compensator
        Bp = gain * Bp
        return np.block([[Ap + Bp @ K.D @ Cp, Bp @ K.C], [K.B @ Cp, K.A]])

    def spectral_radius(self, gain: float = 1.0, extra_delay: float = 0.0) -> float:
        """Largest |eigenvalue| of :meth:`closed_loop_matrix` (< 1: stable).

        Parameters
        ----------
        gain : float, optional
            Actuator gain g, as for :meth:`closed_loop_matrix`.
        extra_delay : float, optional
            Extra plant input delay (s), as for :meth:`closed_loop_matrix`.

        Returns
        -------
        float
            Spectral radius ρ of the sampled closed loop; < 1 is asymptotically stable.
        """
        return float(np.abs(np.linalg.eigvals(self.closed_loop_matrix(gain, extra_delay))).max())


def sampled_loop(model: CartPendulum, estimator: EstimatorSettings, design: Design,
                 plant_delay: float | None = None,
                 plant_model: CartPendulum | None = None,
                 plant_gain: float = 1.0) -> SampledLoop:
    """Build the loop of a design and the estimator's settings.

    Parameters
    ----------
    model : CartPendulum
        The model the estimator and the controller believe.
    estimator : EstimatorSettings
        Vd, Vn and the measured channels C of the Kalman filter.
    design : Design
        Gains from :func:`invpend_ros.design.lqr.design_controller`, discrete; its ``delay``
        is the delay the compensator assumes.
    plant_delay : float, optional
        Input delay the plant really has, s (default: ``design.delay``, the delay known).
    plant_model : CartPendulum, optional
        The physical system the plant really is (default: ``model``, the belief).
    plant_gain : float, optional
        The plant's ``actuator_gain`` g: the force u the compensator sends acts as g·u, so the
        loop's B is g·B (default 1, the belief).

    Returns
    -------
    SampledLoop
        The true plant and the compensator of the belief, broken at the plant input.
    """
    A, B = model.linearize()
    T = design.period
    dm = delayed_zoh(A, B, T, design.delay)
    Qd = discrete_process_noise(A, estimator.Vd, T)
    L = filter_gain(dm.Phi, estimator.C, Qd, estimator.Vn)
    K = compensator_system(design, dm.Phi, dm, estimator.C, L)
    tau = design.delay if plant_delay is None else float(plant_delay)
    truth = model if plant_model is None else plant_model
    Ap, Bp = truth.linearize()
    Bp = float(plant_gain) * Bp
    return SampledLoop(truth, Ap, Bp, estimator.C, plant_system(Ap, Bp, estimator.C, T, tau),
                       K, T, design.delay, tau)
