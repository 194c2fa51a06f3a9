r"""
Two network namespaces joined by a link with a one-way delay: two hosts on one machine.

:class:`SplitLink` makes the plant namespace ``<tag>p`` and the control namespace ``<tag>c``,
joined by a veth link, 10.231.0.1/30 (plant side) ↔ 10.231.0.2/30; both bring up ``lo`` and
have no other interface and no route anywhere else, so no packet leaves them.  The delay
comes from one of two back ends (``backend``):

* ``netem`` — the veth pair joins the two namespaces directly and each end gets
  ``tc qdisc add dev <veth> root netem delay <N>ms``;
* ``relay`` — for kernels without ``sch_netem`` (CONFIG_NET_SCH_NETEM unset): each
  namespace's veth ends in a third, address-less namespace ``<tag>w`` whose only process,
  :func:`invpend_ros.tools.netns_parts.relay.relay`, copies every Ethernet frame to the other side
  N ms after it arrived.  TX checksum offload is switched off on the two endpoint veths so
  that the frames it copies carry complete checksums.

The processes inside get :func:`split_env`: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``
(multicast discovery on the link) and ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: namespaces on one
machine share ``/dev/shm`` and the host name, and pinning the transport to UDPv4 makes sure
that no sample skips the link through shared memory (docs/deployment.md).

Everything is removed on the way out (a context manager; SIGTERM and SIGINT end it through the
same path): the relay, any process left in the namespaces (they are this run's), the
namespaces (which deletes their veths).  Needs root and iproute2 (``ip``; ``tc`` for netem).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
from typing import Any, Sequence

from invpend_ros.tools.harness_parts.processes import with_package_path

PLANT_ADDR, CONTROL_ADDR = "10.231.0.1/30", "10.231.0.2/30"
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


def tx_checksum_off(ifname: str) -> None:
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
                      "from invpend_ros.tools.netns_parts.link import tx_checksum_off as f; "
                      "f('veth0')"])
        if self.backend == "relay":
            self._relay = subprocess.Popen(
                ["ip", "netns", "exec", w, sys.executable, "-m", "invpend_ros.tools.netns",
                 "relay", "wp", "wc", "--delay-ms", f"{self.delay_ms:g}",
                 "--loss-percent", f"{self.loss_percent:g}"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                env=with_package_path(os.environ), start_new_session=True)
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


def split_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment of the processes inside the namespaces (see the module docstring)."""
    env = with_package_path(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env.pop("ROS_STATIC_PEERS", None)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    return env
