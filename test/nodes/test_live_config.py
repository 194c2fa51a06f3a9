"""LiveConfig in one process: the answer to a parameter change always matches what happens."""

import math

from invpend_ros.params.checks import ConfigError, positive
from invpend_ros.nodes.ros.parameters import LiveConfig
from invpend_ros.params.schema import Param
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult

pytestmark = [pytest.mark.ros]
_NODE = ('plant',)
TABLE = (Param('gain', 'float', 1.0, '', True, _NODE, 'a gain > 0'),
         Param('limit', 'float', 2.0, '', True, _NODE, 'a limit > gain'),
         Param('mass', 'float', None, 'kg', True, _NODE, 'unset (NaN): default 5'),
         Param('shape', 'str', 'round', '', False, _NODE, 'fixed'))


def build(values):
    gain = positive('gain', values['gain'])
    if values['limit'] <= gain:
        raise ConfigError(f"limit: must exceed gain {gain:g}")
    return (gain, values['limit'], 5.0 if values['mass'] is None else values['mass'])


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    n = Node('live_config_test', context=context)
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=context)


def test_valid_change_is_pending_until_the_step_boundary(node):
    live = LiveConfig(node, TABLE, build)
    assert live.active == (1.0, 2.0, 5.0)
    (result,) = node.set_parameters([Parameter('gain', value=1.5)])
    assert result.successful
    assert live.active == (1.0, 2.0, 5.0)  # the loop still runs on the old values …
    assert live.take() == (1.5, 2.0, 5.0)  # … until its next step swaps the new ones in
    assert live.active == (1.5, 2.0, 5.0) and live.changes == 1 and live.take() is None


def test_refusal_names_the_changed_parameter_and_keeps_everything(node):
    live = LiveConfig(node, TABLE, build)
    (result,) = node.set_parameters([Parameter('gain', value=-1.0)])
    assert not result.successful and result.reason == 'gain: must be positive, got -1'
    (result,) = node.set_parameters([Parameter('gain', value=3.0)])  # fails on `limit`
    assert not result.successful
    assert result.reason == 'gain: limit: must exceed gain 3'
    assert node.get_parameter('gain').value == 1.0 and live.take() is None
    (result,) = node.set_parameters([Parameter('shape', value='square')])
    assert not result.successful and 'read-only' in result.reason


def test_nan_is_unset_only_where_the_default_is_nan(node):
    live = LiveConfig(node, TABLE, build)
    (result,) = node.set_parameters([Parameter('gain', value=math.nan)])
    assert not result.successful and result.reason == 'gain: must be finite, got nan'
    (result,) = node.set_parameters([Parameter('mass', value=7.0)])
    assert result.successful and live.take()[2] == 7.0
    (result,) = node.set_parameters([Parameter('mass', value=math.nan)])
    assert result.successful and live.take()[2] == 5.0  # NaN: the default again


def test_no_commit_when_a_later_callback_refuses(node):
    # registered first, so rclpy calls it after LiveConfig's (it calls the newest first):
    # LiveConfig has already accepted when this one refuses the second change
    def veto(parameters):
        refuse = any(p.name == 'gain' and p.value == 1.4 for p in parameters)
        return SetParametersResult(successful=not refuse, reason='vetoed' if refuse else '')
    node.add_on_set_parameters_callback(veto)
    live = LiveConfig(node, TABLE, build)
    (result,) = node.set_parameters([Parameter('gain', value=1.2)])
    assert result.successful and live.take() == (1.2, 2.0, 5.0)
    (result,) = node.set_parameters([Parameter('gain', value=1.4)])
    assert not result.successful and result.reason == 'vetoed'
    assert node.get_parameter('gain').value == 1.2 and live.take() is None
    assert live.values['gain'] == 1.2 and live.active == (1.2, 2.0, 5.0)


def test_atomic_batch_is_one_swap(node):
    live = LiveConfig(node, TABLE, build)
    result = node.set_parameters_atomically([Parameter('gain', value=4.0),
                                             Parameter('limit', value=5.0)])
    assert result.successful  # either alone would fail: validated as one candidate
    assert live.take() == (4.0, 5.0, 5.0) and live.changes == 1
