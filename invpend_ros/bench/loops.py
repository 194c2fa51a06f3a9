"""
The benchmark's harness sections: the realtime loop at each rate, and lockstep speed.

Each row is one :func:`invpend_ros.tools.harness_parts.session.run` of ``config/single.yaml``
(lockstep: ``single`` or ``double``) with ``control_rate`` and ``physics_rate`` overridden, the
nodes as three processes (``three``) or composed in one (``composed``: the ``loop``
executable, the harness's ``--compose``); what is taken from its summary and diagnostics is
listed in :mod:`invpend_ros.bench.run`.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from invpend_ros import interface as ifc
from invpend_ros.params.files import config_file
from invpend_ros.analysis.stats import percentiles
from invpend_ros.tools.harness_parts.scenario import NODES, HarnessError, Scenario
from invpend_ros.tools.harness_parts.session import run
from invpend_ros.tools.harness_parts.table import read_csv

LOCKSTEP_CONFIGS = {"single": "single.yaml", "double": "double.yaml"}
#: The config files' physics step is 1/400 s; never coarser, and a multiple of the control rate.
BASE_PHYSICS_RATE = 400.0
#: Processes whose CPU is reported (the harness process holds the recorder; ``loop`` is the
#: composed process).
PROCS = ("plant", "estimator", "controller", "loop", "harness")
#: How the nodes run: three processes, or one (the ``loop`` executable).
MODES = ("three", "composed")


def physics_rate(control_rate: float) -> float:
    """Smallest multiple of ``control_rate`` that is at least 400 Hz."""
    return control_rate * math.ceil(BASE_PHYSICS_RATE / control_rate - 1e-9)


def number(v: Any) -> float | None:
    """Parse a diagnostics value (a string) or a number; None when missing or not finite."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def scenario(params: Path, mode: str, rate: float, duration: float, domain: int | None,
             out: Path, rt_priority: int = 0, processes: str = "three") -> Scenario:
    """Return the bench's harness scenario: ``params`` at ``rate`` Hz in time mode ``mode``."""
    sets = [f"all.control_rate={rate!r}", f"plant.physics_rate={physics_rate(rate)!r}"]
    prefix = {n: ["chrt", "-f", str(rt_priority)] for n in NODES} if rt_priority else {}
    return Scenario(params_file=params, duration=duration, time_mode=mode, sets=sets,
                    domain_id=domain, out=out, plot=False, stall_timeout=10.0,
                    launch_prefix=prefix, compose=processes == "composed")


def harness_run(sc: Scenario, log: Callable[[str], None]) -> dict[str, Any]:
    """Run a scenario; the summary plus ``error`` (None when it completed)."""
    t0 = time.monotonic()
    try:
        res = run(sc, log=log)
    except HarnessError as exc:
        return {"error": str(exc), "summary": {}, "bench_wall_s": time.monotonic() - t0}
    return {"error": res.error, "summary": res.summary, "out": res.out,
            "bench_wall_s": time.monotonic() - t0}


def _recorder_latency_us(out: Path | None) -> dict[str, float | None]:
    """Per-step latency as the recorder saw it (force arrival − measurement source time)."""
    try:
        table = read_csv(Path(out) / "run.csv")
    except (OSError, TypeError, ValueError):
        table = {"latency_ms": []}
    p50, p99, top = percentiles([1e3 * v for v in table["latency_ms"]], (50.0, 99.0, 100.0))
    return {"p50": p50, "p99": p99, "max": top}


def run_realtime(rates: Sequence[float], seconds: float, domain: int | None, tmp: Path,
                 log: Callable[[str], None], rt_priority: int = 0,
                 modes: Sequence[str] = ("three",)) -> list[dict[str, Any]]:
    """One harness run per mode (:data:`MODES`) and control rate; see the module docstring.

    ``rt_priority`` > 0 starts the nodes under ``chrt -f <rt_priority>`` (SCHED_FIFO).
    """
    rows = []
    tag = f"_fifo{rt_priority}" if rt_priority else ""
    for mode, rate in [(m, r) for m in modes for r in rates]:
        log(f"bench: realtime {rate:g} Hz for {seconds:g} s, {mode}"
            + (f" (SCHED_FIFO {rt_priority})" if rt_priority else ""))
        r = harness_run(scenario(config_file("single.yaml"), ifc.REALTIME, rate, seconds,
                                 domain, tmp / f"realtime_{mode}_{rate:g}{tag}", rt_priority,
                                 mode), log)
        s = r["summary"]
        plant = s.get("last_diagnostics", {}).get("plant", {})
        cpu = s.get("cpu_percent", {})
        rows.append({
            "processes": mode, "control_rate_hz": rate, "physics_rate_hz": physics_rate(rate),
            "duration_s": seconds, "error": r["error"],
            "scheduling": f"SCHED_FIFO {rt_priority}" if rt_priority else "default",
            "skipped_periods": number(plant.get(ifc.SKIPPED_PERIODS)),
            "estimator_reinit": number(s.get("last_diagnostics", {}).get("estimator", {})
                                       .get(ifc.REINIT)),
            "latency_us": {"p50": number(plant.get(ifc.LATENCY_RUN_P50_US)),
                           "p99": number(plant.get(ifc.LATENCY_RUN_P99_US)),
                           "max": number(plant.get(ifc.LATENCY_MAX_US)),
                           "samples": number(plant.get(ifc.LATENCY_SAMPLES)),
                           "source": "plant diagnostics, run-wide histogram: force receipt − "
                                     "publish of the measurement it answers (plant "
                                     "perf_counter), every accepted force, late ones too; "
                                     "last 1 Hz report"},
            "recorder_latency_us": _recorder_latency_us(r.get("out")),
            "no_fresh_force_share": number(plant.get(ifc.NO_FRESH_FORCE_SHARE)),
            "watchdog": number(plant.get(ifc.WATCHDOG)),
            "plant_steps": number(plant.get(ifc.STEP)),
            "missing_steps": s.get("missing_steps"),
            "cpu_percent": {k: cpu.get(k) for k in PROCS},
            "stayed_up": bool(s.get("steps")) and not s.get("fell", True),
            "stabilised": bool(s.get("stabilised")),
            "stabilised_reason": s.get("stabilised_reason"),
        })
    return rows


def run_lockstep(models: Sequence[str], rates: Sequence[float], steps: int,
                 domain: int | None, tmp: Path, log: Callable[[str], None],
                 modes: Sequence[str] = ("three",)) -> list[dict]:
    """One lockstep harness run per model, rate and mode, ``steps`` control steps each.

    The modes of one model and rate run one after the other, so that their ratio compares
    runs a few seconds apart on the shared machine.
    """
    rows = []
    for model in models:
        for rate, mode in [(r, m) for r in rates for m in modes]:
            duration = steps / rate
            log(f"bench: lockstep {model} {rate:g} Hz, {duration:g} s simulated, {mode}")
            r = harness_run(scenario(config_file(LOCKSTEP_CONFIGS[model]), ifc.LOCKSTEP, rate,
                                     duration, domain, tmp / f"lockstep_{model}_{rate:g}_{mode}",
                                     processes=mode), log)
            s = r["summary"]
            rtf = number(s.get("real_time_factor"))
            cpu = s.get("cpu_percent", {})
            rows.append({
                "model": model, "processes": mode, "control_rate_hz": rate,
                "physics_rate_hz": physics_rate(rate),
                "sim_s": duration, "error": r["error"], "real_time_factor": rtf,
                "steps_per_s": None if rtf is None else rtf * rate,
                "wall_us_per_step": None if not rtf else 1e6 / (rtf * rate),
                "timeouts": number(s.get("last_diagnostics", {}).get("plant", {})
                                   .get(ifc.TIMEOUTS)),
                "cpu_percent": {k: cpu.get(k) for k in PROCS},
                "stabilised": bool(s.get("stabilised")),
            })
    return rows
