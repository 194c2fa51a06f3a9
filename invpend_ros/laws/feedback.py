"""Runtime state-feedback law with integral action, saturation and anti-windup (seed 002 §4).

``u = −K (x̂ − x̄) − K_I w`` with ``w⁺ = w + T (x̂ − x̄)`` (seed form, eq 20), or
``u = −K (x̂ − x̄) − k_z z`` with ``z⁺ = z + T (x̂_cart − x_sp)`` (LQI), where
``x̄ = [x_sp, 0, …]``.  Anti-windup is conditional integration: while the force is
saturated, the integrator is not advanced in the direction that deepens the saturation.
A design for an input delay adds ``−K_u · p``, p = [u[k−1], …, u[k−N]] the forces sent
(after the limit), kept here newest first.
"""

from __future__ import annotations

import numpy as np

from invpend_ros.design.lqr import Design


class Controller:
    """Discrete LQR/LQI controller; one :meth:`step` per control period.

    Parameters
    ----------
    design : Design
        Gains K, K_I (seed 002 eq 20) or k_z (LQI), and K_u for an input delay.
    setpoint : float, optional
        Cart position set-point x_sp (m).
    force_limit : float, optional
        Saturation ±force_limit (N); 0 disables it.
    """

    #: The balance law has one mode and never switches (:class:`invpend_ros.laws.law.Law`).
    mode = "balance"
    switches = 0

    def __init__(self, design: Design, setpoint: float = 0.0, force_limit: float = 0.0) -> None:
        """Start from a zero integrator state."""
        self.design = design
        self.setpoint = float(setpoint)
        self.force_limit = float(force_limit)
        self.w = np.zeros(design.K.shape[1])
        self.z = 0.0
        self.saturated = False
        self.u_past = np.zeros(design.K_u.size)

    def retune(self, design: Design, setpoint: float, force_limit: float,
               settings: None = None) -> None:
        """Swap in a new design and limits, keeping the integrator state.

        An integrator the new design does not use is cleared (w unless seed form, z unless
        LQI), and the past forces p start from zero if the number of delay states changes.

        Parameters
        ----------
        design : Design
            New gains K, K_I or k_z, K_u and period T.
        setpoint : float
            Cart position set-point x_sp (m).
        force_limit : float
            Saturation ±force_limit (N); 0 disables it.
        settings : None, optional
            The balance law has no settings of its own (the :class:`~invpend_ros.laws.law.Law`
            signature); anything else is a ValueError.
        """
        if settings is not None:
            raise ValueError(f"balance law: no law settings expected, got {settings!r}")
        self.design = design
        self.setpoint = float(setpoint)
        self.force_limit = float(force_limit)
        if design.integral != "seed":
            self.w[:] = 0.0
        if design.integral != "lqi":
            self.z = 0.0
        if design.K_u.size != self.u_past.size:
            self.u_past = np.zeros(design.K_u.size)

    def reset(self) -> None:
        """Clear the integrator (a re-acquired loop starts afresh)."""
        self.w[:] = 0.0
        self.z = 0.0
        self.saturated = False
        self.u_past[:] = 0.0

    def step(self, x_hat: np.ndarray) -> float:
        """Force for this period from the state estimate; advances the integrator.

        u = −K (x̂ − x̄) minus the integral term (and −K_u p), clipped to ±force_limit, by
        :func:`step_batch`; sets :attr:`saturated` and records u in the past forces p.

        Parameters
        ----------
        x_hat : numpy.ndarray
            State estimate x̂, shape ``(n,)`` (m, rad, m/s, rad/s).

        Returns
        -------
        float
            Saturated force u in N.
        """
        u, sat, self.w, z = step_batch(self.design, x_hat, self.w, self.z, self.setpoint,
                                       self.force_limit, self.u_past)
        self.z = float(z)
        if self.u_past.size:
            self.u_past = np.concatenate([[float(u)], self.u_past[:-1]])
        self.saturated = bool(sat)
        return float(u)

    def saturate(self, u: float) -> float:
        """Clip to ±force_limit (0 disables the limit).

        Parameters
        ----------
        u : float
            Force in N.

        Returns
        -------
        float
            min(max(u, −force_limit), force_limit), or u without a limit.
        """
        if self.force_limit > 0.0:
            return min(max(u, -self.force_limit), self.force_limit)
        return u


def saturate_batch(u: np.ndarray, force_limit: float) -> np.ndarray:
    """Clip each force to ±force_limit (0 disables the limit).

    Parameters
    ----------
    u : numpy.ndarray
        Forces (N), any shape.
    force_limit : float
        Saturation limit (N); 0 disables it.

    Returns
    -------
    numpy.ndarray
        The clipped forces, shape of ``u``.
    """
    if force_limit > 0.0:
        return np.minimum(np.maximum(u, -force_limit), force_limit)
    return u


def step_batch(design: Design, x_hat: np.ndarray, w: np.ndarray, z: np.ndarray | float,
               setpoint: float = 0.0, force_limit: float = 0.0,
               u_past: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One period of the law above for a batch of estimates ``x_hat`` of shape ``(..., n)``.

    ``u = −K e − K_I w`` (seed) or ``u = −K e − k_z z`` (LQI), ``e = x̂ − x̄``, clipped to
    ±force_limit; the integrator advances by ``T e`` (seed) or ``T e_0`` (LQI) except where
    the force is saturated and advancing would push it further into saturation.  ``w`` has
    shape ``(..., n)`` and ``z`` shape ``(...)``; a delay design (``design.K_u`` not empty)
    also subtracts ``u_past @ K_u``, ``u_past`` of shape ``(..., N)`` the forces already sent,
    newest first (the caller shifts it).  Pure: returns
    ``(u_sat, saturated, w_next, z_next)``.  :meth:`Controller.step` is this on one state.

    Parameters
    ----------
    design : Design
        Gains K, K_I (seed 002 integral action) or k_z (LQI), K_u, and the period T.
    x_hat : numpy.ndarray
        State estimates, shape ``(..., n)``.
    w : numpy.ndarray
        Seed integrator states, shape ``(..., n)``.
    z : numpy.ndarray or float
        LQI integrator states, shape ``(...)``.
    setpoint : float, optional
        Cart position set-point x_sp (m).
    force_limit : float, optional
        Saturation limit (N); 0 disables it.
    u_past : numpy.ndarray or None, optional
        Forces already sent, shape ``(..., N)``, newest first; needed when K_u is not empty.

    Returns
    -------
    u_sat : numpy.ndarray
        Saturated forces, shape ``(...)``.
    saturated : numpy.ndarray
        Where the limit clipped the force, boolean, shape ``(...)``.
    w_next : numpy.ndarray
        Advanced seed integrator states.
    z_next : numpy.ndarray
        Advanced LQI integrator states.
    """
    err = np.array(x_hat, dtype=float)
    err[..., 0] -= setpoint
    u = -(err @ design.K[0])
    if design.integral == "seed":
        u = u - w @ design.K_I
    elif design.integral == "lqi":
        u = u - design.k_z * z
    if design.K_u.size:
        u = u - np.asarray(u_past, dtype=float) @ design.K_u
    u_sat = saturate_batch(u, force_limit)
    saturated = u_sat != u
    # advance unless saturated and the increment's effect on u has the sign of u (deepens it)
    if design.integral == "seed":
        dw = design.period * err
        keep = ~saturated | ((dw @ design.K_I) * u >= 0.0)
        w = w + dw * keep[..., None]
    elif design.integral == "lqi":
        dz = design.period * err[..., 0]
        keep = ~saturated | ((design.k_z * dz) * u >= 0.0)
        z = z + dz * keep
    return u_sat, saturated, w, z
