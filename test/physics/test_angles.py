"""angles.wrap_angle: the half-open interval (−π, π], arrays and scalars."""

import math

import numpy as np
import pytest

from invpend_ros.physics.angles import wrap_angle


def test_wrap_angle():
    th = np.array([0.0, math.pi, -math.pi, 2 * math.pi + 0.1, -3 * math.pi / 2, 7.0])
    w = wrap_angle(th)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(w, [0.0, math.pi, math.pi, 0.1, math.pi / 2, 7.0 - 2 * math.pi],
                               atol=1e-12)


def test_wrap_angle_half_open_interval():
    """(−π, π]: ±π map to π, 3π/2 to −π/2; a scalar stays a scalar."""
    np.testing.assert_allclose(wrap_angle(np.array([math.pi, -math.pi, 1.5 * math.pi, 7.0])),
                               [math.pi, math.pi, -0.5 * math.pi, 7.0 - 2 * math.pi])
    assert np.ndim(wrap_angle(0.25)) == 0 and wrap_angle(0.25) == pytest.approx(0.25)
