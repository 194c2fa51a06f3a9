"""
Monte-Carlo campaign: how often the configured loop stabilises plants that are not its model.

``campaign --params-file F --vary NAME=SPEC … --samples N --seed S`` draws N true plants
(:mod:`invpend_ros.analysis.variation`), runs each against the nominal estimator and controller
with the batch simulation of the lockstep loop (:mod:`invpend_ros.analysis.monte_carlo`) for
``--duration`` s, and reports the share the harness would call *stabilised* with a 95 % Wilson
interval. The samples are split into tasks on Dask: a local cluster with one worker process per
core, or ``--scheduler tcp://host:8786``.  ``--nodes K`` replays the first K samples through the
real nodes in lockstep (the harness) and reports how many verdicts agree.

Exit status: 0 done, 2 bad input or no scheduler, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, NoReturn, Sequence

from invpend_ros import interface as ifc
from invpend_ros.analysis import monte_carlo, variation
from invpend_ros.assembly.designed_loop import build_belief
from invpend_ros.params.checks import ConfigError
from invpend_ros.params.files import config_file
from invpend_ros.params.schema import with_defaults
from invpend_ros.tools import harness
from invpend_ros.tools.campaign_parts.campaign_files import format_report, write_outputs

CONNECT_TIMEOUT_S = 5.0


class CampaignError(RuntimeError):
    """Bad input or an unreachable scheduler; the message is one line."""


@dataclass
class Plan:
    """Everything a campaign runs: per-node parameters, the belief and the cases."""

    params: dict[str, dict]
    belief: monte_carlo.Belief
    cases: list[dict[str, Any]]
    steps: int
    time_mode: str


def wilson_interval(k: int, n: int, z: float = 1.959964) -> list[float]:
    """95 % Wilson score interval of a binomial proportion k/n."""
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def make_plan(args: argparse.Namespace) -> Plan:
    """Validate the input and draw the cases (CampaignError with a one-line reason)."""
    if args.samples < 1:
        raise CampaignError(f"--samples: must be >= 1, got {args.samples}")
    if not args.duration > 0:
        raise CampaignError(f"--duration: must be positive, got {args.duration:g}")
    if args.nodes < 0 or (args.workers is not None and args.workers < 1):
        raise CampaignError("--nodes: must be >= 0" if args.nodes < 0 else
                            f"--workers: must be >= 1, got {args.workers}")
    try:
        varies = [variation.parse_vary(item) for item in args.vary]
        sc = harness.Scenario(params_file=args.params_file, time_mode=args.time_mode)
        if not Path(sc.params_file).is_file():
            raise CampaignError(f"--params-file {sc.params_file}: not found")
        params = sc.params()
        period = 1.0 / float(with_defaults("controller", params["controller"])["control_rate"])
        steps = int(round(args.duration / period))
        belief = build_belief(params["estimator"], params["controller"], steps,
                              with_defaults("plant", params["plant"])["actuation"])
        cases = variation.draw_cases(varies, params["plant"], args.samples, args.seed)
        for case in cases:   # a drawn value the plant would refuse (a..b below zero…)
            monte_carlo.truth_from_params(params["plant"], case)
    except (variation.VaryError, harness.HarnessError) as exc:
        raise CampaignError(str(exc)) from None
    except ConfigError as exc:
        raise CampaignError(f"configuration: {exc}") from None
    if args.nodes and belief.timing.time_mode != ifc.LOCKSTEP:
        raise CampaignError("--nodes: replay is deterministic in lockstep only; add "
                            "--time-mode lockstep")
    return Plan(params, belief, cases, steps, belief.timing.time_mode)


def connect(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """Connect to ``scheduler``, else to a new local cluster (one process per core)."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: no answer "
                                f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") \
                from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=50)
    return Client(cluster), cluster


def chunks(cases: Sequence[dict], workers: int, per_worker: int = 4,
           least: int = 500) -> list[list[dict]]:
    """Split the cases into tasks: up to ``per_worker`` per worker, of ``least`` cases or more.

    A batch step costs a numpy call per term whatever the batch size, so small tasks waste
    most of their time in call overhead; every worker still gets a task.
    """
    n = len(cases)
    size = max(1, min(max(least, math.ceil(n / max(1, workers * per_worker))),
                      math.ceil(n / max(1, workers))))
    return [list(cases[i:i + size]) for i in range(0, n, size)]


def _progress(done: int, total: int) -> None:
    width = 30
    fill = int(width * done / total)
    sys.stderr.write(f"\rcampaign [{'#' * fill}{'.' * (width - fill)}] {done}/{total} tasks")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def distribute(client: Any, plan: Plan, progress: bool) -> tuple[list[dict], float]:
    """Run the cases as Dask tasks; returns the verdicts in case order and the wall time."""
    from distributed import as_completed
    workers = max(1, len(client.scheduler_info()["workers"]))
    start = time.perf_counter()
    belief = client.scatter(plan.belief, broadcast=True)
    parts = chunks(plan.cases, workers)
    futures = [client.submit(monte_carlo.simulate_cases, belief, plan.params["plant"], part,
                             plan.steps, pure=False) for part in parts]
    order = {f.key: i for i, f in enumerate(futures)}
    results: list[list[dict]] = [[] for _ in parts]
    for done, fut in enumerate(as_completed(futures), 1):
        results[order[fut.key]] = fut.result()
        if progress:
            _progress(done, len(futures))
    return [v for part in results for v in part], time.perf_counter() - start


def replay(plan: Plan, args: argparse.Namespace, verdicts: Sequence[dict],
           log: Callable[[str], None], namespace: str = "") -> dict[str, Any]:
    """Run the first ``--nodes`` cases through the real nodes (lockstep harness).

    Each run's artefacts go to ``--out``/nodes/NNNN, else to a new temporary directory.
    """
    k = min(args.nodes, len(plan.cases))
    agree, runs = 0, []
    base = args.out / "nodes" if args.out else Path(tempfile.mkdtemp(prefix="campaign-nodes-"))
    for i in range(k):
        sets = [f"plant.{name}={json.dumps(value)}" for name, value in plan.cases[i].items()]
        sc = harness.Scenario(params_file=args.params_file, duration=args.duration,
                              time_mode=ifc.LOCKSTEP, sets=sets, plot=False, namespace=namespace,
                              out=base / f"{i:04d}", compose=args.compose)
        result = harness.run(sc, log=lambda _msg: None)
        if not result.completed:
            raise CampaignError(f"--nodes: replay {i} did not complete: {result.error}")
        same = bool(result.stabilised) == verdicts[i]["stabilised"]
        agree += same
        runs.append({"case": i, "nodes_stabilised": result.stabilised, "agree": same,
                     "out": str(result.out)})
        log(f"nodes replay {i + 1}/{k}: batch {verdicts[i]['stabilised']}, "
            f"nodes {result.stabilised}")
    return {"replayed": k, "agree": agree, "runs": runs}


def report(plan: Plan, verdicts: Sequence[dict], wall: float, scheduler: str,
           workers: int, nodes_check: dict) -> dict[str, Any]:
    """Build the ``--json`` document."""
    n = len(verdicts)
    ok = sum(v["stabilised"] for v in verdicts)
    return {
        "samples": n, "success_rate": ok / n, "ci95": wilson_interval(ok, n),
        "scheduler": scheduler, "workers": workers,
        "trajectories_per_s": n / wall if wall > 0 else None,
        "cases": [{"plant": c, **v} for c, v in zip(plan.cases, verdicts)],
        "nodes_check": {k: nodes_check[k] for k in ("replayed", "agree")},
    }


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (no usage block), exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"campaign: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """Return the ``campaign`` argument parser."""
    ap = _Parser(prog="campaign", description=__doc__.strip().split("\n\n")[0])
    ap.add_argument("--params-file", type=Path, default=None,
                    help="node parameters (default: the harness's default, single.yaml)")
    ap.add_argument("--vary", action="append", default=[], metavar="NAME=SPEC",
                    help="vary a plant parameter: P%% (±P %% per element around the nominal) "
                         "or a..b (uniform); NAME one of " + ", ".join(variation.NAMES))
    ap.add_argument("--samples", type=int, default=100, help="number of samples (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    ap.add_argument("--duration", type=float, default=15.0, help="simulated s (default 15)")
    ap.add_argument("--time-mode", choices=ifc.TIME_MODES,
                    help="default: the params file's time_mode")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing Dask scheduler, e.g. tcp://host:8786 (default: a local "
                         "cluster, one worker process per core)")
    ap.add_argument("--workers", type=int, help="local cluster size (default: the cores)")
    ap.add_argument("--nodes", type=int, default=0, metavar="K",
                    help="replay the first K samples through the real nodes (lockstep)")
    ap.add_argument("--compose", action="store_true",
                    help="with --nodes: the three nodes in one process (the harness's "
                         "--compose)")
    ap.add_argument("--json", action="store_true", help="print the JSON report")
    ap.add_argument("--out", type=Path, help="write campaign.json, cases.csv, success.png here")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``campaign`` CLI; returns the exit status (see the module docstring)."""
    args = build_parser().parse_args(argv)
    args.params_file = args.params_file or str(config_file("single"))
    client = cluster = None
    try:
        plan = make_plan(args)
        client, cluster = connect(args.scheduler, args.workers)
        workers = len(client.scheduler_info()["workers"])
        verdicts, wall = distribute(client, plan, sys.stderr.isatty() and not args.json)
        check = (replay(plan, args, verdicts, _log) if args.nodes
                 else {"replayed": 0, "agree": 0})
        doc = report(plan, verdicts, wall, args.scheduler or "local", workers, check)
    except CampaignError as exc:
        print(f"campaign: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("campaign: interrupted", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    if args.out:
        write_outputs(args.out, doc)
    print(json.dumps(doc, indent=2) if args.json else format_report(doc, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
