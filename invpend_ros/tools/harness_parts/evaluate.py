"""
Analysis of a recording: the per-step table, the run metrics and what the nodes reported.

The nodes' ``<node>: loop`` diagnostics statuses are read here (the plant's latency and
failure, every node's last report); the metrics are :mod:`invpend_ros.analysis.run_metrics`'s.
No rclpy.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from invpend_ros import interface as ifc
from invpend_ros.params.files import node_fqn
from invpend_ros.assembly.design_margins import delay_warning
from invpend_ros.params.schema import default, with_defaults
from invpend_ros.plant.truth import differing
from invpend_ros.analysis import run_metrics as metrics
from invpend_ros.tools.harness_parts.recorder import Sample
from invpend_ros.tools.harness_parts.scenario import NODES, Scenario
from invpend_ros.tools.harness_parts.table import build_table, state_block, table_state_names

if TYPE_CHECKING:
    from invpend_ros.tools.harness_parts.session import Recording


def plant_status(diag: Sequence[Sample], ns: str) -> list[dict[str, str]]:
    """Key/values of the plant's ``plant: loop`` statuses (of this run's namespace)."""
    return node_status(diag, ns, "plant")


def node_status(diag: Sequence[Sample], ns: str, node: str) -> list[dict[str, str]]:
    """Key/values of a node's ``<node>: loop`` statuses (of this run's namespace)."""
    want = node_fqn(node, ns)
    out = []
    for s in sorted(diag, key=lambda s: s.recv_ns):
        for st in s.msg.status:
            if st.name == ifc.status_name(node) and st.hardware_id in (want, ""):
                out.append({kv.key: kv.value for kv in st.values})
    return out


def plant_latency(diag: Sequence[Sample], ns: str) -> tuple[float | None, float | None]:
    """p50/p99 in ms from the plant's last ``plant: loop`` status that reports both."""
    for values in reversed(plant_status(diag, ns)):
        got = [to_ms(k, values[k]) if k in values else None
               for k in (ifc.LATENCY_P50_US, ifc.LATENCY_P99_US)]
        if all(g is not None for g in got):
            return got[0], got[1]
    return None, None


def to_ms(key: str, value: str) -> float | None:
    """Convert a diagnostics duration to ms: ``…ms`` keys are in ms, ``…_s`` in s, others µs."""
    try:
        v = float(value)
    except ValueError:
        return None
    if not math.isfinite(v):
        return None
    k = key.lower()
    scale = 1.0 if k.endswith("ms") else 1e3 if k.endswith("_s") else 1e-3  # contract: µs
    return v * scale


def plant_failure(diag: Sequence[Sample], ns: str) -> str:
    """Return the plant's last reported ``failure`` (fell, track limit, …) or ``""``."""
    for values in plant_status(diag, ns)[-1:]:
        v = values.get(ifc.FAILURE, "").strip()
        return "" if v.lower() in ("", "none") else v
    return ""


def trim(table: dict, duration: float) -> dict:
    """Keep the steps with ``t <= duration`` (the nodes run on a little while being stopped)."""
    keep = table["t"] <= duration + 1e-9
    return {k: v[keep] for k, v in table.items()}


def missing_steps(t: Any, period: float) -> int:
    """Count the steps of ``period`` between the first and last ``t`` that have no row."""
    if len(t) < 2:
        return 0
    return max(0, int(round((t[-1] - t[0]) / period)) + 1 - len(t))


def analyse(rec: Recording, sc: Scenario, mode: str, params: Mapping[str, dict]) -> tuple[
        dict, dict]:
    """Per-step table and summary dict of a recording (:mod:`invpend_ros.analysis.run_metrics`)."""
    ctrl, plant = params["controller"], params["plant"]
    setpoint = float(ctrl.get("setpoint") or default("setpoint"))
    table = trim(build_table(rec.samples, setpoint=setpoint), sc.duration)
    fall = float(plant.get("fall_angle") or default("fall_angle"))
    swingup = ctrl.get("mode") == "swingup"
    thresholds = metrics.Thresholds(fall_angle=math.inf if swingup else
                                    fall if fall > 0 else math.pi / 2)
    names = table_state_names(table)
    force = np.where(np.isnan(table["force"]), table["applied_force"], table["force"])
    true = state_block(table, "true")
    if swingup:  # from hanging: angles count modulo 2π, and no angle is a fall
        true = metrics.wrap_states(true)
    out = metrics.summarize(
        table["t"], true, state_block(table, "est"),
        force, table["setpoint"], table["latency_ms"], table["wall_t"], names,
        thresholds, plant_failure=plant_failure(rec.samples[ifc.DIAGNOSTICS], sc.namespace))
    if swingup:
        out["time_to_upright_s"] = metrics.time_to_upright(table["t"], true,
                                                           thresholds.final_angle)
    p50, p99 = plant_latency(rec.samples[ifc.DIAGNOSTICS], sc.namespace)
    if p50 is not None:
        out["latency_ms"] = {"p50": p50, "p99": p99,
                             "source": "plant diagnostics (force receipt − stamp, last report)"}
    else:
        out["latency_ms"]["source"] = ("recorder (force arrival at the recorder − measurement "
                                       "publish time, DDS source timestamp)")
    rate = float(plant.get("control_rate") or default("control_rate"))
    force_limit = float(ctrl.get("force_limit") or plant.get("force_limit")
                        or default("force_limit"))
    out.update({
        "completed": rec.failure is None,
        "error": rec.failure,
        "time_mode": mode,
        "duration_requested_s": sc.duration,
        "missing_steps": missing_steps(table["t"], 1.0 / rate),
        "first_step_t_s": float(table["t"][0]) if len(table["t"]) else None,
        "steps_without_estimate": int(np.isnan(table["est_" + names[0]]).sum()) if names else 0,
        "steps_without_force": int(np.isnan(table["force"]).sum()),
        "wall_s": rec.wall_s,
        "cpu_percent": rec.cpu,
        "last_diagnostics": {n: (node_status(rec.samples[ifc.DIAGNOSTICS], sc.namespace, n)
                                 or [{}])[-1] for n in NODES},
        "setpoint": setpoint,
        "force_limit": force_limit or None,
        "truth_differs": differing(plant, ctrl),
        "params_file": str(sc.params_file),
        "overrides": sc.overrides(),
        "executables": "installed" if rec.installed else "python -m",
        "composed": sc.compose,
        "exit_codes": {n: e["code"] for n, e in rec.exits.items()},
        "stop_signals": {n: e["stop_signal"] for n, e in rec.exits.items()},
        "messages": {k: len(v) for k, v in rec.samples.items()},
    })
    out["delay_warning"] = delay_warning_of(out, mode, params)
    return table, out


def delay_warning_of(summary: Mapping[str, Any], mode: str,
                     params: Mapping[str, dict]) -> str | None:
    """Return the warning when the delay the design does not know exceeds its margin, or None.

    That delay is the measured latency p99 in realtime ``on_arrival`` (less one period for
    ``next_tick``, which the design knows; none in lockstep, where a force acts at its
    sample's time) plus the plant's ``actuation_delay`` beyond the controller's
    (:func:`invpend_ros.assembly.design_margins.delay_warning`, the rule the controller warns by).
    """
    margin = to_ms(ifc.DELAY_MARGIN_S, summary["last_diagnostics"]["controller"].get(
        ifc.DELAY_MARGIN_S, "nan"))
    if margin is None:      # not analysed yet, or infinite
        return None
    plant = with_defaults("plant", params["plant"])
    ctrl = with_defaults("controller", params["controller"])
    latency = 0.0
    p99 = summary.get("latency_ms", {}).get("p99")
    if mode == ifc.REALTIME and p99 is not None:
        latency = 1e-3 * p99 - (1.0 / plant["control_rate"]
                                if plant["actuation"] == "next_tick" else 0.0)
    unknown = max(0.0, plant["actuation_delay"] - ctrl["actuation_delay"])
    return delay_warning(1e-3 * margin, max(0.0, latency), unknown)
