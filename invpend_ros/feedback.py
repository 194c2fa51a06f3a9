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
        n = design.K.shape[1]
        self._k = np.ascontiguousarray(design.K[0])
        self._xbar = np.zeros(n)
        self._err = np.zeros(n)
        self.w = np.zeros(n)
        self.z = 0.0
        self.saturated = False

    def retune(self, design: Design, setpoint: float, force_limit: float) -> None:
        """Swap in a new design and limits, keeping the integrator state."""
        self.design = design
        self._k = np.ascontiguousarray(design.K[0])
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
        d = self.design
        self._xbar[0] = self.setpoint
        np.subtract(x_hat, self._xbar, out=self._err)
        u = -float(self._k @ self._err)
        if d.integral == "seed":
            u -= float(d.K_I @ self.w)
        elif d.integral == "lqi":
            u -= d.k_z * self.z
        u_sat = self.saturate(u)
        self.saturated = u_sat != u
        if d.integral == "seed":
            dw = d.period * self._err
            # integrate only where doing so does not push u further into saturation
            if not self.saturated or np.sign(-float(d.K_I @ dw)) != np.sign(u):
                self.w += dw
        elif d.integral == "lqi":
            dz = d.period * float(self._err[0])
            if not self.saturated or np.sign(-d.k_z * dz) != np.sign(u):
                self.z += dz
        return u_sat

    def saturate(self, u: float) -> float:
        """Clip to ±force_limit (0 disables the limit)."""
        if self.force_limit > 0.0:
            return min(max(u, -self.force_limit), self.force_limit)
        return u
