"""``monitor --foxglove PORT``: the monitor's subscriptions feed a Foxglove live view.

:class:`~invpend_ros.nodes.viewers.foxglove_view.FoxgloveView` serves the channels (bound to
127.0.0.1 unless ``--foxglove-host`` says otherwise); :class:`FoxgloveFeed` turns the ROS
messages into its calls.  ``robot_description`` (TRANSIENT_LOCAL, from the plant) gives the
view the model for ``/scene`` and ``/tf``; the loop topics are read BEST_EFFORT, which
matches both time modes.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from invpend_ros import interface as ifc
from invpend_ros.params.checks import ConfigError
from invpend_ros.nodes.viewers.foxglove_feed import FoxgloveFeed
from invpend_ros.nodes.viewers.foxglove_view import FoxgloveView
from invpend_ros.nodes.ros.qos import DEFAULT_QOS, loop_qos, profile


def serve(node: Any, port: int, host: str = "127.0.0.1") -> FoxgloveView:
    """Start the view on ``host:port`` and subscribe ``node`` to what feeds it.

    A port that cannot be bound is a ConfigError naming ``--foxglove``.
    """
    if not 0 <= port <= 65535:
        raise ConfigError(f"--foxglove: a TCP port is 0..65535, got {port}")
    try:
        view = FoxgloveView(None, port=port, host=host)
    except Exception as exc:  # noqa: B902 - the SDK raises its own error types
        raise ConfigError(f"--foxglove: cannot listen on {host}:{port}: {exc}") from None
    feed = FoxgloveFeed(view)
    log = node.get_logger()

    def on_description(msg: String) -> None:
        reason = feed.robot_description(msg)
        if reason is not None:
            log.warning(f"robot_description not drawn: {reason}")

    qos = loop_qos(ifc.REALTIME)
    node.create_subscription(String, ifc.ROBOT_DESCRIPTION, on_description,
                             profile(ifc.DESCRIPTION_QOS))
    node.create_subscription(JointState, ifc.TRUE_STATE, feed.true_state, qos)
    node.create_subscription(JointState, ifc.STATE_ESTIMATE, feed.state_estimate, qos)
    node.create_subscription(Float64MultiArray, ifc.STATE_COVARIANCE, feed.state_covariance,
                             qos)
    node.create_subscription(WrenchStamped, ifc.FORCE, feed.force, qos)
    node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, feed.diagnostics, DEFAULT_QOS)
    log.info(f"Foxglove live view on ws://{host}:{view.port}")
    return view
