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
    """
    One classical Runge-Kutta step of ẋ = f(x, u) with u constant over the step.

    Integrates the first-order form of the equations of motion (seed 000 eq 2.7).

    Parameters
    ----------
    f : callable
        ``f(x, u)`` returns ẋ, broadcasting over leading batch axes of ``x``.
    x : numpy.ndarray
        State(s) at the start of the step.
    u : numpy.ndarray or float
        Input held over the step.
    h : float
        Step length (s).

    Returns
    -------
    numpy.ndarray
        x + h/6 · (k₁ + 2k₂ + 2k₃ + k₄), the state(s) after the step.
    """
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def zoh_step(f: Dynamics, x: np.ndarray, u: np.ndarray | float, period: float,
             substeps: int = 1) -> np.ndarray:
    """
    Advance one control period with u held constant (zero-order hold), in RK4 steps.

    Parameters
    ----------
    f : callable
        ``f(x, u)`` returns ẋ (seed 000 eq 2.7).
    x : numpy.ndarray
        State(s) at the start of the period.
    u : numpy.ndarray or float
        Input held over the period.
    period : float
        Control period T (s).
    substeps : int
        RK4 steps of length ``T / substeps``; at least 1 (ValueError otherwise).

    Returns
    -------
    numpy.ndarray
        The state(s) one period later.
    """
    if substeps < 1:
        raise ValueError(f"substeps: must be >= 1, got {substeps}")
    h = period / substeps
    for _ in range(substeps):
        x = rk4_step(f, x, u, h)
    return x


def rk4_step_floats(acc: Callable[[list, list, float], list], x: list, u: float,
                    h: float) -> list:
    """
    :func:`rk4_step` for one state on Python floats (bit-identical, a few times faster).

    The arithmetic is :func:`rk4_step`'s, operation by operation, so the result equals it to
    the last bit while skipping numpy's per-call overhead on 4- to 8-element arrays (the
    plant's hot path).

    Parameters
    ----------
    acc : callable
        ``acc(q, qd, u)`` returns q̈ as a list (seed 000 eq 2.6 solved for q̈).
    x : list of float
        The state [q, q̇].
    u : float
        Input held over the step.
    h : float
        Step length (s).

    Returns
    -------
    list of float
        The state after the step.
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
