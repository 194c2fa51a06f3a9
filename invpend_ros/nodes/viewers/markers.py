"""``visualization`` MarkerArray of the pendulum for RViz / Foxglove (a pure function).

Everything is drawn in one fixed frame (``world`` by default, the URDF's root), from the state
alone, so it needs no TF: the cart (CUBE), one CYLINDER per link, the applied force (ARROW
from the cart's centre, length ∝ u), the track and its end stops at ±``track_limit`` (LINE_LIST,
only where a limit is set) and the cart setpoint (SPHERE on the track).  Positions and sizes
come from :mod:`invpend_ros.physics.geometry`, the same as the URDF's.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from geometry_msgs.msg import Point, Pose, Vector3
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from invpend_ros.physics.geometry import (COLOURS, Body, bodies, force_arrow, setpoint_position,
                                          shapes, track_lines)
from invpend_ros.physics.model import CartPendulum

#: Marker namespace; ids: 0 cart, 1…N the links, N+1 force, N+2 track, N+3 setpoint.
NAMESPACE = "invpend"


class Throttle:
    """Decide by sample stamps when to publish at ``rate`` Hz (0: never).

    Stamps, not the wall clock, so in lockstep the markers follow simulated time.  Publish
    times are due every ``1/rate`` s of stamps from the first sample; each due time takes the
    first sample at or after it, so the count per second is ``rate`` on average (a sample
    period that does not divide ``1/rate`` jitters them by up to one period).  After a jump in
    the stamps of more than ``1/rate`` (a pause) the schedule restarts at the new sample.
    """

    def __init__(self, rate: float) -> None:
        """Publish ``rate`` times per second of stamps; 0 turns publishing off."""
        if not rate >= 0:
            raise ValueError(f"visualization_rate: must be >= 0 Hz, got {rate}")
        self.period_ns = round(1e9 / rate) if rate > 0 else None
        self.next_ns: int | None = None

    def due(self, stamp_ns: int) -> bool:
        """Return whether the sample stamped ``stamp_ns`` is to be published (and note it)."""
        if self.period_ns is None:
            return False
        if self.next_ns is not None and stamp_ns < self.next_ns:
            return False
        behind = self.next_ns is None or stamp_ns - self.next_ns >= self.period_ns
        self.next_ns = (stamp_ns if behind else self.next_ns) + self.period_ns
        return True


def _point(p: Sequence[float]) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _marker(kind: int, ident: int, colour: str, scale: Sequence[float]) -> Marker:
    m = Marker(ns=NAMESPACE, id=ident, type=kind, action=Marker.ADD)
    m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
    r, g, b, a = COLOURS[colour]
    m.color = ColorRGBA(r=r, g=g, b=b, a=a)
    m.pose.orientation.w = 1.0
    return m


def _solid(body: Body, ident: int) -> Marker:
    kind = Marker.CUBE if body.kind == "box" else Marker.CYLINDER
    m = _marker(kind, ident, "cart" if body.kind == "box" else "pole", body.size)
    qx, qy, qz, qw = body.quaternion
    m.pose = Pose(position=_point(body.position))
    m.pose.orientation.x, m.pose.orientation.y = qx, qy
    m.pose.orientation.z, m.pose.orientation.w = qz, qw
    return m


def marker_array(model: CartPendulum, x: Sequence[float], u: float, track_limit: float,
                 setpoint: float, stamp_ns: int, frame: str = "world",
                 force_scale: float | None = None) -> MarkerArray:
    """Markers of state ``x`` = [q, q̇] with force ``u`` (N), stamped ``stamp_ns`` in ``frame``.

    ``force_scale`` in m/N (default :func:`geometry.force_arrow`'s); ``track_limit`` ≤ 0 leaves
    the track marker out.
    """
    q = np.asarray(x, dtype=float)[:model.n_q]
    markers = [_solid(b, i) for i, b in enumerate(bodies(model, q))]
    n, width = model.n_links, shapes(model).pole_radius
    arrow = _marker(Marker.ARROW, n + 1, "force", (width, 2 * width, 2 * width))
    arrow.points = [_point(p) for p in force_arrow(model, q, u, force_scale)]
    markers.append(arrow)
    lines = track_lines(model, track_limit)
    if lines:
        track = _marker(Marker.LINE_LIST, n + 2, "track", (width / 2, 0.0, 0.0))
        track.points = [_point(p) for segment in lines for p in segment]
        markers.append(track)
    dot = _marker(Marker.SPHERE, n + 3, "setpoint", (2 * width,) * 3)
    dot.pose.position = _point(setpoint_position(model, setpoint))
    markers.append(dot)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    for m in markers:
        m.header.frame_id = frame
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    return MarkerArray(markers=markers)
