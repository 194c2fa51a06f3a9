"""Constrained linear MPC balance law: the LQR/LQI law where nothing binds.

The QP (:mod:`invpend_ros.laws.mpc_qp`) is posed on the discrete model the LQR/LQI gain was
designed on — the ZOH model, augmented with the past forces for an input delay and with the
LQI integrator (``Design.A_loop``, ``B_loop``) — with the same stage weights (Q, R, Qi) and
the terminal cost ξᵀPξ, P the discrete Riccati solution of that same problem (``Design.P``).
Each step it plans H forces under the hard bound |u| ≤ ``force_limit`` and the soft bound
|x_cart| ≤ ``track_limit`` (a slack with weight ``mpc_track_weight``: always feasible) and
applies the first.

Why it is the LQR where no constraint binds.  Without constraints the H-step problem with
terminal cost P is solved by dynamic programming backwards from V_H(ξ) = ξᵀPξ: the Riccati
step V_{k}(ξ) = min_u ξᵀQξ + uᵀRu + V_{k+1}(Aξ + Bu) maps P to Q + AᵀPA −
AᵀPB(R + BᵀPB)⁻¹BᵀPA, which is P again (P solves the discrete algebraic Riccati equation).
So every V_k is ξᵀPξ and the minimiser at every stage is u = −(R + BᵀPB)⁻¹BᵀPA ξ = −K ξ,
the infinite-horizon LQR/LQI gain ``Design.K_loop`` = [K, K_u, k_z].  The QP is strictly
convex in the forces (R > 0) and the slacks are zero when the bounds hold (their penalty
is increasing), so when the LQR's own H-step rollout respects the bounds it is the unique
optimum, and the first force is the LQR/LQI force (test/laws/test_mpc.py checks it to
1e-6 relative on closed-loop runs, with and without a delay).

Integrator and past forces.  z⁺ = z + T (x_cart − x_sp) as the model predicts it (the plan
accounts for the bound, so there is no wind-up to stop); the past forces p are the forces
sent, newest first, as in :class:`~invpend_ros.laws.feedback.Controller`.

Fallback.  A solve that fails, reaches its iteration limit or takes longer than its time
budget (realtime only: a time limit would make lockstep runs depend on the machine's load)
applies the saturated LQR/LQI force of :func:`~invpend_ros.laws.feedback.step_batch` with its
anti-windup, and counts a fallback: never a NaN, never a missing force.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from invpend_ros.design.lqr import Design
from invpend_ros.laws.feedback import step_batch
from invpend_ros.laws.mpc_qp import MpcQp
from invpend_ros.params.checks import ConfigError, choice, non_negative, positive
from invpend_ros.params.schema import default

#: QP solvers of the ``mpc_solver`` row.
MPC_SOLVERS = ("osqp", "proxsuite")

#: Horizons accepted, steps.
HORIZON_RANGE = (1, 500)

#: Solve times kept for the p50/p99 statistics.
TIME_WINDOW = 1000


@dataclass(frozen=True)
class MpcSettings:
    """The MPC's own settings (the schema's ``mpc_*`` rows and ``track_limit``).

    Parameters
    ----------
    horizon : int
        Prediction horizon H, steps.
    track_limit : float
        Soft bound |x_cart| ≤ track_limit, m (0: none).
    track_weight : float
        ρ of the slack penalty ρ (s + s²).
    track_margin : float
        The plan's bound is track_limit − track_margin, m: the end stop less the estimate's
        and the linear model's error (the plant fails at track_limit itself).
    time_budget : float
        Time limit per solve, s (0: none; lockstep: none).
    solver : str
        QP solver, one of :data:`MPC_SOLVERS`.
    max_iter : int
        Iteration limit per solve.
    """

    horizon: int = default("mpc_horizon")
    track_limit: float = default("track_limit")
    track_weight: float = default("mpc_track_weight")
    track_margin: float = default("mpc_track_margin")
    time_budget: float = 0.0
    solver: str = default("mpc_solver")
    max_iter: int = 4000


def mpc_from_params(params: Mapping[str, Any], period: float,
                    lockstep: bool) -> MpcSettings:
    """Validate ``mpc_horizon``, ``mpc_track_*``, ``mpc_time_budget``, ``mpc_solver``.

    Parameters
    ----------
    params : Mapping[str, Any]
        The controller's values (with the schema defaults).
    period : float
        Control period T, s: the time budget's default is T / 2 and its bound T.
    lockstep : bool
        Lockstep time: the time budget is not applied (runs stay bit-identical).

    Returns
    -------
    MpcSettings
        The validated settings.

    Raises
    ------
    ConfigError
        Naming the parameter.
    """
    H = params.get("mpc_horizon", default("mpc_horizon"))
    if isinstance(H, bool) or not isinstance(H, (int, np.integer)) \
            or not HORIZON_RANGE[0] <= H <= HORIZON_RANGE[1]:
        raise ConfigError(f"mpc_horizon: must be a whole number of steps in "
                          f"{HORIZON_RANGE[0]}..{HORIZON_RANGE[1]}; got {H!r}")
    budget = params.get("mpc_time_budget", default("mpc_time_budget"))
    budget = 0.5 * period if budget is None or budget != budget else \
        positive("mpc_time_budget", budget)
    if budget > period:
        raise ConfigError(f"mpc_time_budget: must not exceed the control period "
                          f"({period:g} s); got {budget:g} s")
    limit = non_negative("track_limit", params.get("track_limit", default("track_limit")))
    margin = non_negative("mpc_track_margin",
                          params.get("mpc_track_margin", default("mpc_track_margin")))
    if limit > 0.0 and margin >= limit:
        raise ConfigError(f"mpc_track_margin: must be less than track_limit ({limit:g} m); "
                          f"got {margin:g} m")
    return MpcSettings(
        horizon=int(H), track_limit=limit, track_margin=margin,
        track_weight=positive("mpc_track_weight",
                              params.get("mpc_track_weight", default("mpc_track_weight"))),
        time_budget=0.0 if lockstep else budget,
        solver=choice("mpc_solver", params.get("mpc_solver", default("mpc_solver")),
                      MPC_SOLVERS))


def check_mpc_design(design: Design) -> None:
    """Refuse a design the MPC cannot pose (ConfigError naming ``integral`` or ``design``).

    Parameters
    ----------
    design : Design
        The LQR/LQI design.

    Raises
    ------
    ConfigError
        For the seed integral form or the continuous design (no discrete loop model).
    """
    if design.integral == "seed":
        raise ConfigError("integral: law mpc supports none or lqi, not seed")
    if design.design != "discrete" or design.P.size == 0:
        raise ConfigError("design: law mpc needs design: discrete (the QP is posed on the "
                          "ZOH model)")


class MpcController:
    """Constrained MPC balance law with the saturated LQR/LQI as its fallback.

    Parameters
    ----------
    design : Design
        A discrete LQR/LQI design (:func:`check_mpc_design`).
    setpoint : float
        Cart set-point x_sp, m.
    force_limit : float
        Hard bound |u| ≤ force_limit, N (0: none).
    settings : MpcSettings
        Horizon, track bound and weight, time budget, solver.
    """

    #: One mode, never switches (:class:`invpend_ros.laws.law.Law`).
    mode = "mpc"
    switches = 0

    def __init__(self, design: Design, setpoint: float, force_limit: float,
                 settings: MpcSettings) -> None:
        """Set up the QP (build and factorise) and zero the law's state."""
        self.settings = settings
        self.solves = 0
        self.fallbacks = 0
        self.iterations = 0
        self.last_iterations = 0
        self.active = 0
        self.last_status = ""
        self.times: deque[float] = deque(maxlen=TIME_WINDOW)
        self.z = 0.0
        self.saturated = False
        self.u_past = np.zeros(design.K_u.size)
        self._setup(design, setpoint, force_limit, settings)

    def _setup(self, design: Design, setpoint: float, force_limit: float,
               settings: MpcSettings) -> None:
        check_mpc_design(design)
        self.design, self.setpoint = design, float(setpoint)
        self.force_limit, self.settings = float(force_limit), settings
        bound = settings.track_limit - settings.track_margin if settings.track_limit else 0.0
        self.qp = MpcQp(design, settings.horizon, self.force_limit, bound,
                        settings.track_weight, settings.max_iter, settings.time_budget,
                        settings.solver)

    def retune(self, design: Design, setpoint: float, force_limit: float,
               settings: MpcSettings | None = None) -> None:
        """Rebuild the QP for a new design, limits or settings (None: keep the settings).

        The integrator z is kept (cleared when the design has no LQI) and the past forces
        too (cleared when their number changes), as in the LQR law.

        Parameters
        ----------
        design : Design
            New discrete LQR/LQI design.
        setpoint : float
            Cart set-point x_sp, m.
        force_limit : float
            Hard bound, N (0: none).
        settings : MpcSettings or None, optional
            New MPC settings; None keeps the current ones.
        """
        self._setup(design, setpoint, force_limit,
                    self.settings if settings is None else settings)
        if design.integral != "lqi":
            self.z = 0.0
        if design.K_u.size != self.u_past.size:
            self.u_past = np.zeros(design.K_u.size)

    def reset(self) -> None:
        """Clear the integrator, the past forces and the previous plan."""
        self.z = 0.0
        self.saturated = False
        self.u_past[:] = 0.0
        self.qp.forget()

    def loop_state(self, x_hat: np.ndarray) -> np.ndarray:
        """ξ₀ = [x̂ − x̄; past forces; z] of the QP's model.

        Parameters
        ----------
        x_hat : numpy.ndarray
            State estimate, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ξ₀, shape ``(m,)``.
        """
        err = np.array(x_hat, dtype=float)
        err[0] -= self.setpoint
        z = [self.z] if self.design.integral == "lqi" else []
        return np.concatenate([err, self.u_past, z])

    def step(self, x_hat: np.ndarray) -> float:
        """Solve the QP from the estimate and return its first force (or the fallback's).

        Parameters
        ----------
        x_hat : numpy.ndarray
            State estimate ``[q, q̇]``, shape ``(n,)``.

        Returns
        -------
        float
            The force u in N, within ±force_limit, always finite.
        """
        d = self.design
        u_lqr, sat, _, z_lqr = step_batch(d, x_hat, np.zeros(d.K.shape[1]), self.z,
                                          self.setpoint, self.force_limit, self.u_past)
        xi0 = self.loop_state(x_hat)
        t0 = time.perf_counter()
        res = self.qp.solve(xi0, self.setpoint) if np.all(np.isfinite(xi0)) else None
        elapsed = time.perf_counter() - t0
        self.times.append(elapsed)
        self.solves += 1
        budget = self.settings.time_budget       # realtime only: 0 in lockstep
        if res is not None and res.ok and not 0.0 < budget < elapsed:
            u = res.u
            self.z = float(self.z + d.period * xi0[0]) if d.integral == "lqi" else 0.0
            self.saturated = self.force_limit > 0.0 and abs(u) >= self.force_limit
            self.active = res.active
        else:
            self.fallbacks += 1
            u = float(u_lqr)
            self.z = float(z_lqr)
            self.saturated = bool(sat)
            self.active = 0
        if res is not None:
            self.last_iterations = res.iterations
            self.iterations += res.iterations
            self.last_status = res.status
        if not np.isfinite(u):
            u = 0.0
        if self.u_past.size:
            self.u_past = np.concatenate([[u], self.u_past[:-1]])
        return u

    def solve_time_us(self, q: float) -> float:
        """Percentile ``q`` (0–100) of the recent solve times, µs (NaN before a solve).

        Parameters
        ----------
        q : float
            Percentile, 0–100.

        Returns
        -------
        float
            The percentile over the last :data:`TIME_WINDOW` solves, µs.
        """
        return float(np.percentile(self.times, q)) * 1e6 if self.times else float("nan")
