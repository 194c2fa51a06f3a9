"""Pure unit tests of the run metrics (no ROS)."""

import math

import numpy as np
import pytest

from invpend_ros.analysis import run_metrics as s

T = 0.01


def _run(theta_of_t, x_of_t=lambda t: 0.0 * t, duration=5.0):
    t = np.arange(0.0, duration + T / 2, T)
    true = np.column_stack([x_of_t(t), theta_of_t(t), np.zeros_like(t), np.zeros_like(t)])
    return t, true


def test_decaying_run_is_stabilised_and_settles():
    t, true = _run(lambda t: 0.1 * np.exp(-2 * t) * np.cos(3 * t))
    ok, why = s.stabilised(t, s.angles(true), true[:, 0], 0.0)
    assert ok, why
    ts = s.settling_time(t, s.angles(true), 0.02)
    # envelope 0.1 e^{-2t} < 0.02 from t = ln 5 / 2 ≈ 0.80 s on
    assert 0.3 < ts <= math.log(5) / 2 + T


def test_settling_time_edge_cases():
    t = np.arange(5) * 0.1
    assert s.settling_time(t, np.zeros((5, 1))) == 0.0
    assert s.settling_time(t, np.array([[0.1], [0.0], [0.03], [0.0], [0.0]])) == \
        pytest.approx(0.2)
    assert s.settling_time(t, np.array([[0.0], [0.0], [0.0], [0.0], [0.03]])) is None
    assert s.settling_time(t, np.array([[0.0], [np.nan], [0.0], [0.0], [0.0]])) == \
        pytest.approx(0.1)
    assert s.settling_time(np.zeros(0), np.zeros((0, 1))) is None
    # any link counts
    two = np.zeros((5, 2))
    two[3, 1] = -0.05
    assert s.settling_time(t, two) == pytest.approx(0.3)


def test_not_stabilised_reasons():
    t, true = _run(lambda t: 0.06 + 0.0 * t)
    ok, why = s.stabilised(t, s.angles(true), true[:, 0], 0.0)
    assert not ok and "max |θ|" in why
    t, true = _run(lambda t: 0.0 * t, lambda t: 0.2 + 0.0 * t)
    ok, why = s.stabilised(t, s.angles(true), true[:, 0], 0.0)
    assert not ok and "setpoint" in why
    ok, _ = s.stabilised(t, s.angles(true), true[:, 0], 0.2)
    assert ok
    ok, why = s.stabilised(t[:100], s.angles(true)[:100], true[:100, 0], 0.0)
    assert not ok and "shorter" in why
    ok, why = s.stabilised(t, s.angles(true), true[:, 0], 0.0, fell=True)
    assert not ok and "fell" in why


def test_only_final_window_matters():
    t, true = _run(lambda t: np.where(t < 2.5, 0.5, 0.01))
    ok, _ = s.stabilised(t, s.angles(true), true[:, 0], 0.0)
    assert ok
    t, true = _run(lambda t: np.where(t < 3.5, 0.0, 0.06))
    ok, _ = s.stabilised(t, s.angles(true), true[:, 0], 0.0)
    assert not ok


def test_fall_detection_and_summary_reason():
    t, true = _run(lambda t: 0.5 * t)
    assert s.fall_step(s.angles(true), math.pi / 2) == int(np.ceil((math.pi / 2) / (0.5 * T)))
    out = s.summarize(t, true, true, np.zeros_like(t))
    assert out["fell"] and not out["stabilised"] and "fell" in out["stabilised_reason"]
    out = s.summarize(t, true, true, np.zeros_like(t), thresholds=s.Thresholds(fall_angle=5.0))
    assert not out["fell"]
    out = s.summarize(*_run(lambda t: 0 * t), _run(lambda t: 0 * t)[1], np.zeros(501),
                      plant_failure="track limit")
    assert out["fell"] and out["stabilised_reason"] == \
        "the plant reported a failure: track limit"


def test_rms_error_joins_and_wraps():
    true = np.zeros((4, 4))
    est = np.array([[1.0, 0.0, 0, 0], [1.0, np.nan, 0, 0], [-1.0, 2 * np.pi, 0, 0],
                    [np.nan, 0.1, 0, np.nan]])
    rms = s.rms_error(est, true)
    assert rms[0] == pytest.approx(1.0)
    assert rms[1] == pytest.approx(math.sqrt(0.01 / 3))   # 2π wraps to 0
    assert rms[2] == 0.0 and rms[3] == 0.0
    assert np.isnan(s.rms_error(np.full((2, 4), np.nan), np.zeros((2, 4)))).all()
    with pytest.raises(ValueError):
        s.rms_error(np.zeros((2, 4)), np.zeros((3, 4)))


def test_percentiles_peaks_rtf():
    assert s.percentiles([1.0, np.nan, 3.0, 2.0]) == [2.0, pytest.approx(2.98)]
    assert s.percentiles([np.nan]) == [None, None]
    assert s.peak_abs([1.0, -3.0, np.nan]) == 3.0
    assert s.peak_abs([]) is None
    assert s.real_time_factor([0.0, 1.0, 2.0], [10.0, 10.5, 11.0]) == pytest.approx(2.0)
    assert s.real_time_factor([0.0], [1.0]) is None


def test_wrap_and_shapes():
    assert s.wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi / 2]))[0] == pytest.approx(np.pi)
    assert s.wrap_angle(np.array([-np.pi]))[0] == pytest.approx(np.pi)
    assert s.wrap_angle(np.array([3 * np.pi / 2]))[0] == pytest.approx(-np.pi / 2)
    assert s.n_links_of(8) == 3
    with pytest.raises(ValueError):
        s.n_links_of(5)


def test_summarize_is_json_ready():
    import json
    t, true = _run(lambda t: 0.1 * np.exp(-3 * t))
    est = true + 0.001
    est[::7] = np.nan
    out = s.summarize(t, true, est, np.sin(t) * 20, latency_ms=np.full(t.size, 1.5),
                      wall_t=t / 2, state_names=["a", "b", "c", "d"])
    json.dumps(out, allow_nan=False)
    assert out["stabilised"] and out["steps"] == t.size
    assert out["peak_abs_theta_rad"] == pytest.approx(0.1)
    assert out["peak_abs_force_N"] == pytest.approx(20.0, rel=1e-3)
    assert out["rms_estimation_error"]["a"] == pytest.approx(0.001)
    assert out["latency_ms"] == {"p50": 1.5, "p99": 1.5}
    assert out["real_time_factor"] == pytest.approx(2.0)
    empty = s.summarize(np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0))
    json.dumps(empty, allow_nan=False)
    assert not empty["stabilised"] and empty["settling_time_s"] is None
