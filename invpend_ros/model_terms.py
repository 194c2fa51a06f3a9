"""Parameters of a cart with N serial links and the terms of eq 2.6 (seed 000, eqs 2.1-2.6).

The conventions are those of :mod:`invpend_ros.model`.  Link i has mass ``m_i``, length
``L_i`` (pivot to next pivot), centre of mass at ``l_i`` from its lower pivot and inertia
``I_i`` about its centre of mass.  The centre of mass of link i is at

    x_i = x_cart + Σ_{j<i} L_j sin θ_j + l_i sin θ_i,   y_i = Σ_{j<i} L_j cos θ_j + l_i cos θ_i.

With ``h_i = m_i l_i + L_i Σ_{k>i} m_k`` (first moment of everything link i carries) the
Lagrangian gives eq 2.6, D(θ)θ̈ + C(θ, θ̇)θ̇ + G(θ) + F θ̇ = H u, with

    D_00 = m_0 + Σ m_i,   D_0i = h_i cos θ_i,
    D_ii = I_i + m_i l_i² + L_i² Σ_{k>i} m_k,   D_ij = L_i h_j cos(θ_i − θ_j)  (i < j),
    C_0i = −h_i sin θ_i θ̇_i,   C_ij = D̃_ij sin(θ_i − θ_j) θ̇_j  (i ≠ j ≥ 1, D̃ = D without cos),
    G_i = −g h_i sin θ_i,   H = e_0.

For N = 2 this is seed 000's eqs 2.3-2.5 with the two seed errors corrected
(E_pot⁽²⁾ = m₂ g y₂, and G₂ = −(½m₁ + m₂) L₁ g sin θ₁ for uniform rods).
``F`` adds viscous cart friction ``b_0`` and joint friction ``c_i`` acting on the *relative*
joint rate θ̇_i − θ̇_{i−1} (the cart does not rotate, so θ_0 ≡ 0 for the first joint).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Self, Sequence

import numpy as np

from invpend_ros.model_kernel import Coefficients

STANDARD_GRAVITY = 9.81


def _tuple(values: float | Sequence[float]) -> tuple[float, ...]:
    return tuple(float(v) for v in np.atleast_1d(np.asarray(values, dtype=float)))


@dataclass(frozen=True)
class CartPendulumTerms:
    """Physical parameters of a cart carrying N serial links (SI units) and the terms of eq 2.6.

    :class:`invpend_ros.model.CartPendulum` adds the dynamics, energies and linearisation.

    Parameters
    ----------
    cart_mass : float
        m_0 in kg.
    link_masses, link_lengths, link_com, link_inertias : tuple of float
        m_i (kg), L_i (m), pivot-to-centre-of-mass l_i (m), inertia about the centre of
        mass I_i (kg·m²), bottom link first.
    cart_friction : float
        Viscous cart friction b_0 in N·s/m.
    joint_friction : tuple of float
        Viscous joint friction c_i in N·m·s/rad on the relative joint rates.
    gravity : float
        g in m/s².
    """

    cart_mass: float
    link_masses: tuple[float, ...]
    link_lengths: tuple[float, ...]
    link_com: tuple[float, ...]
    link_inertias: tuple[float, ...]
    cart_friction: float = 0.0
    joint_friction: tuple[float, ...] = ()
    gravity: float = STANDARD_GRAVITY
    _h: np.ndarray = field(init=False, repr=False, compare=False)
    _diag: np.ndarray = field(init=False, repr=False, compare=False)
    _coupling: np.ndarray = field(init=False, repr=False, compare=False)
    _friction: np.ndarray = field(init=False, repr=False, compare=False)
    _coef: "Coefficients" = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Normalise the tuples and precompute the constant parts of D, G and F."""
        for name in ("link_masses", "link_lengths", "link_com", "link_inertias"):
            object.__setattr__(self, name, _tuple(getattr(self, name)))
        n = len(self.link_masses)
        if not self.joint_friction:
            object.__setattr__(self, "joint_friction", (0.0,) * n)
        object.__setattr__(self, "joint_friction", _tuple(self.joint_friction))
        sizes = {len(getattr(self, k)) for k in
                 ("link_masses", "link_lengths", "link_com", "link_inertias", "joint_friction")}
        if sizes != {n} or n == 0:
            raise ValueError("link parameters: link_masses, link_lengths, link_com, "
                             "link_inertias and joint_friction must have the same length >= 1")
        m = np.array(self.link_masses)
        L = np.array(self.link_lengths)
        lc = np.array(self.link_com)
        inertia = np.array(self.link_inertias)
        carried = np.concatenate([np.cumsum(m[::-1])[::-1][1:], [0.0]])  # Σ_{k>i} m_k
        h = m * lc + L * carried
        diag = inertia + m * lc ** 2 + L ** 2 * carried
        # coupling[i, j] = L_min(i,j) h_max(i,j) for i != j (angles only).
        idx = np.arange(n)
        lo, hi = np.minimum.outer(idx, idx), np.maximum.outer(idx, idx)
        coupling = L[lo] * h[hi]
        np.fill_diagonal(coupling, 0.0)
        c = np.array(self.joint_friction)
        friction = np.zeros((n + 1, n + 1))
        friction[0, 0] = self.cart_friction
        for i in range(n):  # joint i couples θ_i with θ_{i-1} (θ_0 is the cart: no rotation)
            a = i + 1
            friction[a, a] += c[i]
            if i > 0:
                friction[a, a - 1] -= c[i]
                friction[a - 1, a] -= c[i]
                friction[a - 1, a - 1] += c[i]
        object.__setattr__(self, "_h", h)
        object.__setattr__(self, "_diag", diag)
        object.__setattr__(self, "_coupling", coupling)
        object.__setattr__(self, "_friction", friction)
        object.__setattr__(self, "_coef", Coefficients(  # floats for the entry-by-entry solve
            n, self.total_mass, self.gravity, h.tolist(), diag.tolist(),
            coupling.tolist(), [(i, j, float(friction[i, j])) for i in range(n + 1)
                                for j in range(n + 1) if friction[i, j] != 0.0]))

    # ------------------------------------------------------------------ sizes
    @property
    def n_links(self) -> int:
        """Return the number of pendulum links N."""
        return len(self.link_masses)

    @property
    def n_q(self) -> int:
        """Return the number of generalised coordinates N + 1."""
        return self.n_links + 1

    @property
    def n_x(self) -> int:
        """State dimension 2(N + 1)."""
        return 2 * self.n_q

    @property
    def total_mass(self) -> float:
        """m_0 + Σ m_i in kg."""
        return self.cart_mass + sum(self.link_masses)

    def with_parameters(self, **changes: object) -> Self:
        """Return a copy with some parameters replaced (validated, constants recomputed).

        Parameters
        ----------
        **changes
            New field values by name, e.g. ``cart_friction=0.3`` or ``link_masses=(0.5,)``.

        Returns
        -------
        CartPendulumTerms
            A model of the same class (a CartPendulum stays one); this one is unchanged.
        """
        return replace(self, **changes)

    # ------------------------------------------------------------- eq 2.6 terms
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D(θ) of eq 2.6, shape ``(..., n_q, n_q)``; symmetric positive definite.

        Parameters
        ----------
        q : numpy.ndarray
            Coordinates [x_cart (m), θ1 … θN (rad)], shape ``(..., n_q)``.

        Returns
        -------
        numpy.ndarray
            D (kg, kg·m, kg·m²), shape ``(..., n_q, n_q)``.
        """
        q = np.asarray(q, dtype=float)
        th = q[..., 1:]
        n = self.n_links
        D = np.empty(q.shape[:-1] + (n + 1, n + 1))
        D[..., 0, 0] = self.total_mass
        D[..., 0, 1:] = self._h * np.cos(th)
        D[..., 1:, 0] = D[..., 0, 1:]
        rel = th[..., :, None] - th[..., None, :]
        D[..., 1:, 1:] = self._coupling * np.cos(rel) + np.diag(self._diag)
        return D

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(θ, θ̇) of eq 2.6 (seed 000 form), shape ``(..., n_q, n_q)``.

        Parameters
        ----------
        q, qd : numpy.ndarray
            Coordinates q (m, rad) and rates q̇ (m/s, rad/s), shape ``(..., n_q)`` each.

        Returns
        -------
        numpy.ndarray
            C, first column zero, so that C q̇ is in N (cart row) and N·m (link rows).
        """
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        th, thd = q[..., 1:], qd[..., 1:]
        n = self.n_links
        C = np.zeros(q.shape[:-1] + (n + 1, n + 1))
        C[..., 0, 1:] = -self._h * np.sin(th) * thd
        rel = th[..., :, None] - th[..., None, :]
        C[..., 1:, 1:] = self._coupling * np.sin(rel) * thd[..., None, :]
        return C

    def gravity_vector(self, q: np.ndarray) -> np.ndarray:
        """G(θ) of eq 2.6, shape ``(..., n_q)``; G_i = −g h_i sin θ_i.

        Parameters
        ----------
        q : numpy.ndarray
            Coordinates, shape ``(..., n_q)``; only the angles θ (rad) enter.

        Returns
        -------
        numpy.ndarray
            G in N (G_0 = 0) and N·m, shape ``(..., n_q)``.
        """
        q = np.asarray(q, dtype=float)
        G = np.zeros(q.shape)
        G[..., 1:] = -self.gravity * self._h * np.sin(q[..., 1:])
        return G

    @property
    def coefficients(self) -> "Coefficients":
        """Return the constant coefficients of eq 2.6 as floats (see :class:`Coefficients`)."""
        return self._coef

    @property
    def friction_matrix(self) -> np.ndarray:
        """Constant viscous friction matrix F (symmetric PSD), shape ``(n_q, n_q)``."""
        return self._friction.copy()

    @property
    def input_vector(self) -> np.ndarray:
        """H of eq 2.6: the force acts on the cart coordinate only."""
        H = np.zeros(self.n_q)
        H[0] = 1.0
        return H
