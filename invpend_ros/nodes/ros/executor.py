"""A lean single-threaded spin loop for one or more nodes (the loop nodes' executor).

Why: with rclpy 7 each callback dispatched by ``SingleThreadedExecutor`` costs about 90 µs on
the benchmark machine for our nodes (see ``docs/benchmarks.md``): every wait rebuilds the wait
set in Python (entities filtered, context managers entered, a new ``WaitSet``), every callback
becomes a ``Task`` around a coroutine, and the executor's guard condition is triggered twice
per callback, which wakes the next wait at once for another full rebuild that finds nothing.
And a loop node carries far more entities than its loop needs: a lifecycle node has ~13
services (parameters, lifecycle, reset) and ~15 QoS event handlers; re-adding them to every
wait cost 1.3 ms of a 3.3 ms lockstep step with the three nodes in one process (issue 17).

:class:`LeanExecutor` spins any number of nodes of one context in the calling thread, in two
kinds of wait:

* the **hot wait**, nearly every time: only the *subscriptions* and *timers* of its nodes and a
  guard condition of its own, which :meth:`LeanExecutor.request_stop` (from the signal
  watcher, :mod:`invpend_ros.nodes.ros.shutdown`) and the context's on-shutdown callback
  trigger, so that a stop request from another thread wakes it;
* the **full wait**, at least every :data:`SERVICE_PERIOD` (20 ms): everything, as before —
  subscriptions, timers, services (parameters, lifecycle, reset), clients, guard conditions of
  the nodes and waitables such as QoS event handlers — with a zero timeout.  The hot wait's
  timeout is capped at the next full wait, so an idle loop still serves a ``ros2 param set``,
  a ``ros2 lifecycle set`` or the dashboard's reset within :data:`SERVICE_PERIOD` (plus the
  callback that may be running: the nodes' callbacks are short).

In both, ready **subscriptions** and **timers** are taken and their callbacks called directly
(as rclpy's ``_take_subscription`` / ``_take_timer`` do, without the Task); anything else that
is ready (a service request, a QoS event, a client response, a guard condition) is handed to a
regular ``SingleThreadedExecutor`` that sees only those entities of the nodes (not their
subscriptions and timers), all that one zero-timeout wait of it finds.  Each wait set is
cached and rebuilt only when a node created or destroyed something: its entity lists are
compared at every full wait, and before a hot one only once rclpy's ``Node._wake_executor``
said that something changed (:meth:`LeanExecutor.wake`).
The two wait sets are never waited on at the same time (one thread), as rmw requires of an
entity in two wait sets.

Single-threaded only; callback groups are irrelevant there.  :func:`make_executor` is how the
nodes, the harness's recorder and the benchmark floor get theirs; ``INVPEND_EXECUTOR=rclpy`` in
the environment gives them rclpy's ``SingleThreadedExecutor`` instead (for comparisons),
``INVPEND_SERVICE_PERIOD=S`` another service period (0: a full wait every time, the behaviour
before issue 17), and ``INVPEND_EXECUTOR_PROFILE=DIR`` the instrumented executor of
:mod:`invpend_ros.nodes.ros.executor_profile`.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any, Iterable

from rclpy.executors import ExternalShutdownException, ShutdownException
from rclpy.executors import SingleThreadedExecutor, TimeoutException
from rclpy.exceptions import InvalidHandle
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly

#: Seconds between two full waits at most: how long a service request (``ros2 param set``,
#: ``ros2 lifecycle set``, a reset), a client's response or a QoS event may wait while the hot
#: path runs.  Measured on the benchmark machine with the lockstep loop running flat out
#: (docs/benchmarks.md): GetParameters answered in 12–14 ms p50, 24–27 ms p99 (2.7 / 8.8 ms
#: when every wait was a full one); a full wait costs ~0.1 ms of CPU per node (~0.2 ms for
#: the three composed), so 20 ms keeps it near 1 % of a core.
SERVICE_PERIOD = 0.020


def service_period() -> float:
    """Return :data:`SERVICE_PERIOD`, or ``INVPEND_SERVICE_PERIOD`` (s) when that is set."""
    text = os.environ.get("INVPEND_SERVICE_PERIOD", "")
    try:
        return max(float(text), 0.0) if text else SERVICE_PERIOD
    except ValueError:
        return SERVICE_PERIOD


class _WaitSet:
    """A cached rcl wait set over some entities of some nodes; rebuilt when they change."""

    def __init__(self, full: bool) -> None:
        self.full = full
        #: the entity lists may have changed: compare them before the next wait
        self.dirty = True
        self.key: tuple | None = None
        self.ws: Any = None
        self.subs: list = []
        self.timers: list = []
        self.services: list = []
        self.clients: list = []
        self.guards: list = []
        self.guard_pointers: set = set()
        self.waitables: list = []

    def entities(self, nodes: Iterable[Node]) -> tuple:
        subs, timers = [], []
        for n in nodes:
            subs.extend(n.subscriptions)
            timers.extend(n.timers)
        if not self.full:
            return subs, timers
        services, clients, guards, waitables = [], [], [], []
        for n in nodes:
            services.extend(n.services)
            clients.extend(n.clients)
            guards.extend(n.guards)
            waitables.extend(n.waitables)
        return subs, timers, services, clients, guards, waitables

    def build(self, key: tuple, context: Any) -> None:
        subs, timers = key[:2]
        services, clients, guards, waitables = key[2:] if self.full else ([], [], [], [])
        counts = [len(subs), len(guards) + 1, len(timers), len(clients), len(services), 0]
        for w in waitables:
            e = w.get_num_entities()
            counts[0] += e.num_subscriptions
            counts[1] += e.num_guard_conditions
            counts[2] += e.num_timers
            counts[3] += e.num_clients
            counts[4] += e.num_services
            counts[5] += e.num_events
        self.release()
        self.ws = _rclpy.WaitSet(*counts, context.handle)
        self.key = key
        self.subs = [(s.handle.pointer, s.handle, s) for s in subs]
        self.timers = [(t.handle.pointer, t.handle, t) for t in timers]
        self.services = [s.handle for s in services]
        self.clients = [c.handle for c in clients]
        self.guards = [g.handle for g in guards]
        self.guard_pointers = {h.pointer for h in self.guards}
        self.waitables = waitables

    def fill(self, wake: Any) -> Any:
        ws = self.ws
        ws.clear_entities()
        for _, handle, _ in self.subs:
            ws.add_subscription(handle)
        for _, handle, _ in self.timers:
            ws.add_timer(handle)
        for handle in self.services:
            ws.add_service(handle)
        for handle in self.clients:
            ws.add_client(handle)
        for handle in self.guards:
            ws.add_guard_condition(handle)
        ws.add_guard_condition(wake)
        for w in self.waitables:
            w.add_to_wait_set(ws)
        return ws

    def others_ready(self, ws: Any) -> int:
        """How many non-hot entities are ready (full wait only)."""
        n = len(ws.get_ready_entities("service")) + len(ws.get_ready_entities("client"))
        if self.guards:
            mine = self.guard_pointers
            n += sum(1 for p in ws.get_ready_entities("guard_condition") if p in mine)
        return n + sum(1 for w in self.waitables if w.is_ready(ws))

    def release(self) -> None:
        """Destroy the rcl wait set now, while the context and the entities still exist.

        (rclpy's executor builds one per wait inside ``with`` blocks; a cached one left to the
        garbage collector may outlive the context at exit and crash in its destructor.)
        """
        ws, self.ws = self.ws, None
        self.key, self.dirty = None, True
        if ws is not None:
            ws.clear_entities()
            ws.destroy_when_not_in_use()


class _NonHot:
    """What the fallback executor sees of a node: all but its subscriptions and timers.

    (Else the fallback, which yields a node's ready timers and subscriptions before its
    services, spends its ``spin_once(0)`` on a loop message while a request waits: with the
    loop always busy, a parameter set then waited several service periods.)
    """

    subscriptions = timers = ()

    def __init__(self, node: Node) -> None:
        self.node = node
        self.executor: Any = None   # set by the fallback's add_node; the node keeps its own

    @property
    def services(self) -> Iterable[Any]:
        return self.node.services

    @property
    def clients(self) -> Iterable[Any]:
        return self.node.clients

    @property
    def guards(self) -> Iterable[Any]:
        return self.node.guards

    @property
    def waitables(self) -> Iterable[Any]:
        return self.node.waitables

    @property
    def context(self) -> Any:
        return self.node.context


class LeanExecutor:
    """Spin nodes with cached hot and full wait sets; see the module docstring."""

    _wait_set_type = _WaitSet

    def __init__(self, *nodes: Node, context: Any = None,
                 period: float | None = None) -> None:
        """Prepare to spin ``nodes`` (all in one context: ``context``, else the first's).

        ``period``: seconds between full waits (default :func:`service_period`).
        """
        self.nodes: list[Node] = []
        self.context = context if context is not None else nodes[0].context
        self.fallback = SingleThreadedExecutor(context=self.context)
        self._wake_gc: GuardCondition | None = GuardCondition(None, None, self.context)
        self._wake_handle = self._wake_gc.handle
        self._wake_lock = threading.Lock()   # _wake runs in the signal watcher's thread
        self._stop = False
        self.context.on_shutdown(self._wake)
        self.period_ns = int(1e9 * (service_period() if period is None else period))
        self._next_full = 0   # the first wait is a full one
        self._hot, self._full = self._wait_set_type(False), self._wait_set_type(True)
        self._proxies: dict[Node, _NonHot] = {}
        for node in nodes:
            self.add_node(node)

    # ------------------------------------------------------------------ nodes
    def add_node(self, node: Node) -> bool:
        """Spin ``node`` too (same context); True if it was added."""
        if node in self.nodes:
            return False
        self.nodes.append(node)
        self._proxies[node] = proxy = _NonHot(node)
        self.fallback.add_node(proxy)
        node.executor = self   # so that node._wake_executor() wakes this one
        self._next_full = 0
        return True

    def get_nodes(self) -> list[Node]:
        """Return the nodes spun."""
        return list(self.nodes)

    def remove_node(self, node: Node) -> None:
        """Stop spinning ``node``; with none left, spins only wait for their timeout."""
        if node in self.nodes:
            self.nodes.remove(node)
            self.fallback.remove_node(self._proxies.pop(node))
            self._hot.release()
            self._full.release()
            if node.executor is self:
                node.executor = None

    # ------------------------------------------------------------------- spin
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait (at most ``timeout_sec``; None: until something) and run what is ready.

        Returns after the first wait that ran something, was woken by :meth:`request_stop`,
        or when the timeout is over.
        """
        if not self.period_ns:   # every wait a full one, blocking (the behaviour before)
            self._wait(self._full, -1 if timeout_sec is None else int(timeout_sec * 1e9))
            return
        now = time.monotonic_ns()
        deadline = None if timeout_sec is None else now + max(int(timeout_sec * 1e9), 0)
        while True:
            if now >= self._next_full:
                self._next_full = now + self.period_ns
                if self._wait(self._full, 0):
                    return
                now = time.monotonic_ns()
            wait_ns = self._next_full - now
            if deadline is not None:
                wait_ns = min(wait_ns, deadline - now)
            if self._wait(self._hot, max(wait_ns, 0)) or self._stop:
                return
            now = time.monotonic_ns()
            if deadline is not None and now >= deadline:
                return

    def _wait(self, cache: _WaitSet, timeout_ns: int) -> bool:
        """One wait on ``cache``'s entities; run what is ready; True if anything ran.

        The entity lists are compared at every full wait, and at a hot wait only after a node
        created or destroyed something (rclpy's ``Node._wake_executor`` calls :meth:`wake`).
        """
        if cache.full or cache.dirty:
            cache.dirty = False
            key = cache.entities(self.nodes)
            if key != cache.key:
                cache.build(key, self.context)
                self._hot.dirty = True
        ws = cache.fill(self._wake_handle)
        self._rcl_wait(ws, timeout_ns, cache.full)
        if not self.context.ok():
            raise ExternalShutdownException()
        ran = False
        try:
            ready_timers = ws.get_ready_entities("timer")
            if ready_timers:
                for ptr, handle, tmr in cache.timers:
                    if ptr in ready_timers and handle.is_timer_ready():
                        self._run_timer(handle, tmr)
                        ran = True
            ready_subs = ws.get_ready_entities("subscription")
            if ready_subs:
                for ptr, handle, sub in cache.subs:
                    if ptr in ready_subs:
                        self._run_subscription(handle, sub)
                        ran = True
        except InvalidHandle:   # destroyed by a callback of this very wait: the rest waits
            cache.dirty = ran = True
        if cache.full:
            others = cache.others_ready(ws)
            if others:
                self._serve(others)
                ran = True
        return ran

    # ------------------------------------------- what the profiler times
    def _rcl_wait(self, ws: Any, timeout_ns: int, full: bool) -> None:
        ws.wait(timeout_ns)

    def _run_timer(self, handle: Any, tmr: Any) -> None:
        handle.call_timer()
        tmr.callback()

    def _run_subscription(self, handle: Any, sub: Any) -> None:
        taken = handle.take_message(sub.msg_type, sub.raw)
        if taken is not None:
            if sub._callback_type is _MESSAGE_ONLY:
                sub.callback(taken[0])
            else:
                sub.callback(*taken)

    def _serve(self, count: int) -> None:
        """Run every ready non-hot entity (``count`` seen) through the fallback executor.

        One fresh ``_wait_for_ready_callbacks(0)`` generator, run to its end: rclpy's own
        handlers (Task, take, callback, response) for all that one zero-timeout wait found.
        Not ``spin_once(0)``: it keeps its generator between calls, so a later call first
        finishes the stale one and then times out, serving nothing — a request then waited
        one more service period.
        """
        try:
            for handler, _entity, _node in self.fallback._wait_for_ready_callbacks(0):
                handler()
                if handler.exception() is not None:
                    raise handler.exception()
        except (TimeoutException, ShutdownException):
            pass

    # ------------------------------------------------------------------- stop
    def _wake(self) -> None:
        """Wake the wait (from :meth:`request_stop` or the context's on-shutdown callback)."""
        with self._wake_lock:
            if self._wake_gc is not None:
                self._wake_gc.trigger()

    def wake(self) -> None:
        """Wake the current wait (rclpy's ``Node._wake_executor``: an entity came or went)."""
        self._hot.dirty = True
        self._wake()

    def request_stop(self) -> None:
        """Make :meth:`spin` return after the current wait (thread-safe)."""
        self._stop = True
        self._wake()

    def spin(self) -> None:
        """Spin until :meth:`request_stop`; ExternalShutdownException if the context ends."""
        while not self._stop:
            if not self.context.ok():
                raise ExternalShutdownException()
            self.spin_once()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Release the guard condition, the wait sets and the fallback executor (idempotent)."""
        with self._wake_lock:
            gc, self._wake_gc = self._wake_gc, None
        try:
            self._hot.release()
            self._full.release()
            self._hot = self._wait_set_type(False)
            self._full = self._wait_set_type(True)
            if gc is not None:
                gc.destroy()
        finally:
            done = self.fallback.shutdown(timeout_sec)
        return done


class RclpyExecutor(SingleThreadedExecutor):
    """rclpy's SingleThreadedExecutor with :meth:`request_stop` (``INVPEND_EXECUTOR=rclpy``)."""

    def __init__(self, context: Any) -> None:
        """Executor in ``context``."""
        super().__init__(context=context)
        self._stop = False

    def request_stop(self) -> None:
        """Make :meth:`spin` return within 0.1 s (thread-safe)."""
        self._stop = True

    def spin(self) -> None:
        """Spin until :meth:`request_stop` or the end of the context.

        (rclpy's wait goes on waiting when only its wake guard condition fired, so the stop
        flag is polled every 0.1 s.)
        """
        while not self._stop and self.context.ok():
            self.spin_once(timeout_sec=0.1)


def make_executor(*nodes: Node, kind: str | None = None) -> LeanExecutor | RclpyExecutor:
    """Return the executor spinning ``nodes`` (one context): ``lean`` (default) or ``rclpy``.

    ``kind`` None reads ``INVPEND_EXECUTOR`` from the environment; with
    ``INVPEND_EXECUTOR_PROFILE`` set the lean one is the instrumented
    :class:`~invpend_ros.nodes.ros.executor_profile.ProfiledExecutor`.
    """
    if (kind or os.environ.get("INVPEND_EXECUTOR", "lean")) == "rclpy":
        executor = RclpyExecutor(nodes[0].context)
        for node in nodes:
            executor.add_node(node)
        return executor
    if os.environ.get("INVPEND_EXECUTOR_PROFILE"):
        from invpend_ros.nodes.ros.executor_profile import ProfiledExecutor
        return ProfiledExecutor(*nodes, out_dir=os.environ["INVPEND_EXECUTOR_PROFILE"])
    return LeanExecutor(*nodes)


def tighten_timer_slack(ns: int = 1) -> bool:
    """Set this process's timer slack to ``ns`` (Linux ``PR_SET_TIMERSLACK``); True if done.

    The default slack (50 µs) is added to every timed wait of the process: the plant's tick
    and every wait with a finite or zero timeout, which Fast DDS turns into a timed futex wait
    (``docs/benchmarks.md``: a zero-timeout wait costs about 85 µs with the default slack, 47
    µs with 1 ns, on the benchmark machine).  Threads created afterwards inherit it.
    """
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, ctypes.c_ulong(ns), 0, 0, 0) == 0  # 29: PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False
