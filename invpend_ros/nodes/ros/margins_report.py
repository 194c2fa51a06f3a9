"""The controller's margins in the node: analyses per (re)design, Vd/Vn, latency, report.

:class:`DesignMargins` is what the controller node holds: it submits every design to the core
:class:`~invpend_ros.assembly.design_margins.MarginsWorker` (a background thread, off the control
step), follows the estimator's Vd/Vn (:class:`~invpend_ros.nodes.ros.peer_params.PeerParameters`),
measures now − estimate stamp at each force publish (realtime), and turns the newest result
into the log line, the warnings and the ``controller: loop`` keys.  Under ``law: mpc`` they
are the margins of its unconstrained law, which is the LQR/LQI of the same design (the MPC
equals it wherever no bound binds), and the log line says so.
"""

from __future__ import annotations

from typing import Any, Mapping

from rclpy.node import Node

from invpend_ros.assembly.design_margins import (diagnostics_values, MarginsWorker,
                                                 summary_line, warnings)
from invpend_ros.design.lqr import Design
from invpend_ros.nodes.ros.diagnostics import RecentStats
from invpend_ros.nodes.ros.peer_params import PeerParameters


class DesignMargins:
    """Margins of the design in use; see the module docstring."""

    def __init__(self, node: Node, values: Mapping[str, Any], design: Design,
                 realtime: bool) -> None:
        """Analyse the first design (schema Vd/Vn until the estimator answers)."""
        self._node = node
        self._values, self._design, self._noise = dict(values), design, None
        self._realtime = realtime
        self.latency = RecentStats(1000)
        self.worker = MarginsWorker()
        self._logged = None
        self.worker.submit(self._values, design, None)
        PeerParameters(node, "estimator", ("Vd", "Vn"), self._on_noise)

    def redesigned(self, values: Mapping[str, Any], design: Design) -> None:
        """Analyse a design just swapped in."""
        self._values, self._design = dict(values), design
        self.worker.submit(self._values, design, self._noise)

    def _on_noise(self, noise: dict[str, Any]) -> None:
        self._noise = noise
        self.worker.submit(self._values, self._design, noise)

    def published(self, stamp_ns: int) -> None:
        """Time a force just published for the estimate stamped ``stamp_ns`` (realtime)."""
        if self._realtime:
            self.latency.add(1e-9 * (self._node.get_clock().now().nanoseconds - stamp_ns))

    def report(self) -> tuple[list[str], dict[str, Any]]:
        """(warnings, diagnostics keys); logs the newest analysis once and each warning."""
        m = self.worker.latest
        log = self._node.get_logger()
        if m is not None and m is not self._logged:
            self._logged = m
            note = "law mpc, the unconstrained law's (= this design's LQR/LQI) " \
                if self._values.get("law") == "mpc" else ""
            log.info(note + summary_line(m))
        (p99,) = self.latency.percentiles(99)
        warn = warnings(m, p99)
        for reason in warn:
            log.warning(reason, throttle_duration_sec=10.0)
        d = self._design
        return warn, {"K_u": d.K_u, "design_delay_s": d.delay,
                      **diagnostics_values(m, self.worker.error),
                      "control_latency_p99_us": 1e6 * p99}

    def close(self) -> None:
        """Stop the analysis thread."""
        self.worker.close()
