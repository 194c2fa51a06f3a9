"""The plant's pushes: the ``disturbance`` subscription and the ``applied_disturbance`` echo.

A push (``geometry_msgs/WrenchStamped``: ``force.x`` N on the cart, ``torque.z`` N·m about pole
1's pivot, read with :data:`~invpend_ros.interface.TORQUE_Z_SIGN`) is held
``disturbance_duration`` from its stamp on the plant's time (lockstep: simulated time; a zero
stamp: now) by :meth:`invpend_ros.plant.simulation.Simulation.push`, which refuses an invalid one
(counted as ``rejected_disturbance``).  What acted over a period goes out on
``applied_disturbance``, stamped at the period's end, only for periods a push acted in.
"""

from __future__ import annotations

import time
from typing import Any

from geometry_msgs.msg import WrenchStamped

from invpend_ros import interface as ifc
from invpend_ros.params.checks import ConfigError
from invpend_ros.nodes.ros.messages import set_stamp, stamp_ns
from invpend_ros.nodes.ros.qos import DEFAULT_QOS


class PlantPushes:
    """``disturbance`` in, ``applied_disturbance`` out, for one plant node."""

    def __init__(self, node: Any, loop_qos: Any) -> None:
        """Subscribe ``disturbance`` (the ROS default QoS) and advertise the echo (loop QoS)."""
        self.node = node
        node.create_subscription(WrenchStamped, ifc.DISTURBANCE, self._on_push, DEFAULT_QOS)
        self._pub = node.create_publisher(WrenchStamped, ifc.APPLIED_DISTURBANCE, loop_qos)
        self._out = WrenchStamped()

    def publish_applied(self) -> None:
        """Publish the mean push of the period just integrated, if one acted."""
        sim = self.node.sim
        F, tau = sim.push_mean
        if F or tau:
            m = self._out
            m.wrench.force.x, m.wrench.torque.z = F, ifc.TORQUE_Z_SIGN * tau
            set_stamp(m.header.stamp, sim.t_ns)
            self._pub.publish(m)

    def _on_push(self, msg: WrenchStamped) -> None:
        """Hold a push from its stamp (zero: now) on the plant's time; refuse an invalid one."""
        node, sim, clock = self.node, self.node.sim, self.node.clock
        now = sim.t_ns if node.lockstep else clock.arrival_ns(time.monotonic_ns())
        start = stamp_ns(msg.header.stamp) or now
        try:
            if not (node.lockstep or clock.started):
                raise ConfigError("disturbance: before the loop started")
            d = sim.push(msg.wrench.force.x, ifc.TORQUE_Z_SIGN * msg.wrench.torque.z, start, now)
        except ConfigError as exc:
            node.stats.count("rejected_disturbance")
            node.get_logger().warning(f"disturbance refused ({exc})", throttle_duration_sec=5.0)
            return
        node.stats.count("disturbances")
        node.get_logger().info(f"push {d.force:g} N, {d.torque:g} N m from {start * 1e-9:.3f} s "
                               f"for {d.duration:g} s")
