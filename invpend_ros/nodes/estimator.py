"""Estimator node: Kalman filter (kf) or EKF from ``measurement`` and ``force`` to the estimate.

Each measurement is predicted over the periods elapsed since the last one with the last force
heard on ``force`` (ZOH; with an input delay, ``actuation_delay`` and ``actuation``, the
forces heard that are in effect over the period), then incorporated; the first one
initialises the filter (measured channels from y, ``initial_estimate`` elsewhere, default
zero; so does a re-initialisation).
A non-finite measurement means predict only (counted).
``state_estimate`` carries the measurement's stamp; ``state_covariance`` follows it (built and
published only while a reader is matched: a bare loop pays nothing for it).

In ``lockstep`` the force for the previous sample must be known before the next measurement
is used (determinism): a measurement that overtakes it on the wire is held until that force
arrives (or until the next measurement, then counted as ``force_missing``).
A new run of the plant (:mod:`invpend_ros.plant.runs`: its time restarted, or a new writer)
re-initialises the filter from its first measurement and forgets the forces heard
(``new_runs``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from invpend_ros import interface as ifc
from invpend_ros.estimation.filters import make_estimator
from invpend_ros.assembly.designed_loop import build_estimator
from invpend_ros.nodes.ros.diagnostics import RecentStats
from invpend_ros.nodes.ros.managed import ManagedNode
from invpend_ros.nodes.ros.messages import (CovarianceWriter, MeasurementLayout, MeasurementReader,
                                            read_force, refuse_future, StateWriter, stamp_ns)
from invpend_ros.nodes.ros.parameters import LiveConfig
from invpend_ros.nodes.ros.qos import loop_qos
from invpend_ros.nodes.ros.runtime import run
from invpend_ros.params.schema import for_node
from invpend_ros.plant.runs import new_run, writer_restarted

#: rclpy's MessageInfo key: the writer's sequence number (a restarted plant starts at 1).
PUBLICATION_SEQUENCE = "publication_sequence_number"


class EstimatorNode(ManagedNode):
    """Runs the core filter on every measurement."""

    NODE_NAME = "estimator"
    ALWAYS_LISTENING = (ifc.FORCE,)   # the force applied while paused is the next ZOH input

    def configure(self) -> None:
        """Declare and validate parameters, build the filter and the interfaces."""
        self.live = LiveConfig(self, for_node(self.NODE_NAME), build_estimator)
        c = self.live.active
        self.lockstep = c.timing.time_mode == ifc.LOCKSTEP
        self.period_ns = int(round(1e9 * c.timing.period))
        self.kf = make_estimator(c.model, c.settings, c.timing.period, delay=c.delay)
        self.reader = MeasurementReader(MeasurementLayout(c.settings.channels, c.model.n_links))
        self._est_out = StateWriter(c.model.joint_names())
        self._cov_out = CovarianceWriter(c.model.n_x)
        qos = loop_qos(c.timing.time_mode)
        self._est_pub = self.create_publisher(JointState, ifc.STATE_ESTIMATE, qos)
        self._cov_pub = self.create_publisher(Float64MultiArray, ifc.STATE_COVARIANCE, qos)
        self.create_subscription(JointState, ifc.MEASUREMENT, self._on_measurement, qos)
        self.create_subscription(WrenchStamped, ifc.FORCE, self._on_force, qos)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.n = dict.fromkeys(ifc.ESTIMATOR_COUNTERS, 0)
        self.last_ns: int | None = None
        self._seq: int | None = None   # publication sequence number of the last measurement
        self.u, self.u_ns = 0.0, -1
        self._pending: tuple[np.ndarray, int] | None = None
        self.nis = RecentStats(200)
        self._diag_count = 0
        self.diagnose(self._report)

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.kf.reset()
        self._pending = None
        resp.success, resp.message = True, "estimator re-initialises from the next measurement"
        return resp

    def _on_measurement(self, msg: JointState, info: dict[str, Any]) -> None:
        y, reason = self.reader.read(msg)
        if reason is not None:
            self.n["rejected_measurement"] += 1
            self.get_logger().warning(f"measurement refused: {reason}", throttle_duration_sec=5.0)
            return
        ns = stamp_ns(msg.header.stamp)
        newest = self._pending[1] if self._pending is not None else self.last_ns
        seq, self._seq = self._seq, info.get(PUBLICATION_SEQUENCE)
        if new_run(newest, ns, self.period_ns, self.lockstep, writer_restarted(seq, self._seq)):
            self._new_run(newest, ns)
            newest = None
        if newest is not None and ns <= newest:
            self.n["out_of_order"] += 1
            return
        if (newest is None or ns - newest > self.live.active.reinit_gap_ns) \
                and refuse_future(self, self.n, ns, "measurement"):
            return
        if self._pending is not None:
            self.n["force_missing"] += 1
            self._process(*self._pending)
            self._pending = None
        if self.lockstep and self.kf.initialised and self.last_ns is not None \
                and self.u_ns < self.last_ns:
            self._pending = (y.copy(), ns)
            return
        self._process(y, ns)

    def _new_run(self, newest: int, ns: int) -> None:
        """Forget the old run of the plant: this measurement initialises the filter."""
        self.kf.reset()
        self.last_ns, self._pending, self.u, self.u_ns = None, None, 0.0, -1
        self.n[ifc.NEW_RUNS] += 1
        self.get_logger().info(f"new run of the plant (measurement {ns * 1e-9:.3f} s after "
                               f"{newest * 1e-9:.3f} s): re-initialising from it")

    def _on_force(self, msg: WrenchStamped) -> None:
        u, reason = read_force(msg)
        ns = stamp_ns(msg.header.stamp)
        if ns < self.u_ns:
            self.n["stale_force"] += 1
            return
        if ns - self.u_ns > self.live.active.reinit_gap_ns \
                and refuse_future(self, self.n, ns, "force"):
            return
        if reason is None:
            self.u = u
        else:  # the plant holds its last good force too; the stamp still counts as heard
            self.n["rejected_force"] += 1
        self.u_ns = ns
        self.resume()

    def resume(self) -> None:
        """Run a held measurement once its force is known (while active: lockstep)."""
        if self.active and self._pending is not None and self.last_ns is not None \
                and self.u_ns >= self.last_ns:
            pending, self._pending = self._pending, None
            self._process(*pending)

    def _process(self, y: np.ndarray, ns: int) -> None:
        """Control-step boundary: swap settings, predict over the gap, update, publish."""
        new = self.live.take()
        if new is not None:
            self.kf.retune(new.settings)
        kf = self.kf
        finite = bool(np.all(np.isfinite(y)))
        if not finite:
            self.n["non_finite_measurement"] += 1
            self.get_logger().warning("non-finite measurement: predicting only",
                                      throttle_duration_sec=5.0)
        gap = 0 if self.last_ns is None else ns - self.last_ns
        if not kf.initialised or gap > self.live.active.reinit_gap_ns:
            if not finite:
                return
            self.n["reinit"] += kf.initialised
            kf.reset(y, x0=self.live.active.prior)
        else:
            for _ in range(max(round(gap / self.period_ns), 1)):
                kf.predict(self.u)
            if finite and kf.update(y):
                self.nis.add(kf.nis)
        self.last_ns = ns
        self.n["estimates"] += 1
        self._est_pub.publish(self._est_out.fill(kf.x, ns))
        if self._cov_pub.get_subscription_count():
            self._cov_pub.publish(self._cov_out.fill(kf.P))

    def _report(self, dt: float) -> tuple[int, str, dict[str, Any]]:
        count = self.n["estimates"] - self._diag_count
        self._diag_count = self.n["estimates"]
        nis50, nis99 = self.nis.percentiles(50, 99)
        bad = self.n["rejected_measurement"] + self.n["non_finite_measurement"]
        return (ifc.WARN if bad or not self.kf.initialised else ifc.OK,
                "running" if self.kf.initialised else "waiting for the first measurement", {
                    "filter": self.live.active.settings.filter, "rate_hz": count / dt,
                    "nis_p50": nis50, "nis_p99": nis99,
                    "nis_expected": len(self.live.active.settings.channels),
                    "trace_P": float(np.trace(self.kf.P)), **self.n,
                    ifc.CONFIG_CHANGES: self.live.changes})


def main(args: list[str] | None = None) -> None:
    """Console entry point ``estimator``."""
    raise SystemExit(run(EstimatorNode, args))


if __name__ == "__main__":
    main()
