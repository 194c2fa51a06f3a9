"""The fit against independent computations: the plant's own simulation, and calibration."""

import numpy as np
import pytest

from invpend_ros.identification.predictor import simulate
from invpend_ros.identification.procedure import identify
from invpend_ros.plant.simulation import build_plant, Simulation
from invpend_ros.params.schema import with_defaults
from support.sysid import loop_recording, TRUTH

FULL = 'config/single_full_state.yaml'
NAMES = ['link_masses', 'cart_friction', 'actuator_gain']
TRUE = {'link_masses': 1.3, 'cart_friction': 2.0, 'actuator_gain': 0.9}


def test_predictor_simulates_as_the_plant_does():
    """Open loop, no noise, a delay of 2.5 ms: the predictor's RK4 is the plant's (400 Hz)."""
    rec, values = loop_recording(FULL, 1.0, plant=TRUTH)
    plant = {**values['plant'], 'Vd': [0.0] * 4, 'Vn': [0.0] * 4, 'actuation_delay': 0.0025}
    sim = Simulation(build_plant(with_defaults('plant', plant)))
    xs = []
    for u in rec.u:
        xs.append(sim.x.copy())
        sim.step(u)
    model = build_plant(with_defaults('plant', plant)).model
    x = simulate(model, 0.9, 0.0025, rec, np.array(xs[0]), 0, rec.n)
    assert np.abs(x - np.array(xs)).max() < 1e-6


@pytest.mark.slow
def test_intervals_cover_the_truth_over_40_seeds():
    """95 % intervals of 3 parameters over 40 seeds (5 s each) cover the truth in 90-99 %.

    Measured (Newey-West covariance, docs/identification.md): 96.7 % of the 120 intervals,
    the errors over the standard errors have a spread of 0.90 (mean 0.09).  The three z of
    one seed are strongly correlated (the scale direction), so 40 seeds are fewer than 120
    independent draws: the bounds are the issue's, not tighter.
    """
    hits, z = [], []
    for seed in range(40):
        rec, values = loop_recording(FULL, 5.0, plant=TRUTH, seed=100 + seed)
        r = identify(rec, values['controller'], values['estimator'], NAMES).result
        for name, t in TRUE.items():
            lo, hi = np.ravel(r['ci95'][name])
            hits.append(lo <= t <= hi)
            z.append((np.ravel(r['estimates'][name])[0] - t) / np.ravel(r['std_errors'][name])[0])
    coverage = np.mean(hits)
    assert 0.90 <= coverage <= 0.99, (coverage, np.round(z, 2))
    assert 0.8 < np.std(z) < 1.25 and abs(np.mean(z)) < 0.3, (np.std(z), np.round(z, 2))
