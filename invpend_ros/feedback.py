"""Runtime state-feedback law with integral action, saturation and anti-windup (seed 002 §4).

``u = −K (x̂ − x̄) − K_I w`` with ``w⁺ = w + T (x̂ − x̄)`` (seed form, eq 20), or
``u = −K (x̂ − x̄) − k_z z`` with ``z⁺ = z + T (x̂_cart − x_sp)`` (LQI), where
``x̄ = [x_sp, 0, …]``.  Anti-windup is conditional integration: while the force is
saturated, the integrator is not advanced in the direction that deepens the saturation.
"""

from __future__ import annotations

import numpy as np

from invpend_ros.design import Design


class Controller:
    """Discrete LQR/LQI controller; one :meth:`step` per control period."""

    def __init__(self, design: Design, setpoint: float = 0.0, force_limit: float = 0.0) -> None:
        """Start from a zero integrator state."""
        self.design = design
        self.setpoint = float(setpoint)
        self.force_limit = float(force_limit)
        self.w = np.zeros(design.K.shape[1])
        self.z = 0.0
        self.saturated = False

    def retune(self, design: Design, setpoint: float, force_limit: float) -> None:
        """Swap in a new design and limits, keeping the integrator state."""
        self.design = design
        self.setpoint = float(setpoint)
        self.force_limit = float(force_limit)
        if design.integral != "seed":
            self.w[:] = 0.0
        if design.integral != "lqi":
            self.z = 0.0

    def reset(self) -> None:
        """Clear the integrator (a re-acquired loop starts afresh)."""
        self.w[:] = 0.0
        self.z = 0.0
        self.saturated = False

    def step(self, x_hat: np.ndarray) -> float:
        """Force for this period from the state estimate; advances the integrator."""
        u, sat, self.w, z = step_batch(self.design, x_hat, self.w, self.z, self.setpoint,
                                       self.force_limit)
        self.z = float(z)
        self.saturated = bool(sat)
        return float(u)

    def saturate(self, u: float) -> float:
        """Clip to ±force_limit (0 disables the limit)."""
        if self.force_limit > 0.0:
            return min(max(u, -self.force_limit), self.force_limit)
        return u


def saturate_batch(u: np.ndarray, force_limit: float) -> np.ndarray:
    """Clip each force to ±force_limit (0 disables the limit)."""
    if force_limit > 0.0:
        return np.minimum(np.maximum(u, -force_limit), force_limit)
    return u


def step_batch(design: Design, x_hat: np.ndarray, w: np.ndarray, z: np.ndarray | float,
               setpoint: float = 0.0, force_limit: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One period of the law above for a batch of estimates ``x_hat`` of shape ``(..., n)``.

    ``u = −K e − K_I w`` (seed) or ``u = −K e − k_z z`` (LQI), ``e = x̂ − x̄``, clipped to
    ±force_limit; the integrator advances by ``T e`` (seed) or ``T e_0`` (LQI) except where
    the force is saturated and advancing would push it further into saturation.  ``w`` has
    shape ``(..., n)`` and ``z`` shape ``(...)``.  Pure: returns
    ``(u_sat, saturated, w_next, z_next)``.  :meth:`Controller.step` is this on one state.
    """
    err = np.array(x_hat, dtype=float)
    err[..., 0] -= setpoint
    u = -(err @ design.K[0])
    if design.integral == "seed":
        u = u - w @ design.K_I
    elif design.integral == "lqi":
        u = u - design.k_z * z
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
