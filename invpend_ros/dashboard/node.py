"""
The dashboard's rclpy node: the latest loop state for the page, and the page's requests.

Subscribes (BEST_EFFORT, which matches the realtime and the lockstep publishers alike, as the
monitor does) to ``true_state``, ``state_estimate``, ``force``, ``setpoint`` and
``/diagnostics`` (``<node>: loop`` statuses of its own namespace); publishes ``setpoint``
(std_msgs/Float64) and ``disturbance`` (geometry_msgs/WrenchStamped, ``wrench.force.x`` = ±F N,
stamp zero = apply at once); calls ``plant/reset``, the parameter services of
``controller`` and ``estimator``, and the lifecycle ``change_state`` service of the three loop
nodes (pause / resume).  The node is spun in a thread of its own
(:class:`DashboardNode.start`); the web server reads :meth:`DashboardNode.snapshot` and sends
requests from its own thread (rclpy's clients and publishers are thread-safe).
"""

from __future__ import annotations

import math
import threading
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from invpend_ros import interface as ifc
from invpend_ros.physics.model import default_model
from invpend_ros.nodes.ros.qos import DEFAULT_QOS, loop_qos

LOOP_NODES = ("plant", "estimator", "controller")
#: Diagnostics keys read by the dashboard (the plant's ``<node>: loop`` status values).
LATENCY_KEYS = {"latency_p50_ms": ifc.LATENCY_P50_US, "latency_p99_ms": ifc.LATENCY_P99_US}


def _finite(v: float) -> float | None:
    """JSON has no NaN: a missing value is ``None``."""
    return float(v) if math.isfinite(v) else None


def _level(raw: Any) -> int:
    return raw[0] if isinstance(raw, (bytes, bytearray)) else int(raw)


class DashboardNode(Node):
    """Collect the loop's state; publish and call what the page asks for."""

    def __init__(self, push_force: float) -> None:
        """Create the subscriptions, publishers and clients (``push_force`` in N)."""
        super().__init__("dashboard")
        self.push_force = push_force
        self._lock = threading.Lock()
        self._state: dict[str, Any] = {"joints": [], "t": None, "true": [], "estimate": [],
                                       "force": None, "setpoint": None, "lengths": None}
        self._diag: dict[str, dict[str, Any]] = {}
        qos = loop_qos(ifc.REALTIME)
        qos.depth = 10
        self.create_subscription(JointState, ifc.TRUE_STATE, self._on_true, qos)
        self.create_subscription(JointState, ifc.STATE_ESTIMATE, self._on_estimate, qos)
        self.create_subscription(WrenchStamped, ifc.FORCE, self._on_force, qos)
        self.create_subscription(Float64, ifc.SETPOINT, self._on_setpoint, DEFAULT_QOS)
        self.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, DEFAULT_QOS)
        self._setpoint_pub = self.create_publisher(Float64, ifc.SETPOINT, DEFAULT_QOS)
        self._push_pub = self.create_publisher(WrenchStamped, "disturbance", DEFAULT_QOS)
        self._reset = self.create_client(Trigger, "plant/reset")
        self.params = {n: AsyncParameterClient(self, n) for n in LOOP_NODES}
        self._lifecycle = {n: self.create_client(ChangeState, f"{n}/change_state")
                           for n in LOOP_NODES}
        self._geometry_timer = self.create_timer(1.0, self._ask_geometry)
        self._executor: SingleThreadedExecutor | None = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ state
    def _on_true(self, m: JointState) -> None:
        with self._lock:
            self._state.update(joints=list(m.name), true=[*m.position, *m.velocity],
                               t=m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)

    def _on_estimate(self, m: JointState) -> None:
        with self._lock:
            self._state["estimate"] = [*m.position, *m.velocity]

    def _on_force(self, m: WrenchStamped) -> None:
        with self._lock:
            self._state["force"] = float(m.wrench.force.x)

    def _on_setpoint(self, m: Float64) -> None:
        with self._lock:
            self._state["setpoint"] = float(m.data)

    def _on_diag(self, m: DiagnosticArray) -> None:
        ns = self.get_namespace().rstrip("/")
        for st in m.status:
            node = st.name.partition(": ")[0]
            if st.name != ifc.status_name(node) or st.hardware_id != f"{ns}/{node}":
                continue  # not a loop status, or a node of another namespace
            with self._lock:
                self._diag[node] = {"level": _level(st.level), "message": st.message,
                                    "values": {kv.key: kv.value for kv in st.values}}

    def _ask_geometry(self) -> None:
        """Read the link lengths (and the setpoint) once the nodes' services are up."""
        plant, ctrl = self.params["plant"], self.params["controller"]
        if self._state["lengths"] is None and plant.services_are_ready():
            plant.get_parameters(["model", "link_lengths"]).add_done_callback(self._on_geometry)
        if self._state["setpoint"] is None and ctrl.services_are_ready():
            ctrl.get_parameters(["setpoint"]).add_done_callback(self._on_setpoint_param)

    def _on_geometry(self, future: Any) -> None:
        if future.exception() is not None:
            return   # asked again at the next timer tick
        model, lengths = (v for v in future.result().values)
        n_links = {"single": 1, "double": 2, "triple": 3}.get(model.string_value, 0)
        found = list(lengths.double_array_value)
        if not found and n_links:
            found = list(default_model(n_links).link_lengths)
        if found:
            with self._lock:
                self._state["lengths"] = found

    def _on_setpoint_param(self, future: Any) -> None:
        if future.exception() is not None:
            return
        value = future.result().values[0].double_value
        with self._lock:
            if self._state["setpoint"] is None:
                self._state["setpoint"] = float(value)

    def snapshot(self) -> dict[str, Any]:
        """Return the page's view: state (None: not received), diagnostics, latency in ms."""
        with self._lock:
            snap = {k: (list(v) if isinstance(v, list) else v) for k, v in self._state.items()}
            diag = {n: {**d, "values": dict(d["values"])} for n, d in self._diag.items()}
        for key in ("true", "estimate"):
            snap[key] = [_finite(v) for v in snap[key]]
        values = diag.get("plant", {}).get("values", {})
        for out, key in LATENCY_KEYS.items():
            try:
                snap[out] = _finite(float(values[key]) / 1000.0)
            except (KeyError, ValueError):
                snap[out] = None
        snap["diagnostics"] = diag
        return snap

    # --------------------------------------------------------------- requests
    def publish_setpoint(self, value: float) -> None:
        """Publish ``setpoint`` (m); the controller takes it as its ``setpoint`` parameter."""
        self._setpoint_pub.publish(Float64(data=float(value)))
        with self._lock:
            self._state["setpoint"] = float(value)

    def push(self, direction: int) -> None:
        """Publish a ``disturbance`` of ``direction · push_force`` N on the cart, at once."""
        msg = WrenchStamped()
        msg.header.frame_id = ifc.FORCE_FRAME   # stamp zero: at once
        msg.wrench.force.x = float(direction) * self.push_force
        self._push_pub.publish(msg)

    def reset(self) -> Any | None:
        """Call ``plant/reset``; return the rclpy future (None when the service is absent)."""
        if not self._reset.service_is_ready():
            return None
        return self._reset.call_async(Trigger.Request())

    def change_state(self, node: str, activate: bool) -> Any | None:
        """Ask ``node`` to activate (or deactivate); the rclpy future (None: no service)."""
        client = self._lifecycle[node]
        if not client.service_is_ready():
            return None
        transition = Transition(id=Transition.TRANSITION_ACTIVATE if activate
                                else Transition.TRANSITION_DEACTIVATE)
        return client.call_async(ChangeState.Request(transition=transition))

    def set_parameters(self, node: str,
                       values: Sequence[tuple[str, list[float]]]) -> Any | None:
        """Set double-array parameters of ``node``; the rclpy future (None: no service)."""
        client = self.params[node]
        if not client.services_are_ready():
            return None
        return client.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, list(v))
                                      for name, v in values])

    def get_parameters(self, node: str, names: Sequence[str]) -> Any | None:
        """Get parameters of ``node``; the rclpy future (None: no service)."""
        client = self.params[node]
        if not client.services_are_ready():
            return None
        return client.get_parameters(list(names))

    # ------------------------------------------------------------- spinning
    def start(self) -> None:
        """Spin the node in a background thread until :meth:`stop`."""
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self)
        self._thread = threading.Thread(target=self._spin, name="dashboard-ros", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        executor = self._executor
        assert executor is not None
        try:
            while rclpy.ok(context=self.context):
                executor.spin_once(timeout_sec=0.1)
        except Exception:  # noqa: B902 - the context shut down under the spin: we are done
            if rclpy.ok(context=self.context):
                raise

    def stop(self) -> None:
        """Shut the context down, join the spin thread, destroy the node."""
        rclpy.try_shutdown(context=self.context)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._executor is not None:
            try:
                self._executor.shutdown()
            except Exception:  # noqa: B902 - handles already released with the context
                pass
        self.destroy_node()
