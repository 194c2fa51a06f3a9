"""Controller node: LQR/LQI state feedback (or swing-up) from ``state_estimate`` to ``force``.

One force per estimate, stamped with the estimate's stamp and already saturated by
``force_limit``.  The integrator is cleared when the estimate stream restarts after a gap of
more than ``reset_gap`` seconds (0.05 s: 5 periods at 100 Hz).  ``setpoint`` (topic) sets the
``setpoint`` parameter, so both always agree; every live change is designed and validated
first and swapped in whole before the next control step.  ``mode: swingup`` (single pendulum) runs
:class:`~invpend_ros.swingup.SwingUpController`: energy swing-up, hand-over to the same
balance law inside the catch set (the automatic one is swept when a configuration is built).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from invpend_ros.config import (ConfigError, ControllerSettings, Timing, controller_from_params,
                                gap_threshold, model_from_params, timing_from_params)
from invpend_ros.design import Design, design_controller
from invpend_ros.feedback import Controller
from invpend_ros.model import CartPendulum
from invpend_ros.nodes.common import (DOUBLE_ARRAY, OK, SHARED_PARAMS, WARN, Diagnostics,
                                      LiveConfig, Param, choice, from_future, run)
from invpend_ros.nodes.messages import ForceWriter, StateReader, stamp_ns
from invpend_ros.nodes.qos import DEFAULT_QOS, loop_qos
from invpend_ros.swingup import (MODES, PARAMETER_DOCS, SwingUpController, SwingUpSettings,
                                 resolve_catch, swingup_from_params)

PARAMS = SHARED_PARAMS + (
    Param("Q", DOUBLE_ARRAY, "LQR state weight, diagonal (n) or full row-major (n^2)"),
    Param("R", DOUBLE_ARRAY, "LQR input weight (1 value)"),
    Param("integral", "none", "integral action: none, seed or lqi"),
    Param("K_I", DOUBLE_ARRAY, "seed integral gains, one per state (unset: seed values)"),
    Param("Qi", 1.0, "LQI weight on the integral of the cart position error"),
    Param("setpoint", 0.0, "cart position setpoint in m (also the setpoint topic)"),
    Param("force_limit", 0.0, "saturation of the commanded force in N (0: none)"),
    Param("design", "discrete", "LQR design: discrete (ZOH model) or continuous"),
    Param("mode", "balance", "balance, or swingup (energy swing-up, then balance; single "
          "pendulum only)", True),
    Param("reset_gap", 0.05, "clear the integrator when estimates resume after a gap longer "
          "than this, s (at least two periods)"),
) + tuple(Param(f"swingup_{f.name}", f.default, PARAMETER_DOCS[f.name])
          for f in fields(SwingUpSettings))


@dataclass(frozen=True)
class ControllerConfig:
    """Validated settings and the gains designed from them."""

    timing: Timing
    settings: ControllerSettings
    design: Design
    reset_gap_ns: int      # ``reset_gap``
    model: CartPendulum | None = None
    swingup: SwingUpSettings | None = None   # mode swingup, with the catch set resolved


def build(values: Mapping[str, Any]) -> ControllerConfig:
    """Validate the weights and design the gains; an unstable loop is a ConfigError."""
    model = model_from_params(values)
    timing = timing_from_params(values)
    settings = controller_from_params(model, values)
    design = design_controller(model, settings, timing.period)
    if not design.stable:
        name = "K_I" if settings.integral == "seed" else "Q"
        raise ConfigError(f"{name}: the designed closed loop is unstable "
                          f"(eigenvalues {design.eigenvalues.round(4).tolist()})")
    swingup = None
    if choice("mode", values.get("mode", "balance"), MODES) == "swingup":
        if model.n_links != 1:
            raise ConfigError(f"mode: swingup needs model single (no reliable catch for more "
                              f"links), got {values.get('model')!r}")
        swingup = resolve_catch(model, design, settings.force_limit, swingup_from_params(values))
    gap = gap_threshold("reset_gap", values["reset_gap"], timing.period)
    return ControllerConfig(timing, settings, design, round(1e9 * gap), model, swingup)


def make_controller(c: ControllerConfig) -> Controller | SwingUpController:
    """Balance law, or swing-up then balance when ``c.swingup`` is set."""
    s = c.settings
    if c.swingup is None:
        return Controller(c.design, s.setpoint, s.force_limit)
    return SwingUpController(c.model, c.design, s.setpoint, s.force_limit, c.swingup)


class ControllerNode(Node):
    """Computes u on each state estimate."""

    NODE_NAME = "controller"

    def __init__(self) -> None:
        """Declare and validate parameters, design the gains and create the interfaces."""
        super().__init__(self.NODE_NAME)
        self.live = LiveConfig(self, PARAMS, build)
        c = self.live.active
        self.ctl = make_controller(c)
        self.reader = StateReader(model_from_params(self.live.values).joint_names())
        self._force_out = ForceWriter()
        qos = loop_qos(c.timing.time_mode)
        self._force_pub = self.create_publisher(WrenchStamped, "force", qos)
        self.create_subscription(JointState, "state_estimate", self._on_estimate, qos)
        self.create_subscription(Float64, "setpoint", self._on_setpoint, DEFAULT_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.n = dict.fromkeys(("steps", "rejected_estimate", "out_of_order", "saturated",
                                "integrator_resets", "rejected_setpoint", "future_stamp"), 0)
        self.last_ns: int | None = None
        self._diag_steps = 0
        Diagnostics(self, self._report)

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
        if last is not None and ns <= last:
            self.n["out_of_order"] += 1
            return
        if last is None or ns - last > self.live.active.reset_gap_ns:
            if from_future(self, ns):  # accepted, it would block every later estimate
                self.n["future_stamp"] += 1
                self.get_logger().warning("estimate refused: stamped in the future",
                                          throttle_duration_sec=5.0)
                return
            if last is not None:
                self.ctl.reset()
                self.n["integrator_resets"] += 1
        self.last_ns = ns
        new = self.live.take()
        if new is not None:
            extra = () if new.swingup is None else (new.swingup,)
            self.ctl.retune(new.design, new.settings.setpoint, new.settings.force_limit, *extra)
        u = self.ctl.step(x)
        self.n["steps"] += 1
        self.n["saturated"] += self.ctl.saturated
        self._force_pub.publish(self._force_out.fill(u, ns))

    def _report(self, dt: float) -> tuple[int, str, dict[str, Any]]:
        steps = self.n["steps"]
        rate = (steps - self._diag_steps) / dt
        self._diag_steps = steps
        d = self.ctl.design
        return (WARN if self.n["rejected_estimate"] else OK, "running" if rate else "idle", {
            "rate_hz": rate, "K": d.K, "k_z": d.k_z, "K_I": d.K_I, "integral": d.integral,
            "closed_loop_max_abs_eig": float(abs(d.eigenvalues).max()), "design": d.design,
            "setpoint": self.ctl.setpoint, "force_limit": self.ctl.force_limit,
            "integrator_z": self.ctl.z, "mode": getattr(self.ctl, "mode", "balance"),
            "mode_switches": getattr(self.ctl, "switches", 0),
            "saturation_share": self.n["saturated"] / max(steps, 1), **self.n,
            "config_changes": self.live.changes})


def main(args: list[str] | None = None) -> None:
    """Console entry point ``controller``."""
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
