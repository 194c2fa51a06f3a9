"""Fixed-step RK4 with the force held over each control period (zero-order hold).

The physics step ``h = T / substeps`` divides the control period ``T``.  Everything broadcasts
over leading batch axes, so the same code steps one state or a batch of them (region-of-
attraction sweeps, Monte-Carlo runs).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

Dynamics = Callable[[np.ndarray, np.ndarray | float], np.ndarray]


def rk4_step(f: Dynamics, x: np.ndarray, u: np.ndarray | float, h: float) -> np.ndarray:
    """One classical Runge-Kutta step of ẋ = f(x, u) with u constant over the step."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def zoh_step(f: Dynamics, x: np.ndarray, u: np.ndarray | float, period: float,
             substeps: int = 1) -> np.ndarray:
    """Advance one control period with u held constant, in ``substeps`` RK4 steps."""
    if substeps < 1:
        raise ValueError(f"substeps: must be >= 1, got {substeps}")
    h = period / substeps
    for _ in range(substeps):
        x = rk4_step(f, x, u, h)
    return x


def substeps_for(physics_rate: float, control_rate: float) -> int:
    """Physics steps per control period (the physics rate is a multiple of the control rate)."""
    if control_rate <= 0 or physics_rate <= 0:
        raise ValueError("physics_rate, control_rate: must be positive")
    ratio = physics_rate / control_rate
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-9 * ratio:
        raise ValueError(f"physics_rate: {physics_rate:g} Hz is not a whole multiple of "
                         f"control_rate {control_rate:g} Hz")
    return k


def simulate(f: Dynamics, x0: np.ndarray, policy: Callable[[np.ndarray, int], np.ndarray],
             period: float, steps: int, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop run: ``u_k = policy(x_k, k)`` held for one period, for ``steps`` periods.

    Returns the states ``(steps + 1, ..., n_x)`` and forces ``(steps, ...)``.
    """
    x = np.asarray(x0, dtype=float)
    xs = np.empty((steps + 1,) + x.shape)
    us = np.empty((steps,) + x.shape[:-1])
    xs[0] = x
    for k in range(steps):
        u = policy(x, k)
        us[k] = u
        x = zoh_step(f, x, u, period, substeps)
        xs[k + 1] = x
    return xs, us


def rk4_step_floats(acc: Callable[[list, list, float], list], x: list, u: float,
                    h: float) -> list:
    """:func:`rk4_step` for one state on Python floats (bit-identical, a few times faster).

    ``acc(q, qd, u)`` returns q̈ as a list; x = [q, q̇] is a list of floats.  The arithmetic is
    :func:`rk4_step`'s, operation by operation, so the result equals it to the last bit while
    skipping numpy's per-call overhead on 4- to 8-element arrays (the plant's hot path).
    """
    n = len(x) // 2
    hh = 0.5 * h

    def f(y: list) -> list:
        return y[n:] + acc(y[:n], y[n:], u)

    k1 = f(x)
    k2 = f([a + hh * b for a, b in zip(x, k1)])
    k3 = f([a + hh * b for a, b in zip(x, k2)])
    k4 = f([a + h * b for a, b in zip(x, k3)])
    h6 = h / 6.0
    return [a + h6 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
