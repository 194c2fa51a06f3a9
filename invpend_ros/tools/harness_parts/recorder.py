"""
The in-process recorder node: it keeps every loop message with its DDS timestamps.

The :class:`Recorder` node made by :func:`make_recorder` keeps every received message as a
:class:`Sample` with its DDS source (publish) and receive timestamps; :mod:`.table` joins them
into one row per control step and :mod:`.mcap_io` stores them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Mapping

from invpend_ros import interface as ifc

LOOP_TOPICS = ifc.LOOP_TOPICS
#: Published by the plant with the loop's QoS, but only for periods a push acted in.
PUSH_TOPICS = (ifc.APPLIED_DISTURBANCE,)
OTHER_TOPICS = (ifc.SETPOINT, ifc.DIAGNOSTICS)


@dataclass
class Sample:
    """One received message with its DDS source (publish) and receive times in ns."""

    recv_ns: int
    source_ns: int
    msg: Any


def loop_qos(time_mode: str, depth: int = 10_000) -> Any:
    """
    Return the recorder's QoS for the loop topics: the contract's, with its own depth.

    Reliability and durability are those of ``interface.LOOP_QOS[time_mode]``.  The
    contract's KEEP_LAST depth (1 realtime, 100 lockstep) is the nodes' choice; a reader's
    depth does not take part in QoS matching, so the recorder keeps a deeper queue (``depth``)
    and loses nothing in a burst without changing what the nodes see.
    """
    from invpend_ros.params.checks import choice
    from invpend_ros.nodes.ros.qos import profile
    mode = choice("time_mode", time_mode, ifc.TIME_MODES)
    return profile(replace(ifc.LOOP_QOS[mode], depth=depth))


def message_types() -> dict[str, type]:
    """ROS message class of every recorded topic (imported lazily: rclpy not needed before)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray
    return {ifc.TRUE_STATE: JointState, ifc.MEASUREMENT: JointState,
            ifc.STATE_ESTIMATE: JointState, ifc.STATE_COVARIANCE: Float64MultiArray,
            ifc.FORCE: WrenchStamped, ifc.SETPOINT: Float64, ifc.DIAGNOSTICS: DiagnosticArray,
            ifc.APPLIED_DISTURBANCE: WrenchStamped}


def make_recorder(context: Any, time_mode: str, namespace: str = "",
                  name: str = "harness_recorder") -> Any:
    """Create the recorder node (a :class:`rclpy.node.Node`) in ``context``."""
    from rclpy.node import Node

    from invpend_ros.nodes.ros.qos import profile

    class Recorder(Node):
        """Subscribe to every loop topic, ``setpoint`` and ``/diagnostics``; keep all samples."""

        def __init__(self) -> None:
            super().__init__(name, namespace=namespace or "", context=context)
            self.samples: dict[str, list[Sample]] = {t: [] for t in message_types()}
            self.topic_names: dict[str, str] = {}
            self.subs: dict[str, Any] = {}
            loop = loop_qos(time_mode)
            other = profile(replace(ifc.DEFAULT_QOS, depth=100))
            for topic, msg_type in message_types().items():
                qos = loop if topic in LOOP_TOPICS + PUSH_TOPICS else other
                sub = self.create_subscription(msg_type, topic, self._keeper(topic), qos)
                self.topic_names[topic] = sub.topic_name
                self.subs[topic] = sub

        def matched(self, topic: str) -> int:
            """Count the publishers matched to the recorder's subscription of ``topic``."""
            return self.subs[topic].get_publisher_count()

        def _keeper(self, topic: str) -> Any:
            store = self.samples[topic]

            def keep(msg: Any, info: Mapping[str, Any]) -> None:
                recv = int(info.get("received_timestamp") or 0) or time.time_ns()
                store.append(Sample(recv, int(info.get("source_timestamp") or 0), msg))
            return keep

    return Recorder()
