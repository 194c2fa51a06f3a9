"""Foxglove live view: a Foxglove WebSocket server fed by plain Python calls (no rclpy).

:class:`FoxgloveView` serves, on 127.0.0.1 by default, the channels

==================  ===========================  ==============================================
topic               schema (encoding)            content
==================  ===========================  ==============================================
``/true_state``     ``JointState`` (json)        name, position, velocity, effort = [u, 0, …]
``/state_estimate`` ``JointStateEstimate`` (json) as above plus ``position_lower/upper``,
                                                 ``velocity_lower/upper`` = x̂ ∓ 2σ, and ``sigma``
``/force``          ``Force`` (json)             ``wrench.force.x`` = u in N
``/latency``        ``Latency`` (json)           ``p50_us``, ``p99_us`` (sensor-to-actuation)
``/diagnostics``    ``Diagnostics`` (json)       ``status``: name, level, message, values
``/scene``          ``foxglove.SceneUpdate``     cart, links, force arrow, track, setpoint
``/tf``             ``foxglove.FrameTransforms`` the URDF's frames (``geometry.chain``)
==================  ===========================  ==============================================

Field names follow the ROS messages (``header.stamp.sec/nanosec``, JointState's arrays,
WrenchStamped's ``wrench.force.x``), so one Foxglove layout plots either this view or the ROS
topics through a bridge.  The WebSocket subprotocol is the SDK's (``foxglove.sdk.v1``).
Nothing is encoded for a channel that no client has subscribed to.

The server is read-only: it advertises no capabilities (no ``clientPublish``, ``parameters``
or ``services``), so a client can subscribe and nothing else.  The SDK checks neither the
``Host`` nor the ``Origin`` of a connection, which is why: any page a local browser opens can
read these channels (docs/dashboard.md, "Security").  Add a capability only behind such a check.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import foxglove
import numpy as np
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.messages import (ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive,
                               FrameTransform, FrameTransforms, LinePrimitive,
                               LinePrimitiveLineType, Point3, Pose, Quaternion, SceneEntity,
                               SceneUpdate, SpherePrimitive, Timestamp, Vector3)

from invpend_ros.physics.geometry import (COLOURS, Body, bodies, force_arrow, joint_transforms,
                                          setpoint_position, shapes, track_lines)
from invpend_ros.physics.model import CartPendulum

_NUMBERS = {"type": "array", "items": {"type": "number"}}
_HEADER = {"type": "object", "properties": {
    "stamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                               "nanosec": {"type": "integer"}}},
    "frame_id": {"type": "string"}}}


def _schema(title: str, **fields: Any) -> dict[str, Any]:
    return {"type": "object", "title": title,
            "properties": {"header": _HEADER, **fields}}


SCHEMAS = {
    "/true_state": _schema("JointState", name={"type": "array", "items": {"type": "string"}},
                           position=_NUMBERS, velocity=_NUMBERS, effort=_NUMBERS),
    "/state_estimate": _schema(
        "JointStateEstimate", name={"type": "array", "items": {"type": "string"}},
        position=_NUMBERS, velocity=_NUMBERS, sigma=_NUMBERS, position_lower=_NUMBERS,
        position_upper=_NUMBERS, velocity_lower=_NUMBERS, velocity_upper=_NUMBERS),
    "/force": _schema("Force", wrench={"type": "object", "properties": {"force": {
        "type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}}}),
    "/latency": _schema("Latency", p50_us={"type": "number"}, p99_us={"type": "number"}),
    "/diagnostics": _schema("Diagnostics", status={"type": "array", "items": {
        "type": "object", "properties": {
            "name": {"type": "string"}, "level": {"type": "integer"},
            "message": {"type": "string"}, "values": {"type": "object"}}}}),
}
#: Every topic the view advertises.
TOPICS = tuple(SCHEMAS) + ("/scene", "/tf")


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _header(t: float, frame: str = "") -> dict[str, Any]:
    sec, nanosec = divmod(_ns(t), 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}


def _floats(values: Any) -> list[float | None]:
    """JSON numbers; NaN/inf (not valid JSON) become null."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def _joint_names(n_q: int) -> list[str]:
    """``cart``, ``pole1`` … for a state of n_q coordinates (``CartPendulum.joint_names``)."""
    return ["cart"] + [f"pole{i}" for i in range(1, n_q)]


def _vec(p: Sequence[float]) -> Vector3:
    return Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _colour(name: str) -> Color:
    r, g, b, a = COLOURS[name]
    return Color(r=r, g=g, b=b, a=a)


def _pose(position: Sequence[float], quaternion: Sequence[float] = (0, 0, 0, 1)) -> Pose:
    x, y, z, w = (float(v) for v in quaternion)
    return Pose(position=_vec(position), orientation=Quaternion(x=x, y=y, z=z, w=w))


def _primitive(body: Body) -> CubePrimitive | CylinderPrimitive:
    pose = _pose(body.position, body.quaternion)
    if body.kind == "box":
        return CubePrimitive(pose=pose, size=_vec(body.size), color=_colour("cart"))
    return CylinderPrimitive(pose=pose, size=_vec(body.size), bottom_scale=1.0, top_scale=1.0,
                             color=_colour("pole"))


class FoxgloveView:
    """Foxglove WebSocket server with the loop's channels (see the module docstring).

    Parameters
    ----------
    model : CartPendulum or None
        The plant's model (shapes of the scene).  ``None`` until it is known
        (:meth:`set_model`, e.g. from ``robot_description``): the state, estimate, force,
        latency and diagnostics channels work without it, ``/scene`` and ``/tf`` stay silent.
    port : int
        TCP port; 0 picks a free one (read it back from :attr:`port`).
    host : str
        Address to bind; loopback by default.
    track_limit, setpoint : float
        Drawn in the scene (m); ``track_limit`` ≤ 0 draws no track.
    """

    def __init__(self, model: CartPendulum | None, port: int = 8765, host: str = "127.0.0.1",
                 track_limit: float = 0.0, setpoint: float = 0.0,
                 name: str = "invpend_ros") -> None:
        """Create the channels on a private context and start the server."""
        self.model = model
        self.track_limit = float(track_limit)
        self.setpoint = float(setpoint)
        self._context = foxglove.Context()
        self._json = {topic: foxglove.Channel(topic, schema=schema, context=self._context)
                      for topic, schema in SCHEMAS.items()}
        self._scene = SceneUpdateChannel("/scene", context=self._context)
        self._tf = FrameTransformsChannel("/tf", context=self._context)
        self._server = foxglove.start_server(name=name, host=host, port=port,
                                             context=self._context)

    def set_model(self, model: CartPendulum) -> None:
        """Draw ``model`` from the next true state on."""
        self.model = model

    @property
    def port(self) -> int:
        """TCP port the server listens on."""
        return self._server.port

    def subscribed(self) -> set[str]:
        """Topics that some client is subscribed to now."""
        channels = {**self._json, "/scene": self._scene, "/tf": self._tf}
        return {topic for topic, channel in channels.items() if channel.has_sinks()}

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        self._server.stop()

    def _log(self, topic: str, t: float, **fields: Any) -> None:
        channel = self._json[topic]
        if channel.has_sinks():
            channel.log({"header": _header(t), **fields})

    # ------------------------------------------------------------ feeds
    def on_true_state(self, t: float, x: Sequence[float], u: float) -> None:
        """Publish the true state x = [q, q̇] at t (s), applied force u (N); move the scene."""
        x = np.asarray(x, dtype=float)
        n = len(x) // 2
        effort = [float(u)] + [0.0] * (n - 1)
        self._log("/true_state", t, name=_joint_names(n), position=_floats(x[:n]),
                  velocity=_floats(x[n:]), effort=_floats(effort))
        if self.model is not None and self.model.n_q == n and np.all(np.isfinite(x[:n])):
            self._log_scene(t, x[:n], float(u))

    def on_estimate(self, t: float, x: Sequence[float], sigma: Sequence[float]) -> None:
        """Publish the estimate x̂ = [q, q̇] with σ = √diag(P) (both of length 2(N+1))."""
        x, s = np.asarray(x, dtype=float), np.asarray(sigma, dtype=float)
        n = len(x) // 2
        lower, upper = x - 2 * s, x + 2 * s
        self._log("/state_estimate", t, name=_joint_names(n), position=_floats(x[:n]),
                  velocity=_floats(x[n:]), sigma=_floats(s),
                  position_lower=_floats(lower[:n]), position_upper=_floats(upper[:n]),
                  velocity_lower=_floats(lower[n:]), velocity_upper=_floats(upper[n:]))

    def on_force(self, t: float, u: float) -> None:
        """Publish the force command u (N) stamped t (s), as on the ``force`` topic."""
        self._log("/force", t, wrench={"force": {"x": _floats([u])[0], "y": 0.0, "z": 0.0}})

    def on_latency(self, t: float, p50_us: float, p99_us: float) -> None:
        """Publish the sensor-to-actuation latency percentiles in µs (plant diagnostics)."""
        p50, p99 = _floats([p50_us, p99_us])
        self._log("/latency", t, p50_us=p50, p99_us=p99)

    def on_diagnostics(self, t: float,
                       statuses: Mapping[str, tuple[int, str, Mapping[str, str]]]) -> None:
        """Publish diagnostic statuses by name: (level 0-3, message, key/values)."""
        self._log("/diagnostics", t, status=[
            {"name": name, "level": int(level), "message": str(message),
             "values": {str(k): str(v) for k, v in values.items()}}
            for name, (level, message, values) in statuses.items()])

    # ------------------------------------------------------------ scene
    def _log_scene(self, t: float, q: np.ndarray, u: float) -> None:
        stamp = Timestamp(*divmod(_ns(t), 1_000_000_000))
        if self._tf.has_sinks():
            self._tf.log(FrameTransforms(transforms=[
                FrameTransform(timestamp=stamp, parent_frame_id=joint.parent,
                               child_frame_id=joint.child, translation=_vec(translation),
                               rotation=Quaternion(x=r[0], y=r[1], z=r[2], w=r[3]))
                for joint, translation, r in joint_transforms(self.model, q)]))
        if self._scene.has_sinks():
            self._scene.log(SceneUpdate(entities=[self.scene_entity(q, u, stamp)]))

    def scene_entity(self, q: np.ndarray, u: float, stamp: Timestamp) -> SceneEntity:
        """Return the pendulum as one entity ``pendulum`` in frame ``world``."""
        solids = [_primitive(b) for b in bodies(self.model, q)]  # the cart first, then links
        r = shapes(self.model).pole_radius
        dot = SpherePrimitive(pose=_pose(setpoint_position(self.model, self.setpoint)),
                              size=_vec((2 * r,) * 3), color=_colour("setpoint"))
        return SceneEntity(timestamp=stamp, frame_id="world", id="pendulum",
                           cubes=solids[:1], cylinders=solids[1:], arrows=[self._arrow(q, u)],
                           lines=self._track(), spheres=[dot])

    def _arrow(self, q: np.ndarray, u: float) -> ArrowPrimitive:
        """Force arrow: tail at the cart, pointing along ±x, total length ∝ |u|."""
        r = shapes(self.model).pole_radius
        start, end = force_arrow(self.model, q, u)
        length = float(abs(end[0] - start[0]))
        head = min(2 * r, length)
        turn = (0, 0, 0, 1) if u >= 0 else (0, 0, 1, 0)  # identity points the arrow along +x
        return ArrowPrimitive(pose=_pose(start, turn), shaft_length=length - head,
                              shaft_diameter=r, head_length=head, head_diameter=2 * r,
                              color=_colour("force"))

    def _track(self) -> list[LinePrimitive]:
        """Return the track and its end stops (none without a track limit)."""
        points = [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                  for segment in track_lines(self.model, self.track_limit) for p in segment]
        if not points:
            return []
        return [LinePrimitive(type=LinePrimitiveLineType.LineList, pose=_pose((0, 0, 0)),
                              thickness=shapes(self.model).pole_radius / 2, points=points,
                              color=_colour("track"))]
