"""Entry-by-entry acceleration kernel of eq 2.7 on floats or component arrays (seed 000).

:class:`Coefficients` holds the constant parts of D(θ), G(θ) and F of eq 2.6;
:func:`accelerations_from` assembles D and the right-hand side for one state (floats) or a
batch (arrays of equal shape) and solves D q̈ = rhs by unpivoted LDLᵀ (D is SPD).  The
model's conventions are in :mod:`invpend_ros.physics.model`.
"""

from __future__ import annotations

from typing import Any, NamedTuple


class Coefficients(NamedTuple):
    """Constant coefficients of eq 2.6 for the entry-by-entry evaluation.

    Floats for one model; arrays of shape ``(S,)`` for a stack of S models with the same
    number of links (:func:`invpend_ros.analysis.monte_carlo.stack_coefficients`), which the same
    arithmetic broadcasts over.

    Parameters
    ----------
    n_links : int
        Number of links N.
    total_mass : float or ndarray
        D_00 = m_0 + Σ m_i in kg.
    gravity : float or ndarray
        g in m/s².
    h : list
        First moments h_i = m_i l_i + L_i Σ_{k>i} m_k in kg·m (D_0i = h_i cos θ_i).
    diag : list
        D_ii = I_i + m_i l_i² + L_i² Σ_{k>i} m_k in kg·m².
    coupling : list of list
        L_min(i,j) h_max(i,j) for i ≠ j (D_ij = coupling_ij cos(θ_i − θ_j)), zero diagonal.
    friction : list of tuple
        ``(i, j, F_ij)`` for the non-zero entries of the friction matrix F.
    """

    n_links: int
    total_mass: Any
    gravity: Any
    h: list
    diag: list
    coupling: list
    friction: list   # (i, j, F_ij) for the non-zero entries of F


def accelerations_from(c: Coefficients, q: list, qd: list, u: Any, sin: Any, cos: Any,
                       Qe: list | None = None) -> list:
    """Return q̈ = D⁻¹(H u + Qe − C q̇ − G − F q̇) of eqs 2.6-2.7 entry by entry.

    Parameters
    ----------
    c : Coefficients
        Constant coefficients of eq 2.6 (floats, or ``(S,)`` arrays for S models).
    q, qd : list
        Components of q = [x_cart, θ1, …, θN] and q̇ (floats or equal-shape arrays).
    u : float or ndarray
        Cart force in N.
    sin, cos : callable
        Sine and cosine for the component type (``math`` for floats, ``numpy`` for arrays).
    Qe : list, optional
        Generalised force besides H u, one component per coordinate.

    Returns
    -------
    list
        The n_q components of q̈.
    """
    N, h, cpl = c.n_links, c.h, c.coupling
    s = [sin(t) for t in q[1:]]
    co = [cos(t) for t in q[1:]]
    w = [t * t for t in qd[1:]]
    n = N + 1
    D: list = [[0.0] * n for _ in range(n)]
    D[0][0] = c.total_mass
    rhs: list = [u] + [c.gravity * h[i] * s[i] for i in range(N)]
    for i in range(N):
        D[0][i + 1] = D[i + 1][0] = h[i] * co[i]
        D[i + 1][i + 1] = c.diag[i]
        rhs[0] = rhs[0] + h[i] * s[i] * w[i]
        for j in range(i + 1, N):
            D[i + 1][j + 1] = D[j + 1][i + 1] = cpl[i][j] * (co[i] * co[j] + s[i] * s[j])
            sij = s[i] * co[j] - co[i] * s[j]  # sin(θi − θj)
            rhs[i + 1] = rhs[i + 1] - cpl[i][j] * sij * w[j]
            rhs[j + 1] = rhs[j + 1] + cpl[i][j] * sij * w[i]
    for i, j, f in c.friction:
        rhs[i] = rhs[i] - f * qd[j]
    if Qe is not None:
        rhs = [r + e for r, e in zip(rhs, Qe)]
    return _spd_solve(D, rhs)


def _spd_solve(D: list, b: list) -> list:
    """Solve D y = b for symmetric positive definite D by LDLᵀ, entry by entry (no pivoting)."""
    n = len(b)
    L: list = [[0.0] * n for _ in range(n)]
    d: list = [0.0] * n
    for j in range(n):
        dj = D[j][j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * d[k]
        d[j] = dj
        for i in range(j + 1, n):
            lij = D[i][j]
            for k in range(j):
                lij = lij - L[i][k] * L[j][k] * d[k]
            L[i][j] = lij / dj
    y = list(b)
    for i in range(n):
        for k in range(i):
            y[i] = y[i] - L[i][k] * y[k]
    y = [y[i] / d[i] for i in range(n)]
    for i in reversed(range(n)):
        for k in range(i + 1, n):
            y[i] = y[i] - L[k][i] * y[k]
    return y
