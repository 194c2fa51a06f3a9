"""The MPC's benchmark (issue 18): QP solve time per step against the LQR step, and the loop.

* **solve** — per model (single, double, triple), horizon and solver (OSQP, ProxQP): a closed
  loop on the nonlinear model (RK4, untimed) driven by :class:`~invpend_ros.laws.mpc.
  MpcController` through a push that makes the bounds bind for a while; every step times the
  MPC step (its QP solve and the LQR fallback beside it) and, on the same estimate, the
  saturated LQR/LQI step of :class:`~invpend_ros.laws.feedback.Controller` — the baseline of
  the same run.  p50/p99 µs, their ratios, iterations, fallbacks and the share of steps with
  an active bound.  Configs: ``single_mpc.yaml``, ``double_mpc.yaml`` and ``triple.yaml``
  with ``law: mpc`` and its 20 N, a ±0.5 m track.
* **realtime** — ``config/single_mpc.yaml`` through the harness at 100 Hz, realtime, three
  processes, ``law: lqr`` then ``law: mpc``: the plant's latency p99 and its ratio to the
  LQR run of the same bench run (goal ≤ 1.2).

No timing thresholds are checked here; :mod:`invpend_ros.bench.tables` prints the goals.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from invpend_ros import interface as ifc
from invpend_ros.analysis.stats import percentiles
from invpend_ros.assembly.designed_loop import build_controller, make_controller
from invpend_ros.bench.loops import harness_run, number, scenario
from invpend_ros.laws.feedback import Controller
from invpend_ros.params.files import config_file, loop_params
from invpend_ros.params.settings import model_from_params
from invpend_ros.physics.integrate import zoh_step

#: Model -> (config file, controller overrides, push N for 0.1 s at t = 1 s).
CASES = {"single": ("single_mpc.yaml", {}, 60.0),
         "double": ("double_mpc.yaml", {}, 20.0),
         "triple": ("triple.yaml", {"law": "mpc", "track_limit": 0.5}, 3.0)}


def solve_row(model: str, horizon: int, solver: str, steps: int) -> dict[str, Any]:
    """Time ``steps`` MPC steps and the LQR step on the same states (one closed loop)."""
    name, extra, push = CASES[model]
    p = loop_params(config_file(name), ifc.LOCKSTEP)
    c = build_controller({**p["controller"], **extra, "mpc_horizon": horizon,
                          "mpc_solver": solver})
    mpc, lqr = make_controller(c), Controller(c.design, c.settings.setpoint,
                                              c.settings.force_limit)
    plant = model_from_params(p["plant"])
    T = c.timing.period
    x = np.zeros(plant.n_x)
    t_mpc, t_lqr, active = np.empty(steps), np.empty(steps), 0
    clock = time.perf_counter_ns
    for k in range(steps):
        t0 = clock()
        u = mpc.step(x)
        t1 = clock()
        lqr.step(x)
        t_mpc[k], t_lqr[k] = t1 - t0, clock() - t1
        active += mpc.active > 0
        f = u + (push if 100 <= k % 400 < 110 else 0.0)
        x = zoh_step(plant.dynamics, x, f, T, 4)
        if not np.all(np.isfinite(x)) or abs(x[1]) > 1.0:
            x = np.zeros(plant.n_x)                       # fell: start again, still timed
            mpc.reset()
    m50, m99 = percentiles(t_mpc / 1e3, (50.0, 99.0))
    l50, l99 = percentiles(t_lqr / 1e3, (50.0, 99.0))
    return {"model": model, "horizon": horizon, "solver": solver, "steps": steps,
            "mpc_us": {"p50": m50, "p99": m99}, "lqr_us": {"p50": l50, "p99": l99},
            "p50_over_lqr": m50 / l50, "p99_over_lqr": m99 / l99,
            "iterations_mean": mpc.iterations / max(mpc.solves, 1),
            "fallbacks": mpc.fallbacks, "active_share": active / steps}


def run_solve(models: Sequence[str], horizons: Sequence[int], solvers: Sequence[str],
              steps: int, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """One :func:`solve_row` per model, horizon and solver."""
    rows = []
    for model in models:
        for horizon in horizons:
            for solver in solvers:
                log(f"bench: mpc solve {model} H {horizon} {solver}")
                rows.append(solve_row(model, horizon, solver, steps))
    return rows


def run_realtime(seconds: float, domain: int | None, tmp: Path,
                 log: Callable[[str], None]) -> list[dict[str, Any]]:
    """``single_mpc.yaml`` realtime at 100 Hz, law lqr then mpc; latency and MPC stats."""
    rows = []
    for law in ("lqr", "mpc"):
        log(f"bench: mpc realtime 100 Hz law {law} for {seconds:g} s")
        sc = scenario(config_file("single_mpc.yaml"), ifc.REALTIME, 100.0, seconds, domain,
                      tmp / f"mpc_realtime_{law}")
        sc.sets.append(f"controller.law={law}")
        r = harness_run(sc, log)
        diag = r["summary"].get("last_diagnostics", {})
        plant, ctl = diag.get("plant", {}), diag.get("controller", {})
        rows.append({"law": law, "duration_s": seconds, "error": r["error"],
                     "latency_us": {"p50": number(plant.get(ifc.LATENCY_RUN_P50_US)),
                                    "p99": number(plant.get(ifc.LATENCY_RUN_P99_US))},
                     "solve_us": {"p50": number(ctl.get(ifc.MPC_SOLVE_P50_US)),
                                  "p99": number(ctl.get(ifc.MPC_SOLVE_P99_US))},
                     "fallbacks": number(ctl.get(ifc.MPC_FALLBACKS)),
                     "solves": number(ctl.get(ifc.MPC_SOLVES)),
                     "stayed_up": bool(r["summary"].get("steps"))
                     and not r["summary"].get("fell", True)})
    lqr = rows[0]["latency_us"]["p99"]
    for row in rows:
        p99 = row["latency_us"]["p99"]
        row["p99_over_lqr"] = p99 / lqr if p99 and lqr else None
    return rows


def goals(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 18's goals a bench run can judge (solve p99 at H 30, realtime latency ratio)."""
    out = []
    for row in result.get("solve", []):
        limit = {"single": 1000.0, "triple": 2000.0}.get(row["model"])
        if row["horizon"] == 30 and limit and row["solver"] == "osqp":
            p99 = row["mpc_us"]["p99"]
            out.append({"goal": f"mpc {row['model']} H 30 (osqp): solve p99 ≤ {limit:g} µs",
                        "value": p99, "met": p99 is not None and p99 <= limit})
    rt = result.get("realtime", [])
    if len(rt) == 2:
        ratio = rt[1]["p99_over_lqr"]
        out.append({"goal": "realtime 100 Hz law mpc: latency p99 ≤ 1.2 × law lqr",
                    "value": ratio, "met": ratio is not None and ratio <= 1.2})
    return out


def table(result: dict[str, Any]) -> str:
    """Markdown tables of the section."""
    f = (lambda v, s=".0f": "n/a" if v is None else format(v, s))
    lines = ["| model | H | solver | MPC step p50 / p99 µs | LQR step p50 / p99 µs "
             "| ratio p50 / p99 | iterations | fallbacks | active share |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result.get("solve", []):
        m, b = r["mpc_us"], r["lqr_us"]
        lines.append(f"| {r['model']} | {r['horizon']} | {r['solver']} | {f(m['p50'])} / "
                     f"{f(m['p99'])} | {f(b['p50'], '.1f')} / {f(b['p99'], '.1f')} | "
                     f"{f(r['p50_over_lqr'])} / {f(r['p99_over_lqr'])} | "
                     f"{f(r['iterations_mean'], '.1f')} | {r['fallbacks']} | "
                     f"{f(r['active_share'], '.2f')} |")
    if result.get("realtime"):
        lines += ["", "| realtime 100 Hz law | latency p50 / p99 µs | p99 / law lqr "
                  "| solve p50 / p99 µs | fallbacks / solves | stayed up |",
                  "|---|---|---|---|---|---|"]
        for r in result["realtime"]:
            lat, sol = r["latency_us"], r["solve_us"]
            lines.append(f"| {r['law']} | {f(lat['p50'])} / {f(lat['p99'])} | "
                         f"{f(r['p99_over_lqr'], '.2f')} | {f(sol['p50'])} / {f(sol['p99'])} "
                         f"| {f(r['fallbacks'])} / {f(r['solves'])} | {r['stayed_up']} |")
    return "\n".join(lines)
