"""
Run one simulation: start the nodes, record, stop them, write and print the results.

The ``plant``, ``estimator`` and ``controller`` nodes run as separate OS processes — the
executables ``ros2 run invpend_ros <exe>`` starts when the package is installed, else
``python -m invpend_ros.nodes.entry <exe>`` — each with ``--ros-args --params-file <yaml>`` and a
generated override file.  An in-process recorder node (:mod:`invpend_ros.tools.record`)
records the loop topics; the run's artefacts go to ``--out`` (default ``runs/<timestamp>/``):
``run.csv``, ``run.mcap``, ``run.png``, ``summary.json`` and ``logs/<node>.{stdout,stderr}``.

Exit status: 0 when the run completed (stabilised or not), 1 with ``--require-stable`` when it
did not stabilise, 2 when it could not complete (a node exited early, no data, a stall), 130
when interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
import yaml

from invpend_ros.tools import record
from invpend_ros.tools import summary as metrics

NODES = ("plant", "estimator", "controller")
PACKAGE = "invpend_ros"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_NODE_LINE = re.compile(r"^\[(plant|estimator|controller)\] ")  # common.run: ConfigError
_EXC_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Interrupt)\b:?")


class HarnessError(RuntimeError):
    """The run could not be set up or did not complete; the message is one line."""


# ------------------------------------------------------------------ parameters
def repo_root() -> Path:
    """Directory holding the ``invpend_ros`` Python package (the repository when run from it)."""
    return Path(__file__).resolve().parents[2]


def default_params_file() -> Path:
    """Return the installed ``share/invpend_ros/config/single.yaml``, else the repository's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        p = Path(get_package_share_directory(PACKAGE), "config", "single.yaml")
        if p.is_file():
            return p
    except (LookupError, OSError, ValueError):
        pass
    return repo_root() / "config" / "single.yaml"


def load_params(path: str | os.PathLike) -> dict:
    """Read a ROS 2 parameter YAML file (``<node>: {ros__parameters: {...}}``)."""
    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except OSError as exc:
        raise HarnessError(f"params file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise HarnessError(f"params file {path}: invalid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise HarnessError(f"params file {path}: not a mapping of node names")
    return doc


def node_params(doc: Mapping[str, Any], node: str, namespace: str = "") -> dict:
    """Parameters a node gets from a file: the wildcard sections, then its own (later wins)."""
    ns = namespace.strip("/")
    keys = ["**", "/**", "/**/" + node, node, "/" + node]
    if ns:
        keys += [f"{ns}/{node}", f"/{ns}/{node}"]
    out: dict = {}
    for k in keys:
        sec = doc.get(k)
        if isinstance(sec, dict) and isinstance(sec.get("ros__parameters"), dict):
            out.update(sec["ros__parameters"])
    return out


def parse_set(item: str) -> tuple[str, str, Any]:
    """Split ``node.name=value`` into (node, name, YAML value); node ``*``/``all``: every node."""
    target, eq, text = item.partition("=")
    node, dot, name = target.strip().partition(".")
    if not eq or not dot or not node or not name:
        raise HarnessError(f"--set {item!r}: expected NODE.PARAM=VALUE, e.g. plant.seed=3")
    if node == "all":
        node = "*"
    if node != "*" and node not in NODES:
        raise HarnessError(f"--set {item!r}: unknown node {node!r} (plant, estimator, "
                           "controller, or * / all)")
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        raise HarnessError(f"--set {item!r}: value is not valid YAML") from None
    return node, name, value


def parse_launch_prefix(items: Sequence[str]) -> dict[str, list[str]]:
    """``NODE=COMMAND`` items (``all``/``*``: every node) as {node: argv prefix}."""
    out: dict[str, list[str]] = {}
    for item in items:
        node, eq, command = item.partition("=")
        node = "*" if node.strip() == "all" else node.strip()
        if not eq or (node != "*" and node not in NODES) or not command.strip():
            raise HarnessError(f"--launch-prefix {item!r}: expected NODE=COMMAND with NODE "
                               "plant, estimator, controller or all")
        for n in (NODES if node == "*" else (node,)):
            out[n] = shlex.split(command)
    return out


def _like(value: Any, base: Any) -> Any:
    """Give ints the float type of the file's value (ROS parameters are strictly typed)."""
    if isinstance(base, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and isinstance(base, list) and base and \
            all(isinstance(b, float) for b in base):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                for v in value]
    return value


# ------------------------------------------------------------------- scenario
@dataclass
class Scenario:
    """What to run; ``None`` fields keep the params file's values."""

    params_file: Path = field(default_factory=default_params_file)
    duration: float = 10.0
    time_mode: str | None = None
    seed: int | None = None
    initial_state: list[float] | None = None
    sets: list[str] = field(default_factory=list)
    namespace: str = ""
    domain_id: int | None = None
    out: Path | None = None
    timeout: float | None = None
    startup_timeout: float = 30.0
    stall_timeout: float = 10.0
    verbose: bool = False
    plot: bool = True
    #: per node, a command the node runs under (``ip netns exec <ns>``, ``taskset -c 1``…)
    launch_prefix: dict[str, list[str]] = field(default_factory=dict)

    def params(self) -> dict[str, dict]:
        """Effective parameters of every node (file + overrides) as the harness expects them."""
        doc = load_params(self.params_file)
        eff = {n: node_params(doc, n, self.namespace) for n in NODES}
        for node, values in self.overrides().items():
            eff[node].update(values)
        return eff

    def resolved_time_mode(self) -> str:
        """``--time-mode``, else the plant's ``time_mode`` from the file, else ``realtime``."""
        if self.time_mode is not None:
            mode = self.time_mode
        else:
            doc = load_params(self.params_file)
            mode = node_params(doc, "plant", self.namespace).get("time_mode", "realtime")
        if mode not in ("realtime", "lockstep"):
            raise HarnessError(f"time_mode: must be realtime or lockstep, got {mode!r}")
        return mode

    def overrides(self) -> dict[str, dict]:
        """Per-node parameters the harness adds on top of the params file."""
        doc = load_params(self.params_file)
        base = {n: node_params(doc, n, self.namespace) for n in NODES}
        mode = self.resolved_time_mode()
        out: dict[str, dict] = {n: {"time_mode": mode} for n in NODES}
        out["plant"]["observers"] = 1   # the plant waits for the recorder before sample 0
        if mode == "lockstep":
            for n in NODES:
                out[n]["use_sim_time"] = True
        if self.seed is not None:
            out["plant"]["seed"] = int(self.seed)
        if self.initial_state is not None:
            out["plant"]["initial_state"] = [float(v) for v in self.initial_state]
        for item in self.sets:
            node, name, value = parse_set(item)
            for n in (NODES if node == "*" else (node,)):
                out[n][name] = _like(value, base[n].get(name))
        return out


def override_yaml(scenario: Scenario) -> str:
    """Return the generated override file: one fully qualified section per node."""
    ns = scenario.namespace.strip("/")
    doc = {(f"/{ns}/{n}" if ns else f"/{n}"): {"ros__parameters": v}
           for n, v in scenario.overrides().items()}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


# ------------------------------------------------------------------ processes
def node_command(exe: str) -> tuple[list[str], bool]:
    """Command that starts a node, and whether it is the installed executable."""
    try:
        from ament_index_python.packages import get_package_prefix
        path = Path(get_package_prefix(PACKAGE), "lib", PACKAGE, exe)
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)], True
    except (LookupError, OSError, ValueError):
        pass
    return [sys.executable, "-m", f"{PACKAGE}.nodes.entry", exe], False


def last_error_line(text: str) -> str:
    """Pick the line that best explains a failed node (its ConfigError, an ERROR, …)."""
    lines = [_ANSI.sub("", ln).strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    for pattern in (_NODE_LINE, re.compile(r"^\[(ERROR|FATAL)\]"), _EXC_LINE):
        hits = [ln for ln in lines if pattern.search(ln)]
        if hits:
            return hits[-1]
    return lines[-1] if lines else "(no output)"


class NodeProcess:
    """One node process, its logs, and a clean stop (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self, exe: str, ros_args: Sequence[str], env: Mapping[str, str],
                 log_dir: Path, verbose: bool = False, nice: int = 0,
                 prefix: Sequence[str] = ()) -> None:
        """Start ``prefix exe --ros-args ros_args`` in its own session, ``nice`` lower."""
        self.name = exe
        cmd, self.installed = node_command(exe)
        self.cmd = [*prefix, *cmd, "--ros-args", *ros_args]
        self.stderr_path = log_dir / f"{exe}.stderr.log"
        self.stdout_path = log_dir / f"{exe}.stdout.log"
        self._out = self.stdout_path.open("wb")
        self._err = self.stderr_path.open("wb")
        self.stop_signal: str | None = None
        self.proc = subprocess.Popen(self.cmd, env=dict(env), stdin=subprocess.DEVNULL,
                                     stdout=None if verbose else self._out, stderr=self._err,
                                     start_new_session=True)
        if nice:
            try:  # before the node creates its threads, which inherit the priority
                os.setpriority(os.PRIO_PROCESS, self.proc.pid, nice)
            except OSError:
                pass

    def poll(self) -> int | None:
        """Exit code, ``None`` while running."""
        return self.proc.poll()

    def reason(self) -> str:
        """Return the one stderr line that explains an exit."""
        self._err.flush()
        try:
            return last_error_line(self.stderr_path.read_text(errors="replace"))
        except OSError:
            return "(no stderr)"

    def _signal(self, sig: signal.Signals) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)  # its own session: the node and any children
            except ProcessLookupError:
                pass

    def close(self) -> None:
        """Close the log files."""
        for f in (self._out, self._err):
            f.close()


def stop_all(procs: Sequence[NodeProcess], grace: float = 5.0) -> dict[str, int | None]:
    """SIGINT every running node, wait ``grace`` s, then SIGTERM (2 s), then SIGKILL."""
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        running = [p for p in procs if p.poll() is None]
        if not running:
            break
        for p in running:
            p.stop_signal = sig.name
            p._signal(sig)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(p.poll() is None for p in running):
            time.sleep(0.02)
    for p in procs:
        p.close()
    return {p.name: p.poll() for p in procs}


# ------------------------------------------------------------------------ run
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


def _out_dir(out: Path | None) -> Path:
    if out is None:
        base = Path("runs") / time.strftime("%Y%m%d-%H%M%S")
        out, k = base, 1
        while out.exists():
            k += 1
            out = base.with_name(f"{base.name}-{k}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    return out


def _child_env(sc: Scenario, installed: bool) -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if sc.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(sc.domain_id)
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env["PYTHONUNBUFFERED"] = "1"
    if not installed:
        paths = [str(repo_root())] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def _origin(stamp: int) -> int:
    """Time origin of the stamps, as :func:`invpend_ros.tools.record.build_table` takes it."""
    return 0 if stamp < 10 ** 15 else stamp


class _Watch:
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
        trues = self.rec.samples["true_state"]
        if len(trues) > self.seen:
            if self.first is None:
                self.first = now
                self.origin = _origin(record.stamp_ns(trues[0].msg.header.stamp))
            self.seen, self.last_arrival = len(trues), now
        if self.first is None:
            if now - self.start > self.sc.startup_timeout:
                return True, (f"no true_state received within {self.sc.startup_timeout:g} s "
                              "of starting the nodes")
            return False, None
        if self.mode == "lockstep":
            latest = max(record.stamp_ns(s.msg.header.stamp) for s in trues[-20:])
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


def _cpu_seconds(pid: int | None = None) -> float | None:
    """User + system CPU seconds of a process (all threads) from ``/proc/<pid>/stat``."""
    if pid is None:
        t = os.times()
        return t.user + t.system
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _cpu_snapshot(procs: Sequence[NodeProcess]) -> tuple[float, dict[str, float | None]]:
    """(monotonic time, CPU seconds per node and of this process as ``harness``)."""
    cpu = {p.name: _cpu_seconds(p.proc.pid) for p in procs}
    cpu["harness"] = _cpu_seconds()
    return time.monotonic(), cpu


def cpu_percent(start: tuple[float, dict], end: tuple[float, dict]) -> dict:
    """CPU of each process between two snapshots, in % of one core, and the window in s."""
    dt = end[0] - start[0]
    out: dict[str, Any] = {"window_s": dt}
    for name, c0 in start[1].items():
        c1 = end[1].get(name)
        out[name] = (100.0 * (c1 - c0) / dt) if (c0 is not None and c1 is not None
                                                 and dt > 0) else None
    return out


def record_run(sc: Scenario, mode: str, out: Path, log: Any = print) -> Recording:
    """Start the nodes, record until done (or failed), stop everything."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from invpend_ros.nodes.executor import make_executor

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    overrides = out / "overrides.yaml"
    overrides.write_text(override_yaml(sc))
    ros_args = ["--params-file", str(sc.params_file), "--params-file", str(overrides)]
    if sc.namespace.strip("/"):
        ros_args += ["-r", f"__ns:=/{sc.namespace.strip('/')}"]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=sc.domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    rec = record.make_recorder(ctx, mode, sc.namespace)
    # the recorder takes 5 loop messages a period: the lean executor saves a third of a core
    executor = make_executor(rec)
    procs: list[NodeProcess] = []
    failure, interrupted, wall_start = None, False, time.monotonic()
    cpu_start: tuple[float, dict] | None = None
    cpu: dict = {}
    installed = node_command("plant")[1]
    try:
        env = _child_env(sc, installed)
        # The plant waits for the estimator, the controller and the recorder (its
        # ``observers`` override) before sample 0, so all three start at once; the recorder
        # waits until it has matched every writer, so no sample is lost to discovery.
        topics = ("true_state", "measurement", "state_estimate", "state_covariance", "force")
        for name in NODES:
            procs.append(NodeProcess(name, ros_args, env, out / "logs", sc.verbose, 0,
                                     sc.launch_prefix.get(name, ())))
        failure = _await_matched(executor, rec, procs, topics, sc.startup_timeout)
        if failure is None:
            log(f"harness: started {', '.join(f'{p.name} (pid {p.proc.pid})' for p in procs)} "
                f"[{'installed executables' if installed else 'python -m'}; {mode}; "
                f"ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', '0')}]")
        watch = _Watch(sc, mode, rec, procs)
        done = failure is not None
        while not done:
            until = time.monotonic() + 0.02
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.005)
            done, failure = watch.check()
            if cpu_start is None and watch.first is not None:
                cpu_start = _cpu_snapshot(procs)  # CPU over the run: from the first sample
        if cpu_start is not None:
            cpu = cpu_percent(cpu_start, _cpu_snapshot(procs))
        if failure is None:  # the last step's estimate and force are still on their way
            until = time.monotonic() + 0.3
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.01)
    except KeyboardInterrupt:
        interrupted, failure = True, "interrupted"
    finally:
        wall = time.monotonic() - wall_start
        executor.remove_node(rec)
        codes = stop_all(procs)
        signals_sent = {p.name: p.stop_signal for p in procs}
        samples, names = rec.samples, dict(rec.topic_names)
        rec.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=ctx)
    exits = {n: {"code": codes[n], "stop_signal": signals_sent[n]} for n in codes}
    return Recording(samples, names, exits, failure, interrupted, wall, installed, cpu)


def _await_matched(executor: Any, rec: Any, procs: Sequence[NodeProcess],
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


def _plant_status(diag: Sequence[record.Sample], ns: str) -> list[dict[str, str]]:
    """Key/values of the plant's ``plant: loop`` statuses (of this run's namespace)."""
    return _node_status(diag, ns, "plant")


def _node_status(diag: Sequence[record.Sample], ns: str, node: str) -> list[dict[str, str]]:
    """Key/values of a node's ``<node>: loop`` statuses (of this run's namespace)."""
    want = f"/{ns.strip('/')}/{node}" if ns.strip("/") else f"/{node}"
    out = []
    for s in sorted(diag, key=lambda s: s.recv_ns):
        for st in s.msg.status:
            if st.name == f"{node}: loop" and st.hardware_id in (want, ""):
                out.append({kv.key: kv.value for kv in st.values})
    return out


def _plant_latency(diag: Sequence[record.Sample], ns: str) -> tuple[float | None, float | None]:
    """p50/p99 in ms from the plant's last ``plant: loop`` status that reports both."""
    for values in reversed(_plant_status(diag, ns)):
        got = []
        for q in ("p50", "p99"):
            kv = next(((k, v) for k, v in values.items()
                       if "latency" in k.lower() and q in k.lower()), None)
            got.append(_to_ms(*kv) if kv else None)
        if all(g is not None for g in got):
            return got[0], got[1]
    return None, None


def _to_ms(key: str, value: str) -> float | None:
    try:
        v = float(value)
    except ValueError:
        return None
    if not math.isfinite(v):
        return None
    k = key.lower()
    scale = 1.0 if k.endswith("ms") else 1e3 if k.endswith("_s") else 1e-3  # contract: µs
    return v * scale


def _plant_failure(diag: Sequence[record.Sample], ns: str) -> str:
    """Return the plant's last reported ``failure`` (fell, track limit, …) or ``""``."""
    for values in _plant_status(diag, ns)[-1:]:
        v = values.get("failure", "").strip()
        return "" if v.lower() in ("", "none") else v
    return ""


def _trim(table: dict, duration: float) -> dict:
    """Keep the steps with ``t <= duration`` (the nodes run on a little while being stopped)."""
    keep = table["t"] <= duration + 1e-9
    return {k: v[keep] for k, v in table.items()}


def _missing_steps(t: Any, period: float) -> int:
    if len(t) < 2:
        return 0
    return max(0, int(round((t[-1] - t[0]) / period)) + 1 - len(t))


def analyse(rec: Recording, sc: Scenario, mode: str, params: Mapping[str, dict]) -> tuple[
        dict, dict]:
    """Per-step table and summary dict of a recording (see :mod:`invpend_ros.tools.summary`)."""
    ctrl, plant = params["controller"], params["plant"]
    setpoint = float(ctrl.get("setpoint", 0.0) or 0.0)
    table = _trim(record.build_table(rec.samples, setpoint=setpoint), sc.duration)
    fall = float(plant.get("fall_angle", 0.0) or 0.0)
    swingup = ctrl.get("mode") == "swingup"
    thresholds = metrics.Thresholds(fall_angle=math.inf if swingup else
                                    fall if fall > 0 else math.pi / 2)
    names = record.table_state_names(table)
    force = np.where(np.isnan(table["force"]), table["applied_force"], table["force"])
    true = record.state_block(table, "true")
    if swingup:  # from hanging: angles count modulo 2π, and no angle is a fall
        true = metrics.wrap_states(true)
    out = metrics.summarize(
        table["t"], true, record.state_block(table, "est"),
        force, table["setpoint"], table["latency_ms"], table["wall_t"], names,
        thresholds, plant_failure=_plant_failure(rec.samples["/diagnostics"], sc.namespace))
    if swingup:
        out["time_to_upright_s"] = metrics.time_to_upright(table["t"], true,
                                                           thresholds.final_angle)
    p50, p99 = _plant_latency(rec.samples["/diagnostics"], sc.namespace)
    if p50 is not None:
        out["latency_ms"] = {"p50": p50, "p99": p99,
                             "source": "plant diagnostics (force receipt − stamp, last report)"}
    else:
        out["latency_ms"]["source"] = ("recorder (force arrival at the recorder − measurement "
                                       "publish time, DDS source timestamp)")
    rate = float(plant.get("control_rate", 100.0) or 100.0)
    force_limit = float(ctrl.get("force_limit", 0.0) or plant.get("force_limit", 0.0) or 0.0)
    out.update({
        "completed": rec.failure is None,
        "error": rec.failure,
        "time_mode": mode,
        "duration_requested_s": sc.duration,
        "missing_steps": _missing_steps(table["t"], 1.0 / rate),
        "first_step_t_s": float(table["t"][0]) if len(table["t"]) else None,
        "steps_without_estimate": int(np.isnan(table["est_" + names[0]]).sum()) if names else 0,
        "steps_without_force": int(np.isnan(table["force"]).sum()),
        "wall_s": rec.wall_s,
        "cpu_percent": rec.cpu,
        "last_diagnostics": {n: (_node_status(rec.samples["/diagnostics"], sc.namespace, n)
                                 or [{}])[-1] for n in NODES},
        "setpoint": setpoint,
        "force_limit": force_limit or None,
        "params_file": str(sc.params_file),
        "overrides": sc.overrides(),
        "executables": "installed" if rec.installed else "python -m",
        "exit_codes": {n: e["code"] for n, e in rec.exits.items()},
        "stop_signals": {n: e["stop_signal"] for n, e in rec.exits.items()},
        "messages": {k: len(v) for k, v in rec.samples.items()},
    })
    return table, out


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
        f"exit codes: {codes}",
    ]
    return "\n".join(lines)


def run(sc: Scenario, log: Any = print) -> RunResult:
    """Run a scenario end to end and write its artefacts; see the module docstring."""
    if not Path(sc.params_file).is_file():
        raise HarnessError(f"params file {sc.params_file}: not found")
    if not sc.duration > 0:
        raise HarnessError(f"--duration: must be positive, got {sc.duration:g}")
    mode = sc.resolved_time_mode()
    params = sc.params()
    out = _out_dir(sc.out)
    rec = record_run(sc, mode, out, log)
    table, summary = analyse(rec, sc, mode, params)
    summary["interrupted"] = rec.interrupted
    files = {}
    if len(table["t"]):
        files["csv"] = str(record.write_csv(out / "run.csv", table))
        if sc.plot:
            from invpend_ros.tools.plot import plot_table
            title = (f"{Path(sc.params_file).name}, {mode}, "
                     f"{'stabilised' if summary['stabilised'] else 'not stabilised'}")
            files["png"] = str(plot_table(table, out / "run.png", summary["force_limit"], title))
    if any(rec.samples.values()):
        files["mcap"] = str(record.write_mcap(out / "run.mcap", rec.samples, rec.topics,
                                              {"time_mode": mode,
                                               "params_file": str(sc.params_file)}))
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return RunResult(rec.failure is None, out, summary, rec.failure, rec.interrupted)


# ------------------------------------------------------------------------ CLI
def _floats(text: str) -> list[float]:
    value = yaml.safe_load(text) if text.strip().startswith("[") else \
        [v for v in re.split(r"[,\s]+", text.strip()) if v]
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send the C-level stdout (Fast DDS log lines) to stderr: stdout carries only results."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no stdout at all
        yield
        return
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def build_parser() -> argparse.ArgumentParser:
    """Return the ``harness`` argument parser."""
    ap = argparse.ArgumentParser(
        prog="harness", description=__doc__.strip().split("\n\n")[0],
        epilog="example: harness --duration 5 --time-mode lockstep --set controller.R=[0.1]")
    ap.add_argument("--params-file", type=Path, default=None,
                    help="node parameters (default: the installed share/invpend_ros/config/"
                         "single.yaml, else the repository's config/single.yaml)")
    ap.add_argument("--duration", type=float, default=10.0,
                    help="simulated seconds to record (lockstep: by the true_state stamps; "
                         "realtime: wall time); default 10")
    ap.add_argument("--time-mode", choices=("realtime", "lockstep"),
                    help="default: the params file's time_mode")
    ap.add_argument("--seed", type=int, help="plant noise seed (plant.seed)")
    ap.add_argument("--initial-state", type=_floats, metavar="X,TH1,..,XD,TH1D,..",
                    help="plant.initial_state, e.g. 0,0.1,0,0")
    ap.add_argument("--set", dest="sets", action="append", default=[],
                    metavar="NODE.PARAM=VALUE",
                    help="override a parameter (YAML value; NODE plant, estimator, controller "
                         "or all), e.g. --set controller.Q=[1.0,10.0,10.0,100.0]; repeatable")
    ap.add_argument("--namespace", default="", help="run the nodes in this namespace")
    ap.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for the run")
    ap.add_argument("--launch-prefix", action="append", default=[], metavar="NODE=COMMAND",
                    help="run NODE (or all) under COMMAND, e.g. estimator='ip netns exec b' "
                         "(see invpend_ros.tools.netns); repeatable")
    ap.add_argument("--out", type=Path, help="output directory (default runs/<timestamp>/)")
    ap.add_argument("--timeout", type=float,
                    help="wall-clock limit in s (default 50 + 10 × duration)")
    ap.add_argument("--require-stable", action="store_true",
                    help="exit 1 when the run completed but did not stabilise")
    ap.add_argument("--no-plot", dest="plot", action="store_false", help="skip run.png")
    ap.add_argument("--json", action="store_true", help="print summary.json instead")
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="show the nodes' stdout (stderr always goes to logs/)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``harness`` CLI; returns the exit status (see the module docstring)."""
    args = build_parser().parse_args(argv)
    sc = Scenario(params_file=args.params_file or default_params_file(),
                  duration=args.duration, time_mode=args.time_mode, seed=args.seed,
                  initial_state=args.initial_state, sets=args.sets, namespace=args.namespace,
                  domain_id=args.domain_id, out=args.out, timeout=args.timeout,
                  verbose=args.verbose, plot=args.plot)
    try:
        sc.launch_prefix = parse_launch_prefix(args.launch_prefix)
        with _stdout_to_stderr():
            result = run(sc, log=lambda msg: print(msg, file=sys.stderr, flush=True))
    except HarnessError as exc:
        print(f"harness: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.summary, indent=2))
    else:
        print(format_report(result.summary, result.out))
    if result.interrupted:
        return 130
    if not result.completed:
        print(f"harness: run failed: {result.error}", file=sys.stderr)
        return 2
    if args.require_stable and not result.stabilised:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
