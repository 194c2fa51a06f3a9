"""What the data cannot separate is said: the scale of the equations, the top link's length."""

import numpy as np
import pytest

from invpend_ros.identification import identifiability
from invpend_ros.identification.procedure import belief_problem, identify
from support.sysid import loop_recording, TRUTH

FULL = 'config/single_full_state.yaml'
SCALED = ['cart_mass', 'link_masses', 'cart_friction', 'actuator_gain']
PUSHES = [(2.0, 20.0), (5.0, -20.0), (8.0, 15.0)]


def test_default_candidates_at_the_belief():
    """Scale → cart_mass fixed; I1 then only moves along it with l1; L1 enters no equation."""
    rec, values = loop_recording(FULL, 3.0, plant=TRUTH)
    p = belief_problem(rec, values['controller'], values['estimator'], [
        'link_masses', 'cart_friction', 'actuator_gain', 'link_com', 'cart_mass',
        'link_inertias', 'link_lengths'])
    _, J = p.jacobian(np.zeros(p.n_unknowns))
    kept, dropped = identifiability.select(J, p.slots, p.n_phys)
    labels = [p.slots[i].label for i in dropped]
    assert labels == ['cart_mass', 'link_inertias[0]', 'link_lengths[0]']
    kinds = [d['kind'] for d in identifiability.directions(J, p.slots, kept, dropped, p.n_phys)]
    assert kinds == ['scale', 'combination', 'no_effect']


@pytest.mark.slow
def test_scale_named_without_a_push_and_identified_with_one():
    rec, values = loop_recording(FULL, 10.0, plant=TRUTH)
    r = identify(rec, values['controller'], values['estimator'], SCALED).result
    (u,) = r['unidentifiable']
    assert u['kind'] == 'scale' and u['parameter'] == 'cart_mass'
    for name in SCALED + ['link_inertias', 'joint_friction']:
        assert name in u['message']
    assert 'fix one of them' in u['message'] and r['fixed'] == {'cart_mass': 5.0}
    rec, values = loop_recording(FULL, 10.0, plant=TRUTH, pushes=PUSHES)
    assert rec.has_push
    r = identify(rec, values['controller'], values['estimator'], SCALED).result
    assert r['unidentifiable'] == [] and r['fixed'] == {}
    truth = {'cart_mass': 5.0, 'link_masses': [1.3], 'cart_friction': 2.0, 'actuator_gain': 0.9}
    for name, t in truth.items():
        assert np.allclose(r['estimates'][name], t, rtol=0.02), (name, r['estimates'][name])
