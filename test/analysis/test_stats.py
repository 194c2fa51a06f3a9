"""stats.percentiles and angles.wrap_angle: the core helpers the tools and benchmarks share."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from invpend_ros.physics.angles import wrap_angle
from invpend_ros.analysis.stats import percentiles


def test_percentiles_type7_over_finite_values():
    """Linear between closest ranks: p50 of 1..4 is 2.5, p99 is 1 + 0.99·3 (worked by hand)."""
    assert percentiles([4.0, 1.0, 3.0, 2.0]) == [2.5, pytest.approx(3.97)]
    got = percentiles([1.0, None, math.nan, math.inf, 3.0], (0.0, 50.0, 100.0))
    assert got == [1.0, 2.0, 3.0]
    assert percentiles(np.array([[1.0, 2.0], [3.0, np.nan]]), (100.0,)) == [3.0]


def test_percentiles_of_nothing_are_none():
    """No finite sample: one None per percentile asked for."""
    assert percentiles([], (50.0, 99.0, 100.0)) == [None, None, None]
    assert percentiles([None, math.nan]) == [None, None]


def test_wrap_angle_half_open_interval():
    """(−π, π]: ±π map to π, 3π/2 to −π/2; a scalar stays a scalar."""
    np.testing.assert_allclose(wrap_angle(np.array([math.pi, -math.pi, 1.5 * math.pi, 7.0])),
                               [math.pi, math.pi, -0.5 * math.pi, 7.0 - 2 * math.pi])
    assert np.ndim(wrap_angle(0.25)) == 0 and wrap_angle(0.25) == pytest.approx(0.25)


def test_shared_core_helpers_import_no_rclpy():
    """stats, angles and paramfile stay ROS-free."""
    code = ("import sys; import invpend_ros.analysis.stats, invpend_ros.physics.angles, "
            "invpend_ros.params.files; "
            "bad = [m for m in sys.modules if m.startswith(('rclpy', 'rcl_', 'sensor_msgs'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    assert result.returncode == 0, result.stdout + result.stderr
