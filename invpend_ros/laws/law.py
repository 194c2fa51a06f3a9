"""What every control law offers the controller node: one typed protocol.

A law turns the state estimate into a force once per control period (``step``), clears its
memory when the loop is re-acquired (``reset``), takes a new design live (``retune``) and
says which of its modes it is in (``mode``, ``switches``) and whether it clipped the last
force (``saturated``).  The laws are :class:`invpend_ros.laws.feedback.Controller` (LQR/LQI
balance, seed 002 §4) and :class:`invpend_ros.laws.swingup.SwingUpController` (energy
swing-up, then balance); :data:`invpend_ros.assembly.designed_loop.LAWS` chooses one.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from invpend_ros.design.lqr import Design


class Law(Protocol):
    """A control law stepped by the controller node (structural: no base class needed).

    Attributes
    ----------
    design : Design
        The balance design in use (K, k_z, K_I, K_u, T).
    setpoint : float
        Cart set-point x_sp, m.
    force_limit : float
        |u| ≤ force_limit, N (0: none).
    z : float
        LQI integrator state.
    mode : str
        The law's current mode, e.g. ``balance`` or ``swingup``.
    switches : int
        Mode changes since start.
    saturated : bool
        Whether the last force was clipped to the limit.
    """

    design: Design          # the balance design in use (K, k_z, K_I, K_u, T)
    setpoint: float         # cart set-point x_sp, m
    force_limit: float      # |u| ≤ force_limit, N (0: none)
    z: float                # LQI integrator state
    mode: str               # the law's current mode, e.g. "balance" or "swingup"
    switches: int           # mode changes since start
    saturated: bool         # whether the last force was clipped to the limit

    def step(self, x_hat: np.ndarray) -> float:
        """Return this period's force u (N) from the estimate x̂; advance the law's state.

        Parameters
        ----------
        x_hat : numpy.ndarray
            State estimate ``[q, q̇]``, shape ``(n_x,)``.

        Returns
        -------
        float
            The force u in N, within ±force_limit.
        """

    def reset(self) -> None:
        """Clear the law's memory (integrators, past forces, mode)."""

    def retune(self, design: Design, setpoint: float, force_limit: float,
               settings: Any = None) -> None:
        """Swap in a new design, set-point, limit and the law's own settings (None: keep).

        Parameters
        ----------
        design : Design
            New balance design.
        setpoint : float
            Cart set-point x_sp, m.
        force_limit : float
            Saturation of |u| in N; 0 for none.
        settings : Any, optional
            The law's own settings (swing-up: its resolved
            :class:`~invpend_ros.laws.swingup.SwingUpSettings`); None keeps them.
        """
