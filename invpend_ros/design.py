"""Controller design: discretisation, rank checks, LQR and LQI (seed 002 §3-4).

python-control does the Riccati work (``lqr``, ``dlqr``, ``ctrb``, ``obsv``, ``c2d``);
this module checks its inputs, augments the model for integral action, and reports the
closed-loop eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import control
import numpy as np

from invpend_ros.config import ConfigError, ControllerSettings
from invpend_ros.model import CartPendulum


def discretize(A: np.ndarray, B: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation A_d = e^{AT}, B_d = ∫₀ᵀ e^{Aτ} dτ B (``control.c2d``)."""
    n = A.shape[0]
    sys = control.c2d(control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1]))), period, "zoh")
    return np.asarray(sys.A), np.asarray(sys.B)


def check_controllable(A: np.ndarray, B: np.ndarray, name: str = "model") -> None:
    """Raise ConfigError unless rank [B AB … Aⁿ⁻¹B] = n (seed 002 §3.2).

    ``name`` is the parameter the message blames (``gravity`` when it is 0: a pendulum
    without gravity is never controllable at the upright, the cart and the poles then obey
    the same double integrator).
    """
    n = A.shape[0]
    rank = np.linalg.matrix_rank(control.ctrb(A, B))
    if rank < n:
        raise ConfigError(f"{name}: (A, B) is not controllable (controllability rank {rank} "
                          f"of {n}); check masses, lengths and gravity")


def check_observable(A: np.ndarray, C: np.ndarray, channels: Sequence[str]) -> None:
    """Raise ConfigError unless rank [C; CA; …; CAⁿ⁻¹] = n (seed 002 §3.3, eq 17)."""
    n = A.shape[0]
    rank = np.linalg.matrix_rank(control.obsv(A, C))
    if rank < n:
        hint = ("measure cart_position too" if "cart_position" not in channels
                else "measure more channels, or check gravity")
        raise ConfigError(f"measured: {list(channels)} is not enough to observe the state "
                          f"(observability rank {rank} of {n}); {hint}")


@dataclass(frozen=True)
class Design:
    """State-feedback gains and what they achieve.

    ``u = −K (x − x̄) − K_I w`` (seed form, w = ∫(x − x̄)dt) or
    ``u = −K (x − x̄) − k_z z`` (LQI, z = ∫(x_cart − x_sp)dt).
    """

    K: np.ndarray
    K_I: np.ndarray
    k_z: float
    integral: str
    design: str
    period: float
    eigenvalues: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray

    @property
    def stable(self) -> bool:
        """Closed-loop eigenvalues inside the unit circle (discrete) or the left half plane.

        The seed integral form integrates every state with one input, so some integrator
        directions are never fed back: those modes sit exactly on the stability boundary
        (z = 1, s = 0) and are allowed here; any mode beyond it is not.
        """
        tol = 1e-9 if self.integral == "seed" else 0.0
        if self.design == "discrete":
            return bool(np.all(np.abs(self.eigenvalues) < 1.0 + tol))
        return bool(np.all(self.eigenvalues.real < tol))


def _lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
         discrete: bool) -> tuple[np.ndarray, np.ndarray]:
    try:
        K, _, E = (control.dlqr if discrete else control.lqr)(A, B, Q, R)
    except Exception as exc:  # python-control raises several types for unsolvable Riccati
        raise ConfigError(f"Q: LQR has no stabilising solution for these weights ({exc})") \
            from None
    return np.asarray(K), np.asarray(E)


def design_controller(model: CartPendulum, settings: ControllerSettings,
                      period: float) -> Design:
    """LQR (+ seed integral or LQI) at the upright equilibrium, discrete or continuous."""
    A, B = model.linearize()
    check_controllable(A, B, "gravity" if model.gravity == 0.0 else "model")
    Ad, Bd = discretize(A, B, period)
    discrete = settings.design == "discrete"
    n = model.n_x
    Q, R = settings.Q, settings.R
    k_z = 0.0
    K_I = np.zeros(n)
    if settings.integral == "lqi":
        # Augment with z, ż = x_cart − x_sp (discrete: z⁺ = z + T (x_cart − x_sp)).
        e0 = np.zeros((1, n))
        e0[0, 0] = 1.0
        if discrete:
            Aa = np.block([[Ad, np.zeros((n, 1))], [period * e0, np.ones((1, 1))]])
            Ba = np.vstack([Bd, np.zeros((1, 1))])
        else:
            Aa = np.block([[A, np.zeros((n, 1))], [e0, np.zeros((1, 1))]])
            Ba = np.vstack([B, np.zeros((1, 1))])
        Qa = np.block([[Q, np.zeros((n, 1))], [np.zeros((1, n)), settings.Qi * np.ones((1, 1))]])
        Ka, E = _lqr(Aa, Ba, Qa, R, discrete)
        K, k_z = Ka[:, :n], float(Ka[0, n])
    else:
        K, _ = _lqr(Ad, Bd, Q, R, True) if discrete else _lqr(A, B, Q, R, False)
        if settings.integral == "seed":
            K_I = np.asarray(settings.K_I, dtype=float)
            if np.any(np.isnan(K_I)):
                K_I = seed_integral_gain(K)
        E = seed_closed_loop_eigenvalues(Ad, Bd, K, K_I, period) if discrete else \
            seed_closed_loop_eigenvalues_ct(A, B, K, K_I)
    return Design(K=K.reshape(1, n), K_I=K_I, k_z=k_z, integral=settings.integral,
                  design=settings.design, period=period, eigenvalues=np.sort_complex(E),
                  Ad=Ad, Bd=Bd)


SEED_K_I = 0.1


def seed_integral_gain(K: np.ndarray) -> np.ndarray:
    """Seed 002's K_I = [.1, .1, .1, .1] carried into this package's sign convention.

    The seed's magnitudes are kept and each sign is taken from the matching LQR gain, so
    the integral acts in the same direction as the proportional term.  Taken literally
    (all +0.1) with θ = 0 upright and u = −K_I w the loop is unstable (a test shows it).
    """
    return SEED_K_I * np.where(np.asarray(K).ravel() < 0, -1.0, 1.0)


def seed_closed_loop_eigenvalues(Ad: np.ndarray, Bd: np.ndarray, K: np.ndarray,
                                 K_I: np.ndarray, period: float) -> np.ndarray:
    """Eigenvalues of the sampled loop x⁺ = A_d x + B_d u, w⁺ = w + T x, u = −Kx − K_I w."""
    n = Ad.shape[0]
    if not np.any(K_I):
        return np.linalg.eigvals(Ad - Bd @ K.reshape(1, n))
    Acl = np.block([[Ad - Bd @ K.reshape(1, n), -Bd @ K_I.reshape(1, n)],
                    [period * np.eye(n), np.eye(n)]])
    return np.linalg.eigvals(Acl)


def seed_closed_loop_eigenvalues_ct(A: np.ndarray, B: np.ndarray, K: np.ndarray,
                                    K_I: np.ndarray) -> np.ndarray:
    """Eigenvalues of ẋ = (A − BK)x − B K_I w, ẇ = x (continuous seed integral form)."""
    n = A.shape[0]
    if not np.any(K_I):
        return np.linalg.eigvals(A - B @ K.reshape(1, n))
    Acl = np.block([[A - B @ K.reshape(1, n), -B @ K_I.reshape(1, n)],
                    [np.eye(n), np.zeros((n, n))]])
    return np.linalg.eigvals(Acl)
