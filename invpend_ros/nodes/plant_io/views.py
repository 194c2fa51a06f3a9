"""What the plant publishes for viewers: ``robot_description`` (URDF) and ``visualization``.

``robot_description`` (``std_msgs/String``, RELIABLE + TRANSIENT_LOCAL depth 1, as
robot_state_publisher publishes it) is the URDF of the plant's own model, the truth
(:func:`invpend_ros.physics.description.urdf_xml`), sent on every activation.  ``visualization``
(``visualization_msgs/MarkerArray``, BEST_EFFORT) is drawn from the true state and the
applied force at ``visualization_rate`` Hz of sample stamps (simulated time in lockstep;
:class:`~invpend_ros.nodes.viewers.markers.Throttle`), and only while a viewer is matched (a
due array with no reader is neither built nor published); the setpoint marker is the last
value heard on ``setpoint`` (0 until then).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from std_msgs.msg import Float64, String
from visualization_msgs.msg import MarkerArray

from invpend_ros import interface as ifc
from invpend_ros.params.checks import ConfigError
from invpend_ros.physics.model import CartPendulum
from invpend_ros.nodes.viewers.markers import marker_array, Throttle
from invpend_ros.nodes.ros.qos import DEFAULT_QOS, profile
from invpend_ros.physics.description import urdf_xml


def visualization_rate(values: Mapping[str, Any]) -> float:
    """Return the plant's ``visualization_rate`` (Hz), or raise ConfigError."""
    rate = values["visualization_rate"]
    if not (isinstance(rate, float) and math.isfinite(rate) and rate >= 0.0):
        raise ConfigError(f"visualization_rate: must be a finite number >= 0 Hz, got {rate}")
    return rate


class PlantViews:
    """The plant's ``robot_description`` and ``visualization`` publishers."""

    def __init__(self, node: Any, model: CartPendulum, track_limit: float,
                 force_limit: float, rate: float) -> None:
        """Create the publishers on ``node`` (and the ``setpoint`` subscription if ``rate``)."""
        self.model, self.track_limit = model, track_limit
        self.setpoint = 0.0
        self._description = String(data=urdf_xml(model, track_limit=track_limit,
                                                 force_limit=force_limit))
        self._description_pub = node.create_publisher(String, ifc.ROBOT_DESCRIPTION,
                                                      profile(ifc.DESCRIPTION_QOS))
        self.throttle = Throttle(rate)
        self._markers_pub = None
        if rate > 0:
            self._markers_pub = node.create_publisher(MarkerArray, ifc.VISUALIZATION,
                                                      profile(ifc.VISUALIZATION_QOS))
            node.create_subscription(Float64, ifc.SETPOINT, self._on_setpoint, DEFAULT_QOS)

    def _on_setpoint(self, msg: Float64) -> None:
        if math.isfinite(msg.data):
            self.setpoint = float(msg.data)

    def describe(self) -> None:
        """Publish the URDF (latched: late subscribers get it too)."""
        self._description_pub.publish(self._description)

    def sample(self, ns: int, x: np.ndarray, u: float) -> None:
        """Publish the markers of the sample stamped ``ns`` if it is due and has a reader."""
        if self._markers_pub is not None and self.throttle.due(ns) \
                and self._markers_pub.get_subscription_count():
            self._markers_pub.publish(marker_array(self.model, x, u, self.track_limit,
                                                   self.setpoint, ns))
