"""A lean single-threaded spin loop for one node (the loop nodes' executor).

Why: with rclpy 7 each callback dispatched by ``SingleThreadedExecutor`` costs about 90 µs on
the benchmark machine for our nodes (see ``docs/benchmarks.md``): every wait rebuilds the wait
set in Python (entities filtered, context managers entered, a new ``WaitSet``), every callback
becomes a ``Task`` around a coroutine, and the executor's guard condition is triggered twice
per callback, which wakes the next wait at once for another full rebuild that finds nothing.

:class:`LeanExecutor` keeps rclpy's semantics for everything but the hot path:

* the wait set holds *every* entity of the node (subscriptions, timers, services, clients,
  guard conditions, waitables such as QoS event handlers) plus a guard condition of its own
  that :meth:`LeanExecutor.request_stop` (from the signal watcher,
  :mod:`invpend_ros.nodes.ros.shutdown`) and the context's on-shutdown callback trigger, so
  nothing is starved and a stop request from another thread wakes it;
* ready **subscriptions** and **timers** are taken and their callbacks called directly (as
  rclpy's ``_take_subscription`` / ``_take_timer`` do, without the Task);
* anything else that is ready (a service request such as a parameter change or a reset, a
  QoS event, a client response, a guard condition) is handed to a regular
  ``SingleThreadedExecutor`` that holds the same node, for one ``spin_once(0)``;
* the entity lists are compared each iteration (a few list comparisons) and the wait set is
  rebuilt only when the node created or destroyed something.

Single-threaded only; callback groups are irrelevant there.  :func:`make_executor` is how the
nodes, the harness's recorder and the benchmark floor get theirs; ``INVPEND_EXECUTOR=rclpy`` in
the environment gives them rclpy's ``SingleThreadedExecutor`` instead (for comparisons).
"""

from __future__ import annotations

import os
import threading
from typing import Any

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly


class LeanExecutor:
    """Spin one node with a cached wait set; see the module docstring."""

    def __init__(self, node: Node) -> None:
        """Prepare to spin ``node`` (in its context)."""
        self.node = node
        self.context = node.context
        self.fallback = SingleThreadedExecutor(context=self.context)
        self.fallback.add_node(node)
        self._wake_gc: GuardCondition | None = GuardCondition(None, None, self.context)
        self._wake_lock = threading.Lock()   # _wake runs in the signal watcher's thread
        self._stop = False
        self.context.on_shutdown(self._wake)
        self._key: tuple | None = None
        self._ws: Any = None

    # ---------------------------------------------------------------- wait set
    def _entities(self) -> tuple:
        n = self.node
        return (list(n.subscriptions), list(n.timers), list(n.services), list(n.clients),
                list(n.guards), list(n.waitables))

    def _build(self, key: tuple) -> None:
        subs, timers, services, clients, guards, waitables = key
        events = sum(w.get_num_entities().num_events for w in waitables)
        counts = [len(subs), len(guards) + 1, len(timers), len(clients), len(services), events]
        for w in waitables:
            e = w.get_num_entities()
            counts[0] += e.num_subscriptions
            counts[1] += e.num_guard_conditions
            counts[2] += e.num_timers
            counts[3] += e.num_clients
            counts[4] += e.num_services
        self._release_wait_set()
        self._ws = _rclpy.WaitSet(*counts, self.context.handle)
        self._key = key
        self._subs = [(s.handle, s) for s in subs]
        self._timers = [(t.handle, t) for t in timers]
        self._other = ([s.handle for s in services], [c.handle for c in clients],
                       [g.handle for g in guards])
        self._waitables = waitables

    def _release_wait_set(self) -> None:
        """Destroy the cached wait set now, while the context and the entities still exist.

        (rclpy's executor builds one per wait inside ``with`` blocks; a cached one left to the
        garbage collector may outlive the context at exit and crash in its destructor.)
        """
        ws, self._ws = self._ws, None
        if ws is not None:
            ws.clear_entities()
            ws.destroy_when_not_in_use()

    def _fill(self) -> None:
        ws = self._ws
        ws.clear_entities()
        for handle, _ in self._subs:
            ws.add_subscription(handle)
        for handle, _ in self._timers:
            ws.add_timer(handle)
        services, clients, guards = self._other
        for handle in services:
            ws.add_service(handle)
        for handle in clients:
            ws.add_client(handle)
        for handle in guards:
            ws.add_guard_condition(handle)
        ws.add_guard_condition(self._wake_gc.handle)
        for w in self._waitables:
            w.add_to_wait_set(ws)

    # ------------------------------------------------------------------- spin
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait (at most ``timeout_sec``; None: forever) and run what is ready."""
        key = self._entities()
        if key != self._key:
            self._build(key)
        self._fill()
        ws = self._ws
        ws.wait(-1 if timeout_sec is None else int(timeout_sec * 1e9))
        if not self.context.ok():
            raise ExternalShutdownException()
        ready_timers = ws.get_ready_entities("timer")
        ready_subs = ws.get_ready_entities("subscription")
        other = (ws.get_ready_entities("service") or ws.get_ready_entities("client")
                 or (self._other[2] and ws.get_ready_entities("guard_condition"))
                 or any(w.is_ready(ws) for w in self._waitables))
        if ready_timers:
            for handle, tmr in self._timers:
                if handle.pointer in ready_timers and handle.is_timer_ready():
                    handle.call_timer()
                    tmr.callback()
        if ready_subs:
            for handle, sub in self._subs:
                if handle.pointer in ready_subs:
                    taken = handle.take_message(sub.msg_type, sub.raw)
                    if taken is not None:
                        if sub._callback_type is _MESSAGE_ONLY:
                            sub.callback(taken[0])
                        else:
                            sub.callback(*taken)
        if other:
            self.fallback.spin_once(timeout_sec=0)

    def _wake(self) -> None:
        """Wake the wait (from :meth:`request_stop` or the context's on-shutdown callback)."""
        with self._wake_lock:
            if self._wake_gc is not None:
                self._wake_gc.trigger()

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

    def remove_node(self, node: Node) -> None:
        """Stop spinning ``node`` (the only one): later spins only wait for their timeout."""
        if node is self.node:
            self.fallback.remove_node(node)
            self.node = _NoEntities()
            self._key = None
            self._release_wait_set()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Release the guard condition and the fallback executor (idempotent)."""
        with self._wake_lock:
            gc, self._wake_gc = self._wake_gc, None
        self._key = None
        self._subs, self._timers, self._waitables = [], [], []
        try:
            self._release_wait_set()
            if gc is not None:
                gc.destroy()
        finally:
            done = self.fallback.shutdown(timeout_sec)
        return done


class _NoEntities:
    """What a removed node leaves: nothing to wait on."""

    subscriptions = timers = services = clients = guards = waitables = ()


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


def make_executor(node: Node, kind: str | None = None) -> LeanExecutor | RclpyExecutor:
    """Return the executor spinning ``node``: ``lean`` (default) or ``rclpy``.

    ``kind`` None reads ``INVPEND_EXECUTOR`` from the environment.
    """
    if (kind or os.environ.get("INVPEND_EXECUTOR", "lean")) == "rclpy":
        executor = RclpyExecutor(node.context)
        executor.add_node(node)
        return executor
    return LeanExecutor(node)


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
