"""All benchmarks in one run (issue 4): DDS floor, realtime loop, lockstep speed, core compute.

Usage::

    bench [--quick] [--json FILE] [--domain-id N]      # or: python -m invpend_ros.bench.run

Sections, all measured in the same run so that the ratios compare like with like:

* **floor** — :mod:`invpend_ros.bench.floor`: bare rclpy JointState → WrenchStamped ping-pong
  between two processes (best effort, depth 1, SingleThreadedExecutor) at each realtime rate;
  one-hop latency = RTT / 2.  Plus a closed-loop ping-pong with the lockstep QoS (reliable,
  depth 100) answered as fast as it goes: the DDS bound of a lockstep step.
* **realtime** — plant, estimator and controller as three processes through the harness
  (``config/single.yaml``; ``control_rate`` and ``physics_rate`` overridden) for each rate:
  sensor-to-actuation latency p50/p99/max from the plant's run-wide histogram (force receipt −
  publish of the measurement it answers, plant clock, late forces included), its ratio to
  3 × the bare one-hop p99 at the same rate, the share of control periods without a fresh
  force, skipped periods and estimator re-inits, CPU per process (utime + stime from
  ``/proc/<pid>/stat`` over the recorded run, % of one core) and whether the pendulum stayed up.
  ``--rt-priority N`` repeats the section with the three nodes under ``chrt -f N``
  (SCHED_FIFO): what the loop does when the OS runs it on time, next to the default.
* **lockstep** — real-time factor (simulated s per wall s) of the single and double pendulum.
* **core** — :mod:`invpend_ros.bench.core` (µs per estimator+controller step, DPIC batch).

Writes a JSON file (``--json``, default ``bench.json``) and prints markdown tables on stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from invpend_ros.tools import harness, record, summary

ROOT = Path(__file__).resolve().parents[2]
LOCKSTEP_CONFIGS = {"single": "single.yaml", "double": "double.yaml"}
#: The config files' physics step is 1/400 s; never coarser, and a multiple of the control rate.
BASE_PHYSICS_RATE = 400.0
#: Processes whose CPU is reported (the harness process holds the recorder).
PROCS = ("plant", "estimator", "controller", "harness")

FULL = {"floor_rates": [200.0, 500.0, 1000.0], "floor_s": 10.0, "closed_loop_s": 5.0,
        "rt_rates": [200.0, 500.0, 1000.0], "rt_s": 20.0,
        "ls_models": ["single", "double"], "ls_rates": [100.0, 500.0], "ls_steps": 2000,
        "core_steps": 5000, "core_sizes": [1, 10, 100, 1000, 10000, 100000],
        "core_links": [1, 2, 3], "core_repeats": 5, "core_work": 20000}
QUICK = {"floor_s": 1.0, "closed_loop_s": 1.0, "rt_s": 3.0, "ls_steps": 200,
         "core_steps": 300, "core_sizes": [1, 100, 10000]}
#: ``--smoke``: one row per section, as short as it goes (the test; numbers mean nothing).
SMOKE = dict(QUICK, floor_rates=[500.0], floor_s=0.5, closed_loop_s=0.5, rt_rates=[500.0],
             rt_s=1.5, ls_models=["single"], ls_rates=[100.0], ls_steps=100, core_steps=100,
             core_sizes=[1, 100], core_links=[1], core_repeats=1, core_work=1000)


# ---------------------------------------------------------------------- helpers
def physics_rate(control_rate: float) -> float:
    """Smallest multiple of ``control_rate`` that is at least 400 Hz."""
    return control_rate * math.ceil(BASE_PHYSICS_RATE / control_rate - 1e-9)


def config_file(name: str) -> Path:
    """Return a config file of the repository, else the installed share directory's."""
    p = ROOT / "config" / name
    if p.is_file():
        return p
    return harness.default_params_file().with_name(name)


def _num(v: Any) -> float | None:
    """Parse a diagnostics value (a string) or a number; None when missing or not finite."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _pcts(values: Sequence[float]) -> dict[str, float | None]:
    import numpy as np
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def machine() -> dict[str, Any]:
    """Describe the machine the numbers were measured on."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import importlib.metadata as md
        rclpy_version = md.version("ros-jazzy-rclpy")
    except Exception:  # noqa: B902 - the system ROS (apt) has no wheel metadata
        rclpy_version = "?"
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {"nproc": os.cpu_count(), "cpu_model": model, "python": platform.python_version(),
            "rclpy": rclpy_version, "rmw": os.environ.get("RMW_IMPLEMENTATION", "default"),
            "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
            "loadavg_start": list(os.getloadavg())}


# ------------------------------------------------------------------------ floor
def run_floor(rates: Sequence[float], seconds: float, closed_loop_s: float,
              env: dict[str, str], log: Callable[[str], None]) -> dict[str, Any]:
    """Run :mod:`floor` in a child process (its own rclpy context and signal handling)."""
    cmd = [sys.executable, "-m", "invpend_ros.bench.floor", "--rates",
           *[f"{r:g}" for r in rates], "--duration", f"{seconds:g}",
           "--closed-loop", f"{closed_loop_s:g}"]
    log(f"bench: floor {' '.join(cmd[3:])}")
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=120 + len(rates) * (seconds + 20) + closed_loop_s)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["floor failed"])[-1]}
    return json.loads(proc.stdout)


# --------------------------------------------------------------------- harness
def _scenario(params: Path, mode: str, rate: float, duration: float, domain: int | None,
              out: Path, rt_priority: int = 0) -> harness.Scenario:
    sets = [f"all.control_rate={rate!r}", f"plant.physics_rate={physics_rate(rate)!r}"]
    prefix = {n: ["chrt", "-f", str(rt_priority)] for n in harness.NODES} if rt_priority else {}
    return harness.Scenario(params_file=params, duration=duration, time_mode=mode, sets=sets,
                            domain_id=domain, out=out, plot=False, stall_timeout=10.0,
                            launch_prefix=prefix)


def _harness_run(sc: harness.Scenario, log: Callable[[str], None]) -> dict[str, Any]:
    """Run a scenario; the summary plus ``error`` (None when it completed)."""
    t0 = time.monotonic()
    try:
        res = harness.run(sc, log=log)
    except harness.HarnessError as exc:
        return {"error": str(exc), "summary": {}, "bench_wall_s": time.monotonic() - t0}
    return {"error": res.error, "summary": res.summary, "out": res.out,
            "bench_wall_s": time.monotonic() - t0}


def _recorder_latency_us(out: Path | None) -> dict[str, float | None]:
    """Per-step latency as the recorder saw it (force arrival − measurement source time)."""
    try:
        table = record.read_csv(Path(out) / "run.csv")
    except (OSError, TypeError, ValueError):
        return _pcts([])
    return _pcts([1e3 * v for v in table["latency_ms"]])


def run_realtime(rates: Sequence[float], seconds: float, domain: int | None, tmp: Path,
                 log: Callable[[str], None], rt_priority: int = 0) -> list[dict[str, Any]]:
    """One harness run per control rate; see the module docstring for what is taken.

    ``rt_priority`` > 0 starts the three nodes under ``chrt -f <rt_priority>`` (SCHED_FIFO).
    """
    rows = []
    tag = f"_fifo{rt_priority}" if rt_priority else ""
    for rate in rates:
        log(f"bench: realtime {rate:g} Hz for {seconds:g} s"
            + (f" (SCHED_FIFO {rt_priority})" if rt_priority else ""))
        r = _harness_run(_scenario(config_file("single.yaml"), "realtime", rate, seconds,
                                   domain, tmp / f"realtime_{rate:g}{tag}", rt_priority), log)
        s = r["summary"]
        plant = s.get("last_diagnostics", {}).get("plant", {})
        cpu = s.get("cpu_percent", {})
        rows.append({
            "control_rate_hz": rate, "physics_rate_hz": physics_rate(rate),
            "duration_s": seconds, "error": r["error"],
            "scheduling": f"SCHED_FIFO {rt_priority}" if rt_priority else "default",
            "skipped_periods": _num(plant.get("skipped_periods")),
            "estimator_reinit": _num(s.get("last_diagnostics", {}).get("estimator", {})
                                     .get("reinit")),
            "latency_us": {"p50": _num(plant.get("latency_run_p50_us")),
                           "p99": _num(plant.get("latency_run_p99_us")),
                           "max": _num(plant.get("latency_max_us")),
                           "samples": _num(plant.get("latency_samples")),
                           "source": "plant diagnostics, run-wide histogram: force receipt − "
                                     "publish of the measurement it answers (plant "
                                     "perf_counter), every accepted force, late ones too; "
                                     "last 1 Hz report"},
            "recorder_latency_us": _recorder_latency_us(r.get("out")),
            "no_fresh_force_share": _num(plant.get("no_fresh_force_share")),
            "watchdog": _num(plant.get("watchdog")),
            "plant_steps": _num(plant.get("step")),
            "missing_steps": s.get("missing_steps"),
            "cpu_percent": {k: cpu.get(k) for k in PROCS},
            "stayed_up": bool(s.get("steps")) and not s.get("fell", True),
            "stabilised": bool(s.get("stabilised")),
            "stabilised_reason": s.get("stabilised_reason"),
        })
    return rows


def run_lockstep(models: Sequence[str], rates: Sequence[float], steps: int,
                 domain: int | None, tmp: Path, log: Callable[[str], None]) -> list[dict]:
    """One lockstep harness run per model and rate, ``steps`` control steps each."""
    rows = []
    for model in models:
        for rate in rates:
            duration = steps / rate
            log(f"bench: lockstep {model} {rate:g} Hz, {duration:g} s simulated")
            r = _harness_run(_scenario(config_file(LOCKSTEP_CONFIGS[model]), "lockstep", rate,
                                       duration, domain, tmp / f"lockstep_{model}_{rate:g}"),
                             log)
            s = r["summary"]
            rtf = _num(s.get("real_time_factor"))
            cpu = s.get("cpu_percent", {})
            rows.append({
                "model": model, "control_rate_hz": rate, "physics_rate_hz": physics_rate(rate),
                "sim_s": duration, "error": r["error"], "real_time_factor": rtf,
                "steps_per_s": None if rtf is None else rtf * rate,
                "wall_us_per_step": None if not rtf else 1e6 / (rtf * rate),
                "timeouts": _num(s.get("last_diagnostics", {}).get("plant", {})
                                 .get("timeouts")),
                "cpu_percent": {k: cpu.get(k) for k in PROCS},
                "stabilised": bool(s.get("stabilised")),
            })
    return rows


# ------------------------------------------------------------------------- run
def derive(result: dict[str, Any]) -> None:
    """Ratios against the floor measured in the same run, and the issue's goals."""
    floor = result.get("floor", {})
    for row in result.get("realtime", []) + result.get("realtime_fifo", []):
        hop = floor.get(f"{row['control_rate_hz']:g}", {}).get("one_hop_us", {})
        p99, hop99 = row["latency_us"]["p99"], _num(hop.get("p99"))
        row["floor_hop_p99_us"] = hop99
        row["latency_p99_over_3_hops"] = (p99 / (3 * hop99)) if p99 and hop99 else None
    closed = floor.get("closed_loop", {})
    hop50 = _num(closed.get("one_hop_us", {}).get("p50"))
    for row in result.get("lockstep", []):
        row["floor_closed_loop_hop_p50_us"] = hop50
        step = row["wall_us_per_step"]
        row["step_over_3_hops"] = (step / (3 * hop50)) if step and hop50 else None
    goals = []
    for key, label in (("realtime", ""), ("realtime_fifo", " (SCHED_FIFO)")):
        rt = {row["control_rate_hz"]: row for row in result.get(key, [])}
        if 500.0 in rt:
            r = rt[500.0]
            ratio = r.get("latency_p99_over_3_hops")
            goals.append({"goal": f"500 Hz realtime{label}: latency p99 ≤ 2 × (3 × bare-hop p99)",
                          "value": ratio, "met": ratio is not None and ratio <= 2.0})
            share = r["no_fresh_force_share"]
            goals.append({"goal": f"500 Hz realtime{label}: < 0.5 % periods without a fresh "
                                  "force", "value": share,
                          "met": share is not None and share < 0.005})
        if 1000.0 in rt:
            r = rt[1000.0]
            goals.append({"goal": f"1000 Hz realtime{label} sustained with the pendulum up",
                          "value": r["no_fresh_force_share"],
                          "met": not r["error"] and r["stayed_up"]})
    for row in result.get("lockstep", []):
        if row["control_rate_hz"] == 100.0:
            goals.append({"goal": f"lockstep {row['model']} 100 Hz ≥ 5× real time",
                          "value": row["real_time_factor"],
                          "met": (row["real_time_factor"] or 0.0) >= 5.0})
    result["goals"] = goals


def run(opts: dict[str, Any], domain: int | None, sections: Sequence[str],
        log: Callable[[str], None] = lambda m: print(m, file=sys.stderr, flush=True),
        keep: Path | None = None) -> dict[str, Any]:
    """Run the selected sections with the options ``opts`` (see :data:`FULL`)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env = dict(os.environ)
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    result: dict[str, Any] = {"machine": machine(), "options": dict(opts),
                              "domain_id": domain}
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="invpend_bench_") as tmpdir:
        tmp = keep or Path(tmpdir)
        if "floor" in sections:
            result["floor"] = run_floor(opts["floor_rates"], opts["floor_s"],
                                        opts["closed_loop_s"], env, log)
        if "realtime" in sections:
            result["realtime"] = run_realtime(opts["rt_rates"], opts["rt_s"], domain, tmp, log)
            if opts.get("rt_priority"):
                result["realtime_fifo"] = run_realtime(opts["rt_rates"], opts["rt_s"], domain,
                                                       tmp, log, opts["rt_priority"])
        if "lockstep" in sections:
            result["lockstep"] = run_lockstep(opts["ls_models"], opts["ls_rates"],
                                              opts["ls_steps"], domain, tmp, log)
    if "core" in sections:
        from invpend_ros.bench import core
        log("bench: core")
        result["core"] = core.run(opts["core_steps"], list(opts["core_sizes"]),
                                  tuple(opts["core_links"]), opts["core_repeats"],
                                  opts["core_work"])
    result["machine"]["loadavg_end"] = list(os.getloadavg())
    result["wall_s"] = time.monotonic() - t0
    derive(result)
    return summary.json_ready(result)


# ---------------------------------------------------------------------- tables
def _f(v: Any, spec: str = ".0f") -> str:
    return "n/a" if v is None else format(v, spec)


def tables(result: dict[str, Any]) -> str:
    """Markdown tables of a :func:`run` result."""
    m = result["machine"]
    la0 = " ".join(f"{v:.2f}" for v in m["loadavg_start"])
    la1 = " ".join(f"{v:.2f}" for v in m.get("loadavg_end", []))
    out = [f"Machine: {m['nproc']} cores, {m['cpu_model']}; load average {la0} at the start, "
           f"{la1} at the end; Python {m['python']}, rclpy {m['rclpy']}, commit {m['commit']}, "
           f"{m['date']}; bench wall time {result['wall_s']:.0f} s.", ""]
    floor = result.get("floor")
    if floor is not None:
        out += ["### Floor: bare rclpy ping-pong, one hop (RTT / 2)", "",
                "| rate Hz | one-hop p50 / p99 / max µs | replies / sent |", "|---|---|---|"]
        for key, r in floor.items():
            if key in ("closed_loop", "error"):
                continue
            h = r["one_hop_us"]
            out.append(f"| {key} | {_f(h['p50'])} / {_f(h['p99'])} / {_f(h['max'])} | "
                       f"{r['received']} / {r['sent']} |")
        c = floor.get("closed_loop")
        if c:
            h = c["one_hop_us"]
            out.append(f"| closed loop, reliable depth 100 | {_f(h['p50'])} / {_f(h['p99'])} / "
                       f"{_f(h['max'])} | {_f(c['round_trips_per_s'])} round trips/s |")
        if "error" in floor:
            out.append(f"\nfloor failed: {floor['error']}")
        out.append("")
    for key, title in (("realtime", "default scheduling"),
                       ("realtime_fifo", "nodes under SCHED_FIFO")):
        rt = result.get(key)
        if rt is None:
            continue
        out += [f"### Realtime loop, {title} (config/single.yaml; control_rate, physics_rate "
                "overridden)", "",
                "| control / physics Hz | latency p50 / p99 / max µs | p99 / (3 × hop p99) "
                "| no fresh force | skipped periods / estimator re-inits "
                "| CPU % plant / est / ctl / harness | up |",
                "|---|---|---|---|---|---|---|"]
        for r in rt:
            la, c = r["latency_us"], r["cpu_percent"]
            share = r["no_fresh_force_share"]
            share = None if share is None else 100 * share
            up = "yes" if r["stayed_up"] else "NO"
            if r["error"]:
                up += f" ({r['error']})"
            out.append(
                f"| {r['control_rate_hz']:g} / {r['physics_rate_hz']:g} | {_f(la['p50'])} / "
                f"{_f(la['p99'])} / {_f(la['max'])} | "
                f"{_f(r.get('latency_p99_over_3_hops'), '.2f')} | {_f(share, '.2f')} % | "
                f"{_f(r.get('skipped_periods'))} / {_f(r.get('estimator_reinit'))} | "
                + " / ".join(_f(c.get(k)) for k in PROCS) + f" | {up} |")
        out.append("")
    ls = result.get("lockstep")
    if ls is not None:
        out += ["### Lockstep", "",
                "| model | rate Hz | real-time factor | steps/s | wall µs/step "
                "| step / (3 × closed-loop hop p50) | CPU % plant / est / ctl / harness |",
                "|---|---|---|---|---|---|---|"]
        for r in ls:
            c = r["cpu_percent"]
            err = f" ({r['error']})" if r["error"] else ""
            out.append(f"| {r['model']} | {r['control_rate_hz']:g} | "
                       f"{_f(r['real_time_factor'], '.2f')}{err} | {_f(r['steps_per_s'])} | "
                       f"{_f(r['wall_us_per_step'])} | {_f(r.get('step_over_3_hops'), '.2f')} | "
                       + " / ".join(_f(c.get(k)) for k in PROCS) + " |")
        out.append("")
    if "core" in result:
        from invpend_ros.bench import core
        out += ["### Core", "", core.table(result["core"]), ""]
    if result.get("goals"):
        out += ["### Goals", ""]
        for g in result["goals"]:
            v = g["value"]
            out.append(f"- {'met' if g['met'] else 'MISSED'}: {g['goal']} "
                       f"(value {_f(v, '.3g')})")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point ``bench``."""
    ap = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="short runs everywhere (a smoke test, not a measurement)")
    ap.add_argument("--smoke", action="store_true",
                    help="one short row per section (the smoke test, ~20 s)")
    ap.add_argument("--json", type=Path, default=Path("bench.json"),
                    help="write the results here (default bench.json)")
    ap.add_argument("--domain-id", type=int,
                    help="ROS_DOMAIN_ID for every run (default: the environment's)")
    ap.add_argument("--sections", nargs="+", default=["floor", "realtime", "lockstep", "core"],
                    choices=["floor", "realtime", "lockstep", "core"])
    ap.add_argument("--rates", type=float, nargs="+",
                    help="realtime (and floor) control rates in Hz (default 200 500 1000)")
    ap.add_argument("--lockstep-rates", type=float, nargs="+", help="default 100 500")
    ap.add_argument("--models", nargs="+", choices=sorted(LOCKSTEP_CONFIGS),
                    help="lockstep models (default single double)")
    ap.add_argument("--realtime-seconds", type=float, help="per rate (default 20; quick 3)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="also run the realtime section with the nodes under chrt -f N "
                         "(SCHED_FIFO; needs the privilege; default 0: off)")
    ap.add_argument("--keep-runs", type=Path, help="keep the harness runs in this directory")
    args = ap.parse_args(argv)
    opts = dict(FULL, **(SMOKE if args.smoke else QUICK if args.quick else {}))
    if args.rates:
        opts["floor_rates"] = opts["rt_rates"] = list(args.rates)
    if args.lockstep_rates:
        opts["ls_rates"] = list(args.lockstep_rates)
    if args.models:
        opts["ls_models"] = list(args.models)
    if args.realtime_seconds:
        opts["rt_s"] = args.realtime_seconds
    opts["rt_priority"] = args.rt_priority
    domain = args.domain_id
    if domain is None and os.environ.get("ROS_DOMAIN_ID", "").isdigit():
        domain = int(os.environ["ROS_DOMAIN_ID"])
    if args.keep_runs:
        args.keep_runs.mkdir(parents=True, exist_ok=True)
    with harness._stdout_to_stderr():   # Fast DDS prints to the C stdout: keep it for tables
        result = run(opts, domain, args.sections, keep=args.keep_runs)
    args.json.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
    print(tables(result))
    print(f"\n(results in {args.json})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
