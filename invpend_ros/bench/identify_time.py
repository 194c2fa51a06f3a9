"""Run time of ``identify`` on a 20 s single-pendulum lockstep recording (issue 21's goal ≤ 30 s).

Usage::

    python -m invpend_ros.bench.identify_time [--repeats N] [--json FILE]

Records 20 s of ``config/single_full_state.yaml`` through the three nodes (harness, lockstep,
the truth of docs/identification.md, a 2 N PRBS), then times the ``identify`` command on it
(default parameter set) ``repeats`` times: wall and CPU seconds (median), and as ratios in
the same run to the recording's 20 simulated seconds and to the ``robustness`` command on the
same params file (the baseline: a tool of the same start-up cost, no fit).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

from invpend_ros.params.files import config_file

TRUTH = ["plant.link_masses=[1.3]", "plant.cart_friction=2.0", "plant.actuator_gain=0.9",
         "controller.excitation=prbs", "controller.excitation_amplitude=2.0"]


def _timed(argv: Sequence[str]) -> tuple[float, float]:
    """Wall and child CPU seconds of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", *argv], check=True, capture_output=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def measure(repeats: int = 3) -> dict[str, Any]:
    """Record once, time identify and the baseline; return medians and ratios."""
    params = str(config_file("single_full_state.yaml"))
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        sets = [a for s in TRUTH for a in ("--set", s)]
        subprocess.run([sys.executable, "-m", "invpend_ros.tools.harness", "--params-file",
                        params, "--time-mode", "lockstep", "--duration", "20", "--no-plot",
                        "--out", str(run), *sets], check=True, capture_output=True)
        ident = [_timed(["invpend_ros.tools.entry", "identify", str(run / "run.mcap"),
                         "--params-file", params]) for _ in range(repeats)]
        base = [_timed(["invpend_ros.tools.entry", "robustness", "--params-file", params])
                for _ in range(repeats)]
    wall = statistics.median(w for w, _ in ident)
    cpu = statistics.median(c for _, c in ident)
    base_wall = statistics.median(w for w, _ in base)
    return {"identify_wall_s": wall, "identify_cpu_s": cpu, "recording_s": 20.0,
            "wall_per_recorded_s": wall / 20.0, "robustness_wall_s": base_wall,
            "ratio_to_robustness": wall / base_wall, "goal_wall_s": 30.0,
            "meets_goal": wall <= 30.0, "load_average": os.getloadavg()[0]}


def main(argv: Sequence[str] | None = None) -> int:
    """Measure and print one markdown row (and write ``--json``)."""
    ap = argparse.ArgumentParser(prog="identify_time", description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    r = measure(a.repeats)
    if a.json:
        a.json.write_text(json.dumps(r, indent=1) + "\n")
    print("| identify 20 s single (lockstep, default set) | wall s | CPU s | × robustness | "
          "≤ 30 s | load |")
    print("|---|---|---|---|---|---|")
    print(f"| | {r['identify_wall_s']:.1f} | {r['identify_cpu_s']:.1f} | "
          f"{r['ratio_to_robustness']:.1f} | {'yes' if r['meets_goal'] else 'NO'} | "
          f"{r['load_average']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
