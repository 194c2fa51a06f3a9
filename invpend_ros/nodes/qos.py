"""QoS profiles per time mode, as fixed by ``docs/interface.md``."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: ``setpoint`` and ``/diagnostics``: the ROS default (RELIABLE, KEEP_LAST 10, VOLATILE).
DEFAULT_QOS = QoSProfile(depth=10)

#: ``/clock`` from the plant: RELIABLE KEEP_LAST 1, compatible with the BEST_EFFORT
#: subscription of rclpy/rclcpp time sources and with reliable subscribers alike.
CLOCK_QOS = QoSProfile(depth=1)


def loop_qos(time_mode: str) -> QoSProfile:
    """Return the QoS of the loop topics (measurement, estimate, covariance, force, true_state).

    ``realtime``: BEST_EFFORT, KEEP_LAST 1, VOLATILE (a stale sample is worth nothing).
    ``lockstep``: RELIABLE, KEEP_LAST 100, TRANSIENT_LOCAL (every step must arrive, for
    determinism; the depth lets a recorder or monitor fall 1 s behind a 100 Hz loop without
    losing samples; TRANSIENT_LOCAL hands a reader that matches late, by a discovery race at
    start-up or after a restart, the samples written before, so the first measurement and the
    first force are never lost).  Volatile subscribers (``ros2 topic echo``'s default) match
    too and see only new samples.
    """
    if time_mode == "lockstep":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
