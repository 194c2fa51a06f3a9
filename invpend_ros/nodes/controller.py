"""Controller node: LQR/LQI state feedback, MPC or swing-up from ``state_estimate`` to ``force``.

One force per estimate, stamped with the estimate's stamp and already saturated by
``force_limit``.  The integrator is cleared when the estimate stream restarts after a gap of
more than ``reset_gap`` seconds (0.05 s: 5 periods at 100 Hz), and at a new run of the plant
(:mod:`invpend_ros.plant.runs`, ``new_runs``).  ``setpoint`` (topic) sets the
``setpoint`` parameter, so both always agree; every live change is designed and validated
first and swapped in whole before the next control step.  ``mode: swingup`` (single pendulum) runs
:class:`~invpend_ros.laws.swingup.SwingUpController`: energy swing-up, hand-over to the same
balance law inside the catch set (the automatic one is swept when a configuration is built).
``law: mpc`` runs :class:`~invpend_ros.laws.mpc.MpcController` (the force and track bounds as
constraints; a live change of an ``mpc_*`` row or ``track_limit`` rebuilds its QP), and
``/diagnostics`` reports its solve times, iterations, fallbacks and active constraints.
Every (re)design is analysed off the control step (:mod:`invpend_ros.nodes.ros.margins_report`):
one log line, the margins in ``/diagnostics``, WARN when the delay margin is below the
measured latency p99 (realtime) or Ms > 6.
"""

from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from invpend_ros import interface as ifc
from invpend_ros.params.settings import model_from_params
from invpend_ros.assembly.designed_loop import build_controller, make_controller
from invpend_ros.laws.excitation import from_params as excitation_from
from invpend_ros.laws.mpc import MpcController
from invpend_ros.nodes.ros.managed import ManagedNode
from invpend_ros.nodes.ros.margins_report import DesignMargins
from invpend_ros.nodes.ros.messages import ForceWriter, refuse_future, StateReader, stamp_ns
from invpend_ros.nodes.ros.parameters import LiveConfig
from invpend_ros.nodes.ros.qos import DEFAULT_QOS, loop_qos
from invpend_ros.nodes.ros.runtime import run
from invpend_ros.params.schema import for_node
from invpend_ros.plant.runs import new_run


class ControllerNode(ManagedNode):
    """Computes u on each state estimate."""

    NODE_NAME = "controller"

    def configure(self) -> None:
        """Declare and validate parameters, design the gains and create the interfaces."""
        self.live = LiveConfig(self, for_node(self.NODE_NAME), build_controller)
        c = self.live.active
        self.ctl = make_controller(c)
        self.excitation = excitation_from(self.live.values, c.timing.period)
        self.signal = 0.0
        self.reader = StateReader(model_from_params(self.live.values).joint_names())
        self._force_out = ForceWriter()
        qos = loop_qos(c.timing.time_mode)
        self._force_pub = self.create_publisher(WrenchStamped, ifc.FORCE, qos)
        self.create_subscription(JointState, ifc.STATE_ESTIMATE, self._on_estimate, qos)
        self.create_subscription(Float64, ifc.SETPOINT, self._on_setpoint, DEFAULT_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.n = dict.fromkeys(ifc.CONTROLLER_COUNTERS, 0)
        self.last_ns: int | None = None
        self.lockstep = c.timing.time_mode == ifc.LOCKSTEP
        self.period_ns = int(round(1e9 * c.timing.period))
        self._diag_steps = 0
        self.margins = DesignMargins(self, self.live.values, c.design,
                                     c.timing.time_mode == ifc.REALTIME)
        self.diagnose(self._report)

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.ctl.reset()
        resp.success, resp.message = True, "integrator cleared"
        return resp

    def _on_setpoint(self, msg: Float64) -> None:
        result = (self.set_parameters([Parameter("setpoint", value=float(msg.data))])[0]
                  if math.isfinite(msg.data) else None)
        if result is None or not result.successful:
            self.n["rejected_setpoint"] += 1
            self.get_logger().warning(f"setpoint {msg.data} refused", throttle_duration_sec=5.0)

    def _on_estimate(self, msg: JointState) -> None:
        x, reason = self.reader.read(msg)
        if reason is not None:
            self.n["rejected_estimate"] += 1
            self.get_logger().warning(f"estimate refused: {reason}", throttle_duration_sec=5.0)
            return
        ns = stamp_ns(msg.header.stamp)
        last = self.last_ns
        if new_run(last, ns, self.period_ns, self.lockstep):
            self.ctl.reset()
            self.n[ifc.NEW_RUNS] += 1
            self.get_logger().info(f"new run of the plant (estimate {ns * 1e-9:.3f} s after "
                                   f"{last * 1e-9:.3f} s): integrator cleared")
            last = None
        if last is not None and ns <= last:
            self.n["out_of_order"] += 1
            return
        if last is None or ns - last > self.live.active.reset_gap_ns:
            if refuse_future(self, self.n, ns, "estimate"):
                return
            if last is not None:
                self.ctl.reset()
                self.n["integrator_resets"] += 1
        self.last_ns = ns
        new = self.live.take()
        if new is not None:
            self.ctl.retune(new.design, new.settings.setpoint, new.settings.force_limit,
                            new.law_settings)
            self.margins.redesigned(self.live.values, new.design)
        u, self.signal = self.excitation.add(self.ctl.step(x), ns, self.ctl.force_limit)
        self.n["steps"] += 1
        self.n["saturated"] += self.ctl.saturated
        self._force_pub.publish(self._force_out.fill(u, ns))
        self.margins.published(ns)

    def _report(self, dt: float) -> tuple[int, str, dict[str, Any]]:
        steps = self.n["steps"]
        rate = (steps - self._diag_steps) / dt
        self._diag_steps = steps
        d = self.ctl.design
        warn, margins = self.margins.report()
        level = ifc.WARN if self.n["rejected_estimate"] or warn else ifc.OK
        return (level, "; ".join(warn) or ("running" if rate else "idle"), {
            "rate_hz": rate, "K": d.K, "k_z": d.k_z, "K_I": d.K_I, "integral": d.integral,
            "closed_loop_max_abs_eig": float(abs(d.eigenvalues).max()), "design": d.design,
            "setpoint": self.ctl.setpoint, ifc.FORCE_LIMIT: self.ctl.force_limit,
            "integrator_z": self.ctl.z, "mode": self.ctl.mode,
            "mode_switches": self.ctl.switches,
            ifc.SATURATION_SHARE: self.n["saturated"] / max(steps, 1), **self.n,
            ifc.CONFIG_CHANGES: self.live.changes, **margins,
            "excitation": self.excitation.kind, "excitation_amplitude": self.excitation.amplitude,
            "excitation_signal": self.signal, **self._law_report()})

    def _law_report(self) -> dict[str, Any]:
        """Return the law's keys of ``controller: loop`` (MPC solve statistics; NaN/0 else)."""
        ctl = self.ctl
        if not isinstance(ctl, MpcController):
            nan = float("nan")
            return {ifc.LAW: self.live.values["law"], ifc.MPC_SOLVE_P50_US: nan,
                    ifc.MPC_SOLVE_P99_US: nan, ifc.MPC_ITERATIONS: nan, ifc.MPC_SOLVES: 0,
                    ifc.MPC_FALLBACKS: 0, ifc.MPC_ACTIVE: 0}
        return {ifc.LAW: "mpc", ifc.MPC_SOLVE_P50_US: ctl.solve_time_us(50.0),
                ifc.MPC_SOLVE_P99_US: ctl.solve_time_us(99.0),
                ifc.MPC_ITERATIONS: ctl.iterations / max(ctl.solves, 1),
                ifc.MPC_SOLVES: ctl.solves, ifc.MPC_FALLBACKS: ctl.fallbacks,
                ifc.MPC_ACTIVE: ctl.active}

    def destroy_node(self) -> None:
        """Stop the margins thread, then the node."""
        self.margins.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console entry point ``controller``."""
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
