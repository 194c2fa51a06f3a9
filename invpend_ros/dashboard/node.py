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

Time on the page is seconds since the loop started (:class:`LoopTime`): the stamps themselves in
lockstep (sample k is stamped k·T, simulated time), the stamps less the loop's first stamp in
realtime (wall-clock stamps; the start is the newest stamp less (step + skipped periods)·T of the
plant's diagnostics).  The margins panel (:func:`margins_view`) sets the controller's delay
margin against the plant's measured latency p99.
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
#: The controller's margins keys shown in the margins panel (``controller: loop`` values).
MARGIN_KEYS = ("delay_margin_s", "gain_margin_lower", "gain_margin_upper", "sensitivity_peak",
               "design_delay_s", "margins_noise")
#: Plant parameters read once its parameter service is up (scene and time axis).
PLANT_PARAMS = ("model", "link_lengths", "time_mode", "control_rate", "track_limit")
#: Delay margin over latency p99 at or above which the margin is green (amber from 1).
GREEN_RATIO = 2.0
#: How far (s) a realtime start estimate must move to count as a new run.
NEW_RUN_S = 1.0
assert set(MARGIN_KEYS) <= set(ifc.DIAGNOSTICS_KEYS["controller"]), MARGIN_KEYS


def _finite(v: float) -> float | None:
    """JSON has no NaN: a missing value is ``None``."""
    return float(v) if math.isfinite(v) else None


def _level(raw: Any) -> int:
    return raw[0] if isinstance(raw, (bytes, bytearray)) else int(raw)


def _number(text: Any) -> float:
    """Parse a diagnostics value (a string, ``inf`` and ``nan`` included); NaN when not one."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _sig3(v: float) -> str:
    """Three significant digits as a person reads them: ``172``, ``0.491``, ``2468``."""
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    text = f"{v:.3g}"
    return f"{v:.0f}" if "e" in text and 1e3 <= abs(v) < 1e5 else text


def _ms(seconds: float) -> str:
    return "–" if math.isnan(seconds) else f"{_sig3(1e3 * seconds)} ms"


def margins_view(values: dict[str, str], level: int, message: str,
                 latency_p99_s: float | None, time_mode: str | None) -> dict[str, Any]:
    """Set the controller's margins against the plant's latency p99: the margins panel.

    Parameters
    ----------
    values : dict[str, str]
        The controller's ``controller: loop`` values as they come (strings); empty when the
        controller has not been heard.
    level, message : int, str
        That status's level and message (the controller's own warnings, ``; ``-joined).
    latency_p99_s : float or None
        The plant's measured latency p99 (s; None: not measured yet).
    time_mode : str or None
        The loop's time mode (lockstep: the latency does not delay the simulated loop).

    Returns
    -------
    dict
        JSON-safe: ``fields`` (the displayed text of each margin, three significant digits;
        the delay margin and design delay in ms), ``ratio`` (delay margin / latency p99, None
        when either is unknown or the margin is infinite), ``verdict`` (``ok`` ≥ 2×,
        ``tight`` ≥ 1×, ``exceeded`` < 1×, ``none`` no delay limit, ``unknown``), ``line``
        (the verdict as one line), ``note`` (the time mode's caveat), ``warning`` (the
        controller's message when it warns, else ``""``) and ``delay_margin_ms`` (a number;
        None unless finite).
    """
    dm = _number(values.get("delay_margin_s"))
    lo, hi = _number(values.get("gain_margin_lower")), _number(values.get("gain_margin_upper"))
    fields = {
        "delay_margin": _ms(dm),
        "gain_margin": "–" if math.isnan(lo) and math.isnan(hi) else
        f"{_sig3(lo)} … {_sig3(hi)}",
        "sensitivity_peak": _sig3(_number(values.get("sensitivity_peak"))),
        "design_delay": _ms(_number(values.get("design_delay_s"))),
        "margins_noise": values.get("margins_noise") or "–",
        "latency_p99": "–" if latency_p99_s is None else _ms(latency_p99_s),
    }
    ratio = None
    if math.isnan(dm) or latency_p99_s is None:
        verdict = "unknown"
        line = ("waiting for the controller's margins" if math.isnan(dm)
                else "waiting for the plant's latency")
    elif math.isinf(dm):
        verdict, line = "none", "no delay limit: the designed loop stands any delay"
    else:
        ratio = dm / latency_p99_s if latency_p99_s > 0 else math.inf
        lat = fields["latency_p99"]
        if ratio >= GREEN_RATIO:
            verdict = "ok"
            line = f"delay margin {fields['delay_margin']} ≥ {GREEN_RATIO:g} × latency p99 {lat}"
        elif ratio >= 1.0:
            verdict = "tight"
            line = (f"delay margin {fields['delay_margin']} < {GREEN_RATIO:g} × latency p99 "
                    f"{lat}: little to spare")
        else:
            verdict = "exceeded"
            line = (f"latency p99 {lat} > delay margin {fields['delay_margin']}: in realtime "
                    f"the loop cannot stand this latency")
        ratio = ratio if math.isfinite(ratio) else None
    note = ("lockstep: the latency does not delay the simulated loop; this is what a realtime "
            "run would face" if time_mode == ifc.LOCKSTEP else "")
    return {"fields": fields, "ratio": ratio, "verdict": verdict, "line": line, "note": note,
            "warning": message if level >= ifc.WARN and values else "",
            "delay_margin_ms": _finite(1e3 * dm)}


class LoopTime:
    """Seconds since the loop started, from the true state's stamps.

    Lockstep: sample k is stamped k·T (simulated time), so the stamp is the answer.  Realtime:
    sample j is stamped t0 + j·T on the plant's (wall) clock; t0 = the newest stamp less
    (``step`` + ``skipped_periods``)·T when a plant diagnostics status arrives (a few periods
    off at most: the status and the newest stamp are not taken at one instant), kept until the
    estimate moves by more than :data:`NEW_RUN_S` with the step going back (a new plant run).
    Paused time counts (the stamps skip it).
    """

    def __init__(self) -> None:
        """Nothing known: no mode, no period, no start."""
        self.mode: str | None = None
        self.period: float | None = None
        self.t0: float | None = None
        self._step = -1

    def heard(self, stamp: float | None, values: dict[str, str]) -> None:
        """Take a plant status's values (``time_mode``, ``step``, ``skipped_periods``)."""
        mode = values.get("time_mode")
        if mode in ifc.TIME_MODES:
            self.mode = mode
        try:
            slots = int(values[ifc.STEP]) + int(values.get(ifc.SKIPPED_PERIODS, 0))
        except (KeyError, ValueError):
            return
        step, self._step = self._step, slots
        if self.mode != ifc.REALTIME or self.period is None or stamp is None:
            return
        t0 = stamp - slots * self.period
        if self.t0 is None or (slots < step and abs(t0 - self.t0) > NEW_RUN_S):
            self.t0 = t0

    def since_start(self, stamp: float | None) -> float | None:
        """Seconds since the loop started of ``stamp``; None while that is not known."""
        if stamp is None or self.mode is None:
            return None
        if self.mode == ifc.LOCKSTEP:
            return stamp
        return None if self.t0 is None else stamp - self.t0


class DashboardNode(Node):
    """Collect the loop's state; publish and call what the page asks for."""

    def __init__(self, push_force: float) -> None:
        """Create the subscriptions, publishers and clients (``push_force`` in N)."""
        super().__init__("dashboard")
        self.push_force = push_force
        self._lock = threading.Lock()
        self._state: dict[str, Any] = {"joints": [], "true": [], "estimate": [],
                                       "force": None, "setpoint": None, "lengths": None,
                                       "track_limit": None}
        self._stamp: float | None = None
        self._time = LoopTime()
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
            self._state.update(joints=list(m.name), true=[*m.position, *m.velocity])
            self._stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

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
            values = {kv.key: kv.value for kv in st.values}
            with self._lock:
                self._diag[node] = {"level": _level(st.level), "message": st.message,
                                    "values": values}
                if node == "plant":
                    self._time.heard(self._stamp, values)

    def _ask_geometry(self) -> None:
        """Read the link lengths (and the setpoint) once the nodes' services are up."""
        plant, ctrl = self.params["plant"], self.params["controller"]
        if self._state["lengths"] is None and plant.services_are_ready():
            plant.get_parameters(list(PLANT_PARAMS)).add_done_callback(self._on_geometry)
        if self._state["setpoint"] is None and ctrl.services_are_ready():
            ctrl.get_parameters(["setpoint"]).add_done_callback(self._on_setpoint_param)

    def _on_geometry(self, future: Any) -> None:
        if future.exception() is not None:
            return   # asked again at the next timer tick
        model, lengths, mode, rate, track = future.result().values
        n_links = {"single": 1, "double": 2, "triple": 3}.get(model.string_value, 0)
        found = list(lengths.double_array_value)
        if not found and n_links:
            found = list(default_model(n_links).link_lengths)
        with self._lock:
            if mode.string_value in ifc.TIME_MODES and self._time.mode is None:
                self._time.mode = mode.string_value
            if rate.double_value > 0:
                self._time.period = 1.0 / rate.double_value
            self._state["track_limit"] = _finite(track.double_value)
            if found:
                self._state["lengths"] = found

    def _on_setpoint_param(self, future: Any) -> None:
        if future.exception() is not None:
            return
        value = future.result().values[0].double_value
        with self._lock:
            if self._state["setpoint"] is None:
                self._state["setpoint"] = float(value)

    def snapshot(self) -> dict[str, Any]:
        """Return the page's view: state (None: not received), diagnostics, latency in ms.

        ``t`` is seconds since the loop started (:class:`LoopTime`; None until known) and
        ``time_mode`` the loop's mode; ``margins`` the margins panel (:func:`margins_view`).
        """
        with self._lock:
            snap = {k: (list(v) if isinstance(v, list) else v) for k, v in self._state.items()}
            diag = {n: {**d, "values": dict(d["values"])} for n, d in self._diag.items()}
            t = self._time.since_start(self._stamp)
            snap["t"] = None if t is None else _finite(t)
            snap["time_mode"] = self._time.mode
        for key in ("true", "estimate"):
            snap[key] = [_finite(v) for v in snap[key]]
        values = diag.get("plant", {}).get("values", {})
        for out, key in LATENCY_KEYS.items():
            try:
                snap[out] = _finite(float(values[key]) / 1000.0)
            except (KeyError, ValueError):
                snap[out] = None
        ctrl = diag.get("controller", {"level": 0, "message": "", "values": {}})
        p99 = snap["latency_p99_ms"]
        snap["margins"] = margins_view(ctrl["values"], ctrl["level"], ctrl["message"],
                                       None if p99 is None else p99 / 1000.0, snap["time_mode"])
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
