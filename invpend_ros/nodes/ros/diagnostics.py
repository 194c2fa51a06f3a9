"""The ``<node>: loop`` status on ``/diagnostics`` and the statistics that feed it."""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from invpend_ros import interface
from invpend_ros.nodes.ros.qos import DEFAULT_QOS

Report = Callable[[float], tuple[int, str, Mapping[str, Any]]]


def steady_clock() -> Clock:
    """Return a wall (steady) clock for timeouts and diagnostics, whatever use_sim_time says."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class Diagnostics:
    """Publishes one ``<node>: loop`` DiagnosticStatus on ``/diagnostics`` at 1 Hz wall time.

    ``keys`` are the keys the contract gives this node (``interface.DIAGNOSTICS_KEYS``): the
    values are published in that order, and a report with other keys is a programming error
    (KeyError / ValueError from the timer), so the contract cannot drift unnoticed.
    """

    def __init__(self, node: Node, report: Report, keys: Sequence[str]) -> None:
        """``report(dt)`` returns (level, message, key/values) for the last ``dt`` wall seconds."""
        self._node = node
        self._report = report
        self._keys = tuple(keys)
        self._pub = node.create_publisher(DiagnosticArray, interface.DIAGNOSTICS, DEFAULT_QOS)
        self._last = time.perf_counter()
        self._timer = node.create_timer(interface.DIAGNOSTICS_PERIOD, self._tick,
                                        clock=steady_clock())

    def _tick(self) -> None:
        now = time.perf_counter()
        level, message, values = self._report(now - self._last)
        self._last = now
        if len(values) != len(self._keys):
            extra = sorted(set(values) - set(self._keys))
            raise ValueError(f"diagnostics keys not in the contract: {extra}")
        node = self._node
        status = DiagnosticStatus(level=bytes([level]),
                                  name=interface.status_name(node.get_name()),
                                  message=message, hardware_id=node.get_fully_qualified_name())
        status.values = [KeyValue(key=k, value=_fmt(values[k])) for k in self._keys]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = node.get_clock().now().to_msg()
        self._pub.publish(msg)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.ndarray):
        return " ".join(f"{x:.6g}" for x in v.ravel())
    return str(v)


class RecentStats:
    """Ring buffer of recent samples for cheap percentiles in diagnostics."""

    def __init__(self, size: int = 1000) -> None:
        """Empty buffer of ``size`` samples."""
        self._buf = np.zeros(size)
        self._n = 0

    def add(self, value: float) -> None:
        """Record one sample."""
        self._buf[self._n % self._buf.size] = value
        self._n += 1

    def percentiles(self, *q: float) -> list[float]:
        """Percentiles of the samples held (NaN when empty)."""
        if self._n == 0:
            return [float("nan")] * len(q)
        return [float(v) for v in np.percentile(self._buf[:min(self._n, self._buf.size)], q)]


class RunHistogram:
    """Run-wide distribution of a latency in 1 µs bins (0 to ``max_s``), plus the exact max.

    ``add`` is one index increment, so it can run every step; percentiles are computed only
    when asked (diagnostics, 1 Hz).  Values beyond ``max_s`` count in the last bin.
    """

    def __init__(self, max_s: float = 0.1) -> None:
        """Empty histogram up to ``max_s`` seconds."""
        self._bins = np.zeros(int(round(max_s * 1e6)) + 1, dtype=np.int64)
        self._last = self._bins.size - 1
        self.count = 0
        self.max = float("nan")

    def add(self, seconds: float) -> None:
        """Record one sample (s)."""
        us = int(seconds * 1e6)
        self._bins[us if 0 <= us < self._last else (0 if us < 0 else self._last)] += 1
        self.count += 1
        if not seconds <= self.max:   # also true while max is NaN
            self.max = seconds

    def percentiles(self, *q: float) -> list[float]:
        """Percentiles in s (upper edge of the 1 µs bin; NaN when empty)."""
        if self.count == 0:
            return [float("nan")] * len(q)
        cum = np.cumsum(self._bins)
        idx = np.searchsorted(cum, [max(1, math.ceil(v / 100.0 * self.count)) for v in q])
        return [float(i + 1) * 1e-6 for i in idx]
