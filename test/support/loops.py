"""A running loop under test: the node processes, a probe recording it, faults to inject."""

import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from invpend_ros.nodes.ros.messages import stamp_ns
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from support.nodes import (DISCOVERY, fresh_namespace, NodeProcess, NODES, observer_layer, Probe,
                           stop_all)


def record_qos(mode):
    """Probe-side QoS: matches the loop's writers; 100 s deep, so that nothing is dropped.

    DDS fills a reader's queue from its own threads: however long the probe's Python is
    starved of CPU on a loaded machine, samples wait there (a KEEP_LAST 100 queue, the
    writers' depth, lost 106 lockstep samples once at load 10).
    """
    if mode == 'lockstep':   # as the writers: a late match still gets their last 100
        return QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(depth=10_000, reliability=ReliabilityPolicy.BEST_EFFORT)


class LoopRun:
    """Nodes in a fresh namespace; the probe records true_state, force, diag.

    The plant, estimator and controller run *composed* — one ``loop`` process, still three
    nodes on the loop topics (issue 17: what the tests use where process separation is not
    the subject) — unless ``compose=False``, some of the three are not started, or one of them
    has its own arguments; then each is an OS process of its own.  Other nodes (``monitor``)
    are always processes of their own.  ``procs`` is keyed by process (``loop`` when composed).
    ``states`` rows: (stamp s, x…, effort, wall); ``forces`` rows: (stamp s, u, wall);
    ``diag[node]`` = the latest (level, message, values) of ``<node>: loop``.  Stopped by
    :meth:`stop` (once; later calls return the same codes), by leaving a ``with`` block, or
    by the teardown of the ``start_loop`` fixture (support/fixtures.py) that started it.
    """

    def __init__(self, params, log_dir, mode, names=NODES, ros_args=None, args=None,
                 compose=None):
        """Start the named nodes with the params files, the probe and its recordings."""
        self.ns = fresh_namespace()
        # the plant waits for the probe's true_state reader (a later layer may say otherwise)
        self.mode, self.log_dir = mode, log_dir
        self.params = [observer_layer(log_dir), *params]
        self.ros_args, self.args = dict(ros_args or {}), dict(args or {})
        own = any(n in self.ros_args or n in self.args for n in NODES)
        can = set(NODES) <= set(names) and not own
        assert can or not compose, 'compose=True needs the three loop nodes, none with own args'
        self.composed = can if compose is None else bool(compose)
        self.procs, self.old, self.codes = {}, [], None
        self.probe = Probe(self.ns)
        try:
            self._start(names, mode)
        except BaseException:
            self.stop()
            raise

    def _start(self, names, mode):
        self.node = self.probe.node
        self.states, self.forces, self.diag, self.diag_log = [], [], {}, []
        force = self.node.create_subscription(WrenchStamped, 'force', self._on_force,
                                              record_qos(mode))
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        for n in ('loop', *(n for n in names if n not in NODES)) if self.composed else names:
            self.start(n)
        # The plant waits for the probe's true_state reader (observers), not for its force
        # reader: that one must match the controller's writer before the first force, or a
        # lockstep loop runs hundreds of periods past it (TRANSIENT_LOCAL replays only the
        # writer's last 100; 480 of 1024 forces seen once).  So the true_state reader, which
        # the plant waits for, comes once the force reader is matched; the nodes start at once.
        if 'plant' in names and 'controller' in names:
            self.spin_until(lambda: force.get_publisher_count() > 0, DISCOVERY)
        self.node.create_subscription(JointState, 'true_state', self._on_state, record_qos(mode))

    # ---------------------------------------------------------------- recording
    def _on_state(self, m):
        self.states.append((stamp_ns(m.header.stamp) * 1e-9, *m.position, *m.velocity,
                            m.effort[0] if len(m.effort) else np.nan, time.monotonic()))

    def _on_force(self, m):
        self.forces.append((stamp_ns(m.header.stamp) * 1e-9, m.wrench.force.x,
                            time.monotonic()))

    def _on_diag(self, m):
        for s in m.status:
            if s.hardware_id.startswith(self.ns + '/'):
                node = s.hardware_id[len(self.ns) + 1:]
                entry = (s.level[0] if isinstance(s.level, bytes) else int(s.level), s.message,
                         {v.key: v.value for v in s.values})
                self.diag[node] = entry
                self.diag_log.append((time.monotonic(), node, *entry))

    def x(self, since_wall=-np.inf):
        """Return the recorded states as an array (rows received after ``since_wall``)."""
        rows = [r for r in self.states if r[-1] > since_wall]
        return np.array(rows) if rows else np.zeros((0, 7))

    def value(self, node, key, cast=float):
        """Return the latest diagnostic value of ``node`` for ``key`` (None if not seen)."""
        entry = self.diag.get(node)
        if entry is None or key not in entry[2]:
            return None
        return cast(entry[2][key])

    def wait_diag(self, node, predicate, timeout=10.0, after=None):
        """Spin until a diagnostic of ``node`` received after wall ``after`` satisfies predicate.

        ``predicate(level, message, values)``; returns the matching entry or None.
        """
        after = time.monotonic() if after is None else after
        found = []

        def match():
            found[:] = [e[2:] for e in self.diag_log
                        if e[0] > after and e[1] == node and predicate(*e[2:])][:1]
            return bool(found)
        self.spin_until(match, timeout)
        return found[0] if found else None

    # ------------------------------------------------------------------ control
    def spin_until(self, condition, timeout, every=0.05):
        """Spin the probe until condition() or timeout; a node dying ends it too.

        The condition is checked every ``every`` s, not after each callback: conditions that
        scan the recording would otherwise starve the probe of CPU as the recording grows.
        """
        end = time.monotonic() + timeout
        while not (condition() or self.exited()) and time.monotonic() < end:
            check = min(end, time.monotonic() + every)
            while time.monotonic() < check:
                self.probe.executor.spin_once(timeout_sec=0.01)
        return bool(condition())

    def spin_for(self, seconds):
        """Spin the probe for a while."""
        self.spin_until(lambda: False, seconds)

    def exited(self):
        """Name the nodes that have died (none while the loop is healthy)."""
        return [n for n, p in self.procs.items() if p.proc.poll() is not None]

    def wait_started(self, timeout=90.0):
        """Spin until the plant publishes integrated states and forces arrive."""
        ok = self.spin_until(lambda: len(self.forces) > 2 and len(self.states) > 2, timeout)
        assert ok and not self.exited(), f'the loop did not start (exited: {self.exited()})'

    def start(self, name, tag='', standby=False):
        """Start (or restart) one node process; a standby one is returned, not registered."""
        proc = NodeProcess(name, self.ns, self.params, self.log_dir, self.args.get(name, ()),
                           self.ros_args.get(name, ()), tag, standby)
        if standby:
            self.old.append(proc)
        else:
            self.procs[name] = proc
        return proc

    def swap_in(self, name, spare, delay=0.0):
        """SIGKILL node ``name`` and release its standby spare in its place ``delay`` s later."""
        self.kill(name)
        self.spin_for(delay)
        self.release(name, spare)

    def release(self, name, spare):
        """Release a standby spare as node ``name`` (its predecessor killed already)."""
        spare.release()
        self.old.remove(spare)
        self.procs[name] = spare

    def kill(self, name, sig=signal.SIGKILL):
        """Send ``sig`` to a node's process; with SIGKILL wait for it and keep its log."""
        assert name in self.procs, f'{name}: no process of its own (LoopRun(compose=False))'
        p = self.procs[name]
        p.proc.send_signal(sig)
        if sig == signal.SIGKILL:
            p.proc.wait()
            del self.procs[name]
            self.old.append(p)

    def reset(self, node):
        """Call ``<node>/reset`` (std_srvs/Trigger); return the response."""
        client = self.node.create_client(Trigger, f'{node}/reset')
        assert self.spin_until(client.service_is_ready, DISCOVERY), f'{node}/reset not ready'
        response = self.probe.call(client.call_async(Trigger.Request()))
        self.node.destroy_client(client)
        return response

    def stop(self, sig=signal.SIGINT):
        """Signal every node, wait, close the probe; return {name: (exit code, stderr)}.

        Only the first call stops; a later one returns the same codes.
        """
        if self.codes is None:
            try:
                self.codes = stop_all(self.procs, sig)
                stop_all(dict(enumerate(self.old)))
            finally:
                self.probe.close()
        return self.codes

    def __enter__(self):
        """Return the running loop; leaving the block stops it."""
        return self

    def __exit__(self, *exc):
        """Stop the loop (if not stopped yet)."""
        self.stop()


def assert_clean_exit(codes):
    """Every node exited with 0 and printed no traceback."""
    for name, (code, err) in codes.items():
        assert code == 0 and 'Traceback' not in err, (name, code, err[-2000:])
