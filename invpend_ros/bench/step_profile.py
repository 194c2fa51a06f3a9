"""Where one lockstep step's time goes: harness runs with the instrumented executor.

Each row is one lockstep run of ``config/single.yaml`` at 100 Hz through the harness, three
processes or composed, with ``INVPEND_EXECUTOR_PROFILE`` set for every process (the nodes and
the harness's recorder: :mod:`invpend_ros.nodes.ros.executor_profile`), in two variants:
``before``, ``INVPEND_SERVICE_PERIOD=0`` (every wait a full one: the executor's behaviour
before issue 17) and ``after`` (the hot wait, a full one every ``SERVICE_PERIOD``).  The
profiles are turned into µs **per step** per process and phase (wait, fill, take, callback
without its publishes, publish, fallback, executor overhead), and µs per call per topic.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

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
    """One process's profile as µs per step per phase, and µs per call per topic.

    Steps: the fewest takes of any loop topic the process reads (each reads its topics once a
    step; the composed process's two ``force`` readers count twice).
    """
    takes = {_base(t): v["count"] for t, v in profile["take"].items()
             if _base(t) in _STEP_TOPICS}
    steps = min(takes.values()) if takes else 0
    per = (lambda ns: ns / 1e3 / steps) if steps else (lambda ns: None)
    phases = {k: per(sum(v["ns"] for v in profile[k].values())) for k in PHASES}
    phases["overhead"] = per(profile["overhead_ns"])
    calls = {k: {_base(t) if t.startswith("/") else t:
                 {"calls_per_step": v["count"] / steps if steps else None,
                  "us_per_call": v["ns"] / 1e3 / max(v["count"], 1)}
                 for t, v in profile[k].items()} for k in ("take", "callback", "publish")}
    return {"process": _process(profile["nodes"]), "steps": steps,
            "window_us_per_step": per(profile["window_ns"]), "us_per_step": phases,
            "per_call": calls}


def run(steps: int, modes: Sequence[str], variants: Sequence[str], domain: int | None,
        tmp: Path, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """One profiled lockstep run per mode and variant (interleaved); see the module docstring."""
    rows = []
    for mode in modes:
        for variant in variants:
            out = tmp / f"profile_{mode}_{variant}"
            prof = out / "profile"
            log(f"bench: profile lockstep single 100 Hz, {mode}, {variant}")
            with environment({**VARIANTS[variant], "INVPEND_EXECUTOR_PROFILE": str(prof)}):
                r = harness_run(scenario(config_file("single.yaml"), ifc.LOCKSTEP, 100.0,
                                         steps / 100.0, domain, out / "run", processes=mode),
                                log)
            procs = [summarise(json.loads(p.read_text()))
                     for p in sorted(prof.glob("profile-*.json"))]
            rows.append({"processes": mode, "variant": variant, "error": r["error"],
                         "real_time_factor": number(r["summary"].get("real_time_factor")),
                         "profiles": procs})
    return rows


def _f(v: Any, spec: str = ".0f") -> str:
    return "n/a" if v is None else format(v, spec)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Tables of :func:`run`: µs per step per process and phase; per call of the composed."""
    out = ["| processes | variant | RTF | process | window µs/step | wait | fill | take "
           "| callback | publish | fallback | overhead |", "|" + "---|" * 12]
    for r in rows:
        for p in r["profiles"]:
            u = p["us_per_step"]
            out.append(f"| {r['processes']} | {r['variant']} | "
                       f"{_f(r['real_time_factor'], '.2f')} | {p['process']} | "
                       f"{_f(p['window_us_per_step'])} | "
                       + " | ".join(_f(u[k]) for k in (*PHASES, "overhead")) + " |")
    for r in rows:
        loop = [p for p in r["profiles"] if p["process"] == "loop"]
        if not loop:
            continue
        out += ["", f"Composed, {r['variant']}: µs per call (calls per step)", "",
                "| entity | take | callback (without publishes) | publish |", "|---|---|---|---|"]
        calls = loop[0]["per_call"]
        for key in sorted(set(calls["take"]) | set(calls["callback"]) | set(calls["publish"])):
            cells = []
            for kind in ("take", "callback", "publish"):
                c = calls[kind].get(key)
                cells.append("" if c is None else
                             f"{c['us_per_call']:.0f} ({_f(c['calls_per_step'], '.2f')})")
            out.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(out)
