"""Where a node process's time goes: the lean executor instrumented with ``perf_counter_ns``.

``INVPEND_EXECUTOR_PROFILE=DIR`` in a node's environment makes
:func:`~invpend_ros.nodes.ros.executor.make_executor` return a :class:`ProfiledExecutor`,
which times, per entity, what :class:`~invpend_ros.nodes.ros.executor.LeanExecutor` does:

* ``wait``: the rcl wait, hot and full (blocked in DDS: idle, or waiting for a peer);
* ``fill``: clearing and refilling the cached wait set (and rebuilding it on a change);
* ``take``: ``take_message`` per topic (DDS take and conversion to a Python message);
* ``callback``: each subscription's and timer's callback, **without** the publishes made
  inside it;
* ``publish``: ``Publisher.publish`` per topic (every publisher of the nodes is wrapped);
* ``fallback``: the fallback ``SingleThreadedExecutor`` serving services, clients and events;
* ``overhead``: the rest of the time inside ``spin_once`` (entity-list comparisons, ready
  lists, the loop itself).

Each is timed in wall time (``perf_counter_ns``) and in the spinning thread's CPU time
(``thread_time_ns``): on a shared machine the wall time of a publish includes being preempted
by the thread it wakes, the CPU time does not.  The window is from the first to the last
callback on a loop topic (``measurement``,
``state_estimate``, ``force``, ``true_state``): waits after the last one (the idle end of
the run) are not counted; everything before the first is dropped.  On :meth:`shutdown` the
process writes ``DIR/profile-<node names>-<pid>.json`` (:meth:`ProfiledExecutor.report`);
``invpend_ros.bench.profile`` turns those files into per-step tables.  The timing itself
costs ~1–2 µs per timed call (``thread_time_ns`` is a system call).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from time import perf_counter_ns, thread_time_ns
from typing import Any, Callable

from invpend_ros import interface as ifc
from invpend_ros.nodes.ros.executor import LeanExecutor, _WaitSet

_LOOP = (ifc.MEASUREMENT, ifc.STATE_ESTIMATE, ifc.FORCE, ifc.TRUE_STATE)
#: The timed phases, as in the module docstring.
PHASES = ("wait", "fill", "take", "callback", "publish", "fallback")


def _now() -> tuple[int, int]:
    """(wall, this thread's CPU) in ns."""
    return perf_counter_ns(), thread_time_ns()


class Tally:
    """Counts, wall nanoseconds and CPU nanoseconds (of the spinning thread) per key."""

    def __init__(self) -> None:
        self.data: dict[str, list[int]] = {}

    def add(self, key: str, t0: tuple[int, int], t1: tuple[int, int],
            less: tuple[int, int] = (0, 0)) -> None:
        """Count the interval ``t0``..``t1`` (:func:`_now`) under ``key``, less ``less``."""
        entry = self.data.get(key)
        if entry is None:
            entry = self.data[key] = [0, 0, 0]
        entry[0] += 1
        entry[1] += t1[0] - t0[0] - less[0]
        entry[2] += t1[1] - t0[1] - less[1]

    def merge(self, other: "Tally") -> None:
        for key, values in other.data.items():
            entry = self.data.setdefault(key, [0, 0, 0])
            for i, v in enumerate(values):
                entry[i] += v

    def total(self, i: int) -> int:
        """Sum of the wall (``i`` 1) or CPU (``i`` 2) nanoseconds."""
        return sum(v[i] for v in self.data.values())

    def as_dict(self) -> dict[str, dict[str, int]]:
        return {k: {"count": c, "ns": ns, "cpu_ns": cpu}
                for k, (c, ns, cpu) in sorted(self.data.items())}


class _Timed(_WaitSet):
    """A wait set whose fill and rebuild are timed into the executor's ``fill`` tally."""

    tally: Tally | None = None

    def build(self, key: tuple, context: Any) -> None:
        t0 = _now()
        super().build(key, context)
        if self.tally is not None:
            self.tally.add("rebuild", t0, _now())

    def fill(self, wake: Any) -> Any:
        t0 = _now()
        ws = super().fill(wake)
        if self.tally is not None:
            self.tally.add("full" if self.full else "hot", t0, _now())
        return ws


class ProfiledExecutor(LeanExecutor):
    """:class:`LeanExecutor` with every phase timed; see the module docstring."""

    _wait_set_type = _Timed

    def __init__(self, *nodes: Any, out_dir: str | Path, **kwargs: Any) -> None:
        """Spin ``nodes`` as the lean executor does; write the profile to ``out_dir``."""
        self.out_dir = Path(out_dir)
        self._reset()
        self._wrapped: set[int] = set()
        self._names: list[str] = []   # of every node added (the report outlives a removal)
        self._dumped = False
        super().__init__(*nodes, **kwargs)
        self._hot.tally = self._full.tally = self.tallies["fill"]
        self._wrap_publishers()

    def _reset(self) -> None:
        self.tallies = {k: Tally() for k in PHASES}
        self.pending_wait = Tally()   # waits since the last loop callback
        self.spin_calls = 0
        self.first: tuple[int, int] | None = None
        self.last: tuple[int, int] | None = None
        self._publishing = [0, 0]
        for cache in (getattr(self, "_hot", None), getattr(self, "_full", None)):
            if cache is not None:
                cache.tally = self.tallies["fill"]

    def add_node(self, node: Any) -> bool:
        """As :meth:`LeanExecutor.add_node`, and its publishers are timed."""
        added = super().add_node(node)
        if added:
            self._names.append(node.get_name())
            self._hot.tally = self._full.tally = self.tallies["fill"]
            self._wrap_publishers()
        return added

    def _wrap_publishers(self) -> None:
        for node in self.nodes:
            for pub in node.publishers:
                if id(pub) not in self._wrapped:
                    self._wrapped.add(id(pub))
                    pub.publish = self._timed_publish(pub.publish, pub.topic_name)

    def _timed_publish(self, publish: Callable[[Any], None], topic: str) -> Callable[[Any], None]:
        def timed(msg: Any) -> None:
            t0 = _now()
            publish(msg)
            t1 = _now()
            self._publishing[0] += t1[0] - t0[0]
            self._publishing[1] += t1[1] - t0[1]
            self.tallies["publish"].add(topic, t0, t1)
        return timed

    # ----------------------------------------------------------------- timing
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """:meth:`LeanExecutor.spin_once`, counted."""
        self.spin_calls += 1
        super().spin_once(timeout_sec)

    def _wait(self, cache: _WaitSet, timeout_ns: int) -> bool:
        if cache.full:
            self._wrap_publishers()
        return super()._wait(cache, timeout_ns)

    def _rcl_wait(self, ws: Any, timeout_ns: int, full: bool) -> None:
        t0 = _now()
        ws.wait(timeout_ns)
        self.pending_wait.add("full" if full else "hot", t0, _now())

    def _run_timer(self, handle: Any, tmr: Any) -> None:
        handle.call_timer()
        self._timed_call(f"timer {tmr.timer_period_ns * 1e-9:g} s", tmr.callback, ())

    def _run_subscription(self, handle: Any, sub: Any) -> None:
        t0 = _now()
        taken = handle.take_message(sub.msg_type, sub.raw)
        t1 = _now()
        topic = sub.topic_name
        if topic.rsplit("/", 1)[-1] in _LOOP:
            self._loop_callback(t0)
        self.tallies["take"].add(topic, t0, t1)
        if taken is not None:
            args = (taken[0],) if sub._callback_type is sub.CallbackType.MessageOnly else taken
            self._timed_call(topic, sub.callback, args)

    def _timed_call(self, key: str, callback: Callable[..., Any], args: tuple) -> None:
        before = tuple(self._publishing)
        t0 = _now()
        try:
            callback(*args)
        finally:
            pub = self._publishing
            self.tallies["callback"].add(key, t0, _now(), (pub[0] - before[0],
                                                           pub[1] - before[1]))

    def _serve(self, count: int) -> None:
        t0 = _now()
        super()._serve(count)
        self.tallies["fallback"].add("serve", t0, _now())

    def _loop_callback(self, now: tuple[int, int]) -> None:
        """Open the window on the first loop message; on later ones commit the waits before."""
        if self.first is None:
            self._reset()
            self.first = now
        else:
            self.tallies["wait"].merge(self.pending_wait)
        self.pending_wait = Tally()
        self.last = now

    # ----------------------------------------------------------------- report
    def report(self) -> dict[str, Any]:
        """Return the profile so far: per-phase tallies and the window (see the module).

        ``overhead_ns`` (``overhead_cpu_ns``) is the window's wall (CPU) time less every timed
        part's (for the harness's recorder, whose thread also checks the run between spins,
        that includes the check).
        """
        t = self.tallies
        first, last = self.first or (0, 0), self.last or (0, 0)
        window, window_cpu = last[0] - first[0], last[1] - first[1]
        return {"pid": os.getpid(), "nodes": list(self._names),
                "window_ns": window, "window_cpu_ns": window_cpu,
                "spin_calls": self.spin_calls, "period_ns": self.period_ns,
                **{k: v.as_dict() for k, v in t.items()},
                "overhead_ns": window - sum(t[k].total(1) for k in PHASES),
                "overhead_cpu_ns": window_cpu - sum(t[k].total(2) for k in PHASES)}

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Write the profile once, then shut down as :meth:`LeanExecutor.shutdown`."""
        if not self._dumped and self._names:
            self._dumped = True
            names = "+".join(self._names)
            self.out_dir.mkdir(parents=True, exist_ok=True)
            path = self.out_dir / f"profile-{names}-{os.getpid()}.json"
            path.write_text(json.dumps(self.report(), indent=1) + "\n")
        return super().shutdown(timeout_sec)
