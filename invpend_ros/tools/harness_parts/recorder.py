"""
The in-process recorder node: it keeps every loop message with its DDS timestamps.

The :class:`Recorder` node made by :func:`make_recorder` keeps every received message as a
:class:`Sample` with its DDS source (publish) and receive timestamps; :mod:`.table` joins them
into one row per control step and :mod:`.mcap_io` stores them.

One record holds one run of the plant.  At the first message of a new run on any loop topic
(:func:`invpend_ros.plant.runs.new_run`: lockstep time back at 0, time back by more than any
replay, or a new writer of the plant's own ``true_state`` / ``measurement``) the recorder
ends the record: it keeps no loop message from then on and says why in :attr:`new_run`
(the harness then ends the session; the summary's ``record_ended``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Mapping

from invpend_ros import interface as ifc
from invpend_ros.plant.runs import new_run, writer_restarted

LOOP_TOPICS = ifc.LOOP_TOPICS
#: Published by the plant with the loop's QoS, but only for periods a push acted in.
PUSH_TOPICS = (ifc.APPLIED_DISTURBANCE,)
OTHER_TOPICS = (ifc.SETPOINT, ifc.DIAGNOSTICS)
#: Topics the plant itself writes: a new writer there is a new run.
PLANT_TOPICS = (ifc.TRUE_STATE, ifc.MEASUREMENT) + PUSH_TOPICS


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
                  name: str = "harness_recorder", period_ns: int = 10_000_000) -> Any:
    """Create the recorder node (a :class:`rclpy.node.Node`) in ``context``.

    ``period_ns`` is the control period (the new-run rule's replay horizon).
    """
    from rclpy.node import Node

    from invpend_ros.nodes.ros.qos import profile
    lockstep = time_mode == ifc.LOCKSTEP

    class Recorder(Node):
        """Subscribe to every loop topic, ``setpoint`` and ``/diagnostics``; keep all samples."""

        def __init__(self) -> None:
            super().__init__(name, namespace=namespace or "", context=context)
            self.samples: dict[str, list[Sample]] = {t: [] for t in message_types()}
            self.topic_names: dict[str, str] = {}
            self.subs: dict[str, Any] = {}
            #: Why the record ended (the first message of a new run), or None.
            self.new_run: str | None = None
            self._last: dict[str, tuple[int, int | None]] = {}   # topic: (stamp, sequence)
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
            loop = topic in LOOP_TOPICS + PUSH_TOPICS

            def keep(msg: Any, info: Mapping[str, Any]) -> None:
                if loop and (self.new_run is not None or self._starts_run(topic, msg, info)):
                    return
                recv = int(info.get("received_timestamp") or 0) or time.time_ns()
                store.append(Sample(recv, int(info.get("source_timestamp") or 0), msg))
            return keep

        def _starts_run(self, topic: str, msg: Any, info: Mapping[str, Any]) -> bool:
            header = getattr(msg, "header", None)
            if header is None:   # state_covariance: follows its estimate
                return False
            ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
            seq = info.get("publication_sequence_number")
            last, last_seq = self._last.get(topic, (None, None))
            restarted = topic in PLANT_TOPICS and writer_restarted(last_seq, seq)
            if new_run(last, ns, period_ns, lockstep, restarted):
                self.new_run = (f"new run of the plant on {topic} (stamp {ns * 1e-9:.3f} s "
                                f"after {last * 1e-9:.3f} s): record ended")
                return True
            self._last[topic] = (max(ns, last if last is not None else ns), seq)
            return False

    return Recorder()
