"""
Runs of the loop split across :class:`invpend_ros.tools.netns_parts.link.SplitLink`, and sweeps.

:func:`run_split` is one harness run with the plant (and the harness's recorder) in the plant
namespace and the estimator and the controller in the control namespace; :func:`row`,
:func:`grouped`, :func:`tolerated` and :func:`format_table` make the sweep's table.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

from invpend_ros.tools.netns_parts.link import CONTROL_ADDR, PLANT_ADDR, SplitLink, split_env


def run_split(params_file: Path, delay_ms: float, duration: float, out: Path,
              time_mode: str | None = None, sets: Sequence[str] = (),
              domain_id: int | None = None, backend: str = "auto",
              timeout: float | None = None, nice: int = 0, loss_percent: float = 0.0) -> dict:
    """One harness run with the plant in one namespace and estimator + controller in the other.

    ``nice`` < 0 runs the three nodes under ``nice -n <nice>`` so that other jobs on a shared
    machine delay them less (not ``chrt``: docs/benchmarks.md, SCHED_FIFO).
    Returns the harness summary plus ``link`` (delay, back end, addresses); a run that could
    not complete has ``completed`` False and ``error`` set.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with SplitLink(delay_ms, backend, loss_percent=loss_percent) as link:
        rt = f"nice -n {int(nice)}" if nice else ""
        control = " ".join(link.exec_prefix("control")) + (f" {rt}" if rt else "")
        cmd = [*link.exec_prefix("plant"), sys.executable, "-m", "invpend_ros.tools.harness",
               "--params-file", str(params_file), "--duration", f"{duration:g}",
               "--out", str(out), "--no-plot", "--json",
               "--launch-prefix", f"estimator={control}",
               "--launch-prefix", f"controller={control}"]
        if rt:
            cmd += ["--launch-prefix", f"plant={rt}"]
        if time_mode:
            cmd += ["--time-mode", time_mode]
        for item in sets:
            cmd += ["--set", item]
        wall = timeout if timeout is not None else 120.0 + 10.0 * duration
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=wall,
                               env=split_env(domain_id))
        except subprocess.TimeoutExpired:
            return {"completed": False, "error": f"harness did not finish within {wall:g} s",
                    "link": _link_info(link)}
        (out / "harness.stderr.log").write_text(p.stderr)
        try:
            summary = json.loads(p.stdout)
        except json.JSONDecodeError:
            err = [ln for ln in p.stderr.splitlines() if ln.strip()]
            summary = {"completed": False,
                       "error": err[-1] if err else f"harness exit {p.returncode}"}
        summary["link"] = _link_info(link)
        summary["link"]["nice"] = nice
        summary["harness_exit"] = p.returncode
        return summary


def _link_info(link: SplitLink) -> dict:
    return {"one_way_delay_ms": link.delay_ms, "loss_percent": link.loss_percent,
            "backend": link.backend,
            "plant": f"{link.plant_ns} {PLANT_ADDR}", "control": f"{link.control_ns} "
            f"{CONTROL_ADDR}"}


def verdict(summary: dict) -> str:
    """One word for a run: ``balanced``, ``fell``, ``unsettled`` or ``error``."""
    if not summary.get("completed"):
        return "error"
    if summary.get("fell"):
        return "fell"
    return "balanced" if summary.get("stabilised") else "unsettled"


def row(config: str, summary: dict) -> dict:
    """Return the sweep table's row for one run."""
    lat = summary.get("latency_ms") or {}
    return {"config": config, "delay_ms": summary["link"]["one_way_delay_ms"],
            "verdict": verdict(summary), "reason": summary.get("stabilised_reason")
            or summary.get("error"), "settling_time_s": summary.get("settling_time_s"),
            "peak_abs_theta_rad": summary.get("peak_abs_theta_rad"),
            "latency_p50_ms": lat.get("p50"), "latency_p99_ms": lat.get("p99"),
            "backend": summary["link"]["backend"]}


def tolerated(rows: Sequence[dict]) -> float | None:
    """Largest delay up to which every run (of one config) balanced; None if 0 ms failed."""
    best = None
    for d in sorted({r["delay_ms"] for r in rows}):
        if any(r["verdict"] != "balanced" for r in rows if r["delay_ms"] == d):
            break
        best = d
    return best


def grouped(rows: Sequence[dict]) -> list[dict]:
    """One row per (config, delay): runs balanced of runs, medians, the failures' verdicts."""
    import statistics
    out = []
    for key in dict.fromkeys((r["config"], r["delay_ms"]) for r in rows):
        rs = [r for r in rows if (r["config"], r["delay_ms"]) == key]

        def med(name: str) -> float | None:
            v = [r[name] for r in rs if r[name] is not None]
            return statistics.median(v) if v else None
        out.append({"config": key[0], "delay_ms": key[1], "runs": len(rs),
                    "balanced": sum(r["verdict"] == "balanced" for r in rs),
                    "failures": sorted(r["verdict"] for r in rs if r["verdict"] != "balanced"),
                    "settling_time_s": med("settling_time_s"),
                    "peak_abs_theta_rad": med("peak_abs_theta_rad"),
                    "latency_p50_ms": med("latency_p50_ms"),
                    "latency_p99_ms": med("latency_p99_ms")})
    return out


def format_table(rows: Sequence[dict]) -> str:
    """Markdown table of a sweep: per-run rows, or :func:`grouped` rows (medians)."""
    lines = ["| config | one-way delay ms | result | settling s | peak abs θ rad | "
             "latency p50 / p99 ms |", "|---|---|---|---|---|---|"]

    def f(v: Any, spec: str) -> str:
        return "—" if v is None else format(v, spec)
    for r in rows:
        result = r.get("verdict") or (f"{r['balanced']}/{r['runs']} balanced" + (
            f" ({', '.join(r['failures'])})" if r["failures"] else ""))
        lines.append(f"| {r['config']} | {r['delay_ms']:g} | {result} | "
                     f"{f(r['settling_time_s'], '.2f')} | {f(r['peak_abs_theta_rad'], '.3f')} | "
                     f"{f(r['latency_p50_ms'], '.1f')} / {f(r['latency_p99_ms'], '.1f')} |")
    return "\n".join(lines)
