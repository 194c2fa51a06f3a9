"""The plant's ``robot_description`` and ``visualization`` topics in a lockstep loop.

The URDF received (TRANSIENT_LOCAL, so a late subscriber gets it) is the one the ``urdf``
tool prints for the same file, and yourdfpy parses it into the joints of ``true_state``.  The
markers come at ``visualization_rate`` per second of stamps: their stamps are exactly the
first sample at or after each multiple of 1/rate (computed here from the sample period),
each array with the cart, the link(s), the force arrow and the setpoint.
"""

import io
import math
from contextlib import redirect_stdout

from invpend_ros import interface as ifc
from invpend_ros.nodes.ros.messages import stamp_ns
from invpend_ros.nodes.ros.qos import profile
from invpend_ros.tools import urdf as urdf_tool
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray
import yourdfpy

from support.nodes import CONFIG, lockstep_layer

pytestmark = pytest.mark.ros
PERIOD_NS = 10_000_000  # single.yaml: 100 Hz
RATE = 30.0


def test_urdf_and_markers_in_lockstep(tmp_path, start_loop):
    rate = tmp_path / 'rate.yaml'
    rate.write_text(f'/**/plant:\n  ros__parameters:\n    visualization_rate: {RATE}\n')
    params = [CONFIG / 'single.yaml', lockstep_layer(tmp_path), rate]
    run = start_loop(params, 'lockstep')
    markers, descriptions = [], []
    run.node.create_subscription(MarkerArray, ifc.VISUALIZATION, markers.append,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    run.wait_started()
    run.node.create_subscription(String, ifc.ROBOT_DESCRIPTION, descriptions.append,
                                 profile(ifc.DESCRIPTION_QOS))
    assert run.spin_until(lambda: descriptions and run.states
                          and run.states[-1][0] > 3.2, 60.0)
    codes = run.stop()
    assert all(code == 0 for code, _ in codes.values()), codes
    out = io.StringIO()
    with redirect_stdout(out):
        assert urdf_tool.main(['--params-file', str(CONFIG / 'single.yaml')]) == 0
    assert descriptions[0].data == out.getvalue()
    path = tmp_path / 'robot.urdf'
    path.write_text(descriptions[0].data)
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert robot.actuated_joint_names == ['cart', 'pole1']
    stamps = [stamp_ns(m.markers[0].header.stamp) for m in markers]
    assert len(set(stamps)) == len(stamps)
    window = [s for s in stamps if 1e9 <= s < 3e9]
    due = [k * 1e9 / RATE for k in range(int(3 * RATE))]
    expected = [math.ceil(t / PERIOD_NS - 1e-9) * PERIOD_NS for t in due]
    assert window == [s for s in expected if s >= 1e9], (window[:5], expected[:5])
    assert len(window) == 2 * RATE
    assert all(len(m.markers) == 4 for m in markers)   # cart, link, force, setpoint
