"""
The frame relay of :class:`invpend_ros.tools.netns_parts.link.SplitLink`'s ``relay`` back end.

:func:`relay` copies every Ethernet frame between two interfaces N ms after it arrived
(AF_PACKET sockets, one FIFO per direction, real-time priority when allowed): a wire with a
delay, transparent to ARP, multicast and fragments.  It runs as the only process of the wire
namespace, started as ``python -m invpend_ros.tools.netns relay A B --delay-ms N``.
"""

from __future__ import annotations

import collections
import os
import select
import socket
import time

ETH_P_ALL = 0x0003
SOL_PACKET, PACKET_IGNORE_OUTGOING = 263, 23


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
