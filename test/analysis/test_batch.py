"""Batched closed loops: failure criteria, force and track limits, the batched Kalman filter."""

import numpy as np

from invpend_ros.analysis.batch import BatchKalman, Criteria, simulate_batch
from invpend_ros.estimation.filters import KalmanEstimator
from invpend_ros.params.settings import estimator_from_params
from invpend_ros.physics.model import default_single
from support.closed_loops import loop_for, pic_states, T


def test_pic_region_contains_small_and_excludes_large_angle_with_force_limit():
    result = simulate_batch(loop_for(default_single(), 50.0), pic_states([0.3, -0.3, 1.4]),
                            Criteria(horizon=5.0))
    assert result.stabilised.tolist() == [True, True, False]
    assert np.all(result.peak_force <= 50.0)
    assert np.isfinite(result.failed_at[2])   # it fell: left |θ| ≤ π/2


def test_batch_kalman_gain_is_the_converged_filter_gain():
    model = default_single()
    s = estimator_from_params(model, {"measured": ["cart_position", "pole1_angle"]})
    batch = BatchKalman(model, s, T)
    kf = KalmanEstimator(model, s, T)
    kf.reset(np.zeros(2))
    for _ in range(3000):
        kf.step(np.zeros(2), 0.0)
    # K = P⁺ Cᵀ Vn⁻¹ for the posterior covariance P⁺
    np.testing.assert_allclose(batch.gain, kf.P @ s.C.T @ np.linalg.inv(s.Vn), rtol=1e-6,
                               atol=1e-9)


def test_estimator_in_the_loop_noise_free_and_seeded():
    model = default_single()
    s = estimator_from_params(model, {"measured": ["cart_position", "pole1_angle"],
                                      "Vn": [1e-6, 1e-6]})
    x0 = pic_states([0.2, 1.4])
    runs = [simulate_batch(loop_for(model, 50.0, "lqi", BatchKalman(model, s, T, seed)), x0,
                           Criteria(horizon=10.0)) for seed in (None, 1, 1)]
    assert all(r.stabilised.tolist() == [True, False] for r in runs)
    np.testing.assert_array_equal(runs[1].final, runs[2].final)   # seeded: reproducible
    assert not np.array_equal(runs[0].final, runs[1].final)


def test_track_limit_counts_as_failure():
    loop = loop_for(default_single())        # this default Q lets the cart run metres away
    free = simulate_batch(loop, pic_states([0.5]), Criteria(horizon=5.0))
    held = simulate_batch(loop, pic_states([0.5]), Criteria(horizon=5.0, track_limit=1.0))
    assert free.stabilised[0] and not held.stabilised[0]


def test_a_per_sample_law_is_stepped_state_by_state():
    """``ClosedLoop.law``: a fresh Controller per state gives the vectorised law's outcome."""
    from dataclasses import replace
    from invpend_ros.laws.feedback import Controller
    loop = loop_for(default_single(), 50.0)
    x0, crit = pic_states([0.3, -0.3, 1.4]), Criteria(horizon=5.0)
    ref = simulate_batch(loop, x0, crit)
    per = simulate_batch(replace(loop, law=lambda: Controller(loop.design, 0.0, 50.0)), x0, crit)
    assert per.stabilised.tolist() == ref.stabilised.tolist() == [True, True, False]
    assert np.allclose(per.final, ref.final, rtol=0, atol=1e-9)
