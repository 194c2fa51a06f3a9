"""Plant node: simulates the cart-pendulum, publishes true_state and noisy measurements.

``realtime``: a wall timer at ``control_rate``; each tick applies the latest valid force (ZOH;
zero, the watchdog, once the newest force is stamped more than ``watchdog_timeout`` before
the last sample; an older force arriving late is stale), integrates one period, samples and
publishes;
until the first valid force arrives it publishes x0 without integrating (the loop is not up).
Both modes start once the estimator and controller (and ``observers`` extra ``true_state``
subscribers, e.g. the harness's recorder) are discovered.
``lockstep``: publishes
``/clock``, ``true_state`` and ``measurement`` for t_k and integrates [t_k, t_k + T) as soon as
the force stamped t_k arrives (from the force callback, no polling); after
``lockstep_timeout`` wall seconds without it, it steps with the last good force (counted),
except before the first force: sample 0 waits for it however long (with TRANSIENT_LOCAL
lockstep QoS a late match still delivers it), so a run is the same for a seed whatever the
discovery timing.
A NaN/inf or |u| > 1e6 N force is refused and the last good force is held.
"""

from __future__ import annotations

import time
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from invpend_ros.nodes.common import (DOUBLE, DOUBLE_ARRAY, ERROR, OK, SHARED_PARAMS, WARN,
                                      Diagnostics, LiveConfig, Param, RecentStats,
                                      RunHistogram, run,
                                      steady_clock)
from invpend_ros.nodes.messages import (MeasurementLayout, MeasurementWriter, StateWriter,
                                        read_force, set_stamp, stamp_ns)
from invpend_ros.nodes.qos import CLOCK_QOS, loop_qos
from invpend_ros.nodes.simulation import PlantConfig, Simulation, build

PARAMS = SHARED_PARAMS + (
    Param("physics_rate", DOUBLE, "RK4 rate in Hz, a multiple of control_rate (NaN: same)",
          True),
    Param("initial_state", DOUBLE_ARRAY, "x0 = [x, th1.., xdot, th1dot..] (used at reset)"),
    Param("Vd", DOUBLE_ARRAY, "true process noise intensity (diag or full), zeros allowed"),
    Param("Vn", DOUBLE_ARRAY, "true measurement noise covariance per sample"),
    Param("seed", 0, "random seed (default_rng); reset re-seeds", True),
    Param("force_limit", 0.0, "actuator limit in N (0: none)"),
    Param("track_limit", 0.0, "|x| beyond this (m) is a failure (0: none)"),
    Param("fall_angle", 0.0, "|theta| beyond this (rad) is a fall (0: none)"),
    Param("watchdog_timeout", 0.2, "realtime: zero force after this many s without one"),
    Param("lockstep_timeout", 1.0, "lockstep: step with the last force after this many s"),
    Param("fall_policy", "stop", "stop (freeze, no force until reset) or continue"),
    Param("observers", 0, "extra true_state subscribers (recorder, monitor) to wait for "
          "before sample 0", True),
)


#: Samples whose publish time the plant keeps for the latency of late forces.
PUB_LOG = 64


class PlantNode(Node):
    """Simulated cart-pendulum; see the module docstring for the two time modes."""

    NODE_NAME = "plant"

    def __init__(self) -> None:
        """Declare and validate parameters, create the interfaces and start the loop."""
        super().__init__(self.NODE_NAME)
        self.live = LiveConfig(self, PARAMS, build)
        c = self.cfg = self.live.active
        self.lockstep = c.timing.time_mode == "lockstep"
        self.period_ns = int(round(1e9 * c.timing.period))
        self.sim = Simulation(c)
        self._state_out = StateWriter(c.model.joint_names(), with_effort=True)
        self._meas_out = MeasurementWriter(MeasurementLayout(c.settings.channels,
                                                             c.model.n_links))
        qos = loop_qos(c.timing.time_mode)
        self._true_pub = self.create_publisher(JointState, "true_state", qos)
        self._meas_pub = self.create_publisher(JointState, "measurement", qos)
        self._force_sub = self.create_subscription(WrenchStamped, "force", self._on_force, qos)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.n = dict.fromkeys(("steps", "rejected_force", "stale_force", "timeouts",
                                "no_fresh", "watchdog", "saturated", "falls"), 0)
        self.latency = RecentStats()
        self.latency_run = RunHistogram()
        # realtime: (monotonic, system) ns of slot 0 and the current slot; see _take_slots
        self._slot0, self._slot, self.skipped_periods = (0, 0), 0, 0
        self.k, self.t_ns = 0, 0
        # publish time (perf_counter) of the last PUB_LOG samples by stamp: the latency of a
        # force that comes after the next sample is measured too, not only of those in time
        self._pub_log: dict[int, float] = {}
        self.u_good, self.u_stamp = 0.0, -1
        self._watchdog_since: float | None = None
        self._diag_last, self._diag_faults = (0, 0), 0
        Diagnostics(self, self._report)
        if self.lockstep:
            self._clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS)
            self._clock_msg = Clock()
        self._timeout = None
        self._ready_since: float | None = None
        self._wait_timer = self.create_timer(0.05, self._wait_for_peers, clock=steady_clock())

    # ------------------------------------------------------------------ state
    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        was = self.sim.failure
        self.sim.reset()
        self.u_good = 0.0
        resp.success, resp.message = True, "plant state restored to initial_state"
        self.get_logger().info(f"reset at step {self.k}" + (f" (cleared: {was})" if was else ""))
        return resp

    def _advance(self, u: float, periods: int = 1) -> None:
        """Step boundary: swap config, integrate ``periods`` periods with u held, publish."""
        new = self.live.take()
        if new is not None:
            self._swap(new)
        failure = self.sim.step(u)
        for _ in range(periods - 1):   # realtime: a tick the timer skipped (_take_slots)
            failure = self.sim.step(u) or failure
        if failure:
            self.n["falls"] += 1
            self.get_logger().warning(f"plant failure: {failure} at step {self.k}")
        self.n["saturated"] += self.sim.u != u and not self.sim.failure
        self.k += 1
        self.n["steps"] += 1
        self._publish_sample()

    def _swap(self, new: PlantConfig) -> None:
        old, self.cfg = self.cfg, new
        self.sim.cfg = new
        if self.lockstep and new.lockstep_timeout != old.lockstep_timeout and self._timeout:
            self._timeout.destroy()
            self._timeout = self.create_timer(new.lockstep_timeout, self._on_timeout,
                                              clock=steady_clock())

    def _publish_sample(self) -> None:
        """Publish measurement, true_state and /clock (lockstep) for sample k.

        The measurement goes first: it starts the loop's critical path (each publish costs
        tens of µs, docs/benchmarks.md); nothing downstream orders itself on /clock.
        """
        if self.lockstep:
            self.t_ns = self.k * self.period_ns
        else:
            self.t_ns = self._slot0[1] + self._slot * self.period_ns
        y = self.sim.sample()
        log = self._pub_log
        log[self.t_ns] = time.perf_counter()
        if len(log) > PUB_LOG:
            del log[next(iter(log))]   # the oldest (dicts keep insertion order)
        self._meas_pub.publish(self._meas_out.fill(y, self.t_ns))
        self._true_pub.publish(self._state_out.fill(self.sim.x, self.t_ns, self.sim.u))
        if self.lockstep:
            set_stamp(self._clock_msg.clock, self.t_ns)
            self._clock_pub.publish(self._clock_msg)
        if self.lockstep and self._timeout is not None:
            self._timeout.reset()

    # ------------------------------------------------------------------- force
    def _on_force(self, msg: WrenchStamped) -> None:
        """Value first (NaN/absurd: ``rejected_force``), then the stamp (``stale_force``).

        Realtime: a force stamped before the last accepted one, after the last sample, or
        more than ``watchdog_timeout`` before the last sample (a backlog delivered after a
        stall) is stale.  Lockstep: only the force stamped t_k counts.
        """
        u, reason = read_force(msg)
        ns = stamp_ns(msg.header.stamp)
        awaited = self.lockstep and self._timeout is not None and ns == self.t_ns
        if reason is not None:
            self.n["rejected_force"] += 1
            self.get_logger().warning(f"force refused ({reason}); holding the last good force",
                                      throttle_duration_sec=5.0)
            if awaited:
                self._advance(self.u_good)
            return
        if self.lockstep:
            stale = not awaited
        else:
            stale = (ns <= self.u_stamp or ns > self.t_ns
                     or self.t_ns - ns > self.cfg.watchdog_timeout * 1e9)
        if stale:
            self.n["stale_force"] += 1
            return
        self.u_good, self.u_stamp = u, ns
        published = self._pub_log.get(ns)
        if published is not None:
            latency = time.perf_counter() - published
            self.latency.add(latency)
            self.latency_run.add(latency)
        if self.lockstep:
            self._advance(self.u_good)

    def _take_slots(self) -> int:
        """Realtime: control slots elapsed since the last sample (0: none, skip this tick).

        Sample j is stamped t0 + j·T on the plant's clock (t0: sample 0) and the simulation
        advances one period per slot, so stamps and simulated time agree however late a tick
        fires.  Stamped with the wall clock instead, a tick late by more than T/2 made the
        estimator count 0 or 2 periods where the plant had integrated one: at 500 Hz one gap
        in eight, enough to diverge (docs/benchmarks.md).  A tick late by more than a period
        integrates every period it covers (``skipped_periods``).
        """
        slot = (time.monotonic_ns() - self._slot0[0]) // self.period_ns
        n = slot - self._slot
        if n <= 0:
            return 0
        self._slot = slot
        self.skipped_periods += n - 1
        return n

    def _tick(self) -> None:
        """Realtime timer: apply the latest force (zero after the watchdog) for one period."""
        periods = self._take_slots()
        if not periods:
            return
        if self.u_stamp < 0:  # not started: publish x0 until the first valid force arrives
            self.k += 1
            self._publish_sample()
            return
        if self.u_stamp != self.t_ns:
            self.n["no_fresh"] += 1
        u = self.u_good
        # age of the newest force at the start of the last period to integrate (a late tick
        # integrates several): never hold a force longer than the watchdog allows
        age = (self.t_ns + (periods - 1) * self.period_ns - self.u_stamp) * 1e-9
        if age > self.cfg.watchdog_timeout:
            u = 0.0
            self.n["watchdog"] += 1
            if self._watchdog_since is None:
                self._watchdog_since = time.perf_counter()
                self.get_logger().warning(f"watchdog: no force for {age:.3f} s; applying zero "
                                          f"force until a fresh one arrives")
        elif self._watchdog_since is not None:
            self.get_logger().info(f"watchdog: force resumed after "
                                   f"{time.perf_counter() - self._watchdog_since:.3f} s at zero")
            self._watchdog_since = None
        self._advance(u, periods)

    def _on_timeout(self) -> None:
        if self.u_stamp < 0:  # no force yet: the loop is not up, sample 0 waits for its force
            self.get_logger().warning("lockstep: waiting for the first force (is the "
                                      "controller running?)", throttle_duration_sec=5.0)
            return
        self.n["timeouts"] += 1
        self.n["no_fresh"] += 1
        self.get_logger().warning("lockstep: no force in time; stepping with the last force",
                                  throttle_duration_sec=5.0)
        self._advance(self.u_good)

    def _wait_for_peers(self) -> None:
        """Start (sample 0) once the estimator and controller are matched, plus a settle time."""
        ready = (self._meas_pub.get_subscription_count() >= 1
                 and self._force_sub.get_publisher_count() >= 1
                 and self.count_publishers("state_estimate") >= 1
                 and self.count_subscribers("state_estimate") >= 1
                 and self.count_subscribers("force") >= 2
                 and self._true_pub.get_subscription_count() >= self.live.values["observers"])
        now = time.perf_counter()
        if not ready:
            self._ready_since = None
        elif self._ready_since is None:
            self._ready_since = now
        elif now - self._ready_since >= 0.3:
            self._wait_timer.cancel()
            self.get_logger().info("estimator and controller discovered; starting")
            if self.lockstep:
                self._timeout = self.create_timer(self.cfg.lockstep_timeout, self._on_timeout,
                                                  clock=steady_clock())
            else:  # slot 0 starts now, just before the timer's phase (_take_slots)
                self._slot0 = (time.monotonic_ns(), self.get_clock().now().nanoseconds)
                self.create_timer(self.cfg.timing.period, self._tick, clock=steady_clock())
            self._publish_sample()

    # ------------------------------------------------------------- diagnostics
    def _report(self, dt: float) -> tuple[int, str, dict[str, Any]]:
        steps, k = self.n["steps"], self.k
        d_steps = steps - self._diag_last[0]
        self._diag_last = (steps, k)
        p50, p99 = self.latency.percentiles(50, 99)
        failure = self.sim.failure
        watchdog = self._watchdog_since is not None
        faults, self._diag_faults = self._diag_faults, self.n["timeouts"] + self.n["watchdog"]
        level = ERROR if failure else (WARN if watchdog or faults != self._diag_faults else OK)
        message = failure or ("watchdog: no fresh force, applying zero" if watchdog
                              else "running")
        return level, message, {
            "watchdog_active": watchdog,
            "time_mode": self.cfg.timing.time_mode, "step": k, "sim_time_s": self.t_ns * 1e-9,
            "steps_per_s": d_steps / dt, "real_time_factor": d_steps * self.cfg.timing.period / dt,
            "latency_p50_us": p50 * 1e6, "latency_p99_us": p99 * 1e6,
            **self._run_latency(),
            "no_fresh_force_share": self.n["no_fresh"] / max(steps, 1),
            "saturation_share": self.n["saturated"] / max(steps, 1),
            **{k_: v for k_, v in self.n.items() if k_ not in ("steps", "no_fresh")},
            "failure": failure or "none", "config_changes": self.live.changes}

    def _run_latency(self) -> dict[str, float]:
        """Latency over the whole run so far (the p50/p99 above cover the last 1000 steps)."""
        h = self.latency_run
        p50, p99 = h.percentiles(50, 99)
        return {"latency_run_p50_us": p50 * 1e6, "latency_run_p99_us": p99 * 1e6,
                "latency_max_us": h.max * 1e6, "latency_samples": h.count,
                "skipped_periods": self.skipped_periods}


def main(args: list[str] | None = None) -> None:
    """Console entry point ``plant``."""
    raise SystemExit(run(PlantNode, args))


if __name__ == "__main__":
    main()
