"""How long a ``ros2 param set`` waits while the loop runs: SetParameters round trips.

The loop (``config/single.yaml`` in lockstep, as fast as it goes: the busiest hot path) runs
as three processes or composed; a client node in this process calls the controller's
parameter services ``calls`` times each, a random 20–50 ms apart so that the calls fall
anywhere in the executor's service period, and times each from the request to the response
(``perf_counter``): ``get`` (GetParameters: the service path alone), ``set_same``
(SetParameters of ``setpoint`` to the value it has: rclpy's whole set path, nothing to
redesign) and ``set_new`` (``setpoint`` 0.05, then 0 again: a validated redesign of the
law, what ``ros2 param set`` usually does; after it a 300 ms pause, so that the controller's
margins analysis of the new design, a thread of ~30–80 ms, does not weigh on the next call).
Variants as in :mod:`invpend_ros.bench.step_profile`: ``before``
(``INVPEND_SERVICE_PERIOD=0``: every wait a full one) and ``after`` (the hot wait; services in
a full wait every ``SERVICE_PERIOD``).
``pythonpath`` runs the nodes from another tree (a checkout of an earlier commit).
"""

from __future__ import annotations

import random
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from invpend_ros import interface as ifc
from invpend_ros.analysis.stats import percentiles
from invpend_ros.bench.step_profile import VARIANTS
from invpend_ros.params.files import config_file
from invpend_ros.tools.harness_parts.processes import NodeProcess, child_env, stop_all
from invpend_ros.tools.harness_parts.scenario import COMPOSED, NODES

NAMESPACE = "/bench_params"
#: The calls timed, in the order of each cycle.
KINDS = ("get", "set_same", "set_new")


def _spin_until(executor: Any, done: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    return done()


def measure(mode: str, variant: str, calls: int, domain: int | None, tmp: Path,
            log: Callable[[str], None], pythonpath: str | None = None) -> dict[str, Any]:
    """One loop (``mode`` three/composed) and ``calls`` timed SetParameters calls."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.signals import SignalHandlerOptions

    from invpend_ros.nodes.ros.qos import loop_qos

    log(f"bench: parameter set latency, lockstep, {mode}, {variant}")
    out = tmp / f"params_{mode}_{variant}"
    (out / "logs").mkdir(parents=True, exist_ok=True)
    layer = out / "lockstep.yaml"
    layer.write_text("/**:\n  ros__parameters: {time_mode: lockstep, use_sim_time: true}\n")
    args = ["--params-file", str(config_file("single.yaml")), "--params-file", str(layer),
            "-r", f"__ns:={NAMESPACE}"]
    env = {**child_env(domain, installed=pythonpath is None), **VARIANTS[variant]}
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + ":" + env.get("PYTHONPATH", "")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_param_client", namespace=NAMESPACE, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    forces = [0]
    node.create_subscription(WrenchStamped, ifc.FORCE,
                             lambda _m: forces.__setitem__(0, forces[0] + 1),
                             loop_qos(ifc.REALTIME))
    client = AsyncParameterClient(node, f"{NAMESPACE}/controller")
    procs = [NodeProcess(exe, args, env, out / "logs") for exe in
             ((COMPOSED,) if mode == "composed" else NODES)]
    times: dict[str, list[float]] = {k: [] for k in KINDS}
    error, rate = None, None
    try:
        if not _spin_until(executor, lambda: client.services_are_ready() and forces[0] > 50,
                           90.0):
            raise RuntimeError("the loop did not start within 90 s")
        rng = random.Random(1)
        f0, t_start = forces[0], time.monotonic()
        setpoint = 0.0
        for i in range(len(KINDS) * calls):
            kind = KINDS[i % len(KINDS)]
            pause = time.monotonic() + rng.uniform(0.02, 0.05) + (0.3 if kind == "get" else 0)
            _spin_until(executor, lambda: time.monotonic() >= pause, 1.0)
            if kind == "set_new":
                setpoint = 0.05 - setpoint
            t0 = time.perf_counter()
            future = (client.get_parameters(["setpoint"]) if kind == "get" else
                      client.set_parameters([Parameter("setpoint", value=setpoint)]))
            if not _spin_until(executor, future.done, 10.0):
                raise RuntimeError(f"call {i} not answered within 10 s")
            times[kind].append(1e3 * (time.perf_counter() - t0))
            if kind != "get" and not future.result().results[0].successful:
                raise RuntimeError(f"call {i} refused: {future.result().results[0].reason}")
        rate = (forces[0] - f0) / (time.monotonic() - t_start)
    except RuntimeError as exc:
        error = str(exc)
    finally:
        stop_all(procs)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    latency = {}
    for kind, values in times.items():
        p50, p99, top = percentiles(values, (50.0, 99.0, 100.0))
        latency[kind] = {"p50": p50, "p99": p99, "max": top}
    return {"processes": mode, "variant": variant, "error": error,
            "calls": len(times["set_new"]), "latency_ms": latency,
            "loop_steps_per_s": rate, "nodes_from": pythonpath or "this tree"}


def run(calls: int, modes: Sequence[str], variants: Sequence[str], domain: int | None,
        tmp: Path, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """:func:`measure` for each mode and variant."""
    return [measure(m, v, calls, domain, tmp, log) for m in modes for v in variants]


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Return the table of :func:`run` (markdown)."""
    def f(v: Any, spec: str = ".1f") -> str:
        return "n/a" if v is None else format(v, spec)
    out = ["ms p50 / p99 / max", "",
           "| processes | variant | calls each | GetParameters | SetParameters, same value "
           "| SetParameters, new setpoint (redesign) | loop steps/s meanwhile |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        err = f" ({r['error']})" if r["error"] else ""
        cells = " | ".join(f"{f(la['p50'])} / {f(la['p99'])} / {f(la['max'])}"
                           for la in (r["latency_ms"][k] for k in KINDS))
        out.append(f"| {r['processes']} | {r['variant']} | {r['calls']}{err} | {cells} | "
                   f"{f(r['loop_steps_per_s'], '.0f')} |")
    return "\n".join(out)
