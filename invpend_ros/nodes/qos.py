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
    ``lockstep``: RELIABLE, KEEP_LAST 100, VOLATILE (every step must arrive, determinism; the
    depth lets a recorder or monitor fall 1 s behind a 100 Hz loop without losing samples).
    """
    if time_mode == "lockstep":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
