"""stats.percentiles: the percentile helper the tools and benchmarks share (type 7)."""

import math

import numpy as np
import pytest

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
