"""
The in-process recorder node: it keeps every loop message with its DDS timestamps.

The :class:`Recorder` node made by :func:`make_recorder` keeps every received message as a
:class:`Sample` with its DDS source (publish) and receive timestamps; :mod:`.table` joins them
into one row per control step and :mod:`.mcap_io` stores them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping

LOOP_TOPICS = ("true_state", "measurement", "state_estimate", "state_covariance", "force")
#: Published by the plant with the loop's QoS, but only for periods a push acted in.
PUSH_TOPICS = ("applied_disturbance",)
OTHER_TOPICS = ("setpoint", "/diagnostics")


@dataclass
class Sample:
    """One received message with its DDS source (publish) and receive times in ns."""

    recv_ns: int
    source_ns: int
    msg: Any


def stamp_ns(stamp: Any) -> int:
    """Convert a ``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def loop_qos(time_mode: str, depth: int = 100) -> Any:
    """
    Return the recorder's QoS for the loop topics (reliability per contract §QoS).

    realtime: BEST_EFFORT, VOLATILE; lockstep: RELIABLE, VOLATILE.  The contract's KEEP_LAST
    depth (1 realtime, 100 lockstep) is the nodes' choice; a reader's depth does not take part
    in QoS matching, so the recorder keeps a deeper queue (``depth``) and loses nothing in a
    burst without changing what the nodes see.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    if time_mode not in ("realtime", "lockstep"):
        raise ValueError(f"time_mode: must be realtime or lockstep, got {time_mode!r}")
    reliability = (ReliabilityPolicy.RELIABLE if time_mode == "lockstep"
                   else ReliabilityPolicy.BEST_EFFORT)
    return QoSProfile(reliability=reliability, history=HistoryPolicy.KEEP_LAST, depth=depth,
                      durability=DurabilityPolicy.VOLATILE)


def message_types() -> dict[str, type]:
    """ROS message class of every recorded topic (imported lazily: rclpy not needed before)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray
    return {"true_state": JointState, "measurement": JointState, "state_estimate": JointState,
            "state_covariance": Float64MultiArray, "force": WrenchStamped, "setpoint": Float64,
            "/diagnostics": DiagnosticArray, "applied_disturbance": WrenchStamped}


def make_recorder(context: Any, time_mode: str, namespace: str = "",
                  name: str = "harness_recorder") -> Any:
    """Create the recorder node (a :class:`rclpy.node.Node`) in ``context``."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    class Recorder(Node):
        """Subscribe to every loop topic, ``setpoint`` and ``/diagnostics``; keep all samples."""

        def __init__(self) -> None:
            super().__init__(name, namespace=namespace or "", context=context)
            self.samples: dict[str, list[Sample]] = {t: [] for t in message_types()}
            self.topic_names: dict[str, str] = {}
            self.subs: dict[str, Any] = {}
            loop = loop_qos(time_mode)
            for topic, msg_type in message_types().items():
                qos = loop if topic in LOOP_TOPICS + PUSH_TOPICS else QoSProfile(depth=100)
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
