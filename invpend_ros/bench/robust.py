"""Robustness benchmark: ``robustness`` run time and campaign throughput, 1 vs 2 workers.

The section ``robustness`` of :mod:`invpend_ros.bench.run`:

* ``robustness`` run time per shipped config: the whole command (``python -m
  invpend_ros.tools.robustness --json``, a new interpreter each time, imports included) and the
  analysis alone (:func:`~invpend_ros.tools.robustness.configured_loop` +
  :func:`~invpend_ros.analysis.margins.analyse` in a child process with one BLAS thread, as the
  nodes run it: what the controller pays per (re)design); medians of ``repeats`` runs, with the CPU
  time.
* campaign throughput (:func:`invpend_ros.bench.campaign_rate.measure`) with 1 and 2 local Dask
  workers, ``repeats`` times: median samples/s per cluster size and the ratio 2 : 1.

Medians and ratios only: on the shared machine a threshold would measure the neighbours.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ("single", "single_full_state", "double", "triple")


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _env() -> dict[str, str]:
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                MKL_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(
                    p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))


def cli_time(config: str, repeats: int) -> dict[str, float]:
    """Median wall and CPU seconds of the ``robustness`` command on ``config/<config>.yaml``."""
    cmd = [sys.executable, "-m", "invpend_ros.tools.robustness", "--params-file",
           str(ROOT / "config" / f"{config}.yaml"), "--json"]
    env = _env()
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = _child_cpu(), time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=ROOT, timeout=120)
        walls.append(time.perf_counter() - t0)
        cpus.append(_child_cpu() - c0)
    return {"wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus)}


def analysis_time(config: str, repeats: int) -> dict[str, float]:
    """Median wall and CPU seconds of building and analysing the loop, in a child process."""
    out = subprocess.run([sys.executable, "-m", "invpend_ros.bench.robust", config,
                          str(repeats)], check=True, capture_output=True, text=True,
                         env=_env(), cwd=ROOT, timeout=300).stdout
    return json.loads(out.splitlines()[-1])


def _analysis_here(config: str, repeats: int) -> dict[str, float]:
    from invpend_ros.analysis.margins import analyse
    from invpend_ros.assembly.designed_loop import configured_loop
    from invpend_ros.params.files import loop_params

    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        p = loop_params(ROOT / "config" / f"{config}.yaml")
        analyse(configured_loop(p["controller"], p["estimator"], p["plant"]).loop)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus)}


def campaign_throughput(samples: int, duration: float, repeats: int,
                        workers: Sequence[int] = (1, 2)) -> dict[str, Any]:
    """Median samples/s per cluster size over ``repeats`` runs, and the ratio to 1 worker."""
    from invpend_ros.bench import campaign_rate as campaign

    runs = [campaign.measure(samples, duration, workers) for _ in range(repeats)]
    rows = []
    for i, n in enumerate(workers):
        rates = [r["rows"][i]["samples_per_s"] for r in runs]
        rows.append({"workers": n, "samples_per_s": statistics.median(rates),
                     "runs": rates,
                     "compute_s": statistics.median(r["rows"][i]["compute_s"] for r in runs)})
    for r in rows:
        r["ratio_to_1"] = r["samples_per_s"] / rows[0]["samples_per_s"]
        r["efficiency"] = r["ratio_to_1"] / (r["workers"] / rows[0]["workers"])
    return {"samples": samples, "duration_s": duration, "repeats": repeats, "rows": rows}


def measure(repeats: int = 5, samples: int = 1000, duration: float = 15.0,
            campaign_repeats: int = 3, configs: Sequence[str] = CONFIGS) -> dict[str, Any]:
    """Measure the whole section: run time per config and the campaign throughput."""
    rows = [{"config": c, "cli": cli_time(c, repeats), "analysis": analysis_time(c, repeats)}
            for c in configs]
    return {"repeats": repeats, "robustness": rows,
            "campaign": campaign_throughput(samples, duration, campaign_repeats)}


def markdown(result: dict[str, Any]) -> str:
    """Format the section as two markdown tables."""
    lines = [f"`robustness` run time, median of {result['repeats']}:", "",
             "| config | command wall s | command CPU s | analysis wall ms | analysis CPU ms |",
             "|---|---|---|---|---|"]
    for r in result["robustness"]:
        c, a = r["cli"], r["analysis"]
        lines.append(f"| {r['config']} | {c['wall_s']:.2f} | {c['cpu_s']:.2f} | "
                     f"{1e3 * a['wall_s']:.0f} | {1e3 * a['cpu_s']:.0f} |")
    camp = result["campaign"]
    lines += ["", f"campaign throughput ({camp['samples']} samples × {camp['duration_s']:g} s, "
              f"median of {camp['repeats']}):", "",
              "| workers | samples/s | compute s | ratio to 1 worker | efficiency |",
              "|---|---|---|---|---|"]
    for r in camp["rows"]:
        lines.append(f"| {r['workers']} | {r['samples_per_s']:.1f} | {r['compute_s']:.2f} | "
                     f"{r['ratio_to_1']:.2f} | {r['efficiency']:.0%} |")
    return "\n".join(lines)


if __name__ == "__main__":     # the child of analysis_time: CONFIG REPEATS → one JSON line
    print(json.dumps(_analysis_here(sys.argv[1], int(sys.argv[2]))))
