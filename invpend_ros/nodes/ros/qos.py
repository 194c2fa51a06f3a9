"""rclpy QoS profiles built from the contract's plain values (:mod:`invpend_ros.interface`)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from invpend_ros import interface
from invpend_ros.params.checks import choice

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE,
                "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE,
               "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def profile(q: interface.Qos) -> QoSProfile:
    """Return the rclpy QoSProfile of ``q`` (KEEP_LAST ``q.depth``)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=q.depth,
                      reliability=_RELIABILITY[q.reliability],
                      durability=_DURABILITY[q.durability])


#: ``setpoint`` and ``/diagnostics``.
DEFAULT_QOS = profile(interface.DEFAULT_QOS)
#: ``/clock`` from the plant.
CLOCK_QOS = profile(interface.CLOCK_QOS)


def loop_qos(time_mode: str) -> QoSProfile:
    """Return a new QoS of the loop topics in ``time_mode`` (see ``interface.LOOP_QOS``)."""
    return profile(interface.LOOP_QOS[choice("time_mode", time_mode, interface.TIME_MODES)])
