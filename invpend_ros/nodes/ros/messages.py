"""JointState / WrenchStamped / Float64MultiArray ⇄ numpy, and validation of incoming messages.

Writers keep one preallocated message each and write into its ``array('d')`` fields through
numpy views (rclpy serialises at ``publish``, so reusing the object is safe).  Readers return
``(value, reason)``: ``reason`` is ``None`` for a usable message, otherwise a short string
naming what is wrong (wrong joint names or lengths, non-finite or absurd values).
"""

from __future__ import annotations

from array import array
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from invpend_ros.params.settings import channel_index
from invpend_ros.interface import ABSURD_FORCE, FORCE_FRAME, FUTURE_TOLERANCE_NS


def stamp_ns(stamp: Time) -> int:
    """Convert a ``builtin_interfaces/Time`` to integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def from_future(node: Node, ns: int) -> bool:
    """Tell whether stamp ``ns`` lies beyond the node's clock plus the tolerance.

    Nodes call it only where a stamp jumps ahead of the stream (first message, or a gap), so
    that the hot path pays nothing.  In lockstep the clock is /clock, which the plant
    publishes with each sample, so a real stamp is never more than a period or two ahead.
    A clock at 0 has not started (``use_sim_time`` before the first /clock: a node restarted
    into a running lockstep loop, which replays it the stamps it missed, while the plant
    waits for their answer) and judges nothing.
    """
    now = node.get_clock().now().nanoseconds
    return now != 0 and ns - now > FUTURE_TOLERANCE_NS


def refuse_future(node: Node, counts: dict[str, int], ns: int, what: str) -> bool:
    """Refuse a ``what`` stamped ``ns`` if it is from the future: count, warn, return True.

    Accepted, it would block every later message of the stream as out of order.
    """
    if not from_future(node, ns):
        return False
    counts["future_stamp"] += 1
    node.get_logger().warning(f"{what} refused: stamped in the future ({ns * 1e-9:.3f} s)",
                              throttle_duration_sec=5.0)
    return True


def set_stamp(stamp: Time, ns: int) -> None:
    """Write integer nanoseconds into a ``builtin_interfaces/Time`` in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def _preallocate(msg: object, field: str, n: int) -> np.ndarray:
    """Give ``msg.<field>`` n zeros and return a writable numpy view of the stored array.

    The view is taken *after* assignment, since the generated setter may copy its argument.
    """
    setattr(msg, field, array("d", bytes(8 * n)))
    return np.frombuffer(getattr(msg, field), dtype=float)


def _as_array(values: Sequence[float]) -> np.ndarray:
    return np.asarray(values, dtype=float)


# ------------------------------------------------------------------- full state
class StateWriter:
    """JointState with every joint: position = q, velocity = q̇, optional effort[0] = u."""

    def __init__(self, joint_names: Sequence[str], with_effort: bool = False) -> None:
        """Preallocate the message for these joints."""
        n = len(joint_names)
        self.n_q = n
        self.msg = JointState()
        self.msg.name = list(joint_names)
        self._q = _preallocate(self.msg, "position", n)
        self._qd = _preallocate(self.msg, "velocity", n)
        if with_effort:
            self._effort = _preallocate(self.msg, "effort", n)

    def fill(self, x: np.ndarray, ns: int, effort: float | None = None) -> JointState:
        """Write state x = [q, q̇] and the stamp; returns the (reused) message."""
        self._q[:] = x[:self.n_q]
        self._qd[:] = x[self.n_q:]
        if effort is not None:
            self._effort[0] = effort
        set_stamp(self.msg.header.stamp, ns)
        return self.msg


class StateReader:
    """Checks and unpacks a full-state JointState into x = [q, q̇]."""

    def __init__(self, joint_names: Sequence[str]) -> None:
        """Expect exactly these joint names, in order."""
        self.names = list(joint_names)
        self.n_q = len(self.names)
        self._x = np.zeros(2 * self.n_q)

    def read(self, msg: JointState) -> tuple[np.ndarray, str | None]:
        """Return (x, reason); x is a reused buffer, valid until the next call."""
        if list(msg.name) != self.names:
            return self._x, f"joint names {list(msg.name)} (expected {self.names})"
        if len(msg.position) != self.n_q or len(msg.velocity) != self.n_q:
            return self._x, (f"position/velocity lengths {len(msg.position)}/"
                             f"{len(msg.velocity)} (expected {self.n_q})")
        self._x[:self.n_q] = _as_array(msg.position)
        self._x[self.n_q:] = _as_array(msg.velocity)
        if not np.all(np.isfinite(self._x)):
            return self._x, "non-finite state"
        return self._x, None


# ------------------------------------------------------------------ measurement
class MeasurementLayout:
    """Where each measured channel sits in a measurement JointState (contract table).

    ``name`` lists the joints that have a measured channel, in ``measured`` order; a channel
    ``<joint>_position|angle`` is ``position[i]``, ``<joint>_velocity`` is ``velocity[i]``;
    ``velocity`` is empty unless some velocity is measured; unmeasured slots are NaN.
    """

    def __init__(self, channels: Sequence[str], n_links: int) -> None:
        """Lay out the channels of a model with ``n_links`` links."""
        self.channels = tuple(channels)
        n_q = n_links + 1
        joints = ["cart"] + [f"pole{i + 1}" for i in range(n_links)]
        self.names: list[str] = []
        pos_slot, pos_chan, vel_slot, vel_chan = [], [], [], []
        for k, c in enumerate(self.channels):
            idx = channel_index(c, n_links)
            joint = joints[idx % n_q]
            if joint not in self.names:
                self.names.append(joint)
            slot = self.names.index(joint)
            (vel_slot if idx >= n_q else pos_slot).append(slot)
            (vel_chan if idx >= n_q else pos_chan).append(k)
        self.state_index = np.array([channel_index(c, n_links) for c in self.channels])
        self.pos_slot, self.pos_chan = np.array(pos_slot, int), np.array(pos_chan, int)
        self.vel_slot, self.vel_chan = np.array(vel_slot, int), np.array(vel_chan, int)
        self.n_joints = len(self.names)
        self.has_velocity = bool(vel_slot)


class MeasurementWriter:
    """Fills the preallocated measurement message from y (one value per channel)."""

    def __init__(self, layout: MeasurementLayout) -> None:
        """Preallocate, with NaN in the unmeasured slots."""
        self.layout = layout
        self.msg = JointState()
        self.msg.name = list(layout.names)
        self._pos = _preallocate(self.msg, "position", layout.n_joints)
        self._pos[:] = np.nan
        if layout.has_velocity:
            self._vel = _preallocate(self.msg, "velocity", layout.n_joints)
            self._vel[:] = np.nan

    def fill(self, y: np.ndarray, ns: int) -> JointState:
        """Write y and the stamp; returns the (reused) message."""
        lay = self.layout
        self._pos[lay.pos_slot] = y[lay.pos_chan]
        if lay.has_velocity:
            self._vel[lay.vel_slot] = y[lay.vel_chan]
        set_stamp(self.msg.header.stamp, ns)
        return self.msg


class MeasurementReader:
    """Checks a measurement JointState and extracts y; non-finite y is returned, not refused."""

    def __init__(self, layout: MeasurementLayout) -> None:
        """Expect the joints and lengths of ``layout``."""
        self.layout = layout
        self._y = np.zeros(len(layout.channels))

    def read(self, msg: JointState) -> tuple[np.ndarray, str | None]:
        """Return (y, reason); reason only for structural faults (names, lengths)."""
        lay = self.layout
        if list(msg.name) != lay.names:
            return self._y, f"joint names {list(msg.name)} (expected {lay.names})"
        n_vel = lay.n_joints if lay.has_velocity else 0
        if len(msg.position) != lay.n_joints or len(msg.velocity) not in (n_vel, lay.n_joints):
            return self._y, (f"position/velocity lengths {len(msg.position)}/"
                             f"{len(msg.velocity)} (expected {lay.n_joints}/{n_vel})")
        self._y[lay.pos_chan] = _as_array(msg.position)[lay.pos_slot]
        if lay.has_velocity:
            self._y[lay.vel_chan] = _as_array(msg.velocity)[lay.vel_slot]
        return self._y, None


# ------------------------------------------------------------------------ force
class ForceWriter:
    """Preallocated WrenchStamped, ``frame_id = "cart"``, force on ``wrench.force.x``."""

    def __init__(self) -> None:
        """Preallocate."""
        self.msg = WrenchStamped()
        self.msg.header.frame_id = FORCE_FRAME

    def fill(self, u: float, ns: int) -> WrenchStamped:
        """Write u and the stamp; returns the (reused) message."""
        self.msg.wrench.force.x = float(u)
        set_stamp(self.msg.header.stamp, ns)
        return self.msg


def read_force(msg: WrenchStamped) -> tuple[float, str | None]:
    """Return (u, reason); NaN/inf or |u| > 1e6 N is refused."""
    u = msg.wrench.force.x
    if not np.isfinite(u):
        return u, "non-finite force"
    if abs(u) > ABSURD_FORCE:
        return u, f"absurd force {u:.3g} N"
    return u, None


# ------------------------------------------------------------------- covariance
class CovarianceWriter:
    """Float64MultiArray with P row-major and dims rows × cols (no header)."""

    def __init__(self, n: int) -> None:
        """Preallocate an n×n layout."""
        self.msg = Float64MultiArray()
        self.msg.layout.dim = [MultiArrayDimension(label="rows", size=n, stride=n * n),
                               MultiArrayDimension(label="cols", size=n, stride=n)]
        self._data = _preallocate(self.msg, "data", n * n)

    def fill(self, P: np.ndarray) -> Float64MultiArray:
        """Write P; returns the (reused) message."""
        self._data[:] = P.ravel()
        return self.msg
