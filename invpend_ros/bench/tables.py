"""The benchmark's derived numbers (ratios to the floor, the goals) and markdown tables."""

from __future__ import annotations

from typing import Any

from invpend_ros.bench.loops import number

#: The processes whose CPU a row shows: the three nodes or the composed one, and the harness.
CPU_COLUMNS = {"three": ("plant", "estimator", "controller", "harness"),
               "composed": ("loop", "harness")}


def _cpu(row: dict[str, Any]) -> str:
    c = row["cpu_percent"]
    return " / ".join(_f(c.get(k)) for k in CPU_COLUMNS[row.get("processes", "three")])


def derive(result: dict[str, Any]) -> None:
    """Ratios against the floor measured in the same run, and the issue's goals."""
    floor = result.get("floor", {})
    for row in result.get("realtime", []) + result.get("realtime_fifo", []):
        hop = floor.get(f"{row['control_rate_hz']:g}", {}).get("one_hop_us", {})
        p99, hop99 = row["latency_us"]["p99"], number(hop.get("p99"))
        row["floor_hop_p99_us"] = hop99
        row["latency_p99_over_3_hops"] = (p99 / (3 * hop99)) if p99 and hop99 else None
    closed = floor.get("closed_loop", {})
    hop50 = number(closed.get("one_hop_us", {}).get("p50"))
    for row in result.get("lockstep", []):
        row["floor_closed_loop_hop_p50_us"] = hop50
        step = row["wall_us_per_step"]
        row["step_over_3_hops"] = (step / (3 * hop50)) if step and hop50 else None
    _composed_over_three(result)
    goals = []
    for key, label in (("realtime", ""), ("realtime_fifo", " (SCHED_FIFO)")):
        rt = {row["control_rate_hz"]: row for row in result.get(key, [])}
        if 500.0 in rt:
            r = rt[500.0]
            ratio = r.get("latency_p99_over_3_hops")
            goals.append({"goal": f"500 Hz realtime{label}: latency p99 ≤ 2 × (3 × bare-hop p99)",
                          "value": ratio, "met": ratio is not None and ratio <= 2.0})
            share = r["no_fresh_force_share"]
            goals.append({"goal": f"500 Hz realtime{label}: < 0.5 % periods without a fresh "
                                  "force", "value": share,
                          "met": share is not None and share < 0.005})
        if 1000.0 in rt:
            r = rt[1000.0]
            goals.append({"goal": f"1000 Hz realtime{label} sustained with the pendulum up",
                          "value": r["no_fresh_force_share"],
                          "met": not r["error"] and r["stayed_up"]})
    goals += _issue17_goals(result)
    if "mpc" in result:
        from invpend_ros.bench import mpc_solve
        goals += mpc_solve.goals(result["mpc"])
    for row in result.get("lockstep", []):
        if row["control_rate_hz"] == 100.0:
            goals.append({"goal": f"lockstep {row['model']} 100 Hz ({_mode(row)}) ≥ 5× real "
                                  "time", "value": row["real_time_factor"],
                          "met": (row["real_time_factor"] or 0.0) >= 5.0})
    result["goals"] = goals


def _mode(row: dict[str, Any]) -> str:
    return "composed" if row.get("processes") == "composed" else "three processes"


def _composed_over_three(result: dict[str, Any]) -> None:
    """Composed rows get their ratio to the three-process row of the same run."""
    three = {(r.get("model"), r["control_rate_hz"]): r for r in result.get("lockstep", [])
             if r.get("processes", "three") == "three"}
    for row in result.get("lockstep", []):
        base = three.get((row.get("model"), row["control_rate_hz"]))
        if row.get("processes") == "composed" and base is not None:
            a, b = row["real_time_factor"], base["real_time_factor"]
            row["rtf_over_three_processes"] = a / b if a and b else None
    for key in ("realtime", "realtime_fifo"):
        three = {r["control_rate_hz"]: r for r in result.get(key, [])
                 if r.get("processes", "three") == "three"}
        for row in result.get(key, []):
            base = three.get(row["control_rate_hz"])
            if row.get("processes") == "composed" and base is not None:
                a, b = row["latency_us"]["p99"], base["latency_us"]["p99"]
                row["p99_over_three_processes"] = a / b if a and b else None


def _issue17_goals(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 17's goals that one bench run can judge (lockstep single, realtime 100 Hz)."""
    goals = []
    for row in result.get("lockstep", []):
        if row.get("model") == "single" and row["control_rate_hz"] == 100.0:
            ratio = row.get("step_over_3_hops")
            goals.append({"goal": f"lockstep single 100 Hz ({_mode(row)}): step ≤ 1.5 × three "
                                  "closed-loop floor hops", "value": ratio,
                          "met": ratio is not None and ratio <= 1.5})
    for row in result.get("realtime", []):
        if row["control_rate_hz"] == 100.0:
            ratio = row.get("latency_p99_over_3_hops")
            goals.append({"goal": f"realtime 100 Hz ({_mode(row)}): latency p99 ≤ 1.5 × three "
                                  "bare hops", "value": ratio,
                          "met": ratio is not None and ratio <= 1.5})
            goals.append({"goal": f"realtime 100 Hz ({_mode(row)}): config/single.yaml stays up "
                                  f"for {row['duration_s']:g} s",
                          "value": row["latency_us"]["p99"],
                          "met": not row["error"] and row["stayed_up"]})
    return goals


def _f(v: Any, spec: str = ".0f") -> str:
    return "n/a" if v is None else format(v, spec)


def tables(result: dict[str, Any]) -> str:
    """Markdown tables of a :func:`run` result."""
    m = result["machine"]
    la0 = " ".join(f"{v:.2f}" for v in m["loadavg_start"])
    la1 = " ".join(f"{v:.2f}" for v in m.get("loadavg_end", []))
    out = [f"Machine: {m['nproc']} cores, {m['cpu_model']}; load average {la0} at the start, "
           f"{la1} at the end; Python {m['python']}, rclpy {m['rclpy']}, commit {m['commit']}, "
           f"{m['date']}; bench wall time {result['wall_s']:.0f} s.", ""]
    floor = result.get("floor")
    if floor is not None:
        out += ["### Floor: bare rclpy ping-pong, one hop (RTT / 2)", "",
                "| rate Hz | one-hop p50 / p99 / max µs | replies / sent |", "|---|---|---|"]
        for key, r in floor.items():
            if key in ("closed_loop", "error"):
                continue
            h = r["one_hop_us"]
            out.append(f"| {key} | {_f(h['p50'])} / {_f(h['p99'])} / {_f(h['max'])} | "
                       f"{r['received']} / {r['sent']} |")
        c = floor.get("closed_loop")
        if c:
            h = c["one_hop_us"]
            out.append(f"| closed loop, reliable depth 100 | {_f(h['p50'])} / {_f(h['p99'])} / "
                       f"{_f(h['max'])} | {_f(c['round_trips_per_s'])} round trips/s |")
        if "error" in floor:
            out.append(f"\nfloor failed: {floor['error']}")
        out.append("")
    for key, title in (("realtime", "default scheduling"),
                       ("realtime_fifo", "nodes under SCHED_FIFO")):
        rt = result.get(key)
        if rt is None:
            continue
        out += [f"### Realtime loop, {title} (config/single.yaml; control_rate, physics_rate "
                "overridden)", "",
                "| processes | control / physics Hz | latency p50 / p99 / max µs "
                "| p99 / (3 × hop p99) | no fresh force | skipped periods / estimator re-inits "
                "| CPU % (plant / est / ctl, or loop) / harness | up |",
                "|---|---|---|---|---|---|---|---|"]
        for r in rt:
            la = r["latency_us"]
            share = r["no_fresh_force_share"]
            share = None if share is None else 100 * share
            up = "yes" if r["stayed_up"] else "NO"
            if r["error"]:
                up += f" ({r['error']})"
            out.append(
                f"| {r.get('processes', 'three')} | {r['control_rate_hz']:g} / "
                f"{r['physics_rate_hz']:g} | {_f(la['p50'])} / "
                f"{_f(la['p99'])} / {_f(la['max'])} | "
                f"{_f(r.get('latency_p99_over_3_hops'), '.2f')} | {_f(share, '.2f')} % | "
                f"{_f(r.get('skipped_periods'))} / {_f(r.get('estimator_reinit'))} | "
                f"{_cpu(r)} | {up} |")
        out.append("")
    ls = result.get("lockstep")
    if ls is not None:
        out += ["### Lockstep", "",
                "| model | rate Hz | processes | real-time factor | composed / three "
                "| steps/s | wall µs/step | step / (3 × closed-loop hop p50) "
                "| CPU % (plant / est / ctl, or loop) / harness |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in ls:
            err = f" ({r['error']})" if r["error"] else ""
            out.append(f"| {r['model']} | {r['control_rate_hz']:g} | "
                       f"{r.get('processes', 'three')} | "
                       f"{_f(r['real_time_factor'], '.2f')}{err} | "
                       f"{_f(r.get('rtf_over_three_processes'), '.2f')} | "
                       f"{_f(r['steps_per_s'])} | "
                       f"{_f(r['wall_us_per_step'])} | {_f(r.get('step_over_3_hops'), '.2f')} | "
                       f"{_cpu(r)} |")
        out.append("")
    if result.get("profile"):
        from invpend_ros.bench import step_profile
        out += ["### Where a lockstep step goes (single, 100 Hz; µs per step)", "",
                step_profile.markdown(result["profile"]), ""]
        check = result.get("publish_check", {})
        out += [f"`get_subscription_count()`: {_f(check.get('get_subscription_count_us'), '.2f')}"
                f" µs per call; the publish it saves (JointState, no reader): "
                f"{_f(check.get('publish_without_reader_us'), '.2f')} µs.", ""]
    if result.get("params"):
        from invpend_ros.bench import param_latency
        out += ["### Parameter set latency (controller, lockstep loop running)", "",
                param_latency.markdown(result["params"]), ""]
    if "core" in result:
        from invpend_ros.bench import core
        out += ["### Core", "", core.table(result["core"]), ""]
    if "robustness" in result:
        from invpend_ros.bench import robust
        out += ["### Robustness and campaigns", "", robust.markdown(result["robustness"]), ""]
    if result.get("mpc"):
        from invpend_ros.bench import mpc_solve
        out += ["### Law mpc: solve time per step against the LQR step", "",
                mpc_solve.table(result["mpc"]), ""]
    if result.get("soak"):
        from invpend_ros.bench import soak
        out += ["### Soak (issue 19)", "", soak.markdown(result["soak"]), ""]
    if result.get("goals"):
        out += ["### Goals", ""]
        for g in result["goals"]:
            v = g["value"]
            out.append(f"- {'met' if g['met'] else 'MISSED'}: {g['goal']} "
                       f"(value {_f(v, '.3g')})")
    return "\n".join(out)
