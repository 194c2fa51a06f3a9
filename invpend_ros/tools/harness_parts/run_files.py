"""
What a run leaves: its files and the summary the ``harness`` CLI prints.

Files: ``run.csv`` (:mod:`.table`), ``run.png`` (:mod:`.plot`), ``run.mcap`` (:mod:`.mcap_io`)
and ``summary.json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from invpend_ros.tools.harness_parts.mcap_io import write_mcap
from invpend_ros.tools.harness_parts.scenario import Scenario
from invpend_ros.tools.harness_parts.table import write_csv
from invpend_ros.plant.truth import describe

if TYPE_CHECKING:
    from invpend_ros.tools.harness_parts.session import Recording


def write_files(out: Path, table: Mapping[str, Any], summary: dict, rec: Recording,
                sc: Scenario, mode: str) -> None:
    """Write the table, plot, MCAP and ``summary.json`` (which lists them under ``files``)."""
    files = {}
    if len(table["t"]):
        files["csv"] = str(write_csv(out / "run.csv", table))
        if sc.plot:
            from invpend_ros.tools.plot import plot_table
            title = (f"{Path(sc.params_file).name}, {mode}, "
                     f"{'stabilised' if summary['stabilised'] else 'not stabilised'}")
            files["png"] = str(plot_table(table, out / "run.png", summary["force_limit"], title))
    if any(rec.samples.values()):
        files["mcap"] = str(write_mcap(out / "run.mcap", rec.samples, rec.topics,
                                       {"time_mode": mode, "params_file": str(sc.params_file)}))
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")


def _fmt(v: Any, spec: str = ".4g", unit: str = "") -> str:
    return "n/a" if v is None else f"{v:{spec}}{unit}"


def format_report(s: Mapping[str, Any], out: Path) -> str:
    """Human-readable summary of a run (what the CLI prints)."""
    lat = s.get("latency_ms", {})
    rms = ", ".join(f"{k} {_fmt(v, '.3g')}" for k, v in s.get("rms_estimation_error", {}).items())
    codes = ", ".join(f"{n} {c}" + (f" (after {s['stop_signals'].get(n)})"
                                    if s["stop_signals"].get(n) not in (None, "SIGINT") else "")
                      for n, c in s.get("exit_codes", {}).items())
    settle = s.get("settling_time_s")
    if not s["steps"]:
        return "\n".join([f"run: {out}  ({s['time_mode']}, no step recorded)",
                          f"exit codes: {codes}"])
    lines = [
        f"run: {out}  ({s['time_mode']}, {s['sim_duration_s']:.3f} s simulated, "
        f"{s['steps']} steps, {s['missing_steps']} missing)",
        f"stabilised: {'yes' if s['stabilised'] else 'NO'} — {s['stabilised_reason']}",
        "settling time: " + (f"{settle:.3f} s" if settle is not None else "not settled")
        + f" (last step with some |θi| > {s['thresholds']['settle_angle']:g} rad)",
        f"peak |θ|: {_fmt(s['peak_abs_theta_rad'], '.4g', ' rad')}   peak |force|: "
        f"{_fmt(s['peak_abs_force_N'], '.4g', ' N')}"
        + (f" (limit {s['force_limit']:g} N)" if s.get("force_limit") else ""),
        f"RMS estimation error: {rms}",
        *([f"time to upright: {_fmt(s['time_to_upright_s'], '.3f', ' s')} (first step with "
           f"every wrapped |θi| < {s['thresholds']['final_angle']:g} rad)"]
          if "time_to_upright_s" in s else []),
        f"latency p50 / p99: {_fmt(lat.get('p50'), '.3g')} / {_fmt(lat.get('p99'), '.3g')} ms "
        f"[{lat.get('source', '')}]",
        f"real-time factor: {_fmt(s['real_time_factor'], '.3g')} (sim s / wall s)",
        *([f"truth differs from the belief: {describe(s['truth_differs'])}"]
          if s.get("truth_differs") else []),
        *([f"WARNING: {s['delay_warning']}"] if s.get("delay_warning") else []),
        f"exit codes: {codes}",
    ]
    return "\n".join(lines)
