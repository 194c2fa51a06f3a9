"""
The node processes of a run: their command, environment, logs, CPU use and a clean stop.

Each node runs as the executable ``ros2 run invpend_ros <exe>`` starts when the package is
installed, else as ``python -m invpend_ros.nodes.start <exe>``, in its own session so that a
stop signal reaches it and any child (composed: one such process, ``loop``, for the
three).  :func:`stdout_to_stderr` keeps this process's own
stdout for results while DDS prints.  No rclpy.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

PACKAGE = "invpend_ros"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_NODE_LINE = re.compile(r"^\[(plant|estimator|controller|loop)\] ")  # runtime.run: ConfigError
_EXC_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Interrupt)\b:?")


def package_root() -> Path:
    """Directory holding the ``invpend_ros`` Python package (the repository when run from it)."""
    return Path(__file__).resolve().parents[3]


def with_package_path(env: Mapping[str, str]) -> dict[str, str]:
    """Copy of ``env`` whose ``PYTHONPATH`` starts with :func:`package_root`, unbuffered."""
    out = dict(env)
    paths = [str(package_root())] + [p for p in out.get("PYTHONPATH", "").split(os.pathsep) if p]
    out["PYTHONPATH"] = os.pathsep.join(paths)
    out["PYTHONUNBUFFERED"] = "1"
    return out


def child_env(domain_id: int | None, installed: bool) -> dict[str, str]:
    """Environment of the node processes: loopback DDS, the run's domain, plain logs."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env["PYTHONUNBUFFERED"] = "1"
    return env if installed else with_package_path(env)


def node_command(exe: str) -> tuple[list[str], bool]:
    """Command that starts a node, and whether it is the installed executable."""
    try:
        from ament_index_python.packages import get_package_prefix
        path = Path(get_package_prefix(PACKAGE), "lib", PACKAGE, exe)
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)], True
    except (LookupError, OSError, ValueError):
        pass
    return [sys.executable, "-m", f"{PACKAGE}.nodes.start", exe], False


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

    def send_signal(self, sig: signal.Signals) -> None:
        """Send ``sig`` to the node's process group while it runs."""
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
            p.send_signal(sig)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(p.poll() is None for p in running):
            time.sleep(0.02)
    for p in procs:
        p.close()
    return {p.name: p.poll() for p in procs}


def cpu_seconds(pid: int | None = None) -> float | None:
    """User + system CPU seconds of a process (all threads) from ``/proc/<pid>/stat``."""
    if pid is None:
        t = os.times()
        return t.user + t.system
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def cpu_snapshot(procs: Sequence[NodeProcess]) -> tuple[float, dict[str, float | None]]:
    """(monotonic time, CPU seconds per node and of this process as ``harness``)."""
    cpu = {p.name: cpu_seconds(p.proc.pid) for p in procs}
    cpu["harness"] = cpu_seconds()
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


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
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
