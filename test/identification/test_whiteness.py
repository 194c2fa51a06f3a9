"""Whiteness: the test itself, and a wrong model structure caught by it."""

import numpy as np
import pytest

from invpend_ros.identification import whiteness
from invpend_ros.identification.procedure import identify
from support.sysid import loop_recording, TRUTH

BASE = ['link_masses', 'cart_friction', 'actuator_gain']


def test_white_noise_passes_and_coloured_noise_fails():
    rng = np.random.default_rng(1)
    e = rng.standard_normal((2000, 1))
    assert whiteness.test(e, ['a'])['white']
    ar = np.zeros_like(e)
    for k in range(1, len(e)):
        ar[k] = 0.3 * ar[k - 1] + e[k]
    r = whiteness.test(ar, ['a'])
    assert not r['white'] and r['channels']['a']['outside_bounds'] > 0
    assert abs(whiteness.autocorrelation(ar[:, 0])[1] - 0.3) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize('truth, extra, value', [
    ({'joint_friction': [0.5]}, 'joint_friction', 0.5),
    ({'actuation_delay': 0.01}, 'actuation_delay', 0.01),
])
def test_unmodelled_structure_fails_whiteness(truth, extra, value):
    """Unmodelled joint friction or delay: not white; estimated: white, and found."""
    rec, values = loop_recording('config/single_full_state.yaml', 6.0, plant={**TRUTH, **truth})
    wrong = identify(rec, values['controller'], values['estimator'], BASE).result
    assert not wrong['whiteness']['white'], wrong['whiteness']
    right = identify(rec, values['controller'], values['estimator'], BASE + [extra]).result
    assert right['whiteness']['white'], right['whiteness']
    assert np.allclose(right['estimates'][extra], value, rtol=0.05)
