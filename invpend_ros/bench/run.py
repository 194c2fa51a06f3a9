"""All benchmarks in one run: DDS floor, realtime loop, lockstep speed, core compute.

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
  Each realtime and lockstep row runs the nodes as three processes and again composed in one
  (the ``loop`` executable, the harness's ``--compose``), one after the other.
* **lockstep** — real-time factor (simulated s per wall s) of the single and double pendulum,
  and the step time against three closed-loop floor hops.
* **profile** — :mod:`invpend_ros.bench.step_profile`: where a lockstep step's time goes,
  per process and phase, with the executor's behaviour before issue 17 and after.
* **params** — :mod:`invpend_ros.bench.param_latency`: SetParameters latency on the
  controller while the lockstep loop runs flat out, before and after.
* **core** — :mod:`invpend_ros.bench.core` (µs per estimator+controller step, DPIC batch).
* **robustness** — :mod:`invpend_ros.bench.robust`: ``robustness`` run time per shipped config
  and the campaign throughput with 1 vs 2 Dask workers (medians and ratios).
* **mpc** — :mod:`invpend_ros.bench.mpc_solve`: law mpc's solve time per step against the LQR
  step (single/double/triple, horizons, OSQP and ProxQP), and realtime 100 Hz law mpc against
  law lqr.
* **soak** — :mod:`invpend_ros.bench.soak`: one lockstep run of 30 simulated minutes with the
  recorder: RSS growth of every process, missing steps (issue 19).

Writes a JSON file (``--json``, default ``bench.json``) and prints markdown tables on stdout.
The sections live in :mod:`.floor`, :mod:`.loops` and :mod:`.core`; ratios, goals and tables
in :mod:`.report`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from invpend_ros.bench import floor, loops
from invpend_ros.bench.tables import derive, tables
from invpend_ros.tools.harness_parts.processes import stdout_to_stderr
from invpend_ros.analysis.run_metrics import json_ready

ROOT = Path(__file__).resolve().parents[2]

FULL = {"floor_rates": [200.0, 500.0, 1000.0], "floor_s": 10.0, "closed_loop_s": 5.0,
        "rt_rates": [200.0, 500.0, 1000.0], "rt_s": 20.0,
        "ls_models": ["single", "double"], "ls_rates": [100.0, 500.0], "ls_steps": 2000,
        "core_steps": 5000, "core_sizes": [1, 10, 100, 1000, 10000, 100000],
        "core_links": [1, 2, 3], "core_repeats": 5, "core_work": 20000,
        "rob_repeats": 5, "camp_samples": 1000, "camp_duration": 15.0, "camp_repeats": 3,
        "modes": ["three", "composed"], "prof_steps": 2000, "prof_rounds": 3,
        "prof_variants": ["before", "after"], "param_calls": 60,
        "param_variants": ["before", "after"], "mpc_models": ["single", "double", "triple"],
        "mpc_horizons": [20, 30, 50], "mpc_solvers": ["osqp", "proxsuite"], "mpc_steps": 2000,
        "mpc_rt_s": 20.0, "soak_s": 1800.0}
QUICK = {"floor_s": 1.0, "closed_loop_s": 1.0, "rt_s": 3.0, "ls_steps": 200, "prof_rounds": 1,
         "core_steps": 300, "core_sizes": [1, 100, 10000], "rob_repeats": 2,
         "camp_samples": 200, "camp_repeats": 1, "prof_steps": 300, "param_calls": 20,
         "mpc_steps": 400, "mpc_rt_s": 5.0, "soak_s": 60.0}
SECTIONS = ("floor", "realtime", "lockstep", "profile", "params", "core", "robustness", "mpc",
            "soak")
#: ``--smoke``: one row per section and mode, as short as it goes (the test; numbers mean nothing).
SMOKE = dict(QUICK, floor_rates=[500.0], floor_s=0.5, closed_loop_s=0.5, rt_rates=[500.0],
             rt_s=1.5, ls_models=["single"], ls_rates=[100.0], ls_steps=100, core_steps=100,
             core_sizes=[1, 100], core_links=[1], core_repeats=1, core_work=1000,
             rob_repeats=1, camp_samples=8, camp_duration=1.0, prof_steps=100,
             prof_modes=["composed"], prof_variants=["after"], param_calls=3,
             param_modes=["composed"], param_variants=["after"], mpc_models=["single"],
             mpc_horizons=[20], mpc_solvers=["osqp"], mpc_steps=50, mpc_rt_s=1.5,
             soak_s=3.0)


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
            result["floor"] = floor.measure_in_child(opts["floor_rates"], opts["floor_s"],
                                                     opts["closed_loop_s"], env, log)
        rt = (opts["rt_rates"], opts["rt_s"], domain, tmp, log)
        modes = opts["modes"]
        if "realtime" in sections:
            result["realtime"] = loops.run_realtime(*rt, modes=modes)
            if opts.get("rt_priority"):
                result["realtime_fifo"] = loops.run_realtime(*rt, opts["rt_priority"], modes)
        if "lockstep" in sections:
            result["lockstep"] = loops.run_lockstep(opts["ls_models"], opts["ls_rates"],
                                                    opts["ls_steps"], domain, tmp, log, modes)
        if "profile" in sections:
            from invpend_ros.bench import step_profile
            result["profile"] = step_profile.run(opts["prof_steps"],
                                                 opts.get("prof_modes", modes),
                                                 opts["prof_variants"], domain, tmp, log,
                                                 opts["prof_rounds"])
            result["publish_check"] = step_profile.count_cost()
        if "params" in sections:
            from invpend_ros.bench import param_latency
            result["params"] = param_latency.run(opts["param_calls"],
                                                 opts.get("param_modes", modes),
                                                 opts["param_variants"], domain, tmp, log)
        if "soak" in sections:
            from invpend_ros.bench import soak
            result["soak"] = soak.run_soak(opts["soak_s"], domain, tmp, log)
    if "core" in sections:
        from invpend_ros.bench import core
        log("bench: core")
        result["core"] = core.run(opts["core_steps"], list(opts["core_sizes"]),
                                  tuple(opts["core_links"]), opts["core_repeats"],
                                  opts["core_work"])
    if "robustness" in sections:
        from invpend_ros.bench import robust
        log("bench: robustness")
        result["robustness"] = robust.measure(opts["rob_repeats"], opts["camp_samples"],
                                              opts["camp_duration"], opts["camp_repeats"])
    if "mpc" in sections:
        from invpend_ros.bench import mpc_solve
        with tempfile.TemporaryDirectory(prefix="invpend_bench_mpc_") as tmpdir:
            result["mpc"] = {"solve": mpc_solve.run_solve(
                opts["mpc_models"], opts["mpc_horizons"], opts["mpc_solvers"],
                opts["mpc_steps"], log), "realtime": mpc_solve.run_realtime(
                opts["mpc_rt_s"], domain, keep or Path(tmpdir), log)}
    result["machine"]["loadavg_end"] = list(os.getloadavg())
    result["wall_s"] = time.monotonic() - t0
    derive(result)
    return json_ready(result)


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
    ap.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS)
    ap.add_argument("--modes", nargs="+", choices=loops.MODES,
                    help="how the nodes run in the realtime, lockstep, profile and params "
                         "sections: three processes and/or composed (default both)")
    ap.add_argument("--rates", type=float, nargs="+",
                    help="realtime (and floor) control rates in Hz (default 200 500 1000)")
    ap.add_argument("--lockstep-rates", type=float, nargs="+", help="default 100 500")
    ap.add_argument("--models", nargs="+", choices=sorted(loops.LOCKSTEP_CONFIGS),
                    help="lockstep models (default single double)")
    ap.add_argument("--realtime-seconds", type=float, help="per rate (default 20; quick 3)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="also run the realtime section with the nodes under chrt -f N "
                         "(SCHED_FIFO; needs the privilege; default 0: off)")
    ap.add_argument("--soak-seconds", type=float,
                    help="simulated seconds of the soak (default 1800; quick 60)")
    ap.add_argument("--keep-runs", type=Path, help="keep the harness runs in this directory")
    args = ap.parse_args(argv)
    opts = dict(FULL, **(SMOKE if args.smoke else QUICK if args.quick else {}))
    if args.rates:
        opts["floor_rates"] = opts["rt_rates"] = list(args.rates)
    if args.lockstep_rates:
        opts["ls_rates"] = list(args.lockstep_rates)
    if args.models:
        opts["ls_models"] = list(args.models)
    if args.modes:
        opts["modes"] = list(args.modes)
    if args.realtime_seconds:
        opts["rt_s"] = args.realtime_seconds
    if args.soak_seconds:
        opts["soak_s"] = args.soak_seconds
    opts["rt_priority"] = args.rt_priority
    domain = args.domain_id
    if domain is None and os.environ.get("ROS_DOMAIN_ID", "").isdigit():
        domain = int(os.environ["ROS_DOMAIN_ID"])
    if args.keep_runs:
        args.keep_runs.mkdir(parents=True, exist_ok=True)
    with stdout_to_stderr():   # Fast DDS prints to the C stdout: keep it for the tables
        result = run(opts, domain, args.sections, keep=args.keep_runs)
    args.json.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
    print(tables(result))
    print(f"\n(results in {args.json})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
