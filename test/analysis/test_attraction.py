"""Region of attraction: batched law = scalar Controller, PIC/DPIC regions, limits, CLI."""

import io
import json

import numpy as np
import pytest

from invpend_ros.params.settings import controller_from_params, estimator_from_params
from invpend_ros.design.lqr import design_controller
from invpend_ros.estimation.filters import KalmanEstimator
from invpend_ros.laws.feedback import Controller, step_batch
from invpend_ros.physics.model import default_double, default_single
from invpend_ros.analysis.attraction import largest_angles, sweep_plane
from invpend_ros.analysis.batch import BatchKalman, ClosedLoop, Criteria, simulate_batch
from invpend_ros.tools import roa as cli

T = 0.01


def loop_for(model, force_limit=0.0, integral="none", estimator=None):
    d = design_controller(model, controller_from_params(model, {"integral": integral}), T)
    return ClosedLoop(model, d, force_limit=force_limit, estimator=estimator)


@pytest.mark.parametrize("integral", ["none", "lqi", "seed"])
def test_batched_law_equals_scalar_controller(integral):
    model = default_single()
    d = design_controller(model, controller_from_params(model, {"integral": integral}), T)
    rng = np.random.default_rng(3)
    states = rng.normal(scale=[0.5, 0.3, 1.0, 1.0], size=(40, 16, 4))  # steps × batch × n
    ctls = [Controller(d, setpoint=0.2, force_limit=20.0) for _ in range(16)]
    w, z = np.zeros((16, 4)), np.zeros(16)
    saturated_any = False
    for x in states:
        u, sat, w, z = step_batch(d, x, w, z, setpoint=0.2, force_limit=20.0)
        ref = np.array([c.step(xi) for c, xi in zip(ctls, x)])
        np.testing.assert_allclose(u, ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(sat, [c.saturated for c in ctls])
        np.testing.assert_allclose(z, [c.z for c in ctls], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(w, [c.w for c in ctls], rtol=1e-12, atol=1e-15)
        saturated_any |= bool(sat.any()) and not bool(sat.all())
    assert saturated_any                      # both branches of the anti-windup exercised


def pic_states(thetas):
    x0 = np.zeros((len(thetas), 4))
    x0[:, 1] = thetas
    return x0


def test_pic_region_contains_small_and_excludes_large_angle_with_force_limit():
    result = simulate_batch(loop_for(default_single(), 50.0), pic_states([0.3, -0.3, 1.4]),
                            Criteria(horizon=5.0))
    assert result.stabilised.tolist() == [True, True, False]
    assert np.all(result.peak_force <= 50.0)
    assert np.isfinite(result.failed_at[2])   # it fell: left |θ| ≤ π/2


def test_stronger_force_limit_gives_larger_region():
    model = default_single()
    crit = Criteria(horizon=5.0)
    grids = [sweep_plane(loop_for(model, f), crit, grid=21) for f in (20.0, 50.0, 0.0)]
    fractions = [g.fraction for g in grids]
    assert 0.0 < fractions[0] < fractions[1] < fractions[2]
    assert not np.any(grids[0].stabilised & ~grids[1].stabilised)   # nested
    angles = [largest_angles(loop_for(model, f), crit, 1.5, points=51)["theta1"]
              for f in (20.0, 50.0, 0.0)]
    assert 0.0 < angles[0] < angles[1] < angles[2]


def test_dpic_region_is_non_empty_and_smaller_than_pic():
    crit = Criteria(horizon=5.0)
    dpic = sweep_plane(loop_for(default_double()), crit, grid=15, spans=(0.6, 0.6))
    assert 0.0 < dpic.fraction < 1.0
    assert dpic.stabilised[7, 7]               # the origin
    d_angles = largest_angles(loop_for(default_double()), crit, 0.6, points=41)
    p_angle = largest_angles(loop_for(default_single()), crit, 1.5, points=51)["theta1"]
    assert 0.0 < d_angles["antisymmetric"] <= d_angles["symmetric"] < p_angle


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


def test_cli_json_png_and_params_file(tmp_path, capsys):
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    model: double\n    control_rate: 100.0\n"
                      "/**/controller:\n  ros__parameters:\n    integral: lqi\n"
                      "    force_limit: 30.0\n/**/plant:\n  ros__parameters:\n"
                      "    physics_rate: 100.0\n    fall_angle: 1.0\n")
    out = tmp_path / "roa.png"
    assert cli.main(["--params-file", str(params), "--grid", "9", "--horizon", "2",
                     "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["model"] == "double" and summary["integral"] == "lqi"
    assert summary["force_limit"] == 30.0 and summary["fall_angle"] == 1.0
    assert summary["grid"] == [9, 9] and 0.0 < summary["stabilised_fraction"] < 1.0
    assert set(summary["largest_angle"]) == {"symmetric", "antisymmetric"}
    assert out.stat().st_size > 10000


def test_progress_lines_without_a_terminal():
    stream = io.StringIO()
    bar = cli.ProgressBar(stream)
    for done in range(0, 101, 5):
        bar(done, 100)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("roa: 0%") and lines[-1] == "roa: 100% (100/100)"
    assert len(lines) == 11
