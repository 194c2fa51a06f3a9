r"""
The loop split across two network namespaces joined by a delayed link: two hosts on one machine.

The plant (and the harness's recorder) run in one namespace, the estimator and the controller
in the other (:mod:`.netns_link`, :mod:`.netns_relay`, :mod:`.netns_sweep`; set-up and results
in docs/deployment.md).

CLI::

    python -m invpend_ros.tools.netns check
    python -m invpend_ros.tools.netns run --params-file config/single.yaml --delay-ms 5 \
        --duration 15 [--time-mode lockstep] [--set NODE.PARAM=VALUE ...]
    python -m invpend_ros.tools.netns sweep --configs single,double --delays 0,2,5,10,20,40

Needs root (network namespaces) and iproute2 (``ip``; ``tc`` for netem).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

from invpend_ros import interface as ifc
from invpend_ros.params.files import config_file
from invpend_ros.tools.netns_parts.link import NetnsError, netem_available, unavailable
from invpend_ros.tools.netns_parts.relay import relay
from invpend_ros.tools.netns_parts.sweep import (format_table, grouped, row, run_split, tolerated,
                                                 verdict)


def main(argv: Sequence[str] | None = None) -> int:
    """``netns`` CLI: check, run, sweep (and the internal relay)."""
    ap = argparse.ArgumentParser(prog="netns", description=__doc__.strip().split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("check", help="say whether namespaces and netem work here")
    r = sub.add_parser("relay", help="(internal) the relay of the wire namespace")
    r.add_argument("a")
    r.add_argument("b")
    r.add_argument("--delay-ms", type=float, default=0.0)
    r.add_argument("--loss-percent", type=float, default=0.0)
    for name in ("run", "sweep"):
        s = sub.add_parser(name)
        s.add_argument("--duration", type=float, default=15.0)
        s.add_argument("--time-mode", choices=ifc.TIME_MODES)
        s.add_argument("--set", dest="sets", action="append", default=[])
        s.add_argument("--domain-id", type=int)
        s.add_argument("--backend", choices=("auto", "netem", "relay"), default="auto")
        s.add_argument("--loss-percent", type=float, default=0.0,
                       help="drop this share of the frames, each direction")
        s.add_argument("--nice", type=int, default=0,
                       help="run the nodes under nice -n N (e.g. -10); 0: as this process")
        s.add_argument("--out", type=Path, default=Path("runs") / time.strftime(
            "netns-%Y%m%d-%H%M%S"))
        if name == "run":
            s.add_argument("--params-file", type=Path, default=config_file("single"))
            s.add_argument("--delay-ms", type=float, default=0.0)
        else:
            s.add_argument("--configs", default="single,double")
            s.add_argument("--delays", default="0,2,5,10,20,40")
            s.add_argument("--repeat", type=int, default=1, help="runs per point")
            s.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args(argv)
    if args.cmd == "relay":
        relay(args.a, args.b, args.delay_ms / 1e3, args.loss_percent / 100.0)
        return 0
    if args.cmd == "check":
        reason = unavailable()
        ok, why = netem_available() if reason is None else (False, reason)
        print(f"namespaces: {'ok' if reason is None else reason}")
        print(f"netem: {'ok' if ok else why}{'' if ok else ' -> the relay back end is used'}")
        return 0 if reason is None else 1
    try:
        if args.cmd == "run":
            s = run_split(args.params_file, args.delay_ms, args.duration, args.out,
                          args.time_mode, args.sets, args.domain_id, args.backend,
                          nice=args.nice, loss_percent=args.loss_percent)
            print(json.dumps(s, indent=2))
            return 0 if verdict(s) == "balanced" else 1
        rows = []
        for k in range(args.repeat):
            for config in args.configs.split(","):
                for d in (float(v) for v in args.delays.split(",")):
                    s = run_split(config_file(config), d, args.duration,
                                  args.out / f"{config}-{d:g}ms-{k}", args.time_mode,
                                  args.sets, args.domain_id, args.backend,
                                  nice=args.nice, loss_percent=args.loss_percent)
                    rows.append(row(config, s))
                    print(format_table(rows[-1:]).splitlines()[-1], file=sys.stderr,
                          flush=True)
        rows.sort(key=lambda r: (args.configs.split(",").index(r["config"]), r["delay_ms"]))
        print(format_table(grouped(rows) if args.repeat > 1 else rows))
        for config in args.configs.split(","):
            print(f"{config}: tolerates up to "
                  f"{tolerated([r for r in rows if r['config'] == config])} ms one-way")
        if args.json:
            args.json.write_text(json.dumps(rows, indent=2) + "\n")
    except NetnsError as exc:
        print(f"netns: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
