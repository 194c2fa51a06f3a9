"""Plant node: simulates the cart-pendulum, publishes true_state and noisy measurements.

Forces take effect by :class:`~invpend_ros.plant.clock.LoopClock`'s rules (docs/interface.md
"Time modes": realtime on arrival or at the next tick, lockstep from their stamp, plus
``actuation_delay``); physics in :class:`~invpend_ros.plant.simulation.Simulation`.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import WrenchStamped
from std_srvs.srv import Trigger

from invpend_ros import interface as ifc
from invpend_ros.plant.clock import LoopClock
from invpend_ros.nodes.ros.diagnostics import steady_clock
from invpend_ros.nodes.ros.managed import ManagedNode
from invpend_ros.nodes.ros.messages import read_force, stamp_ns
from invpend_ros.nodes.ros.parameters import LiveConfig
from invpend_ros.nodes.plant_io.outputs import PlantOutputs
from invpend_ros.nodes.plant_io.pushes import PlantPushes
from invpend_ros.nodes.plant_io.counters import PlantStats
from invpend_ros.nodes.ros.qos import loop_qos
from invpend_ros.nodes.ros.runtime import run
from invpend_ros.params.schema import for_node
from invpend_ros.plant.simulation import build_plant, PlantConfig, Simulation
from invpend_ros.plant.truth import truth_report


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
        qos = loop_qos(c.timing.time_mode)
        self.out = PlantOutputs(self, c, qos, self.lockstep)
        self._force_sub = self.create_subscription(WrenchStamped, ifc.FORCE, self._on_force, qos)
        self.pushes = PlantPushes(self, qos)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._deferred: int | None = None
        self.diagnose(self.stats.report)
        self._timeout = None
        self._wait_timer = self.create_timer(0.05, self._wait_for_peers, clock=steady_clock())

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        was = self.sim.failure
        self.clock.drop_force()
        self.sim.reset()
        resp.success, resp.message = True, "plant state restored to initial_state"
        cleared = f" (cleared: {was})" if was else ""
        self.get_logger().info(f"reset at step {self.clock.k}{cleared}")
        return resp

    def resume(self) -> None:
        """Activated: publish the URDF; after a pause, continue the loop where it stopped."""
        self.out.views.describe()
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
        self.stats.stepped(failure)
        self.clock.advance()
        self._publish_sample()

    def _swap(self, new: PlantConfig) -> None:
        old, self.cfg = self.cfg, new
        self.sim.reconfigure(new)
        self.clock.reconfigure(new.watchdog_timeout)
        if self.lockstep and new.lockstep_timeout != old.lockstep_timeout and self._timeout:
            self._timeout.destroy()
            self._timeout = self.create_timer(new.lockstep_timeout, self._on_timeout,
                                              clock=steady_clock())

    def _publish_sample(self) -> None:
        """Publish sample k (:class:`PlantOutputs`); lockstep: restart the force timeout."""
        ns = self.clock.next_sample()
        self.stats.published(ns)
        self.out.publish(ns, self.sim.sample(), self.sim.x, self.sim.u)
        if self.lockstep and self._timeout is not None:
            self._timeout.reset()

    def _on_force(self, msg: WrenchStamped) -> None:
        """Value first (NaN/absurd: ``rejected_force``), then the stamp (``stale_force``)."""
        u, reason = read_force(msg)
        ns = stamp_ns(msg.header.stamp)
        awaited = self.clock.awaited(ns)
        if reason is not None:
            self.stats.count("rejected_force")
            self.get_logger().warning(f"force refused ({reason}); holding the last good force",
                                      throttle_duration_sec=5.0)
            if awaited:   # the last good force stays scheduled
                self._advance()
            return
        if self.clock.stale(ns):
            self.stats.count("stale_force")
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
            self.clock.advance()
            self._publish_sample()
            self.sim.skip_to(self.clock.t_ns)
            return
        self.stats.count("no_fresh", not self.clock.fresh())
        _, event = self.clock.hold(periods, time.perf_counter())
        self.stats.count("watchdog", self.clock.watchdog_active)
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
        self.stats.count("timeouts")
        self.stats.count("no_fresh")
        self.get_logger().warning("lockstep: no force in time; stepping with the last force",
                                  throttle_duration_sec=5.0)
        self._advance()

    def _peers_ready(self) -> bool:
        return (self.out.readers_matched(self.live.values["observers"])
                and self._force_sub.get_publisher_count() >= 1
                and self.count_publishers(ifc.STATE_ESTIMATE) >= 1
                and self.count_subscribers(ifc.STATE_ESTIMATE) >= 1
                and self.count_subscribers(ifc.FORCE) >= 2)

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
