"""
Live console monitor of the balancing loop (contract: ``docs/interface.md``).

Only subscribes (never publishes a loop topic), so it coexists with ``ros2 topic echo``. Loop
topics are read BEST_EFFORT / VOLATILE, which matches both the realtime (best-effort) and the
lockstep (reliable) publishers, so one monitor works in either time mode.  What it shows:
:mod:`invpend_ros.nodes.viewers.monitor_view`.  ``--plain`` / ``plain:=true`` prints one line per
refresh; ``--once`` / ``once:=true`` prints one snapshot once the data is complete, then exits.
``--foxglove PORT`` also serves a Foxglove live view
(:mod:`invpend_ros.nodes.viewers.foxglove_monitor`).
"""

from __future__ import annotations

import argparse
from collections import deque
import math
import sys
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from invpend_ros import interface as ifc
from invpend_ros.nodes.viewers.monitor_view import render, REQUIRED, Snapshot, Status
from invpend_ros.nodes.ros.diagnostics import steady_clock
from invpend_ros.nodes.ros.log import ThrottledLogging
from invpend_ros.nodes.ros.messages import stamp_ns
from invpend_ros.nodes.ros.parameters import check_unknown, declare_table, read_table
from invpend_ros.nodes.ros.qos import loop_qos
from invpend_ros.nodes.ros.runtime import run
from invpend_ros.params.schema import for_node

#: Wall seconds ``once`` waits for a diagnostics status (they come at 1 Hz).
DIAGNOSTICS_WAIT = 3.0


class Monitor(ThrottledLogging, Node):
    """Collect the loop topics and ``/diagnostics`` into a :class:`Snapshot`; print it."""

    NODE_NAME = "monitor"

    def __init__(self, plain: bool = False, once: bool = False, timeout: float = 0.0,
                 foxglove: tuple[int, str] | None = None) -> None:
        """Declare the parameters (the arguments override them), subscribe, start the timer.

        ``foxglove``: (port, host) of a Foxglove live view to serve as well.
        """
        super().__init__(self.NODE_NAME)
        table = for_node(self.NODE_NAME)
        declare_table(self, table)
        check_unknown(self, self.NODE_NAME)
        p = read_table(self, table)
        self.window = float(p["rate_window"])
        self.once = once or bool(p["once"])
        self.tty = not (plain or p["plain"] or not sys.stdout.isatty())
        self.timeout = timeout or float(p["timeout"])
        self.snap, self.exit_code, self.start = Snapshot(), 0, time.monotonic()
        loop: tuple[tuple[str, Any, Callable[[Any], None] | None], ...] = (
            (ifc.TRUE_STATE, JointState, self._on_true_state),
            (ifc.STATE_ESTIMATE, JointState, self._on_state_estimate),
            (ifc.STATE_COVARIANCE, Float64MultiArray, self._on_state_covariance),
            (ifc.MEASUREMENT, JointState, None),   # its rate only
            (ifc.FORCE, WrenchStamped, self._on_force))
        self.arrivals = {topic: deque(maxlen=20000) for topic, _, _ in loop}
        qos = loop_qos(ifc.REALTIME)  # BEST_EFFORT: matches the RELIABLE lockstep publishers
        qos.depth = 10  # a little slack so the rates count what was published, not what we kept
        for topic, msg_type, on_msg in loop:
            self.create_subscription(msg_type, topic, self._counted(topic, on_msg), qos)
        self.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, qos)
        self.create_timer(1.0 / max(float(p["refresh_rate"]), 0.1), self._refresh,
                          clock=steady_clock())
        self.foxglove = None
        if foxglove is not None:   # the SDK loads only when asked for
            from invpend_ros.nodes.viewers.foxglove_monitor import serve
            self.foxglove = serve(self, *foxglove)

    def destroy_node(self) -> None:
        """Stop the Foxglove server too."""
        if self.foxglove is not None:
            self.foxglove.close()
        super().destroy_node()

    def _counted(self, topic: str,
                 on_msg: Callable[[Any], None] | None) -> Callable[[Any], None]:
        """Return the callback of ``topic``: note the arrival (its rate), then ``on_msg``."""
        arrivals = self.arrivals[topic]

        def cb(msg: Any) -> None:
            arrivals.append(time.monotonic())
            if on_msg is not None:
                on_msg(msg)
        return cb

    def _on_true_state(self, m: JointState) -> None:
        self.snap.t = stamp_ns(m.header.stamp) * 1e-9
        self.snap.joints = list(m.name)
        self.snap.true_pos, self.snap.true_vel = list(m.position), list(m.velocity)

    def _on_state_estimate(self, m: JointState) -> None:
        self.snap.est_pos, self.snap.est_vel = list(m.position), list(m.velocity)
        self.snap.joints = self.snap.joints or list(m.name)

    def _on_state_covariance(self, m: Float64MultiArray) -> None:
        d = np.asarray(m.data, dtype=float)
        n = math.isqrt(d.size)
        if n and n * n == d.size:
            diag = np.diag(d.reshape(n, n))
            self.snap.sigma = list(np.sqrt(np.where(diag >= 0, diag, np.nan)))

    def _on_force(self, m: WrenchStamped) -> None:
        self.snap.force = float(m.wrench.force.x)

    def _on_diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            node, _, kind = st.name.partition(': ')
            fq = st.hardware_id if st.hardware_id.startswith('/') else node
            if kind != 'loop' or ('/' in fq and (fq.rpartition('/')[0] or '/')
                                  != self.get_namespace()):
                continue  # not a loop status, or a node of another namespace
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else st.level
            self.snap.diagnostics[node.rpartition('/')[2]] = Status(
                int(level), st.message, {kv.key: kv.value for kv in st.values})

    def _refresh(self) -> None:
        now = time.monotonic()
        for topic, q in self.arrivals.items():
            while q and q[0] < now - self.window:
                q.popleft()
            self.snap.rates[topic] = len(q) / self.window
        if self.once:
            have = all(self.arrivals[t] for t in REQUIRED) and (
                self.snap.diagnostics or now - self.start > DIAGNOSTICS_WAIT)
            late = self.timeout > 0 and now - self.start > self.timeout
            if not late and not (have and now - self.start >= self.window):
                return
            if not have:
                self.exit_code = 1
                self.get_logger().error(f'no complete data within {self.timeout} s')
        print(render(self.snap, self.tty), end='' if self.tty else '\n', flush=True)
        if self.once:
            raise SystemExit(self.exit_code)  # out of the spin; run() cleans up


def main(args: list[str] | None = None) -> int:
    """Run the monitor until Ctrl-C / SIGTERM (or, with ``--once``, one complete snapshot)."""
    from rclpy.utilities import remove_ros_args

    p = argparse.ArgumentParser(prog='monitor', description=__doc__.strip().splitlines()[0])
    p.add_argument('--plain', action='store_true', help='one plain line per refresh')
    p.add_argument('--once', action='store_true', help='print one complete snapshot and exit')
    p.add_argument('--timeout', type=float, default=0.0, help='with --once: give up after s')
    p.add_argument('--foxglove', type=int, metavar='PORT',
                   help='also serve a Foxglove live view on this port (0: a free one)')
    p.add_argument('--foxglove-host', default='127.0.0.1', metavar='HOST',
                   help='address the Foxglove view binds (default: loopback only)')
    opts = p.parse_args(remove_ros_args(sys.argv if args is None else args)[1:])

    def factory() -> Monitor:
        foxglove = None if opts.foxglove is None else (opts.foxglove, opts.foxglove_host)
        return Monitor(opts.plain, opts.once, opts.timeout, foxglove)

    factory.NODE_NAME = Monitor.NODE_NAME  # type: ignore[attr-defined]
    try:
        return run(factory, args)
    except SystemExit as done:  # --once: the snapshot is printed
        return int(done.code or 0)
    except BrokenPipeError:  # e.g. piped into `head`
        return 0


if __name__ == '__main__':
    sys.exit(main())
