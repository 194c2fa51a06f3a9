"""The MPC's quadratic program on the LQR's own discrete model, set up once per design.

The model is the one the LQR/LQI gain was designed on (``Design.A_loop``, ``B_loop``):
ξ = [x − x̄; u[k−1..k−N]; z] — the state error, the forces already sent when the loop has an
input delay (:mod:`invpend_ros.design.delay`), and the LQI integrator z⁺ = z + T (x_cart −
x_sp).  Over a horizon of H steps, from the current ξ₀::

    minimise   Σ_{k=1}^{H−1} ξₖᵀ Q ξₖ + ξ_Hᵀ P ξ_H + Σ_{k=0}^{H−1} uₖᵀ R uₖ
               + ρ Σ_{k=1}^{H} (sₖ + sₖ²)
    subject to ξₖ₊₁ = A ξₖ + B uₖ                 (k = 0 … H−1)
               −F ≤ uₖ ≤ F                         (hard; F = force_limit > 0)
               −L − s_k ≤ x_cart,k ≤ L + s_k,  sₖ ≥ 0   (soft; L = track_limit > 0)

with Q = ``Q_loop``, R and P the discrete Riccati solution of the same problem
(``Design.P``).  The track bound is soft, so the QP is always feasible; its penalty has a
linear term (exact: no slack is used while a feasible plan exists and ρ exceeds the
constraint's multiplier) and a quadratic one.

It is the condensed formulation: the variable is [u₀ … u_{H−1}, s₁ … s_H], the predicted
states Ξ = Φ ξ₀ + Γ U are eliminated, so the Hessian 2(ΓᵀQ̄Γ + R̄) and the constraint matrix
do not depend on ξ₀ and OSQP factorises them once (:class:`MpcQp`).  A step writes the
linear cost 2ΓᵀQ̄Φ ξ₀ and the track bounds (which move with ξ₀ and the set-point), warm-starts
from the previous plan shifted by one step (its tail closed by the LQR gain, the duals
shifted alike) and solves.  Where nothing binds the warm start (the LQR's own rollout, zero
duals) is already the optimum, and OSQP stops at its first check.
"""

from __future__ import annotations

from dataclasses import dataclass
import signal

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from invpend_ros.design.lqr import Design

#: OSQP settings.  ADMM to 1e-5, then polishing: it solves the KKT system of the active set
#: the ADMM found, so the plan is the exact optimum (where nothing binds: the LQR force to
#: round-off, ~1e-9 relative).  No duality-gap test (it needs hundreds of iterations more and
#: polishing supersedes it), a fixed adaptive-rho interval (never the time-based one:
#: lockstep runs stay bit-identical), quiet.  The iteration limit (``MpcSettings.max_iter``)
#: is 4000: at H 100 the condensed Hessian carries the unstable Aᵏ up to k = 100 and, once
#: the track bound binds, ADMM needs up to ~1400 iterations to 1e-5 (measured on the 60 N
#: push of test/nodes/test_mpc_loop.py; median 40); the former limit of 400 ended a third
#: of those solves ``maximum iterations reached`` / ``solved inaccurate``, each a fallback to
#: the saturated LQR.  eps 1e-4 converges in ≤ 170 but polishing then fails on ~4 % of
#: active-bound states and the plan is off by up to 0.04 N (test/laws/test_mpc.py).
OSQP_SETTINGS = {"eps_abs": 1e-5, "eps_rel": 1e-5, "check_dualgap": False, "polishing": True,
                 "polish_refine_iter": 5, "adaptive_rho_interval": 25, "check_termination": 5,
                 "verbose": False, "warm_starting": True}

#: A bound counts as active within this much of it (N, m).
ACTIVE_TOL = 1e-6


@dataclass(frozen=True)
class QpResult:
    """One solve: its status, the first force and what bound the plan.

    Parameters
    ----------
    ok : bool
        Solved to tolerance (status ``solved``) with a finite first force.
    u : float
        The plan's first force u₀, N (NaN unless ``ok``).
    status : str
        OSQP's status text.
    iterations : int
        ADMM iterations.
    active : int
        Active constraints in the plan: forces at ±F and predicted cart positions at or
        beyond ±L.
    """

    ok: bool
    u: float
    status: str
    iterations: int
    active: int


Solution = tuple[bool, np.ndarray | None, np.ndarray | None, str, int]


class _Osqp:
    """OSQP (ADMM, sparse LDLᵀ), set up once; a solve updates q, l, u and warm-starts."""

    def __init__(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lo: np.ndarray,
                 hi: np.ndarray, max_iter: int, time_budget: float) -> None:
        self.solver = osqp.OSQP()
        self.solver.setup(P, q, A, lo, hi, max_iter=max_iter,
                          time_limit=time_budget if time_budget > 0.0 else 1e10,
                          **OSQP_SETTINGS)

    def solve(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
              y: np.ndarray) -> Solution:
        self.solver.update(q=q, l=lo, u=hi)
        self.solver.warm_start(x=x, y=y)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SIGINT:
            # OSQP installs a SIGINT handler of its own for the length of a solve (the solve
            # returns "interrupted"; the process's handler never runs), so a Ctrl-C would be
            # lost and the node spin on.  Deliver it again, now that the process's handler is
            # back; this step's solve counts as failed (the fallback).  Not complete: a SIGINT
            # after OSQP's last check (its polish step) sets only OSQP's flag and is lost
            # (docs/limits.md).
            signal.raise_signal(signal.SIGINT)
        return (res.info.status_val == osqp.SolverStatus.OSQP_SOLVED, res.x, res.y,
                str(res.info.status), int(res.info.iter))


class _ProxQp:
    """ProxQP (proximal augmented Lagrangian, dense), set up once; warm-started alike.

    It has no time limit of its own: :class:`~invpend_ros.laws.mpc.MpcController` falls
    back after an over-budget solve.  Infinite bounds are passed as ±1e20 (ProxQP's
    convention for none).
    """

    def __init__(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lo: np.ndarray,
                 hi: np.ndarray, max_iter: int, time_budget: float) -> None:
        import proxsuite
        self.prox = proxsuite.proxqp
        self.qp = self.prox.dense.QP(P.shape[0], 0, A.shape[0])
        st = self.qp.settings
        st.eps_abs, st.eps_rel, st.max_iter, st.verbose = PROXQP_EPS, 0.0, max_iter, False
        st.initial_guess = self.prox.InitialGuess.WARM_START
        self.qp.init(P.toarray(), q, None, None, A.toarray(), *_finite(lo, hi))

    def solve(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
              y: np.ndarray) -> Solution:
        self.qp.update(g=q, l=_finite(lo, hi)[0], u=_finite(lo, hi)[1],
                       update_preconditioner=False)
        self.qp.solve(x, None, y)
        r = self.qp.results
        return (r.info.status == self.prox.PROXQP_SOLVED, r.x, r.z, str(r.info.status.name),
                int(r.info.iter))


def _finite(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.maximum(lo, -1e20), np.minimum(hi, 1e20)


#: ProxQP's absolute tolerance (it has no polishing: tight enough for the 1e-6 LQR match).
PROXQP_EPS = 1e-9

#: The QP solvers, by the ``mpc_solver`` row's values.
SOLVERS = {"osqp": _Osqp, "proxsuite": _ProxQp}


class MpcQp:
    """The QP of the module docstring for one design, bounds and horizon; OSQP set up once.

    Parameters
    ----------
    design : Design
        A discrete LQR/LQI design with its loop model (``A_loop`` … ``P``).
    horizon : int
        H, steps ≥ 1.
    force_limit : float
        F, N; 0: no input bound.
    track_limit : float
        L, m; 0: no track bound (and no slack variables).
    track_weight : float
        ρ of the slack penalty ρ (s + s²).
    max_iter : int
        OSQP's iteration limit.
    time_budget : float
        The solver's time limit per solve, s; 0: none.
    solver : str, optional
        A key of :data:`SOLVERS`.
    """

    def __init__(self, design: Design, horizon: int, force_limit: float, track_limit: float,
                 track_weight: float, max_iter: int, time_budget: float,
                 solver: str = "osqp") -> None:
        """Condense the prediction, build the matrices and factorise them (OSQP setup)."""
        A, B = design.A_loop, design.B_loop
        self.A, self.B, self.K = A, B, design.K_loop
        self.m, self.H = m, H = A.shape[0], int(horizon)
        self.F, self.L = float(force_limit), float(track_limit)
        self.ns = ns = H if self.L > 0.0 else 0
        powers = [np.eye(m)]
        for _ in range(H):
            powers.append(A @ powers[-1])
        self.Phi = np.vstack(powers[1:])                       # Hm × m
        Gamma = np.zeros((H * m, H))
        for k in range(H):                                     # ξ_{k+1} = … + A^{k−j} B u_j
            for j in range(k + 1):
                Gamma[k * m:(k + 1) * m, j] = (powers[k - j] @ B)[:, 0]
        self.Gamma = Gamma
        Qbar = scipy.linalg.block_diag(*([design.Q_loop] * (H - 1) + [design.P]))
        hess = Gamma.T @ Qbar @ Gamma + float(design.R[0, 0]) * np.eye(H)
        self.G = 2.0 * Gamma.T @ Qbar @ self.Phi               # q_U = G ξ₀
        cost = sp.block_diag([sp.csc_matrix(2.0 * (hess + hess.T) / 2.0)]
                             + ([2.0 * track_weight * sp.eye(ns)] if ns else []), format="csc")
        self.q = np.concatenate([np.zeros(H), np.full(ns, track_weight)])
        self.pos_Phi, self.pos_Gamma = self.Phi[0::m], Gamma[0::m]   # predicted x_cart − x_sp
        F = self.F if self.F > 0.0 else np.inf
        rows = [sp.hstack([sp.eye(H), sp.csc_matrix((H, ns))])]
        lo, hi = [np.full(H, -F)], [np.full(H, F)]
        if ns:
            pg, eye_s = sp.csc_matrix(self.pos_Gamma), sp.eye(ns)
            rows += [sp.hstack([pg, -eye_s]), sp.hstack([pg, eye_s]),
                     sp.hstack([sp.csc_matrix((ns, H)), eye_s])]
            lo += [np.full(ns, -np.inf), np.zeros(ns), np.zeros(ns)]
            hi += [np.zeros(ns), np.full(ns, np.inf), np.full(ns, np.inf)]
        self.lo, self.hi = np.concatenate(lo), np.concatenate(hi)
        self.solver = SOLVERS[solver](cost, self.q, sp.vstack(rows, format="csc"), self.lo,
                                      self.hi, int(max_iter), float(time_budget))
        self.plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # U, S, ξ_H

    def forget(self) -> None:
        """Drop the previous plan: the next solve warm-starts from the LQR's rollout."""
        self.plan = None

    def _lqr_force(self, xi: np.ndarray) -> float:
        u = float(-(self.K[0] @ xi))
        return min(max(u, -self.F), self.F) if self.F > 0.0 else u

    def _warm(self, xi0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, y): the previous plan shifted by one step, closed by the LQR; or the rollout."""
        H, ns = self.H, self.ns
        if self.plan is None:
            U, xi = np.empty(H), xi0
            for k in range(H):
                U[k] = self._lqr_force(xi)
                xi = self.A @ xi + self.B[:, 0] * U[k]
            return np.concatenate([U, np.zeros(ns)]), np.zeros(self.lo.size)
        U, S, xi_H, y = self.plan
        U = np.concatenate([U[1:], [self._lqr_force(xi_H)]])
        S = np.concatenate([S[1:], S[-1:]]) if ns else S
        y = np.concatenate([np.concatenate([b[1:], [0.0]]) for b in np.split(y, y.size // H)])
        return np.concatenate([U, S]), y

    def solve(self, xi0: np.ndarray, setpoint: float) -> QpResult:
        """Solve from ξ₀ = [x − x̄; past forces; z] with the cart set-point x_sp.

        Parameters
        ----------
        xi0 : numpy.ndarray
            The current loop state ξ₀, shape ``(m,)``.
        setpoint : float
            x_sp, m: the track bound on x_cart = ξ[0] + x_sp.

        Returns
        -------
        QpResult
            The status, the first force (NaN unless solved) and the active constraints.
        """
        H, ns = self.H, self.ns
        q = self.q.copy()
        q[:H] = self.G @ xi0
        lo, hi = self.lo, self.hi
        if ns:
            free = self.pos_Phi @ xi0 + setpoint
            lo, hi = lo.copy(), hi.copy()
            hi[H:H + ns] = self.L - free
            lo[H + ns:H + 2 * ns] = -self.L - free
        solved, sol, dual, status, iters = self.solver.solve(q, lo, hi, *self._warm(xi0))
        ok = solved and sol is not None and bool(np.all(np.isfinite(sol)))
        if not ok:
            self.plan = None
            return QpResult(False, float("nan"), status, iters, 0)
        U, S = np.array(sol[:H]), np.array(sol[H:])
        Xi = self.Phi @ xi0 + self.Gamma @ U
        self.plan = (U, S, Xi[-self.m:], np.array(dual))
        active = int(np.sum(np.abs(U) >= self.F - ACTIVE_TOL)) if self.F > 0.0 else 0
        if ns:
            active += int(np.sum(np.abs(Xi[0::self.m] + setpoint) >= self.L - ACTIVE_TOL))
        u0 = float(U[0])
        if self.F > 0.0:
            u0 = min(max(u0, -self.F), self.F)
        return QpResult(True, u0, status, iters, active)
