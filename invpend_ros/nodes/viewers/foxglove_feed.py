"""Feed a :class:`FoxgloveView` from the ROS messages the monitor receives.

One method per topic of ``docs/interface.md``; the monitor's subscription callbacks call them
with the message as received (``monitor --foxglove PORT``).  ``robot_description`` (the
plant's URDF, TRANSIENT_LOCAL) gives the view its model, so the monitor needs no parameters
file to draw the scene.  The estimate is published with
the σ of the newest ``state_covariance`` (NaN until one has arrived); the plant's
``latency_p50_us`` / ``latency_p99_us`` diagnostic values feed ``/latency``.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from invpend_ros import interface as ifc
from invpend_ros.nodes.viewers.foxglove_view import FoxgloveView
from invpend_ros.physics.description import model_from_urdf

PLANT_STATUS = ifc.status_name("plant")


def _seconds(msg: JointState | WrenchStamped) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _level(level: bytes | int) -> int:
    """DiagnosticStatus.level (a ``byte``: rclpy gives a 1-byte ``bytes``) as an int."""
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


class FoxgloveFeed:
    """ROS messages → :class:`FoxgloveView` calls."""

    def __init__(self, view: FoxgloveView) -> None:
        """Feed ``view``; σ is unknown (NaN) until the first covariance."""
        self.view = view
        self.sigma: np.ndarray | None = None
        self.t = 0.0

    def robot_description(self, msg: String) -> str | None:
        """``robot_description``: give the view its model; return why not, if it cannot."""
        try:
            self.view.set_model(model_from_urdf(msg.data))
        except ValueError as exc:
            return str(exc)
        return None

    def true_state(self, msg: JointState) -> None:
        """``true_state``: x = [position, velocity], u = effort[0]."""
        self.t = _seconds(msg)
        u = msg.effort[0] if len(msg.effort) else math.nan
        self.view.on_true_state(self.t, np.r_[msg.position, msg.velocity], u)

    def state_covariance(self, msg: Float64MultiArray) -> None:
        """``state_covariance``: keep σ = √diag(P) for the next estimate."""
        n = math.isqrt(len(msg.data))
        if n > 0 and n * n == len(msg.data):
            P = np.asarray(msg.data, dtype=float).reshape(n, n)
            self.sigma = np.sqrt(np.clip(np.diag(P), 0.0, None))

    def state_estimate(self, msg: JointState) -> None:
        """``state_estimate``: x̂ with the newest σ (NaN while none of its size has come)."""
        x = np.r_[msg.position, msg.velocity]
        sigma = self.sigma if self.sigma is not None and len(self.sigma) == len(x) \
            else np.full(len(x), math.nan)
        self.view.on_estimate(_seconds(msg), x, sigma)

    def force(self, msg: WrenchStamped) -> None:
        """``force``: u = wrench.force.x."""
        self.view.on_force(_seconds(msg), msg.wrench.force.x)

    def diagnostics(self, msg: DiagnosticArray) -> None:
        """``/diagnostics``: every status, and the plant's latency percentiles."""
        statuses = {s.name: (_level(s.level), s.message, {kv.key: kv.value for kv in s.values})
                    for s in msg.status}
        self.view.on_diagnostics(self.t, statuses)
        if PLANT_STATUS in statuses:
            values = statuses[PLANT_STATUS][2]
            self.view.on_latency(self.t, _number(values.get(ifc.LATENCY_P50_US, "nan")),
                                 _number(values.get(ifc.LATENCY_P99_US, "nan")))
