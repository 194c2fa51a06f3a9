"""The plant's counters, its sensor-to-actuation latency and its ``plant: loop`` report."""

from __future__ import annotations

import time
from typing import Any

from invpend_ros import interface as ifc
from invpend_ros.nodes.ros.diagnostics import RecentStats, RunHistogram

#: Samples whose publish time the plant keeps for the latency of late forces.
PUB_LOG = 64


class PlantStats:
    """Counters and latency of a :class:`~invpend_ros.nodes.plant.PlantNode`; its report."""

    def __init__(self, plant: Any) -> None:
        """Zero counters for ``plant`` (read at each report: sim, clock, cfg, live)."""
        self._plant = plant
        self.n = dict.fromkeys(ifc.PLANT_COUNTERS + ("steps", "no_fresh"), 0)
        self.latency = RecentStats()
        self.latency_run = RunHistogram()
        # publish time (perf_counter) of the last PUB_LOG samples by stamp: the latency of a
        # force that comes after the next sample is measured too, not only of those in time
        self._pub_log: dict[int, float] = {}
        self._last_steps, self._last_faults = 0, 0

    def count(self, counter: str, times: int = 1) -> None:
        """Add ``times`` (a bool counts 0 or 1) to ``counter``, a key of :attr:`n`."""
        self.n[counter] += times

    def stepped(self, failure: str) -> None:
        """Count one control step (and a new ``failure``, logged), after the simulation ran."""
        p, n = self._plant, self.n
        if failure:
            n["falls"] += 1
            p.get_logger().warning(f"plant failure: {failure} at step {p.clock.k}")
        n["saturated"] += p.sim.saturated and not p.sim.failure
        n["steps"] += 1

    def published(self, ns: int) -> None:
        """Sample ``ns`` is being published now."""
        log = self._pub_log
        log[ns] = time.perf_counter()
        if len(log) > PUB_LOG:
            del log[next(iter(log))]   # the oldest (dicts keep insertion order)

    def force_received(self, ns: int) -> None:
        """Record the latency of an accepted force stamped ``ns`` that arrived now."""
        published = self._pub_log.get(ns)
        if published is not None:
            latency = time.perf_counter() - published
            self.latency.add(latency)
            self.latency_run.add(latency)

    def report(self, dt: float) -> tuple[int, str, dict[str, Any]]:
        """Level, message and the :data:`~invpend_ros.interface.PLANT_KEYS` values."""
        p = self._plant
        n, clock, period = self.n, p.clock, p.cfg.timing.period
        steps = n["steps"]
        d_steps, self._last_steps = steps - self._last_steps, steps
        p50, p99 = self.latency.percentiles(50, 99)
        failure = p.sim.failure
        watchdog = clock.watchdog_active
        faults, self._last_faults = self._last_faults, n["timeouts"] + n["watchdog"]
        level = ifc.ERROR if failure else (
            ifc.WARN if watchdog or faults != self._last_faults else ifc.OK)
        message = failure or ("watchdog: no fresh force, applying zero" if watchdog
                              else "running")
        h = self.latency_run
        r50, r99 = h.percentiles(50, 99)
        return level, message, {
            ifc.WATCHDOG_ACTIVE: watchdog, "time_mode": p.cfg.timing.time_mode,
            ifc.STEP: clock.k, "sim_time_s": clock.t_ns * 1e-9, "steps_per_s": d_steps / dt,
            "real_time_factor": d_steps * period / dt,
            ifc.LATENCY_P50_US: p50 * 1e6, ifc.LATENCY_P99_US: p99 * 1e6,
            ifc.LATENCY_RUN_P50_US: r50 * 1e6, ifc.LATENCY_RUN_P99_US: r99 * 1e6,
            ifc.LATENCY_MAX_US: h.max * 1e6, ifc.LATENCY_SAMPLES: h.count,
            ifc.SKIPPED_PERIODS: clock.skipped_periods,
            ifc.NO_FRESH_FORCE_SHARE: n["no_fresh"] / max(steps, 1),
            ifc.SATURATION_SHARE: n["saturated"] / max(steps, 1), "actuation": p.cfg.actuation,
            **{k: n[k] for k in ifc.PLANT_COUNTERS}, ifc.TRUTH_DIFFERS: p.truth_differs,
            ifc.FAILURE: failure or "none", ifc.CONFIG_CHANGES: p.live.changes}
