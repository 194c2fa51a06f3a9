"""Plant node: simulates the cart-pendulum, publishes true_state and noisy measurements.

``realtime``: a force takes effect when it arrives (``actuation: on_arrival``) or from the
next tick (``next_tick``), plus ``actuation_delay``; a wall timer at ``control_rate``
integrates the periods elapsed with the forces in effect (zero after the watchdog), then
samples and publishes.  ``lockstep``: the force stamped t_k takes effect at t_k +
``actuation_delay`` (on the physics grid) and steps [t_k, t_k + T) from its callback;
``lockstep_timeout`` wall seconds without it step with the last good force (sample 0 waits
however long).  ``disturbance`` pushes are held ``disturbance_duration`` from their stamp
(zero: at once); the plant publishes what it applied on ``applied_disturbance``.  Both start
once the estimator and controller (and ``observers`` extra ``true_state`` readers) are matched.
Rules: docs/interface.md "Time modes", :class:`~invpend_ros.loop_clock.LoopClock`;
physics: :class:`~invpend_ros.simulation.Simulation`.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from invpend_ros import interface as ifc
from invpend_ros.loop_clock import LoopClock
from invpend_ros.nodes.diagnostics import steady_clock
from invpend_ros.nodes.managed import ManagedNode
from invpend_ros.nodes.messages import (MeasurementLayout, MeasurementWriter, read_force,
                                        set_stamp, StateWriter, stamp_ns)
from invpend_ros.nodes.parameters import LiveConfig
from invpend_ros.nodes.plant_pushes import PlantPushes
from invpend_ros.nodes.plant_report import PlantStats
from invpend_ros.nodes.plant_views import PlantViews, visualization_rate
from invpend_ros.nodes.qos import CLOCK_QOS, loop_qos
from invpend_ros.nodes.runtime import run
from invpend_ros.params import for_node
from invpend_ros.simulation import build_plant, PlantConfig, Simulation
from invpend_ros.truth import truth_report


class PlantNode(ManagedNode):
    """Simulated cart-pendulum; see the module docstring for the two time modes."""

    NODE_NAME = "plant"
    ALWAYS_LISTENING = (ifc.FORCE,)   # an awaited force that comes while paused is deferred

    def configure(self) -> None:
        """Declare and validate parameters, create the interfaces and start the loop."""
        self.live = LiveConfig(self, for_node(self.NODE_NAME), build_plant)
        c = self.cfg = self.live.active
        self.lockstep = c.timing.time_mode == ifc.LOCKSTEP
        self.clock = LoopClock(int(round(1e9 * c.timing.period)), self.lockstep,
                               c.watchdog_timeout)
        self.sim = Simulation(c)
        self.stats = PlantStats(self)
        self.truth_differs = truth_report(self.live.values, sys.argv, self.get_namespace())
        if self.truth_differs != "none":
            self.get_logger().info(f"truth differs from the belief: {self.truth_differs}")
        self._state_out = StateWriter(c.model.joint_names(), with_effort=True)
        self._meas_out = MeasurementWriter(MeasurementLayout(c.settings.channels,
                                                             c.model.n_links))
        qos = loop_qos(c.timing.time_mode)
        self._true_pub = self.create_publisher(JointState, ifc.TRUE_STATE, qos)
        self._meas_pub = self.create_publisher(JointState, ifc.MEASUREMENT, qos)
        self._force_sub = self.create_subscription(WrenchStamped, ifc.FORCE, self._on_force, qos)
        self.pushes = PlantPushes(self, qos)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.views = PlantViews(self, c.model, c.settings.track_limit, c.settings.force_limit,
                                visualization_rate(self.live.values))
        self._deferred: int | None = None
        self.diagnose(self.stats.report)
        if self.lockstep:
            self._clock_pub = self.create_publisher(Clock, ifc.CLOCK, CLOCK_QOS)
            self._clock_msg = Clock()
        self._timeout = None
        self._wait_timer = self.create_timer(0.05, self._wait_for_peers, clock=steady_clock())

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        was, self.clock.u_good = self.sim.failure, 0.0
        self.sim.reset()
        resp.success, resp.message = True, "plant state restored to initial_state"
        cleared = f" (cleared: {was})" if was else ""
        self.get_logger().info(f"reset at step {self.clock.k}{cleared}")
        return resp

    def resume(self) -> None:
        """Activated: publish the URDF; after a pause, continue the loop where it stopped."""
        self.views.describe()
        self.clock.resume(time.monotonic_ns())
        if self._timeout is not None:
            self._timeout.reset()
        deferred, self._deferred = self._deferred, None
        if deferred is not None:
            self._advance(deferred)

    def pause(self) -> None:
        """Deactivating: the simulation stops (a force awaited meanwhile steps on resume)."""
        self.clock.pause(time.monotonic_ns())

    def _advance(self, periods: int = 1) -> None:
        """Step boundary: swap config, integrate ``periods`` periods, publish."""
        if not self.active:
            self._deferred = periods
            return
        new = self.live.take()
        if new is not None:
            self._swap(new)
        failure = ""
        for _ in range(periods):   # realtime: the slots a late tick covers
            failure = self.sim.advance() or failure
            self.pushes.publish_applied()
        if failure:
            self.stats.n["falls"] += 1
            self.get_logger().warning(f"plant failure: {failure} at step {self.clock.k}")
        self.stats.n["saturated"] += self.sim.saturated and not self.sim.failure
        self.stats.n["steps"] += 1
        self.clock.k += 1
        self._publish_sample()

    def _swap(self, new: PlantConfig) -> None:
        old, self.cfg = self.cfg, new
        self.sim.cfg, self.clock.watchdog_timeout = new, new.watchdog_timeout
        if self.lockstep and new.lockstep_timeout != old.lockstep_timeout and self._timeout:
            self._timeout.destroy()
            self._timeout = self.create_timer(new.lockstep_timeout, self._on_timeout,
                                              clock=steady_clock())

    def _publish_sample(self) -> None:
        """Publish measurement (first: it starts the critical path), true_state and /clock."""
        ns = self.clock.next_sample()
        y = self.sim.sample()
        self.stats.published(ns)
        self._meas_pub.publish(self._meas_out.fill(y, ns))
        self._true_pub.publish(self._state_out.fill(self.sim.x, ns, self.sim.u))
        self.views.sample(ns, self.sim.x, self.sim.u)
        if self.lockstep:
            set_stamp(self._clock_msg.clock, ns)
            self._clock_pub.publish(self._clock_msg)
            if self._timeout is not None:
                self._timeout.reset()

    def _on_force(self, msg: WrenchStamped) -> None:
        """Value first (NaN/absurd: ``rejected_force``), then the stamp (``stale_force``)."""
        u, reason = read_force(msg)
        ns = stamp_ns(msg.header.stamp)
        awaited = self.clock.awaited(ns)
        if reason is not None:
            self.stats.n["rejected_force"] += 1
            self.get_logger().warning(f"force refused ({reason}); holding the last good force",
                                      throttle_duration_sec=5.0)
            if awaited:   # the last good force stays scheduled
                self._advance()
            return
        if self.clock.stale(ns):
            self.stats.n["stale_force"] += 1
            return
        self.clock.accept(u, ns)
        self.stats.force_received(ns)
        c = self.cfg
        if self.lockstep:
            self.sim.command(u, self.sim.effect_ns(ns))
            self._advance()
        else:
            self.sim.command(u, self.clock.effect_ns(time.monotonic_ns(), c.actuation,
                                                     c.actuator.delay))

    def _tick(self) -> None:
        """Realtime timer: apply the latest force (zero after the watchdog) for one period."""
        periods = self.clock.take_slots(time.monotonic_ns())
        if not periods:
            return
        if not self.clock.loop_up:   # publish x0 until the first valid force arrives
            self.clock.k += 1
            self._publish_sample()
            self.sim.t_ns = self.clock.t_ns
            return
        self.stats.n["no_fresh"] += not self.clock.fresh()
        _, event = self.clock.hold(periods, time.perf_counter())
        self.stats.n["watchdog"] += self.clock.watchdog_active
        if self.clock.watchdog_active:
            self.sim.command(0.0, self.sim.t_ns)
        if event is not None:
            log = self.get_logger()
            (log.warning if event.kind == "tripped" else log.info)(event.message)
        self._advance(periods)

    def _on_timeout(self) -> None:
        if not self.clock.loop_up:   # sample 0 waits for its force however long
            self.get_logger().warning("lockstep: waiting for the first force (is the "
                                      "controller running?)", throttle_duration_sec=5.0)
            return
        self.stats.n["timeouts"] += 1
        self.stats.n["no_fresh"] += 1
        self.get_logger().warning("lockstep: no force in time; stepping with the last force",
                                  throttle_duration_sec=5.0)
        self._advance()

    def _peers_ready(self) -> bool:
        return (self._meas_pub.get_subscription_count() >= 1
                and self._force_sub.get_publisher_count() >= 1
                and self.count_publishers(ifc.STATE_ESTIMATE) >= 1
                and self.count_subscribers(ifc.STATE_ESTIMATE) >= 1
                and self.count_subscribers(ifc.FORCE) >= 2
                and self._true_pub.get_subscription_count() >= self.live.values["observers"])

    def _wait_for_peers(self) -> None:
        """Start (sample 0) once the estimator and controller are matched, plus a settle time."""
        if not self.clock.settled(self._peers_ready(), time.perf_counter()):
            return
        self._wait_timer.cancel()
        self.get_logger().info("estimator and controller discovered; starting")
        if self.lockstep:
            self.clock.start()
            self._timeout = self.create_timer(self.cfg.lockstep_timeout, self._on_timeout,
                                              clock=steady_clock())
        else:   # slot 0 starts now, just before the timer's phase
            self.clock.start(time.monotonic_ns(), self.get_clock().now().nanoseconds)
            self.sim.start(self.clock.next_sample())
            self.create_timer(self.cfg.timing.period, self._tick, clock=steady_clock())
        self._publish_sample()


def main(args: list[str] | None = None) -> None:
    """Console entry point ``plant``."""
    raise SystemExit(run(PlantNode, args))


if __name__ == "__main__":
    main()
