"""
The soak: one long lockstep run with the recorder; memory of every process and lost steps.

``config/single_full_state.yaml`` in lockstep at 100 Hz, the three nodes as processes under
the harness (its recorder in this process), for ``soak_s`` simulated seconds (1800 in a full
bench run).  A thread reads the resident set size (``VmRSS`` of ``/proc/<pid>/status``) of
the three node processes and of this one every few seconds; the row reports, per process,
the RSS once warm (after the first tenth of the run), at the end and the growth between, in
kB and per simulated minute.  The nodes keep nothing per step, so theirs must stay flat; the
recorder keeps every message of the run by design (the record), so the harness grows with
the run's length.  ``missing_steps`` (true_state stamps with no row) must be 0.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Callable

from invpend_ros import interface as ifc
from invpend_ros.bench.loops import harness_run, number, scenario
from invpend_ros.params.files import config_file

#: The processes whose memory is followed (``harness``: this process, with the recorder).
NAMES = ("plant", "estimator", "controller", "harness")
#: Seconds between two memory readings (at most; a short run reads every 1/100 of it).
INTERVAL_S = 5.0


def rss_kb(pid: int) -> int | None:
    """Return the resident set size of ``pid`` in kB (None if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def node_pids() -> dict[str, int]:
    """Map each node name to the pid of a child process of this one that runs it."""
    me, found = os.getpid(), {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(stat.rpartition(")")[2].split()[1]) != me:
            continue
        words = {os.path.basename(a.decode(errors="replace")) for a in argv}
        for name in NAMES[:3]:
            if name in words:
                found[name] = int(entry.name)
    return found


class MemoryLog(threading.Thread):
    """Read the RSS of the node processes and of this one every ``interval`` s."""

    def __init__(self, interval: float = INTERVAL_S) -> None:
        """Start empty; :meth:`stop` ends the thread."""
        super().__init__(daemon=True)
        self.interval = interval
        self.rows: list[tuple[float, dict[str, int]]] = []
        self._halt = threading.Event()

    def run(self) -> None:
        """Take one reading per interval until stopped."""
        while not self._halt.wait(self.interval):
            pids = dict(node_pids(), harness=os.getpid())
            sizes = {n: rss_kb(p) for n, p in pids.items()}
            self.rows.append((time.monotonic(), {n: v for n, v in sizes.items() if v}))

    def stop(self) -> None:
        """End the thread and wait for it."""
        self._halt.set()
        self.join()


def growth(rows: list[tuple[float, dict[str, int]]], sim_min: float) -> dict[str, Any]:
    """Per process: RSS once warm (first tenth skipped), at the end, growth, growth/min."""
    out: dict[str, Any] = {}
    for name in NAMES:
        series = [r[name] for _, r in rows if name in r]
        if len(series) < 2:
            out[name] = None
            continue
        warm, end = series[len(series) // 10], series[-1]
        out[name] = {"warm_kb": warm, "end_kb": end, "max_kb": max(series),
                     "growth_kb": end - warm,
                     "growth_kb_per_sim_min": (end - warm) / (0.9 * sim_min) if sim_min else None}
    return out


def run_soak(sim_s: float, domain: int | None, tmp: Path,
             log: Callable[[str], None]) -> dict[str, Any]:
    """Run the soak (``sim_s`` simulated s, lockstep 100 Hz); return its row."""
    log(f"bench: soak, lockstep single_full_state 100 Hz, {sim_s:g} s simulated")
    memory = MemoryLog(min(INTERVAL_S, max(0.1, sim_s / 100)))
    memory.start()
    try:
        r = harness_run(scenario(config_file("single_full_state.yaml"), ifc.LOCKSTEP, 100.0,
                                 sim_s, domain, tmp / "soak"), log)
    finally:
        memory.stop()
    s = r["summary"]
    plant = s.get("last_diagnostics", {}).get("plant", {})
    return {"config": "single_full_state.yaml", "control_rate_hz": 100.0, "sim_s": sim_s,
            "error": r["error"], "bench_wall_s": r["bench_wall_s"], "wall_s": s.get("wall_s"),
            "real_time_factor": number(s.get("real_time_factor")), "steps": s.get("steps"),
            "missing_steps": s.get("missing_steps"),
            "steps_without_force": s.get("steps_without_force"),
            "timeouts": number(plant.get(ifc.TIMEOUTS)), "stabilised": bool(s.get("stabilised")),
            "record_ended": s.get("record_ended"), "readings": len(memory.rows),
            "rss": growth(memory.rows, sim_s / 60.0)}


def markdown(row: dict[str, Any]) -> str:
    """Return the soak row as a markdown table (one line per process)."""
    head = (f"{row['sim_s']:g} s simulated ({row['sim_s'] / 60:.1f} min), lockstep "
            f"{row['control_rate_hz']:g} Hz, {row['config']}: {row.get('steps')} steps, "
            f"missing_steps {row.get('missing_steps')}, steps without force "
            f"{row.get('steps_without_force')}, timeouts {row.get('timeouts')}, real-time "
            f"factor {row.get('real_time_factor') or float('nan'):.2f}, stabilised "
            f"{row.get('stabilised')}, {row.get('readings')} memory readings"
            + (f"; error: {row['error']}" if row.get("error") else ""))
    lines = [head, "", "| process | RSS warm MB | RSS end MB | max MB | growth MB "
             "| growth kB per simulated min |", "|---|---|---|---|---|---|"]
    for name in NAMES:
        r = (row.get("rss") or {}).get(name)
        if not r:
            lines.append(f"| {name} | – | – | – | – | – |")
            continue
        per_min = r["growth_kb_per_sim_min"]
        lines.append(f"| {name} | {r['warm_kb'] / 1024:.1f} | {r['end_kb'] / 1024:.1f} | "
                     f"{r['max_kb'] / 1024:.1f} | {r['growth_kb'] / 1024:.1f} | "
                     f"{'–' if per_min is None else f'{per_min:.0f}'} |")
    return "\n".join(lines)
