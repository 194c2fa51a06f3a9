"""
Run one simulation: start the nodes, record, stop them, write and print the results.

The ``plant``, ``estimator`` and ``controller`` nodes run as separate OS processes — the
executables ``ros2 run invpend_ros <exe>`` starts when the package is installed, else
``python -m invpend_ros.nodes.start <exe>`` — each with ``--ros-args --params-file <yaml>`` and a
generated override file; with ``--compose`` the three nodes run in one process instead, the
``loop`` executable (:mod:`invpend_ros.nodes.loop`), with the same arguments.  An in-process
recorder node
(:mod:`invpend_ros.tools.harness_parts.recorder`) records the loop topics; the run's artefacts go
to ``--out`` (default ``runs/<timestamp>/``): ``run.csv``, ``run.mcap``, ``run.png``,
``summary.json`` and ``logs/<node>.{stdout,stderr}``.  One record holds one run of the plant:
at the first message of a new run (a plant restarted, or cleaned up and configured again:
:func:`invpend_ros.plant.runs.new_run`) the recorder keeps nothing more and the session ends
there, as if the duration were covered; ``summary.json``'s ``record_ended`` says why (null
otherwise).

Exit status: 0 when the run completed (stabilised or not), 1 with ``--require-stable`` when it
did not stabilise, 2 when it could not complete (a node exited early, no data, a stall), 130
when interrupted.

The work is done by :mod:`.scenario` (what to run, parameters), :mod:`.processes` (the node
processes), :mod:`.session` (recording a run), :mod:`.analysis` (table and metrics) and
:mod:`.report` (files and the printed summary); this module is the command line.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Sequence

import yaml

from invpend_ros import interface as ifc
from invpend_ros.tools.harness_parts.processes import stdout_to_stderr
from invpend_ros.tools.harness_parts.run_files import format_report
from invpend_ros.tools.harness_parts.scenario import (HarnessError, Scenario, default_params_file,
                                                      parse_launch_prefix)
from invpend_ros.tools.harness_parts.session import run


def _floats(text: str) -> list[float]:
    value = yaml.safe_load(text) if text.strip().startswith("[") else \
        [v for v in re.split(r"[,\s]+", text.strip()) if v]
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    """Return the ``harness`` argument parser."""
    ap = argparse.ArgumentParser(
        prog="harness", description=__doc__.strip().split("\n\n")[0],
        epilog="example: harness --duration 5 --time-mode lockstep --set controller.R=[0.1]")
    ap.add_argument("--params-file", type=Path, default=None,
                    help="node parameters (default: config/single_full_state.yaml of the "
                         "source checkout, else the installed share/invpend_ros/config/ one)")
    ap.add_argument("--duration", type=float, default=10.0,
                    help="simulated seconds to record (lockstep: by the true_state stamps; "
                         "realtime: wall time); default 10")
    ap.add_argument("--time-mode", choices=ifc.TIME_MODES,
                    help="default: the params file's time_mode")
    ap.add_argument("--seed", type=int, help="plant noise seed (plant.seed)")
    ap.add_argument("--initial-state", type=_floats, metavar="X,TH1,..,XD,TH1D,..",
                    help="plant.initial_state, e.g. 0,0.1,0,0")
    ap.add_argument("--set", dest="sets", action="append", default=[],
                    metavar="NODE.PARAM=VALUE",
                    help="override a parameter (YAML value; NODE plant, estimator, controller "
                         "or all), e.g. --set controller.Q=[1.0,10.0,10.0,100.0]; repeatable")
    ap.add_argument("--namespace", default="", help="run the nodes in this namespace")
    ap.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for the run")
    ap.add_argument("--launch-prefix", action="append", default=[], metavar="NODE=COMMAND",
                    help="run NODE (or all) under COMMAND, e.g. estimator='ip netns exec b' "
                         "(see invpend_ros.tools.netns); repeatable")
    ap.add_argument("--compose", action="store_true",
                    help="run plant, estimator and controller in one process (the loop "
                         "executable: three nodes on one executor) instead of three")
    ap.add_argument("--out", type=Path, help="output directory (default runs/<timestamp>/)")
    ap.add_argument("--timeout", type=float,
                    help="wall-clock limit in s (default 50 + 10 × duration)")
    ap.add_argument("--require-stable", action="store_true",
                    help="exit 1 when the run completed but did not stabilise")
    ap.add_argument("--no-plot", dest="plot", action="store_false", help="skip run.png")
    ap.add_argument("--json", action="store_true", help="print summary.json instead")
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="show the nodes' stdout (stderr always goes to logs/)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``harness`` CLI; returns the exit status (see the module docstring)."""
    args = build_parser().parse_args(argv)
    sc = Scenario(params_file=args.params_file or default_params_file(),
                  duration=args.duration, time_mode=args.time_mode, seed=args.seed,
                  initial_state=args.initial_state, sets=args.sets, namespace=args.namespace,
                  domain_id=args.domain_id, out=args.out, timeout=args.timeout,
                  verbose=args.verbose, plot=args.plot, compose=args.compose)
    try:
        sc.launch_prefix = parse_launch_prefix(args.launch_prefix)
        with stdout_to_stderr():
            result = run(sc, log=lambda msg: print(msg, file=sys.stderr, flush=True))
    except HarnessError as exc:
        print(f"harness: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.summary, indent=2))
    else:
        print(format_report(result.summary, result.out))
    if result.interrupted:
        return 130
    if not result.completed:
        print(f"harness: run failed: {result.error}", file=sys.stderr)
        return 2
    if args.require_stable and not result.stabilised:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
