"""The per-value checks: matrices from lists, gap thresholds; one line naming the parameter."""

import numpy as np
import pytest

from invpend_ros.params.checks import as_matrix, ConfigError, gap_threshold


def rejects(match, builder, *args):
    with pytest.raises(ConfigError, match=match) as info:
        builder(*args)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_matrix_diagonal_or_full():
    np.testing.assert_array_equal(as_matrix("Q", [1.0, 2.0], 2), np.diag([1.0, 2.0]))
    np.testing.assert_array_equal(as_matrix("Q", [1.0, 2.0, 3.0, 4.0], 2),
                                  [[1.0, 2.0], [3.0, 4.0]])


@pytest.mark.parametrize("values, match", [
    ([[1.0, 2.0], [3.0, 4.0]], None),                   # 2-D is read row-major
    ([[[1.0]], [[2.0]]], r"^Q: expected a list of numbers$"),
    ([[1.0, 2.0], [3.0]], r"^Q: expected a list of numbers$"),
    (["big", 1.0], r"^Q: expected a list of numbers$"),
])
def test_as_matrix_shapes(values, match):
    if match is None:
        np.testing.assert_array_equal(as_matrix("Q", values, 2), [[1.0, 2.0], [3.0, 4.0]])
    else:
        rejects(match, as_matrix, "Q", values, 2)


def test_gap_threshold_needs_two_periods():
    assert gap_threshold("reinit_gap", 0.1, 0.01) == 0.1
    assert gap_threshold("reset_gap", 0.002, 0.001) == 0.002
    rejects(r"^reinit_gap: 0\.015 s is shorter than two control periods \(0\.02 s\)$",
            gap_threshold, "reinit_gap", 0.015, 0.01)
    rejects(r"^reset_gap: must be positive", gap_threshold, "reset_gap", 0.0, 0.01)
    rejects(r"^reset_gap: must be finite", gap_threshold, "reset_gap", float("nan"), 0.01)
