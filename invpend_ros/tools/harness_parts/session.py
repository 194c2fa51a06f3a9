"""
One recorded run: start the nodes, record, stop them, analyse and write the results.

:func:`record_run` records until the duration is covered or something fails and stops
everything; :func:`run` adds the analysis and the files.

The plant waits for the estimator, the controller and the recorder (its ``observers``
override) before sample 0, so all three start at once; the in-process recorder waits until
it has matched every writer, so no sample is lost to discovery.  With
:attr:`Scenario.compose <invpend_ros.tools.harness_parts.scenario.Scenario.compose>` one
process, the ``loop`` executable (:mod:`invpend_ros.nodes.loop`), holds the three nodes;
the recording and the summary are the same (its exit code and CPU under ``loop``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from invpend_ros import interface as ifc
from invpend_ros.assembly.design_margins import NOT_ANALYSED
from invpend_ros.nodes.ros.messages import stamp_ns
from invpend_ros.params.schema import default
from invpend_ros.tools.harness_parts import recorder as record
from invpend_ros.tools.harness_parts.evaluate import analyse, node_status
from invpend_ros.tools.harness_parts.processes import (NodeProcess, child_env, cpu_percent,
                                                       cpu_snapshot, node_command, stop_all)
from invpend_ros.tools.harness_parts.run_files import write_files
from invpend_ros.tools.harness_parts.scenario import (HarnessError, NODES, Scenario,
                                                      override_yaml)


@dataclass
class RunResult:
    """Outcome of :func:`run`: ``completed`` False comes with a one-line ``error``."""

    completed: bool
    out: Path
    summary: dict
    error: str | None = None
    interrupted: bool = False

    @property
    def stabilised(self) -> bool:
        """Whether the summary says the pendulum was stabilised."""
        return bool(self.summary.get("stabilised"))


def out_dir(out: Path | None) -> Path:
    """Create ``out`` (default ``runs/<timestamp>[-k]/``) and its ``logs/``; return it."""
    if out is None:
        base = Path("runs") / time.strftime("%Y%m%d-%H%M%S")
        out, k = base, 1
        while out.exists():
            k += 1
            out = base.with_name(f"{base.name}-{k}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    return out


def _origin(stamp: int) -> int:
    """Time origin of the stamps, as ``harness_parts.table.build_table`` takes it."""
    return 0 if stamp < 10 ** 15 else stamp


class Watch:
    """Stop and failure conditions, checked while the recorder spins."""

    def __init__(self, sc: Scenario, mode: str, rec: Any, procs: Sequence[NodeProcess]) -> None:
        self.sc, self.mode, self.rec, self.procs = sc, mode, rec, procs
        self.start = time.monotonic()
        self.first: float | None = None
        self.origin = 0
        self.seen = 0
        self.last_arrival = self.start
        self.wall_limit = sc.timeout if sc.timeout is not None else \
            sc.startup_timeout + 20.0 + 10.0 * sc.duration

    def check(self) -> tuple[bool, str | None]:
        """(done, failure): done when the run covered the duration; failure is one line."""
        now = time.monotonic()
        for p in self.procs:
            code = p.poll()
            if code is not None:
                return True, f"{p.name} exited early with code {code}: {p.reason()}"
        trues = self.rec.samples[ifc.TRUE_STATE]
        if len(trues) > self.seen:
            if self.first is None:
                self.first = now
                self.origin = _origin(stamp_ns(trues[0].msg.header.stamp))
            self.seen, self.last_arrival = len(trues), now
        if self.rec.new_run is not None:   # one record, one run: end the session here
            return True, None
        if self.first is None:
            if now - self.start > self.sc.startup_timeout:
                return True, (f"no true_state received within {self.sc.startup_timeout:g} s "
                              "of starting the nodes")
            return False, None
        if self.mode == ifc.LOCKSTEP:
            latest = max(stamp_ns(s.msg.header.stamp) for s in trues[-20:])
            if (latest - self.origin) / 1e9 >= self.sc.duration - 1e-9:
                return True, None
        elif now - self.first >= self.sc.duration:
            return True, None
        if now - self.last_arrival > self.sc.stall_timeout:
            return True, f"no new true_state for {self.sc.stall_timeout:g} s (stalled)"
        if now - self.start > self.wall_limit:
            return True, f"run exceeded the wall-clock limit of {self.wall_limit:g} s"
        return False, None


@dataclass
class Recording:
    """What :func:`record_run` brings back."""

    samples: dict[str, list[record.Sample]]
    topics: dict[str, str]
    exits: dict[str, dict]
    failure: str | None
    interrupted: bool
    wall_s: float
    installed: bool
    cpu: dict = field(default_factory=dict)
    new_run: str | None = None   # why the record ended early (a new run of the plant)


#: How long a finished run waits for the nodes' statuses and the controller's first margins
#: analysis (wall s).
MARGINS_WAIT_S = 60.0


def reported(rec: Any, namespace: str) -> bool:
    """Whether each loop node has published a status (1 Hz, wall) and the controller its margins.

    A short lockstep run can be over before the first: 3 simulated s of a composed loop take
    ~0.2 s, and the summary's ``last_diagnostics`` (truth_differs, the counters) would be
    empty; the controller's first statuses precede its margins analysis (``delay_warning``).
    """
    diag = rec.samples[ifc.DIAGNOSTICS]
    statuses = {n: node_status(diag, namespace, n) for n in NODES}
    return (all(statuses.values())
            and statuses["controller"][-1].get(ifc.MARGINS_NOISE) != NOT_ANALYSED)


def record_run(sc: Scenario, mode: str, out: Path, log: Any = print) -> Recording:
    """Start the nodes, record until done (or failed), stop everything."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from invpend_ros.nodes.ros.executor import make_executor

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    overrides = out / "overrides.yaml"
    overrides.write_text(override_yaml(sc))
    ros_args = ["--params-file", str(sc.params_file), "--params-file", str(overrides)]
    if sc.namespace.strip("/"):
        ros_args += ["-r", f"__ns:=/{sc.namespace.strip('/')}"]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=sc.domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    rate = float(sc.params()["plant"].get("control_rate") or default("control_rate"))
    rec = record.make_recorder(ctx, mode, sc.namespace, period_ns=int(round(1e9 / rate)))
    # the recorder takes 5 loop messages a period: the lean executor saves a third of a core
    executor = make_executor(rec)
    procs: list[NodeProcess] = []
    failure, interrupted, wall_start = None, False, time.monotonic()
    cpu_start: tuple[float, dict] | None = None
    cpu: dict = {}
    installed = node_command(next(iter(sc.processes())))[1]
    try:
        env = child_env(sc.domain_id, installed)
        for name, prefix in sc.processes().items():  # all at once: see the module docstring
            procs.append(NodeProcess(name, ros_args, env, out / "logs", sc.verbose, 0,
                                     prefix))
        failure = await_matched(executor, rec, procs, record.LOOP_TOPICS, sc.startup_timeout)
        if failure is None:
            log(f"harness: started {', '.join(f'{p.name} (pid {p.proc.pid})' for p in procs)} "
                f"[{'installed executables' if installed else 'python -m'}; {mode}; "
                f"ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', '0')}]")
        watch = Watch(sc, mode, rec, procs)
        done = failure is not None
        while not done:
            until = time.monotonic() + 0.02
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.005)
            done, failure = watch.check()
            if cpu_start is None and watch.first is not None:
                cpu_start = cpu_snapshot(procs)  # CPU over the run: from the first sample
        if cpu_start is not None:
            cpu = cpu_percent(cpu_start, cpu_snapshot(procs))
        if failure is None:  # the last step's estimate and force are still on their way,
            # and a short run can end before a node's first status or the controller's margins
            until, analysed_by = time.monotonic() + 0.3, time.monotonic() + MARGINS_WAIT_S
            while time.monotonic() < until or (not reported(rec, sc.namespace)
                                               and time.monotonic() < analysed_by):
                executor.spin_once(timeout_sec=0.01)
    except KeyboardInterrupt:
        interrupted, failure = True, "interrupted"
    finally:
        wall = time.monotonic() - wall_start
        executor.remove_node(rec)
        codes = stop_all(procs)
        signals_sent = {p.name: p.stop_signal for p in procs}
        samples, names, new_run = rec.samples, dict(rec.topic_names), rec.new_run
        rec.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=ctx)
    exits = {n: {"code": codes[n], "stop_signal": signals_sent[n]} for n in codes}
    if new_run is not None:
        log(f"harness: {new_run}")
    return Recording(samples, names, exits, failure, interrupted, wall, installed, cpu, new_run)


def await_matched(executor: Any, rec: Any, procs: Sequence[NodeProcess],
                  topics: Sequence[str], timeout: float) -> str | None:
    """Spin until the recorder has matched a publisher on each topic; failure line or None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for p in procs:
            if p.poll() is not None:
                return f"{p.name} exited early with code {p.poll()}: {p.reason()}"
        missing = [t for t in topics if rec.matched(t) == 0]
        if not missing:
            settle = time.monotonic() + 0.2  # let the writers' side of the match complete too
            while time.monotonic() < settle:
                executor.spin_once(timeout_sec=0.02)
            return None
        executor.spin_once(timeout_sec=0.02)
    return (f"no publisher of {', '.join(missing)} matched within {timeout:g} s of starting "
            f"{', '.join(p.name for p in procs)}")


def run(sc: Scenario, log: Any = print) -> RunResult:
    """Run a scenario end to end and write its artefacts; see the module docstring."""
    if not Path(sc.params_file).is_file():
        raise HarnessError(f"params file {sc.params_file}: not found")
    if not sc.duration > 0:
        raise HarnessError(f"--duration: must be positive, got {sc.duration:g}")
    mode = sc.resolved_time_mode()
    sc.processes()   # a --compose with per-node prefixes is refused before anything starts
    params = sc.params()
    out = out_dir(sc.out)
    rec = record_run(sc, mode, out, log)
    table, summary = analyse(rec, sc, mode, params)
    summary["interrupted"] = rec.interrupted
    summary["record_ended"] = rec.new_run
    write_files(out, table, summary, rec, sc, mode)
    return RunResult(rec.failure is None, out, summary, rec.failure, rec.interrupted)
