"""Controller design: discretisation, rank checks, LQR and LQI (seed 002 §3-4).

python-control does the Riccati work (``lqr``, ``dlqr``, ``ctrb``, ``obsv``, ``c2d``);
this module checks its inputs, augments the model for integral action, and reports the
closed-loop eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import control
import numpy as np
import scipy.linalg

from invpend_ros.params.settings import ControllerSettings
from invpend_ros.params.checks import ConfigError
from invpend_ros.design.delay import delayed_zoh, discretize
from invpend_ros.physics.model import CartPendulum


def check_controllable(A: np.ndarray, B: np.ndarray, name: str = "model") -> None:
    """Raise ConfigError unless rank [B AB … Aⁿ⁻¹B] = n (seed 002 §3.2).

    ``name`` is the parameter the message blames (``gravity`` when it is 0: a pendulum
    without gravity is never controllable at the upright, the cart and the poles then obey
    the same double integrator).

    Parameters
    ----------
    A : numpy.ndarray
        State matrix, n × n.
    B : numpy.ndarray
        Input matrix, n × m.
    name : str, optional
        Configuration parameter named in the error message.

    Raises
    ------
    ConfigError
        When the controllability rank is below n.
    """
    n = A.shape[0]
    rank = np.linalg.matrix_rank(control.ctrb(A, B))
    if rank < n:
        raise ConfigError(f"{name}: (A, B) is not controllable (controllability rank {rank} "
                          f"of {n}); check masses, lengths and gravity")


def check_observable(A: np.ndarray, C: np.ndarray, channels: Sequence[str]) -> None:
    """Raise ConfigError unless rank [C; CA; …; CAⁿ⁻¹] = n (seed 002 §3.3, eq 17).

    Parameters
    ----------
    A : numpy.ndarray
        State matrix, n × n.
    C : numpy.ndarray
        Output matrix of the measured channels (seed 002: C = [1 0 0 0]).
    channels : Sequence[str]
        Names of the measured channels, used in the error message.

    Raises
    ------
    ConfigError
        When the observability rank is below n.
    """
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
    ``u = −K (x − x̄) − k_z z`` (LQI, z = ∫(x_cart − x_sp)dt), each minus ``K_u · p`` for
    an input delay (``delay`` > 0 s): p = [u[k−1], …, u[k−N]] are the forces already sent
    (:mod:`invpend_ros.design.delay`).  ``Ad``, ``Bd`` are the undelayed ZOH model.

    Parameters
    ----------
    K : numpy.ndarray
        State-feedback gain, 1 × n (seed 002 LQR with weights Q, R).
    K_I : numpy.ndarray
        Seed integral gain on w = ∫(x − x̄)dt, length n (zeros unless ``integral`` is seed).
    k_z : float
        LQI gain on the cart-position integral z (0 unless ``integral`` is lqi).
    integral : str
        Integral action: ``seed``, ``lqi`` or none.
    design : str
        ``discrete`` (dlqr on the ZOH model) or ``continuous`` (lqr).
    period : float
        Control period T (s).
    eigenvalues : numpy.ndarray
        Closed-loop eigenvalues, sorted (z-plane for discrete, s-plane for continuous).
    Ad : numpy.ndarray
        Undelayed ZOH state matrix e^{AT}.
    Bd : numpy.ndarray
        Undelayed ZOH input matrix ∫₀ᵀ e^{As} ds B.
    K_u : numpy.ndarray, optional
        Gains on the past forces p = [u[k−1], …, u[k−N]] (empty without delay).
    delay : float, optional
        Total input delay (s) the design compensates.
    A_loop, B_loop : numpy.ndarray, optional
        The discrete model the gain was designed on, ξ⁺ = A_loop ξ + B_loop u with
        ξ = [x − x̄; u[k−1..k−N]; z] (the past forces with a delay, z with LQI); empty for
        the continuous design and the seed integral form.
    Q_loop : numpy.ndarray, optional
        Stage weight of ξ in that design, blockdiag(Q, 0, Qi).
    P : numpy.ndarray, optional
        The discrete Riccati solution of that design: ξᵀPξ is the optimal cost to go, and
        K_loop = [K, K_u, k_z] = (R + BᵀPB)⁻¹BᵀPA (the MPC's terminal cost,
        :mod:`invpend_ros.laws.mpc`).
    R : numpy.ndarray, optional
        Input weight of that design, 1 × 1.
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
    K_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    delay: float = 0.0
    A_loop: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    B_loop: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    Q_loop: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    P: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    R: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def K_loop(self) -> np.ndarray:
        """Return the gain on ξ = [x − x̄; u[k−1..k−N]; z]: [K, K_u, k_z] (LQI) or [K, K_u]."""
        z = [self.k_z] if self.integral == "lqi" else []
        return np.concatenate([self.K[0], self.K_u, z]).reshape(1, -1)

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
         discrete: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        K, S, E = (control.dlqr if discrete else control.lqr)(A, B, Q, R)
    except Exception as exc:  # python-control raises several types for unsolvable Riccati
        raise ConfigError(f"Q: LQR has no stabilising solution for these weights ({exc})") \
            from None
    return np.asarray(K), np.asarray(E), np.asarray(S)


def _loop(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
          P: np.ndarray) -> dict[str, np.ndarray]:
    """Return the Design fields of the discrete problem the gain solves (A_loop … R)."""
    return {"A_loop": A, "B_loop": B, "Q_loop": Q, "P": P, "R": np.asarray(R).reshape(1, 1)}


def design_controller(model: CartPendulum, settings: ControllerSettings,
                      period: float, delay: float = 0.0) -> Design:
    """LQR (+ seed integral or LQI) at the upright equilibrium, discrete or continuous.

    ``delay`` (s, ≥ 0) is the total input delay the loop has; > 0 designs on the
    augmented model of :func:`invpend_ros.design.delay.delayed_zoh` (discrete design only).

    Parameters
    ----------
    model : CartPendulum
        Plant, linearised at the upright (seed 000 eqs 2.3–2.7).
    settings : ControllerSettings
        Weights Q, R (seed 002 LQR), integral mode and its weight Qi (LQI) or K_I.
    period : float
        Control period T (s).
    delay : float, optional
        Total input delay (s); > 0 uses the delayed ZOH of Åström & Wittenmark eq 2.12.

    Returns
    -------
    Design
        Gains, closed-loop eigenvalues and the ZOH model they were designed on.

    Raises
    ------
    ConfigError
        When the model is uncontrollable or the Riccati equation has no stabilising
        solution.
    """
    A, B = model.linearize()
    check_controllable(A, B, "gravity" if model.gravity == 0.0 else "model")
    if delay > 0.0:
        return _design_delayed(A, B, settings, period, delay)
    Ad, Bd = discretize(A, B, period)
    discrete = settings.design == "discrete"
    n = model.n_x
    Q, R = settings.Q, settings.R
    k_z = 0.0
    K_I = np.zeros(n)
    loop: dict[str, np.ndarray] = {}
    if settings.integral == "lqi":
        if discrete:
            Aa, Ba = _with_integrator(Ad, Bd, period)
        else:
            Aa, Ba = _with_integrator(A, B, None)
        Qa = scipy.linalg.block_diag(Q, settings.Qi)
        Ka, E, S = _lqr(Aa, Ba, Qa, R, discrete)
        K, k_z = Ka[:, :n], float(Ka[0, n])
        if discrete:
            loop = _loop(Aa, Ba, Qa, R, S)
    else:
        K, _, S = _lqr(Ad, Bd, Q, R, True) if discrete else _lqr(A, B, Q, R, False)
        K_I = _seed_gains(settings, K)
        E = seed_closed_loop_eigenvalues(Ad, Bd, K, K_I, period) if discrete else \
            seed_closed_loop_eigenvalues_ct(A, B, K, K_I)
        if discrete and settings.integral == "none":
            loop = _loop(Ad, Bd, Q, R, S)
    return Design(K=K.reshape(1, n), K_I=K_I, k_z=k_z, integral=settings.integral,
                  design=settings.design, period=period, eigenvalues=np.sort_complex(E),
                  Ad=Ad, Bd=Bd, **loop)


def _with_integrator(A: np.ndarray, B: np.ndarray,
                     period: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Append z with z⁺ = z + T x_cart (discrete) or ż = x_cart (``period`` None)."""
    n = A.shape[0]
    e0 = np.zeros((1, n))
    e0[0, 0] = 1.0
    if period is None:
        Aa = np.block([[A, np.zeros((n, 1))], [e0, np.zeros((1, 1))]])
    else:
        Aa = np.block([[A, np.zeros((n, 1))], [period * e0, np.ones((1, 1))]])
    return Aa, np.vstack([B, np.zeros((1, 1))])


def _seed_gains(settings: ControllerSettings, K: np.ndarray) -> np.ndarray:
    """K_I of the seed integral form (zeros for any other mode)."""
    if settings.integral != "seed":
        return np.zeros(K.size)
    K_I = np.asarray(settings.K_I, dtype=float)
    return seed_integral_gain(K) if np.any(np.isnan(K_I)) else K_I


def _design_delayed(A: np.ndarray, B: np.ndarray, settings: ControllerSettings,
                    period: float, delay: float) -> Design:
    """Discrete LQR/LQI on ξ = [x; u[k−1..k−N]] (+ z), cost Σ xᵀQx + uᵀRu (A&W §11.3)."""
    if settings.design != "discrete":
        raise ConfigError(f"design: continuous cannot compensate an input delay of "
                          f"{delay:g} s; use design: discrete")
    dm = delayed_zoh(A, B, period, delay)
    Aa, Ba = dm.augmented()
    n, N = A.shape[0], dm.n_past
    Qa = scipy.linalg.block_diag(settings.Q, np.zeros((N, N)))
    k_z = 0.0
    if settings.integral == "lqi":
        Ai, Bi = _with_integrator(Aa, Ba, period)
        Qai = scipy.linalg.block_diag(Qa, settings.Qi)
        Ka, E, S = _lqr(Ai, Bi, Qai, settings.R, True)
        k_z = float(Ka[0, n + N])
        loop = _loop(Ai, Bi, Qai, settings.R, S)
    else:
        Ka, E, S = _lqr(Aa, Ba, Qa, settings.R, True)
        loop = _loop(Aa, Ba, Qa, settings.R, S) if settings.integral == "none" else {}
    K, K_u = Ka[:, :n], Ka[0, n:n + N].copy()
    K_I = _seed_gains(settings, K)
    if np.any(K_I):   # w⁺ = w + T x integrates the n states of x, not the past forces
        Acl = np.block([[Aa - Ba @ Ka[:, :n + N], -Ba @ K_I.reshape(1, n)],
                        [period * np.eye(n, n + N), np.eye(n)]])
        E = np.linalg.eigvals(Acl)
    Ad, Bd = discretize(A, B, period)
    return Design(K=K.reshape(1, n), K_I=K_I, k_z=k_z, integral=settings.integral,
                  design="discrete", period=period, eigenvalues=np.sort_complex(E),
                  Ad=Ad, Bd=Bd, K_u=K_u, delay=dm.delay, **loop)


SEED_K_I = 0.1


def seed_integral_gain(K: np.ndarray) -> np.ndarray:
    """Seed 002's K_I = [.1, .1, .1, .1] carried into this package's sign convention.

    The seed's magnitudes are kept and each sign is taken from the matching LQR gain, so
    the integral acts in the same direction as the proportional term.  Taken literally
    (all +0.1) with θ = 0 upright and u = −K_I w the loop is unstable (a test shows it).

    Parameters
    ----------
    K : numpy.ndarray
        LQR state-feedback gain, n entries (any shape).

    Returns
    -------
    numpy.ndarray
        K_I, length n: ±0.1 with the signs of ``K``.
    """
    return SEED_K_I * np.where(np.asarray(K).ravel() < 0, -1.0, 1.0)


def seed_closed_loop_eigenvalues(Ad: np.ndarray, Bd: np.ndarray, K: np.ndarray,
                                 K_I: np.ndarray, period: float) -> np.ndarray:
    """Eigenvalues of the sampled loop x⁺ = A_d x + B_d u, w⁺ = w + T x, u = −Kx − K_I w.

    Parameters
    ----------
    Ad : numpy.ndarray
        ZOH state matrix, n × n.
    Bd : numpy.ndarray
        ZOH input matrix, n × 1.
    K : numpy.ndarray
        State-feedback gain, n entries.
    K_I : numpy.ndarray
        Seed 002 integral gain, n entries; all zeros gives eig(A_d − B_d K).
    period : float
        Control period T (s) of the integrator w⁺ = w + T x.

    Returns
    -------
    numpy.ndarray
        The n (no integral) or 2n closed-loop eigenvalues, unsorted.
    """
    n = Ad.shape[0]
    if not np.any(K_I):
        return np.linalg.eigvals(Ad - Bd @ K.reshape(1, n))
    Acl = np.block([[Ad - Bd @ K.reshape(1, n), -Bd @ K_I.reshape(1, n)],
                    [period * np.eye(n), np.eye(n)]])
    return np.linalg.eigvals(Acl)


def seed_closed_loop_eigenvalues_ct(A: np.ndarray, B: np.ndarray, K: np.ndarray,
                                    K_I: np.ndarray) -> np.ndarray:
    """Eigenvalues of ẋ = (A − BK)x − B K_I w, ẇ = x (continuous seed integral form).

    Parameters
    ----------
    A : numpy.ndarray
        State matrix, n × n.
    B : numpy.ndarray
        Input matrix, n × 1.
    K : numpy.ndarray
        State-feedback gain, n entries.
    K_I : numpy.ndarray
        Seed 002 integral gain, n entries; all zeros gives eig(A − BK).

    Returns
    -------
    numpy.ndarray
        The n (no integral) or 2n closed-loop eigenvalues, unsorted.
    """
    n = A.shape[0]
    if not np.any(K_I):
        return np.linalg.eigvals(A - B @ K.reshape(1, n))
    Acl = np.block([[A - B @ K.reshape(1, n), -B @ K_I.reshape(1, n)],
                    [np.eye(n), np.zeros((n, n))]])
    return np.linalg.eigvals(Acl)
