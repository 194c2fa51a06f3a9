r"""Identify the cart-pendulum's physical parameters from a recording (prediction-error method).

::

    ros2 run invpend_ros identify RECORDING --params-file BELIEF.yaml [--params-file …] \
        [--estimate NAME,NAME…] [--json] [--write FILE] [--out DIR]

RECORDING is the harness's ``run.mcap`` or a rosbag2 directory of MCAP files holding the
contract's ``measurement`` and ``force`` (and ``applied_disturbance`` when pushes were made);
the params files give the belief (what the controller and the estimator are configured with).
Prints the estimates with standard errors and 95 % intervals, what the data cannot identify and
the whiteness test; ``--json`` one JSON object instead; ``--write FILE`` the identified belief
as a params-file layer; ``--out DIR`` ``identify.json`` and ``fit.png``.  Method and accuracy:
docs/identification.md.  A bad input is one line and exit code 2.  No rclpy.
"""

from __future__ import annotations

import os

from invpend_ros.blas import single_thread_blas

single_thread_blas(os.environ)    # before numpy loads: the matrices are small

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Mapping, Sequence  # noqa: E402

from invpend_ros.identification import layer, report  # noqa: E402
from invpend_ros.identification.procedure import check_names, identify  # noqa: E402
from invpend_ros.params import files  # noqa: E402
from invpend_ros.params.checks import ConfigError  # noqa: E402
from invpend_ros.params.schema import default  # noqa: E402
from invpend_ros.params.settings import model_from_params, timing_from_params  # noqa: E402
from invpend_ros.tools.identify_parts.bag import load, RecordingError  # noqa: E402


def _num(v: Any) -> str:
    return "fixed" if v is None else f"{v:.4g}"


def table(result: Mapping[str, Any]) -> str:
    """Return the human-readable result.

    Parameters
    ----------
    result : Mapping[str, Any]
        The result of :func:`~invpend_ros.identification.procedure.identify`.

    Returns
    -------
    str
        Estimates, standard errors and intervals, then what is unidentifiable and whiteness.
    """
    lines = [f"{'parameter':<20} {'estimate':>12} {'std error':>10}   95 % interval"]
    for name, v in result["estimates"].items():
        sds, cis = result["std_errors"][name], result["ci95"][name]
        items = zip(v, sds, cis) if isinstance(v, list) else [(v, sds, cis)]
        for i, (x, sd, ci) in enumerate(items):
            label = f"{name}[{i}]" if isinstance(v, list) else name
            span = "" if ci is None else f"[{ci[0]:.5g}, {ci[1]:.5g}]"
            lines.append(f"{label:<20} {x:>12.6g} {_num(sd):>10}   {span}")
    lines.append(f"rank {result['rank']} of {result['parameters']}, condition "
                 f"{result['condition']:.3g}")
    lines += [f"unidentifiable: {u['message']}" for u in result["unidentifiable"]]
    w = result["whiteness"]
    lines.append("innovations white: " + ("yes" if w["white"] else "NO (model structure?)")
                 + " (Ljung–Box p: " + ", ".join(f"{c} {d['p_value']:.3g}"
                                                 for c, d in w["channels"].items()) + ")")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n\n")[0])
    p.add_argument("recording", help="run.mcap of the harness, or a rosbag2 (MCAP) directory")
    p.add_argument("--params-file", action="append", required=True,
                   help="the belief's params file(s), in --params-file order")
    p.add_argument("--estimate", help="comma-separated parameter names (default: what the "
                                      "data can identify)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--write", help="write the identified belief as a params-file layer")
    p.add_argument("--out", help="directory for identify.json and fit.png")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the tool; return the exit code (2 for a bad input)."""
    a = parse_args(argv)
    try:
        docs = [files.load(f) for f in a.params_file]
        ctl = files.node_params(docs, "controller")
        est = files.node_params(docs, "estimator")
        names = None if not a.estimate else [n.strip() for n in a.estimate.split(",") if n]
        if names is not None:
            check_names(names)
        model = model_from_params(ctl)
        channels = tuple(est.get("measured") or ctl.get("measured") or default("measured"))
        rec = load(a.recording, channels, model.n_links, timing_from_params(ctl).period)
        started = time.perf_counter()
        found = identify(rec, ctl, est, names)
    except (files.ParamFileError, ConfigError, RecordingError, ValueError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    result = {**found.result, "seconds": time.perf_counter() - started,
              "recording": str(a.recording)}
    if a.write:
        Path(a.write).write_text(layer.layer_text(result["estimates"], a.recording))
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "identify.json").write_text(json.dumps(result, indent=1))
        report.write(found, out / "fit.png")
    print(json.dumps(result, indent=1) if a.json else table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
