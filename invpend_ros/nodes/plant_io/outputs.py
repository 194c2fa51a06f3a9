"""What the plant publishes for every sample: ``measurement``, ``true_state``, ``/clock``, views.

The order is the critical path's: the measurement first (it starts the estimator), then the
ground truth, the viewers' markers (:class:`~invpend_ros.nodes.plant_io.views.PlantViews`) and, in
lockstep, ``/clock``.  Topic names and QoS from :mod:`invpend_ros.interface`.  The ground truth
is built and published only while a reader is matched (``get_subscription_count``, ~1 µs):
a bare loop pays nothing for it; the ``observers`` a run waits for are matched before sample
0, and a reader that matches later gets the samples from then on (docs/interface.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from invpend_ros import interface as ifc
from invpend_ros.nodes.ros.messages import (MeasurementLayout, MeasurementWriter, set_stamp,
                                            StateWriter)
from invpend_ros.nodes.plant_io.views import PlantViews, visualization_rate
from invpend_ros.nodes.ros.qos import CLOCK_QOS
from invpend_ros.plant.simulation import PlantConfig


class PlantOutputs:
    """The plant's per-sample publishers and their reusable messages."""

    def __init__(self, node: Any, c: PlantConfig, loop_qos: Any, lockstep: bool) -> None:
        """Create the publishers on ``node`` for configuration ``c``."""
        self._state_out = StateWriter(c.model.joint_names(), with_effort=True)
        self._meas_out = MeasurementWriter(MeasurementLayout(c.settings.channels,
                                                             c.model.n_links))
        self.true_pub = node.create_publisher(JointState, ifc.TRUE_STATE, loop_qos)
        self.meas_pub = node.create_publisher(JointState, ifc.MEASUREMENT, loop_qos)
        self.views = PlantViews(node, c.model, c.settings.track_limit, c.settings.force_limit,
                                visualization_rate(node.live.values))
        self._clock_pub = node.create_publisher(Clock, ifc.CLOCK, CLOCK_QOS) if lockstep else None
        self._clock_msg = Clock()

    def readers_matched(self, observers: int) -> bool:
        """Whether the estimator reads ``measurement`` and ``observers`` read ``true_state``."""
        return (self.meas_pub.get_subscription_count() >= 1
                and self.true_pub.get_subscription_count() >= observers)

    def publish(self, ns: int, y: np.ndarray, x: np.ndarray, u: float) -> None:
        """Publish sample ``ns``: measurement y, true state x with applied force u, /clock."""
        self.meas_pub.publish(self._meas_out.fill(y, ns))
        if self.true_pub.get_subscription_count():
            self.true_pub.publish(self._state_out.fill(x, ns, u))
        self.views.sample(ns, x, u)
        if self._clock_pub is not None:
            set_stamp(self._clock_msg.clock, ns)
            self._clock_pub.publish(self._clock_msg)
