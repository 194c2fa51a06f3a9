"""Core benchmark: µs per estimator+controller step, and batch DPIC state-steps per second.

Per-step times are medians and 99th percentiles of individually timed steps, next to a
baseline measured in the same run: filterpy's ``KalmanFilter.predict``/``update`` called
directly (the "naive" way) driving the same controller, so the ratio is our wrapper's cost.
Batch throughput is RK4 state-steps per second of the nonlinear DPIC as the batch grows
(median of repeats).  No rclpy here.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any, Callable

import numpy as np
from filterpy.kalman import KalmanFilter

from invpend_ros.params.settings import controller_from_params, estimator_from_params
from invpend_ros.design.lqr import design_controller
from invpend_ros.estimation.filters import KalmanEstimator
from invpend_ros.laws.feedback import Controller
from invpend_ros.physics.integrate import rk4_step
from invpend_ros.physics.model import default_double, default_model
from invpend_ros.analysis.stats import percentiles

PERIOD = 0.01
MEASURED = {1: ["cart_position"], 2: ["cart_position", "pole1_angle", "pole2_angle"],
            3: ["cart_position", "pole1_angle", "pole2_angle", "pole3_angle"]}


def step_percentiles(samples_ns: np.ndarray) -> dict[str, float | None]:
    """Median and 99th percentile of per-step times, in µs."""
    p50, p99 = percentiles(samples_ns / 1e3, (50.0, 99.0))
    return {"p50_us": p50, "p99_us": p99}


def time_steps(step: Callable[[int], Any], steps: int,
               untimed: Callable[[int], Any] = lambda k: None) -> np.ndarray:
    """Time ``steps`` calls of ``step(k)`` one by one (ns), after a warm-up.

    ``untimed(k)`` runs after each step outside the timed region (the simulated plant).
    """
    for k in range(200):
        step(k)
        untimed(k)
    out = np.empty(steps)
    clock = time.perf_counter_ns
    for k in range(steps):
        t0 = clock()
        step(k)
        out[k] = clock() - t0
        untimed(k)
    return out


def loop_step_times(n_links: int, baseline: bool, steps: int) -> np.ndarray:
    """Per-step ns of KF predict+update plus the LQI control law for one model.

    ``baseline``: a filterpy ``KalmanFilter`` set up by hand from the estimator's matrices,
    its ``predict``/``update`` called directly with column vectors instead of going through
    :class:`KalmanEstimator`.
    """
    model = default_model(n_links)
    channels = MEASURED[n_links]
    settings = estimator_from_params(model, {"measured": channels})
    est = KalmanEstimator(model, settings, PERIOD)
    ctl = Controller(design_controller(model, controller_from_params(
        model, {"integral": "lqi"}), PERIOD))
    noise = np.random.default_rng(0).normal(scale=1e-3, size=(steps + 200, len(channels)))
    C = settings.C
    state = {"u": 0.0, "x": np.full(model.n_x, 0.01)}

    est.step(C @ state["x"], 0.0)
    kf = KalmanFilter(dim_x=model.n_x, dim_z=len(channels), dim_u=1)
    kf.F, kf.B, kf.H, kf.Q, kf.R = est.Ad, est.Bd.reshape(-1, 1), est.C, est.Qd, est.Vn
    kf.x, kf.P = est.x.reshape(-1, 1).copy(), est.P.copy()

    def step(k: int) -> None:
        state["u"] = ctl.step(est.step(C @ state["x"] + noise[k], state["u"]))

    def step_baseline(k: int) -> None:
        kf.predict(u=np.array([[state["u"]]]))
        kf.update((C @ state["x"] + noise[k]).reshape(-1, 1))
        state["u"] = ctl.step(kf.x[:, 0])

    def plant(k: int) -> None:   # linear ZOH plant closing the loop, not timed
        state["x"] = est.Ad @ state["x"] + est.Bd * state["u"]
    return time_steps(step_baseline if baseline else step, steps, plant)


def batch_throughput(sizes: list[int], repeats: int = 5,
                     work: int = 20000) -> list[dict[str, float]]:
    """DPIC RK4 state-steps/s per batch size (median of ``repeats`` of ~``work`` state-steps)."""
    model = default_double()
    rows = []
    for size in sizes:
        x = np.random.default_rng(1).normal(scale=0.05, size=(size, model.n_x))
        u = np.zeros(size)
        inner = max(1, work // size)
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            y = x
            for _ in range(inner):
                y = rk4_step(model.dynamics, y, u, 1e-3)
            rates.append(size * inner / (time.perf_counter() - t0))
        rows.append({"batch": size, "state_steps_per_s": float(np.median(rates))})
    return rows


def run(steps: int = 5000, sizes: list[int] | None = None, links: tuple = (1, 2, 3),
        repeats: int = 5, work: int = 20000) -> dict[str, Any]:
    """All core measurements as a JSON-ready dict."""
    result: dict[str, Any] = {"step": [], "batch": []}
    for n in links:
        fast = step_percentiles(loop_step_times(n, False, steps))
        base = step_percentiles(loop_step_times(n, True, steps))
        result["step"].append({"links": n, "ours": fast, "filterpy_baseline": base,
                               "overhead_p50": fast["p50_us"] / base["p50_us"]})
    result["batch"] = batch_throughput(sizes or [1, 10, 100, 1000, 10000, 100000], repeats,
                                       work)
    return result


def table(result: dict[str, Any]) -> str:
    """Markdown tables of a :func:`run` result."""
    lines = ["| links | estimator+controller p50 / p99 µs "
             "| bare filterpy + controller p50 / p99 µs | ratio (p50) |",
             "|---|---|---|---|"]
    for r in result["step"]:
        o, b = r["ours"], r["filterpy_baseline"]
        lines.append(f"| {r['links']} | {o['p50_us']:.1f} / {o['p99_us']:.1f} | "
                     f"{b['p50_us']:.1f} / {b['p99_us']:.1f} | {r['overhead_p50']:.2f} |")
    lines += ["", "| DPIC batch size | RK4 state-steps/s |", "|---|---|"]
    lines += [f"| {r['batch']} | {r['state_steps_per_s']:.3g} |" for r in result["batch"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m invpend_ros.bench.core [--steps N] [--json FILE]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--json", help="also write the result to this file")
    args = parser.parse_args(argv)
    result = run(args.steps)
    print(table(result))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
