"""The one builder: parameter values -> the designed loop (assembly.designed_loop)."""

import pytest

from invpend_ros.assembly.designed_loop import (build_belief, build_controller, build_estimator,
                                                configured_loop, LAWS, loop_delay,
                                                make_controller)
from invpend_ros.laws.feedback import Controller
from invpend_ros.laws.swingup import SwingUpController
from invpend_ros.params.checks import ConfigError
from invpend_ros.params.settings import timing_from_params

T = 0.01


def test_missing_names_take_the_schema_defaults():
    """An empty mapping is the schema's single pendulum: a stable LQI design, the balance law."""
    c = build_controller({})
    assert c.law == 'balance' and c.design.stable and c.timing.period == T
    assert isinstance(make_controller(c), Controller)
    e = build_estimator({})
    assert e.settings.channels == ('cart_position',) and e.delay == 0.0


def test_the_law_is_chosen_in_one_place():
    """``mode`` and ``law`` pick a key of LAWS; anything else is refused naming the parameter."""
    assert set(LAWS) == {'balance', 'swingup', 'mpc'}
    c = build_controller({'mode': 'swingup', 'force_limit': 20.0})
    assert c.law == 'swingup' and c.swingup is not None and not c.swingup.auto_catch
    assert isinstance(make_controller(c), SwingUpController)
    with pytest.raises(ConfigError, match=r"^mode: must be one of balance, swingup; got 'spin'"):
        build_controller({'mode': 'spin'})


@pytest.mark.parametrize('values, delay', [
    ({}, 0.0),
    ({'actuation_delay': 0.02}, 0.02),
    ({'time_mode': 'realtime', 'actuation': 'next_tick'}, T),
    ({'time_mode': 'lockstep', 'actuation': 'next_tick'}, 0.0),
    ({'time_mode': 'realtime', 'actuation': 'next_tick', 'actuation_delay': 0.004}, T + 0.004),
])
def test_one_delay_rule_for_controller_and_estimator(values, delay):
    """The controller designs for, and the estimator predicts with, the same known delay."""
    c, e = build_controller(values), build_estimator(values)
    assert c.design.delay == pytest.approx(delay) and e.delay == pytest.approx(delay)
    full = {'actuation_delay': 0.0, 'actuation': 'on_arrival', **values}
    assert loop_delay(full, timing_from_params(full)) == pytest.approx(delay)


def test_an_unstable_design_is_refused_with_the_nodes_message():
    """Gravity 0 leaves the model uncontrollable: one line naming the parameter."""
    with pytest.raises(ConfigError, match='^gravity: '):
        build_controller({'gravity': 0.0})


def test_the_configured_loop_is_the_true_one():
    """A plant-only delay is the truth: designed for none, the loop has it."""
    belief = configured_loop({}, {})
    assert belief.loop.design_delay == belief.loop.plant_delay == 0.0
    truth = configured_loop({}, {}, {'actuation_delay': 0.02})
    assert truth.loop.design_delay == 0.0 and truth.loop.plant_delay == 0.02
    assert 'actuation_delay' in truth.truth_differs
    known = configured_loop({'actuation_delay': 0.02}, {'actuation_delay': 0.02},
                            {'actuation_delay': 0.02})
    assert known.loop.design_delay == known.loop.plant_delay == 0.02


def test_the_campaign_belief_is_built_as_the_nodes_build_theirs():
    """Same design as the controller's, the filter's delay the estimator's; ekf/swingup refused."""
    b = build_belief({}, {}, 10)
    assert b.design_delay == 0.0 and b.mode_delay == 0.0    # realtime on_arrival: none known
    b = build_belief({'time_mode': 'lockstep'}, {'time_mode': 'lockstep'}, 10, 'next_tick')
    assert b.design_delay == 0.0 and b.mode_delay == 0.0    # lockstep: the sample's time
    b = build_belief({'time_mode': 'realtime'}, {'time_mode': 'realtime'}, 10, 'next_tick')
    c = build_controller({'time_mode': 'realtime', 'actuation': 'next_tick'})
    assert b.design_delay == b.mode_delay == T and (b.design.K == c.design.K).all()
    with pytest.raises(ConfigError, match='^filter: '):
        build_belief({'filter': 'ekf'}, {}, 10)
    with pytest.raises(ConfigError, match='^mode: '):
        build_belief({}, {'mode': 'swingup'}, 10)
