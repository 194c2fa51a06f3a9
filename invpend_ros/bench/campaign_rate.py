"""Campaign benchmark: batch-simulation throughput on Dask, 1 → 2 local workers (issue 10).

Usage::

    python -m invpend_ros.bench.campaign_rate [--samples 1000] [--duration 15] [--json FILE]

For each local cluster size it times the campaign's own :func:`~invpend_ros.tools.campaign.
distribute` (scatter, tasks, gather) after a warm-up that imports the simulation on every
worker, and separately the cluster start.  ``end_to_end_s`` adds planning and the cluster
start: what ``campaign`` takes from the command line.  Efficiency of n workers =
rate(n) / (n · rate(1)) in wall time; on a shared machine also the CPU efficiency, the
workers' CPU seconds with 1 worker / with n (1.0: the split costs nothing).  :func:`measure`
is the section ``bench.run`` can call.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from invpend_ros.tools import campaign

ROOT = Path(__file__).resolve().parents[2]


def _warm() -> bool:
    import invpend_ros.analysis.monte_carlo  # noqa: F401  (the import the first task would pay)
    return True


def measure(samples: int = 1000, duration: float = 15.0, workers: Sequence[int] = (1, 2),
            params_file: Path | None = None) -> dict[str, Any]:
    """Samples/s of single-pendulum LQG campaigns (``link_masses=20%``) per cluster size."""
    args = campaign.build_parser().parse_args(
        ["--params-file", str(params_file or ROOT / "config" / "single.yaml"),
         "--time-mode", "lockstep", "--vary", "link_masses=20%", "--samples", str(samples),
         "--duration", str(duration), "--seed", "1"])
    t0 = time.perf_counter()
    plan = campaign.make_plan(args)
    plan_s = time.perf_counter() - t0
    rows = []
    for n in workers:
        t0 = time.perf_counter()
        client, cluster = campaign.connect(None, n)
        try:
            client.wait_for_workers(n)
            client.run(_warm)
            start_s = time.perf_counter() - t0
            cpu0 = client.run(time.process_time)
            verdicts, wall = campaign.distribute(client, plan, progress=False)
            cpu1 = client.run(time.process_time)
        finally:
            client.close()
            cluster.close()
        rows.append({"workers": n, "cluster_start_s": start_s, "compute_s": wall,
                     "samples_per_s": samples / wall, "end_to_end_s": plan_s + start_s + wall,
                     "worker_cpu_s": sum(cpu1[w] - cpu0[w] for w in cpu1),
                     "success_rate": sum(v["stabilised"] for v in verdicts) / samples})
    base = rows[0]["samples_per_s"] / rows[0]["workers"]
    for r in rows:
        r["efficiency"] = r["samples_per_s"] / (r["workers"] * base)
        r["cpu_efficiency"] = rows[0]["worker_cpu_s"] / r["worker_cpu_s"]
    return {"samples": samples, "duration_s": duration, "steps": plan.steps,
            "plan_s": plan_s, "rows": rows}


def markdown(result: dict[str, Any]) -> str:
    """Format the result as a markdown table."""
    lines = [f"campaign: {result['samples']} samples × {result['duration_s']:g} s "
             f"({result['steps']} steps), planning {result['plan_s']:.2f} s", "",
             "| workers | cluster start s | compute s | samples/s | efficiency | worker CPU s "
             "| CPU efficiency | end to end s |", "|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['workers']} | {r['cluster_start_s']:.2f} | {r['compute_s']:.2f} | "
                     f"{r['samples_per_s']:.1f} | {r['efficiency']:.0%} | "
                     f"{r['worker_cpu_s']:.2f} | {r['cpu_efficiency']:.0%} | "
                     f"{r['end_to_end_s']:.2f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the table (and write JSON with ``--json``)."""
    ap = argparse.ArgumentParser(prog="bench-campaign", description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    try:
        result = measure(args.samples, args.duration, args.workers)
    except campaign.CampaignError as exc:
        print(f"bench-campaign: {exc}", file=sys.stderr)
        return 2
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
