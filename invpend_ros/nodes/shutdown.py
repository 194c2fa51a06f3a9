"""SIGINT/SIGTERM for the nodes: one watcher thread shuts the context down, nothing else races.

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
blocked reading the other end, wakes and shuts the attached context down with
``Context.try_shutdown``, which runs under the context's lock (the same lock ``Context.ok()``
takes) and calls the on-shutdown callbacks through which the executors wake up.  After that the
watcher touches nothing.  A signal before a context is attached (during the imports, which take
a second or more) ends the process at once with 0: nothing has been started that needs
cleaning up.  A second signal ends the process at once with ``128 + signum`` (an impatient
second Ctrl-C).  The console scripts install it first thing (:mod:`invpend_ros.nodes.entry`).

This module imports nothing heavy (not even rclpy), so that it can be installed before the
node modules are imported.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import threading
from typing import Any, Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _noop(signum: int, frame: Any) -> None:
    """Python-level handler: nothing to do, the watcher thread acts on the wakeup byte."""


class SignalWatcher:
    """Take SIGINT/SIGTERM in a daemon thread; the first shuts the attached context down.

    Create it in the main thread (``signal.set_wakeup_fd`` requires that), through
    :func:`install`.
    """

    def __init__(self) -> None:
        """Install the handlers and start the watcher thread."""
        self.received: int | None = None
        self._context: Any = None
        self._lock = threading.Lock()
        self._rx, tx = socket.socketpair()
        tx.setblocking(False)       # CPython's C handler must never block
        self._tx = tx
        signal.set_wakeup_fd(tx.fileno(), warn_on_full_buffer=False)
        for sig in SIGNALS:
            signal.signal(sig, _noop)
        self._thread = threading.Thread(target=self._watch, name="invpend-signals",
                                        daemon=True)
        self._thread.start()

    @contextlib.contextmanager
    def starting(self) -> Iterator[None]:
        """Hold a signal's handling back while the context is initialised (``rclpy.init``)."""
        with self._lock:
            yield

    def attach(self, context: Any) -> None:
        """Shut ``context`` (an ``rclpy.context.Context``) down on the first signal.

        Call it inside :meth:`starting`, right after the context was initialised; if a
        signal came before, the context is shut down at once.
        """
        self._context = context
        if self.received is not None:
            context.try_shutdown()

    def _next(self) -> int:
        """Block until a watched signal arrives; return its number."""
        while True:
            data = self._rx.recv(1)
            if data and data[0] in SIGNALS:
                return data[0]

    def _watch(self) -> None:
        self.received = self._next()
        with self._lock:
            context = self._context
        if context is None:
            os._exit(0)             # still importing: nothing to clean up
        context.try_shutdown()
        os._exit(128 + self._next())


_watcher: SignalWatcher | None = None


def install() -> SignalWatcher:
    """Return the process's watcher, installing it on the first call (main thread only)."""
    global _watcher
    if _watcher is None:
        _watcher = SignalWatcher()
    return _watcher
