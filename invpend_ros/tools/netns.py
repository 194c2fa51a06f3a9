r"""
The loop split across two network namespaces joined by a delayed link: two hosts on one machine.

The plant (and the harness's recorder) run in namespace ``<tag>p``, the estimator and the
controller in ``<tag>c``.  The two are joined by a veth link, 10.231.0.1/30 (plant side) ↔
10.231.0.2/30; both namespaces bring up ``lo`` and have no other interface and no route
anywhere else, so no packet leaves them.  DDS discovers over the link: the processes in the
namespaces get ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (multicast discovery on the link) and
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (see below).

One-way delay, two back ends (``backend``):

* ``netem`` — the veth pair joins the two namespaces directly and each end gets
  ``tc qdisc add dev <veth> root netem delay <N>ms``;
* ``relay`` — for kernels without ``sch_netem`` (CONFIG_NET_SCH_NETEM unset, as on the
  machine this was written on): each namespace's veth ends in a third, address-less
  namespace ``<tag>w`` whose only process, :func:`relay`, copies every Ethernet frame from
  one side to the other N ms after it arrived (AF_PACKET sockets, one FIFO per direction,
  real-time priority when allowed).  It is a wire with a delay, transparent to ARP, multicast
  and fragments; TX checksum offload is switched off on the two endpoint veths so that the
  frames it copies carry complete checksums.

Why UDPv4 only: Fast DDS uses shared memory between participants it believes are on the same
host, and namespaces on one machine share ``/dev/shm`` and the host name.  Measured, it does
not do so across these namespaces (10 ms each way with the default transports: latency p50
24.8 ms, the two crossings plus computing), but pinning the namespaced processes to UDPv4
makes sure that no sample can skip the link and its delay, as between real hosts.

Everything is removed on the way out (:class:`SplitLink` is a context manager; SIGTERM and
SIGINT end it through the same path): the relay, any process left in the namespaces (they
are this run's), the namespaces (which deletes their veths).

CLI::

    python -m invpend_ros.tools.netns check
    python -m invpend_ros.tools.netns run --params-file config/single.yaml --delay-ms 5 \
        --duration 15 [--time-mode lockstep] [--set NODE.PARAM=VALUE ...]
    python -m invpend_ros.tools.netns sweep --configs single,double --delays 0,2,5,10,20,40

Needs root (network namespaces) and iproute2 (``ip``; ``tc`` for netem).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

PLANT_ADDR, CONTROL_ADDR = "10.231.0.1/30", "10.231.0.2/30"
ETH_P_ALL = 0x0003
SOL_PACKET, PACKET_IGNORE_OUTGOING = 263, 23
SIOCETHTOOL, ETHTOOL_STXCSUM = 0x8946, 0x00000017


class NetnsError(RuntimeError):
    """Setting up the namespaces failed; the message is one line."""


def _run(cmd: Sequence[str], check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(list(cmd), capture_output=True, text=True)
    if check and p.returncode != 0:
        err = (p.stderr or p.stdout).strip().splitlines()
        raise NetnsError(f"{' '.join(cmd)}: {err[-1] if err else f'exit {p.returncode}'}")
    return p


def _ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    return _run(["ip", *(("-n", ns) if ns else ()), *args], check)


# ------------------------------------------------------------------ capability
def unavailable() -> str | None:
    """Why namespaces cannot be made here (one line), or None when they can."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (run as root, or in a privileged container)"
    if shutil.which("ip") is None:
        return "iproute2 is not installed (apt-get install -y iproute2)"
    probe = f"ipx{os.getpid()}probe"
    try:
        _ip("netns", "add", probe)
        _ip("link", "add", "name", "vprobe0", "netns", probe, "type", "veth", "peer", "name",
            "vprobe1", "netns", probe)
    except NetnsError as exc:
        return f"cannot create a network namespace with a veth pair: {exc}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


def netem_available() -> tuple[bool, str]:
    """(whether ``tc qdisc … netem delay`` works, the reason when not)."""
    if shutil.which("tc") is None:
        return False, "tc (iproute2) is not installed"
    probe = f"ipx{os.getpid()}netem"
    try:
        _ip("netns", "add", probe)
        _ip("link", "add", "name", "vprobe0", "netns", probe, "type", "veth", "peer", "name",
            "vprobe1", "netns", probe)
        p = _run(["tc", "-n", probe, "qdisc", "add", "dev", "vprobe0", "root", "netem", "delay",
                  "1ms"], check=False)
        if p.returncode != 0:
            return False, f"tc netem: {(p.stderr or p.stdout).strip()} (kernel without sch_netem)"
        return True, ""
    except NetnsError as exc:
        return False, str(exc)
    finally:
        _ip("netns", "del", probe, check=False)


def _tx_checksum_off(ifname: str) -> None:
    """``ethtool -K <ifname> tx off`` through the ioctl (ethtool itself may be missing)."""
    import array
    import fcntl
    value = array.array("I", [ETHTOOL_STXCSUM, 0])
    addr, _ = value.buffer_info()
    ifreq = struct.pack("16sP", ifname.encode(), addr) + bytes(16)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        fcntl.ioctl(s.fileno(), SIOCETHTOOL, ifreq)


# ------------------------------------------------------------------- the link
class SplitLink:
    """Two namespaces (plant ``<tag>p``, control ``<tag>c``) joined by a link with a delay."""

    def __init__(self, delay_ms: float = 0.0, backend: str = "auto",
                 tag: str | None = None, loss_percent: float = 0.0) -> None:
        """Describe the link (one-way delay, frame loss); nothing is created before enter."""
        if delay_ms < 0 or not 0 <= loss_percent < 100:
            raise ValueError("delay_ms: must be >= 0; loss_percent: in [0, 100)")
        self.delay_ms = float(delay_ms)
        self.loss_percent = float(loss_percent)
        self.tag = tag or f"ipx{os.getpid() % 100000}"
        self.plant_ns, self.control_ns, self.wire_ns = (f"{self.tag}p", f"{self.tag}c",
                                                        f"{self.tag}w")
        self.backend = backend
        self._relay: subprocess.Popen | None = None
        self._created: list[str] = []

    def exec_prefix(self, side: str) -> list[str]:
        """Command prefix that runs a program in the ``plant`` or ``control`` namespace."""
        return ["ip", "netns", "exec", self.plant_ns if side == "plant" else self.control_ns]

    def __enter__(self) -> "SplitLink":
        """Create and configure everything; on any failure remove what was made, re-raise."""
        reason = unavailable()
        if reason:
            raise NetnsError(reason)
        if self.backend == "auto":
            self.backend = "netem" if netem_available()[0] else "relay"
        previous = {signal.SIGTERM: signal.getsignal(signal.SIGTERM)}
        signal.signal(signal.SIGTERM, _raise_interrupt)
        self._previous_signals = previous
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        """Remove everything (also after an exception)."""
        self.close()

    def _add_ns(self, name: str) -> None:
        _ip("netns", "del", name, check=False)  # a leftover of a crashed run of the same tag
        _ip("netns", "add", name)
        self._created.append(name)
        _ip("link", "set", "lo", "up", ns=name)

    def _create(self) -> None:
        p, c, w = self.plant_ns, self.control_ns, self.wire_ns
        self._add_ns(p)
        self._add_ns(c)
        if self.backend == "netem":
            _ip("link", "add", "name", "veth0", "netns", p, "type", "veth", "peer", "name",
                "veth0", "netns", c)
        else:
            self._add_ns(w)
            _ip("link", "add", "name", "veth0", "netns", p, "type", "veth", "peer", "name", "wp",
                "netns", w)
            _ip("link", "add", "name", "veth0", "netns", c, "type", "veth", "peer", "name", "wc",
                "netns", w)
            for dev in ("wp", "wc"):
                _ip("link", "set", dev, "promisc", "on", "up", ns=w)
        for ns, addr in ((p, PLANT_ADDR), (c, CONTROL_ADDR)):
            _ip("addr", "add", addr, "dev", "veth0", ns=ns)
            _ip("link", "set", "veth0", "up", ns=ns)
            _ip("route", "add", "224.0.0.0/4", "dev", "veth0", ns=ns)  # DDS discovery
            if self.backend == "netem" and (self.delay_ms > 0 or self.loss_percent > 0):
                _run(["tc", "-n", ns, "qdisc", "add", "dev", "veth0", "root", "netem",
                      "delay", f"{self.delay_ms:g}ms", "loss", f"{self.loss_percent:g}%"])
            if self.backend == "relay":
                _run(["ip", "netns", "exec", ns, sys.executable, "-c",
                      "from invpend_ros.tools.netns import _tx_checksum_off as f; "
                      "f('veth0')"])
        if self.backend == "relay":
            self._relay = subprocess.Popen(
                ["ip", "netns", "exec", w, sys.executable, "-m", "invpend_ros.tools.netns",
                 "relay", "wp", "wc", "--delay-ms", f"{self.delay_ms:g}",
                 "--loss-percent", f"{self.loss_percent:g}"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                env=_python_env(), start_new_session=True)
            line = self._relay.stdout.readline() if self._relay.stdout else ""
            if not line.startswith("ready"):
                err = self._relay.stderr.read() if self._relay.stderr else ""
                raise NetnsError(f"relay did not start: {line.strip()} {err.strip()[-300:]}")

    def close(self) -> None:
        """Stop the relay and what is left in the namespaces, delete the namespaces."""
        if self._relay is not None and self._relay.poll() is None:
            self._relay.terminate()
            try:
                self._relay.wait(3.0)
            except subprocess.TimeoutExpired:
                self._relay.kill()
                self._relay.wait()
        self._relay = None
        for ns in reversed(self._created):
            pids = _ip("netns", "pids", ns, check=False).stdout.split()
            for pid in pids:  # only this run's processes can be in this run's namespaces
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", ns, check=False)
        self._created.clear()
        for sig, handler in getattr(self, "_previous_signals", {}).items():
            signal.signal(sig, handler)
        self._previous_signals = {}


def _raise_interrupt(signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _python_env() -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(
        os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def split_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment of the processes inside the namespaces (see the module docstring)."""
    env = _python_env()
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env.pop("ROS_STATIC_PEERS", None)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    return env


# ------------------------------------------------------------------------ relay
def relay(a: str, b: str, delay_s: float, loss: float = 0.0, seed: int = 0) -> None:
    """Copy Ethernet frames between interfaces a and b, each ``delay_s`` after its arrival.

    With ``loss`` > 0 each frame is dropped with that probability (independently).
    """
    import random
    rng = random.Random(seed)
    try:  # a late wake-up is added delay: ask for real-time scheduling where allowed
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(30))
    except (AttributeError, OSError, PermissionError):
        pass
    socks = []
    for name in (a, b):
        s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        s.setsockopt(SOL_PACKET, PACKET_IGNORE_OUTGOING, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        s.bind((name, 0))
        s.setblocking(False)
        socks.append(s)
    queues: list[collections.deque] = [collections.deque(), collections.deque()]
    poll = select.poll()
    for s in socks:
        poll.register(s, select.POLLIN)
    fd_side = {s.fileno(): i for i, s in enumerate(socks)}
    stats = {"frames": 0, "dropped": 0}
    print("ready", flush=True)
    while True:
        now = time.monotonic()
        due = [q[0][0] for q in queues if q]
        timeout = None if not due else max(0.0, min(due) - now) * 1e3
        for fd, _ev in poll.poll(timeout):
            side = fd_side[fd]
            while True:
                try:
                    frame = socks[side].recv(65600)
                except BlockingIOError:
                    break
                if loss and rng.random() < loss:
                    stats["dropped"] += 1
                    continue
                queues[1 - side].append((time.monotonic() + delay_s, frame))
        now = time.monotonic()
        for out, q in enumerate(queues):
            while q and q[0][0] <= now:
                _, frame = q.popleft()
                try:
                    socks[out].send(frame)
                    stats["frames"] += 1
                except OSError:
                    stats["dropped"] += 1


# ------------------------------------------------------------------------- runs
def run_split(params_file: Path, delay_ms: float, duration: float, out: Path,
              time_mode: str | None = None, sets: Sequence[str] = (),
              domain_id: int | None = None, backend: str = "auto",
              timeout: float | None = None, nice: int = 0, loss_percent: float = 0.0) -> dict:
    """One harness run with the plant in one namespace and estimator + controller in the other.

    ``nice`` < 0 runs the three nodes under ``nice -n <nice>`` so that other jobs on a shared
    machine delay them less (SCHED_FIFO via ``chrt`` was tried: the Python nodes then spin at
    100 % CPU and never finish discovery).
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


# ------------------------------------------------------------------------- CLI
def _config_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    return Path(__file__).resolve().parents[2] / "config" / f"{name}.yaml"


def main(argv: Sequence[str] | None = None) -> int:
    """``netns`` CLI: check, run, sweep (and the internal relay)."""
    ap = argparse.ArgumentParser(prog="netns", description=__doc__.strip().split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("check", help="say whether namespaces and netem work here")
    r = sub.add_parser("relay", help="(internal) the relay of the wire namespace")
    r.add_argument("a")
    r.add_argument("b")
    r.add_argument("--delay-ms", type=float, default=0.0)
    r.add_argument("--loss-percent", type=float, default=0.0)
    for name in ("run", "sweep"):
        s = sub.add_parser(name)
        s.add_argument("--duration", type=float, default=15.0)
        s.add_argument("--time-mode", choices=("realtime", "lockstep"))
        s.add_argument("--set", dest="sets", action="append", default=[])
        s.add_argument("--domain-id", type=int)
        s.add_argument("--backend", choices=("auto", "netem", "relay"), default="auto")
        s.add_argument("--loss-percent", type=float, default=0.0,
                       help="drop this share of the frames, each direction")
        s.add_argument("--nice", type=int, default=0,
                       help="run the nodes under nice -n N (e.g. -10); 0: as this process")
        s.add_argument("--out", type=Path, default=Path("runs") / time.strftime(
            "netns-%Y%m%d-%H%M%S"))
        if name == "run":
            s.add_argument("--params-file", type=Path, default=_config_path("single"))
            s.add_argument("--delay-ms", type=float, default=0.0)
        else:
            s.add_argument("--configs", default="single,double")
            s.add_argument("--delays", default="0,2,5,10,20,40")
            s.add_argument("--repeat", type=int, default=1, help="runs per point")
            s.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args(argv)
    if args.cmd == "relay":
        relay(args.a, args.b, args.delay_ms / 1e3, args.loss_percent / 100.0)
        return 0
    if args.cmd == "check":
        reason = unavailable()
        ok, why = netem_available() if reason is None else (False, reason)
        print(f"namespaces: {'ok' if reason is None else reason}")
        print(f"netem: {'ok' if ok else why}{'' if ok else ' -> the relay back end is used'}")
        return 0 if reason is None else 1
    try:
        if args.cmd == "run":
            s = run_split(args.params_file, args.delay_ms, args.duration, args.out,
                          args.time_mode, args.sets, args.domain_id, args.backend,
                          nice=args.nice, loss_percent=args.loss_percent)
            print(json.dumps(s, indent=2))
            return 0 if verdict(s) == "balanced" else 1
        rows = []
        for k in range(args.repeat):
            for config in args.configs.split(","):
                for d in (float(v) for v in args.delays.split(",")):
                    s = run_split(_config_path(config), d, args.duration,
                                  args.out / f"{config}-{d:g}ms-{k}", args.time_mode,
                                  args.sets, args.domain_id, args.backend,
                                  nice=args.nice, loss_percent=args.loss_percent)
                    rows.append(row(config, s))
                    print(format_table(rows[-1:]).splitlines()[-1], file=sys.stderr,
                          flush=True)
        rows.sort(key=lambda r: (args.configs.split(",").index(r["config"]), r["delay_ms"]))
        print(format_table(grouped(rows) if args.repeat > 1 else rows))
        for config in args.configs.split(","):
            print(f"{config}: tolerates up to "
                  f"{tolerated([r for r in rows if r['config'] == config])} ms one-way")
        if args.json:
            args.json.write_text(json.dumps(rows, indent=2) + "\n")
    except NetnsError as exc:
        print(f"netns: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
