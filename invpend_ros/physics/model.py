"""Cart with an N-link inverted pendulum, derived by Lagrange (seed 000, eqs 2.1-2.7).

Conventions (one for every model)
---------------------------------
* Generalised coordinates ``q = [x_cart, θ1, …, θN]``; state ``x = [q, q̇]``.
* ``x_cart`` in m, positive to the right; ``θi`` in rad, the *absolute* angle of link i from
  the **upward** vertical, positive clockwise (the link's top moves towards +x). ``θ = 0`` is
  the inverted, unstable equilibrium; ``θ = π`` hangs down.
* ``u`` is the horizontal force on the cart in N, positive towards +x.

Link geometry and the terms of eq 2.6 (D, C, G, F, H) come first, then the first-order form
eq 2.7, the energies and the upright linearisation; the functions at the end build the seeds'
models.

Every function broadcasts over leading batch axes: ``x`` of shape ``(..., 2n)`` with ``u`` of
shape ``(...)``.

Terms
-----

Link i has mass ``m_i``, length ``L_i`` (pivot to next pivot), centre of mass at ``l_i``
from its lower pivot and inertia ``I_i`` about its centre of mass.  The centre of mass of link i is
at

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

import math
from dataclasses import dataclass, field, replace
from typing import Any, Self, Sequence

import numpy as np

from invpend_ros.physics.kernel import accelerations_from, Coefficients

STANDARD_GRAVITY = 9.81


def _tuple(values: float | Sequence[float]) -> tuple[float, ...]:
    return tuple(float(v) for v in np.atleast_1d(np.asarray(values, dtype=float)))


@dataclass(frozen=True)
class CartPendulum:
    """The cart-pendulum model: the terms of eq 2.6, the dynamics (eq 2.7), energies, A and B.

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
        CartPendulum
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

    # --------------------------------------------------------------- dynamics
    def accelerations(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray | float,
                      Qe: np.ndarray | None = None) -> np.ndarray:
        """q̈ = D⁻¹(H u + Qe − Cθ̇ − G − Fθ̇) (eq 2.7), shape ``(..., n_q)``.

        Entry by entry (N is small), on floats for one state, on component arrays for a
        batch; D is SPD: unpivoted LDLᵀ (:func:`~invpend_ros.physics.kernel.accelerations_from`).

        Parameters
        ----------
        q, qd : numpy.ndarray
            Coordinates q (m, rad) and rates q̇ (m/s, rad/s), shape ``(..., n_q)``.
        u : numpy.ndarray or float
            Cart force in N, shape ``(...)``.
        Qe : numpy.ndarray, optional
            Generalised force besides H u (N, N·m), shape ``(..., n_q)``, e.g. a torque on
            link 1 (:func:`invpend_ros.plant.actuation.pivot_torque`).

        Returns
        -------
        numpy.ndarray
            q̈ in m/s² and rad/s², the broadcast batch shape + ``(n_q,)``.
        """
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        if q.ndim == 1 and qd.ndim == 1 and np.ndim(u) == 0 and np.ndim(Qe) <= 1:
            Qf = None if Qe is None else [float(v) for v in Qe]
            return np.array(self._accelerations(q.tolist(), qd.tolist(), float(u), math.sin,
                                                math.cos, Qf))
        shape = np.broadcast_shapes(q.shape[:-1], qd.shape[:-1], np.shape(u),
                                    () if Qe is None else np.shape(Qe)[:-1])
        qs = [np.ascontiguousarray(np.broadcast_to(q[..., i], shape)) for i in range(self.n_q)]
        qds = [np.ascontiguousarray(np.broadcast_to(qd[..., i], shape)) for i in range(self.n_q)]
        Qs = None if Qe is None else [np.asarray(Qe)[..., i] for i in range(self.n_q)]
        return np.stack(self._accelerations(qs, qds, u, np.sin, np.cos, Qs), axis=-1)

    def accelerations_floats(self, q: list, qd: list, u: float,
                             Qe: list | None = None) -> list:
        """q̈ of eq 2.7 for one state on Python floats (lists in, list out; ``Qe`` optional).

        The arithmetic of :meth:`accelerations` without its array conversions, which cost more
        than the arithmetic for one state: the plant's RK4 inner loop calls this.

        Parameters
        ----------
        q, qd : list of float
            q (m, rad) and q̇ (m/s, rad/s), n_q entries each.
        u : float
            Cart force in N.
        Qe : list of float, optional
            Generalised force besides H u, n_q entries.

        Returns
        -------
        list of float
            q̈ (m/s², rad/s²), n_q entries.
        """
        return self._accelerations(q, qd, u, math.sin, math.cos, Qe)

    def _accelerations(self, q: list, qd: list, u: Any, sin: Any, cos: Any,
                       Qe: list | None = None) -> list:
        return accelerations_from(self._coef, q, qd, u, sin, cos, Qe)

    def dynamics(self, x: np.ndarray, u: np.ndarray | float = 0.0,
                 Qe: np.ndarray | None = None) -> np.ndarray:
        """First-order form ẋ = f(x, u, Qe) = [q̇; q̈] (eq 2.7), broadcasting over leading axes.

        Parameters
        ----------
        x : numpy.ndarray
            State [q, q̇], shape ``(..., n_x)``.
        u : numpy.ndarray or float, optional
            Cart force in N, shape ``(...)``.
        Qe : numpy.ndarray, optional
            Generalised force besides H u, shape ``(..., n_q)`` (:meth:`accelerations`).

        Returns
        -------
        numpy.ndarray
            ẋ = [q̇, q̈], the broadcast batch shape + ``(n_x,)``.
        """
        x = np.asarray(x, dtype=float)
        n = self.n_q
        q, qd = x[..., :n], x[..., n:]
        qdd = self.accelerations(q, qd, u, Qe)
        return np.concatenate([np.broadcast_to(qd, qdd.shape), qdd], axis=-1)

    # ----------------------------------------------------------------- energy
    def kinetic_energy(self, x: np.ndarray) -> np.ndarray:
        """T = ½ q̇ᵀ D(θ) q̇ in J (E_kin of eq 2.2).

        Parameters
        ----------
        x : numpy.ndarray
            State [q, q̇], shape ``(..., n_x)``.

        Returns
        -------
        numpy.ndarray
            T in J, shape ``(...)``.
        """
        x = np.asarray(x, dtype=float)
        n = self.n_q
        qd = x[..., n:]
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, self.mass_matrix(x[..., :n]), qd)

    def potential_energy(self, x: np.ndarray) -> np.ndarray:
        """V = g Σ m_i y_i = g Σ h_i cos θ_i in J (zero at the pivot height; E_pot of eq 2.2).

        Parameters
        ----------
        x : numpy.ndarray
            State [q, q̇], shape ``(..., n_x)``; only the angles enter.

        Returns
        -------
        numpy.ndarray
            V in J, shape ``(...)``.
        """
        x = np.asarray(x, dtype=float)
        return self.gravity * np.sum(self._h * np.cos(x[..., 1:self.n_q]), axis=-1)

    def energy(self, x: np.ndarray) -> np.ndarray:
        """Total mechanical energy T + V in J.

        Parameters
        ----------
        x : numpy.ndarray
            State [q, q̇], shape ``(..., n_x)``.

        Returns
        -------
        numpy.ndarray
            E = T + V in J, shape ``(...)``.
        """
        return self.kinetic_energy(x) + self.potential_energy(x)

    def upright_energy(self) -> float:
        """Energy of the upright equilibrium at rest, g Σ h_i, in J.

        Returns
        -------
        float
            E_up = V(θ = 0) in J.
        """
        return float(self.gravity * np.sum(self._h))

    # ----------------------------------------------------------- linearisation
    def linearize(self) -> tuple[np.ndarray, np.ndarray]:
        """Analytic A, B of ẋ ≈ A x + B u at the upright equilibrium x = 0, u = 0.

        C(θ, θ̇)θ̇ is quadratic in θ̇ and drops out; ∂G/∂θ = −g diag(0, h); so
        A = [[0, I], [D₀⁻¹ g diag(0, h), −D₀⁻¹ F]], B = [0; D₀⁻¹ H].

        Returns
        -------
        A : numpy.ndarray
            ∂f/∂x at the upright, shape ``(n_x, n_x)``.
        B : numpy.ndarray
            ∂f/∂u at the upright, shape ``(n_x, 1)``.
        """
        n = self.n_q
        D0 = self.mass_matrix(np.zeros(n))
        dG = np.diag(np.concatenate([[0.0], -self.gravity * self._h]))
        Dinv = np.linalg.inv(D0)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -Dinv @ dG
        A[n:, n:] = -Dinv @ self._friction
        B = np.zeros((2 * n, 1))
        B[n:, 0] = Dinv @ self.input_vector
        return A, B

    def joint_names(self) -> list[str]:
        """ROS joint names: ``cart``, ``pole1``, …, ``poleN``.

        Returns
        -------
        list of str
            N + 1 names in the order of q.
        """
        return ["cart"] + [f"pole{i + 1}" for i in range(self.n_links)]


def uniform_rods(cart_mass: float, link_masses: Sequence[float], link_lengths: Sequence[float],
                 **kwargs: object) -> CartPendulum:
    """Build links as uniform rods: l = L/2, I = m L²/12 (seed 000 §2.1, Bogdanov 2004).

    Parameters
    ----------
    cart_mass : float
        m_0 in kg.
    link_masses, link_lengths : sequence of float
        m_i in kg and L_i in m, bottom link first.
    **kwargs
        Further :class:`CartPendulum` fields (friction, gravity).

    Returns
    -------
    CartPendulum
        The model of eq 2.6 with these links.
    """
    m = np.asarray(link_masses, dtype=float)
    L = np.asarray(link_lengths, dtype=float)
    return CartPendulum(cart_mass, tuple(m), tuple(L), tuple(L / 2), tuple(m * L ** 2 / 12),
                        **kwargs)


def point_masses(cart_mass: float, link_masses: Sequence[float], link_lengths: Sequence[float],
                 **kwargs: object) -> CartPendulum:
    """Build point-mass bobs at the ends of massless rods: l = L, I = 0 (seed 002 PIC).

    Parameters
    ----------
    cart_mass : float
        m_0 in kg.
    link_masses, link_lengths : sequence of float
        m_i in kg and L_i in m, bottom link first.
    **kwargs
        Further :class:`CartPendulum` fields (friction, gravity).

    Returns
    -------
    CartPendulum
        The model of eq 2.6 with these links.
    """
    m = np.asarray(link_masses, dtype=float)
    L = np.asarray(link_lengths, dtype=float)
    return CartPendulum(cart_mass, tuple(m), tuple(L), tuple(L), tuple(np.zeros_like(m)),
                        **kwargs)


def default_single() -> CartPendulum:
    """Return the seed-002 PIC: cart 5 kg, pole 1 kg, 2 m (uniform rod), b = 1 N·s/m.

    Returns
    -------
    CartPendulum
        The model.
    """
    return uniform_rods(5.0, [1.0], [2.0], cart_friction=1.0)


def default_double() -> CartPendulum:
    """Return the DPIC of Bogdanov 2004 (seed 000 ref [9]).

    Uniform rods: m0 1.5, m1 0.5, m2 0.75 kg; L 0.5, 0.75 m.

    Returns
    -------
    CartPendulum
        The model.
    """
    return uniform_rods(1.5, [0.5, 0.75], [0.5, 0.75])


def default_triple() -> CartPendulum:
    """Return the triple pendulum: the DPIC with a third 0.5 kg, 0.5 m rod on top.

    Returns
    -------
    CartPendulum
        The model.
    """
    return uniform_rods(1.5, [0.5, 0.75, 0.5], [0.5, 0.75, 0.5])


def default_model(n_links: int) -> CartPendulum:
    """Return the default model with 1, 2 or 3 links.

    Parameters
    ----------
    n_links : int
        Number of links N (1, 2 or 3).

    Returns
    -------
    CartPendulum
        :func:`default_single`, :func:`default_double` or :func:`default_triple`.

    Raises
    ------
    ValueError
        For any other number of links.
    """
    try:
        return {1: default_single, 2: default_double, 3: default_triple}[n_links]()
    except KeyError:
        raise ValueError(f"model: no default for {n_links} links (1, 2 or 3)") from None
