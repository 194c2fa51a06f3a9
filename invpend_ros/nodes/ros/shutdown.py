"""SIGINT/SIGTERM for the nodes: a watcher thread asks the main thread to stop, nothing more.

Why not rclpy's own handlers (``SignalHandlerOptions.ALL``): in rclpy 7 the C signal handler
wakes a C++ thread that, without the GIL or a lock, walks the global list of SIGINT guard
conditions to trigger each one and then calls ``rcl_shutdown`` on every context.  The main
thread, woken by the first trigger, goes on to tear down its executor, whose
``SignalHandlerGuardCondition.destroy`` frees that very list (and the guard condition) — a
use-after-free.  We saw it as an estimator exiting with SIGSEGV (-11) on SIGINT in CI, and
under CPU load as nodes that never saw a SIGINT sent during start-up and spun on forever.

Here :func:`install` gives both signals a no-op Python handler and points Python's wakeup fd
at a socket pair.  CPython's C handler, in whichever thread the kernel picked (numpy and DDS
start threads of their own), writes the signal number to that socket; the watcher thread,
blocked reading the other end, wakes and calls the stop callback that the main thread
attached (the executor's ``request_stop``: set a flag, trigger a guard condition).  The main
thread then leaves its spin and tears everything down itself (context, executor, node — the
order rclpy's own signal handling produced): no other thread touches rclpy meanwhile.

Both signals are also *blocked* in the installing thread, so that every thread started after
it (DDS's, the margins worker, …) inherits the block: a signal then stays pending until the
watcher takes it with ``sigwait``, and no handler runs at all — not even one a library installs
for the length of a call (OSQP holds SIGINT with a handler of its own during each solve, which
lost a Ctrl-C to a node with ``law: mpc``; docs/limits.md).  A thread that existed before the
install (a node module run directly, after its imports) may still take a signal: that one
goes through the handler and the socket as above.  A child process inherits the block; the
nodes start none.

Before the main thread has :meth:`~SignalWatcher.arm`-ed the watcher (i.e. during the imports,
which take a second or more), a signal ends the process at once with 0: nothing has been
started that needs cleaning up.  After that and before a callback is attached (``rclpy.init``,
the node's construction), the signal is remembered and the main thread checks
:attr:`~SignalWatcher.received`.  A second signal ends the process at once with
``128 + signum`` (an impatient second Ctrl-C).  The console scripts install the watcher first
thing (:mod:`invpend_ros.nodes.start`).

This module imports nothing heavy (not even rclpy), so that it can be installed before the
node modules are imported.
"""

from __future__ import annotations

import os
import queue
import signal
import socket
import threading
from typing import Any, Callable

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _noop(signum: int, frame: Any) -> None:
    """Python-level handler: nothing to do, the watcher thread acts on the wakeup byte."""


class SignalWatcher:
    """Take SIGINT/SIGTERM in a daemon thread and pass the first to the attached callback.

    Create it in the main thread (``signal.set_wakeup_fd`` requires that), through
    :func:`install`.
    """

    def __init__(self) -> None:
        """Install the handlers and start the watcher thread."""
        self.received: int | None = None
        self._armed = False
        self._callback: Callable[[], None] | None = None
        self._lock = threading.Lock()
        self._rx, tx = socket.socketpair()
        tx.setblocking(False)       # CPython's C handler must never block
        self._tx = tx
        signal.set_wakeup_fd(tx.fileno(), warn_on_full_buffer=False)
        for sig in SIGNALS:
            signal.signal(sig, _noop)
        signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)   # inherited by later threads
        self._queue: queue.SimpleQueue[int] = queue.SimpleQueue()
        for source in (self._from_sigwait, self._from_socket):
            threading.Thread(target=source, name="invpend-signal-source", daemon=True).start()
        self._thread = threading.Thread(target=self._watch, name="invpend-signals",
                                        daemon=True)
        self._thread.start()

    def arm(self) -> None:
        """From now on a signal is handled by the main thread (no immediate exit)."""
        with self._lock:
            self._armed = True

    def attach(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` (from the watcher thread) on the first signal; at once if it came."""
        with self._lock:
            self._armed = True
            self._callback = callback
            fire = self.received is not None
        if fire:
            callback()

    def _from_sigwait(self) -> None:
        """Take the blocked signals (pending in every thread started after the install)."""
        while True:
            self._queue.put(signal.sigwait(SIGNALS))

    def _from_socket(self) -> None:
        """Take the signals a thread older than the install ran the handler for."""
        while True:
            data = self._rx.recv(1)
            if data and data[0] in SIGNALS:
                self._queue.put(data[0])

    def _next(self) -> int:
        """Block until a watched signal arrives; return its number."""
        return int(self._queue.get())

    def _watch(self) -> None:
        sig = self._next()
        with self._lock:
            self.received = sig
            armed, callback = self._armed, self._callback
        if not armed:
            os._exit(0)             # still importing: nothing to clean up
        if callback is not None:
            callback()
        os._exit(128 + self._next())


_watcher: SignalWatcher | None = None


def install() -> SignalWatcher:
    """Return the process's watcher, installing it on the first call (main thread only)."""
    global _watcher
    if _watcher is None:
        _watcher = SignalWatcher()
    return _watcher
