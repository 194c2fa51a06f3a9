"""Where one lockstep step's time goes: harness runs with the instrumented executor.

Each row is one lockstep run of ``config/single.yaml`` at 100 Hz through the harness, three
processes or composed, with ``INVPEND_EXECUTOR_PROFILE`` set for every process (the nodes and
the harness's recorder: :mod:`invpend_ros.nodes.ros.executor_profile`), in two variants:
``before``, ``INVPEND_SERVICE_PERIOD=0`` (every wait a full one: the executor's wait policy
before issue 17; its other refinements stay) and ``after`` (the hot wait, a full one every
``SERVICE_PERIOD``).  With ``rounds`` > 1 the runs are interleaved round by round and each
number is the median over the rounds.  The profiles are turned into µs **per step** per
process and phase (wait, fill, take, callback without its publishes, publish, fallback,
executor overhead), and µs per call per topic.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from invpend_ros import interface as ifc
from invpend_ros.bench.loops import harness_run, number, scenario
from invpend_ros.params.files import config_file

#: The variants: extra environment of every process of the run.
VARIANTS = {"before": {"INVPEND_SERVICE_PERIOD": "0"}, "after": {}}
PHASES = ("wait", "fill", "take", "callback", "publish", "fallback")
_STEP_TOPICS = (ifc.MEASUREMENT, ifc.STATE_ESTIMATE, ifc.FORCE, ifc.TRUE_STATE)


@contextlib.contextmanager
def environment(extra: Mapping[str, str]) -> Iterator[None]:
    """Set ``extra`` in ``os.environ`` (inherited by the harness's processes), then restore."""
    saved = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _base(topic: str) -> str:
    return topic.rsplit("/", 1)[-1]


def _process(nodes: Sequence[str]) -> str:
    names = [n.rsplit("/", 1)[-1] for n in nodes]
    if len(names) > 1:
        return "loop"
    return "recorder" if names and names[0].startswith("harness") else (names or ["?"])[0]


def summarise(profile: dict[str, Any]) -> dict[str, Any]:
    """One process's profile as µs per step per phase (wall and CPU), and µs per call.

    Steps: the fewest takes of any loop topic the process reads (each reads its topics once a
    step; the composed process's two ``force`` readers count twice).
    """
    takes = {_base(t): v["count"] for t, v in profile["take"].items()
             if _base(t) in _STEP_TOPICS}
    steps = min(takes.values()) if takes else 0

    def per(ns: float) -> float | None:
        return ns / 1e3 / steps if steps else None

    out: dict[str, Any] = {"process": _process(profile["nodes"]), "steps": steps,
                           "window_us_per_step": per(profile["window_ns"]),
                           "window_cpu_us_per_step": per(profile["window_cpu_ns"])}
    for label, field in (("us_per_step", "ns"), ("cpu_us_per_step", "cpu_ns")):
        phases = {k: per(sum(v[field] for v in profile[k].values())) for k in PHASES}
        phases["overhead"] = per(profile["overhead_ns" if field == "ns" else "overhead_cpu_ns"])
        out[label] = phases
    out["per_call"] = {k: {_base(t) if t.startswith("/") else t:
                           {"calls_per_step": v["count"] / steps if steps else None,
                            "us_per_call": v["ns"] / 1e3 / max(v["count"], 1),
                            "cpu_us_per_call": v["cpu_ns"] / 1e3 / max(v["count"], 1)}
                           for t, v in profile[k].items()}
                       for k in ("take", "callback", "publish")}
    return out


def median_of(values: Sequence[Any]) -> Any:
    """Median of numbers, recursively of dicts with the same keys (missing ones skipped)."""
    values = [v for v in values if v is not None]
    if not values:
        return None
    if isinstance(values[0], dict):
        keys = {k for v in values for k in v}
        return {k: median_of([v.get(k) for v in values]) for k in sorted(keys)}
    if isinstance(values[0], (int, float)) and not isinstance(values[0], bool):
        return float(np.median(values))
    return values[0]


def run(steps: int, modes: Sequence[str], variants: Sequence[str], domain: int | None,
        tmp: Path, log: Callable[[str], None], rounds: int = 1) -> list[dict[str, Any]]:
    """Profiled lockstep runs, ``rounds`` of every mode and variant, interleaved.

    A row per mode and variant: the medians over the rounds (per process, phase and entity),
    and each round's own numbers under ``rounds``.
    """
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for k in range(rounds):
        for mode in modes:
            for variant in variants:
                out = tmp / f"profile_{mode}_{variant}_{k}"
                prof = out / "profile"
                log(f"bench: profile lockstep single 100 Hz, {mode}, {variant} "
                    f"({k + 1}/{rounds})")
                with environment({**VARIANTS[variant], "INVPEND_EXECUTOR_PROFILE": str(prof)}):
                    r = harness_run(scenario(config_file("single.yaml"), ifc.LOCKSTEP, 100.0,
                                             steps / 100.0, domain, out / "run",
                                             processes=mode), log)
                procs = [summarise(json.loads(p.read_text()))
                         for p in sorted(prof.glob("profile-*.json"))]
                runs.setdefault((mode, variant), []).append(
                    {"error": r["error"],
                     "real_time_factor": number(r["summary"].get("real_time_factor")),
                     "profiles": {p["process"]: p for p in procs}})
    rows = []
    for (mode, variant), done in runs.items():
        names = sorted({n for d in done for n in d["profiles"]})
        rows.append({"processes": mode, "variant": variant,
                     "error": next((d["error"] for d in done if d["error"]), None),
                     "real_time_factor": median_of([d["real_time_factor"] for d in done]),
                     "profiles": [median_of([d["profiles"].get(n) for d in done])
                                  for n in names],
                     "rounds": done})
    return rows


def count_cost(calls: int = 20000) -> dict[str, float]:
    """µs per ``get_subscription_count()`` (the check before an optional publish), median of 5.

    On a lockstep-QoS lifecycle publisher with no reader, in this process; next to it the
    publish it saves (a JointState, no reader).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.lifecycle import LifecycleNode
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from invpend_ros.nodes.ros.qos import loop_qos

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = LifecycleNode("bench_count_cost", context=ctx)
        pub = node.create_lifecycle_publisher(JointState, "bench_count_cost",
                                              loop_qos(ifc.LOCKSTEP))
        pub.on_activate(None)
        msg = JointState(name=["cart", "pole1"], position=[0.0, 0.1], velocity=[0.0, 0.0])

        def median(f: Callable[[], Any]) -> float:
            runs = []
            for _ in range(5):
                t0 = time.perf_counter_ns()
                for _ in range(calls):
                    f()
                runs.append((time.perf_counter_ns() - t0) / calls / 1e3)
            return sorted(runs)[2]
        out = {"get_subscription_count_us": median(pub.get_subscription_count),
               "publish_without_reader_us": median(lambda: pub.publish(msg))}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return out


def _f(v: Any, spec: str = ".0f") -> str:
    return "n/a" if v is None else format(v, spec)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Tables of :func:`run`: per step per process and phase; per call in the composed one.

    Each cell is ``CPU / wall`` µs: the spinning thread's CPU time, then the wall time (which
    on a shared machine also holds the time the thread was preempted).
    """
    out = ["µs per step, CPU / wall (the spinning thread); RTF and every cell the median over "
           f"{len(rows[0].get('rounds', [None])) if rows else 0} round(s)", "",
           "| processes | variant | RTF | process | window | wait | fill | take "
           "| callback | publish | fallback | overhead |", "|" + "---|" * 12]
    for r in rows:
        for p in r["profiles"]:
            u, c = p["us_per_step"], p["cpu_us_per_step"]
            out.append(f"| {r['processes']} | {r['variant']} | "
                       f"{_f(r['real_time_factor'], '.2f')} | {p['process']} | "
                       f"{_f(p['window_cpu_us_per_step'])} / {_f(p['window_us_per_step'])} | "
                       + " | ".join(f"{_f(c[k])} / {_f(u[k])}" for k in (*PHASES, "overhead"))
                       + " |")
    for r in rows:
        loop = [p for p in r["profiles"] if p["process"] == "loop"]
        if not loop:
            continue
        out += ["", f"Composed, {r['variant']}: µs per call, CPU / wall (calls per step)", "",
                "| entity | take | callback (without publishes) | publish |", "|---|---|---|---|"]
        calls = loop[0]["per_call"]
        for key in sorted(set(calls["take"]) | set(calls["callback"]) | set(calls["publish"])):
            cells = []
            for kind in ("take", "callback", "publish"):
                c = calls[kind].get(key)
                cells.append("" if c is None else
                             f"{c['cpu_us_per_call']:.0f} / {c['us_per_call']:.0f} "
                             f"({_f(c['calls_per_step'], '.2f')})")
            out.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(out)
