"""Angle arithmetic shared by the controller's swing-up and the run metrics.  No rclpy."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(theta: np.ndarray | float) -> np.ndarray | float:
    """
    Wrap angles to (−π, π].

    Parameters
    ----------
    theta : array_like or float
        Angles in rad.

    Returns
    -------
    numpy.ndarray or float
        ``π − ((π − θ) mod 2π)``, which maps π and −π to π.
    """
    return math.pi - np.mod(math.pi - np.asarray(theta, dtype=float), 2.0 * math.pi)
