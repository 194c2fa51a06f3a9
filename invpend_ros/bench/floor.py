"""Bare DDS latency floor: a JointState -> WrenchStamped ping-pong between two processes.

The *pinger* (this process) publishes ``sensor_msgs/JointState`` from a wall timer at each
requested rate; the *echo* (a child process) answers every message with a
``geometry_msgs/WrenchStamped`` carrying the same header stamp.  The pinger measures the round
trip against its own clock; the one-hop latency reported is half the round trip.  The QoS is
the one the loop nodes use in realtime mode (``interface.LOOP_QOS``: best effort, keep last 1,
volatile).  Both sides
spin a SingleThreadedExecutor the way the nodes do (``spin_once()`` without a timeout, i.e.
what ``spin()`` does; no per-call timeout timer).

``--closed-loop S`` adds a lockstep-like run: on separate topics with the lockstep QoS
(reliable, keep last 100, transient local), the pinger sends the next ping as soon as the
previous pong is back, for S seconds: ``round_trips_per_s`` is the DDS ceiling of a loop that
waits for its answer (a lockstep step makes three such hops).

Usage::

    python -m invpend_ros.bench.floor --rates 200 500 1000 --duration 5

prints a JSON object keyed by rate (Hz).  Both processes exit 0 on SIGINT / SIGTERM.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from typing import Callable, Dict, List, Optional, Sequence

from invpend_ros import interface as ifc
from invpend_ros.analysis import stats
from invpend_ros.tools.harness_parts.processes import stdout_to_stderr

PING_TOPIC = 'invpend_bench/floor/ping'
PONG_TOPIC = 'invpend_bench/floor/pong'
CL_PING_TOPIC = 'invpend_bench/floor/cl_ping'
CL_PONG_TOPIC = 'invpend_bench/floor/cl_pong'

_stop = False


def _on_signal(signum: int, frame: object) -> None:
    """Ask the spin loops to finish (checked at least every 100 ms)."""
    global _stop
    _stop = True


def _install_signal_handlers() -> None:
    """Route SIGINT and SIGTERM to a stop flag so both processes exit cleanly."""
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


def _init_rclpy(argv: Optional[List[str]] = None):
    """Initialise rclpy without its own signal handlers; return the rclpy module."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    return rclpy


def loop_qos():
    """Return the contract's realtime-mode loop QoS (``interface.LOOP_QOS``)."""
    from invpend_ros.nodes.ros.qos import loop_qos as contract_qos
    return contract_qos(ifc.REALTIME)


def lockstep_qos():
    """Return the contract's lockstep-mode loop QoS (``interface.LOOP_QOS``)."""
    from invpend_ros.nodes.ros.qos import loop_qos as contract_qos
    return contract_qos(ifc.LOCKSTEP)


#: Executor of both sides: ``rclpy`` (SingleThreadedExecutor) or ``lean`` (the nodes' own,
#: :class:`invpend_ros.nodes.ros.executor.LeanExecutor`); set by ``--executor``.
EXECUTOR = os.environ.get('INVPEND_FLOOR_EXECUTOR', 'rclpy')


def make_executor(node):
    """Return the executor spinning ``node`` (see :data:`EXECUTOR`)."""
    from invpend_ros.nodes.ros.executor import make_executor as make
    return make(node, kind=EXECUTOR)


def percentiles(values_us: Sequence[float]) -> Dict[str, Optional[float]]:
    """Return p50 / p99 / max of a sample (µs, to 0.1 µs), ``None`` each for an empty one."""
    qs = stats.percentiles(values_us, (50.0, 99.0, 100.0))
    return dict(zip(('p50', 'p99', 'max'), (None if v is None else round(v, 1) for v in qs)))


def run_echo() -> int:
    """Answer each ping JointState with a WrenchStamped (same stamp) until signalled."""
    _install_signal_handlers()
    rclpy = _init_rclpy()
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    node = rclpy.create_node('invpend_floor_echo')
    reply = WrenchStamped()
    reply.header.frame_id = ifc.FORCE_FRAME

    def echo(ping_topic: str, pong_topic: str, qos) -> None:
        pub = node.create_publisher(WrenchStamped, pong_topic, qos)

        def on_ping(msg: JointState) -> None:
            reply.header.stamp = msg.header.stamp
            pub.publish(reply)

        node.create_subscription(JointState, ping_topic, on_ping, qos)

    echo(PING_TOPIC, PONG_TOPIC, loop_qos())
    echo(CL_PING_TOPIC, CL_PONG_TOPIC, lockstep_qos())
    # A 0.1 s timer only to look at the stop flag; spin_once() itself waits without a timeout,
    # as Executor.spin() (what the nodes run) does.
    node.create_timer(0.1, lambda: None)
    executor = make_executor(node)
    try:
        while not _stop and rclpy.ok():
            executor.spin_once()
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


class _Pinger:
    """A pinger node: JointState pings out, WrenchStamped pongs back, RTTs recorded."""

    def __init__(self, rclpy, name: str, ping_topic: str, pong_topic: str, qos,
                 on_reply=None) -> None:
        """Create the node, its publisher and pong subscription, and the executor."""
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node(name)
        self.pub = self.node.create_publisher(JointState, ping_topic, qos)
        self.clock = self.node.get_clock()
        self.rtts_us: List[float] = []
        self.recording = False
        self._on_reply = on_reply
        self.msg = JointState()
        self.msg.name = ['cart', 'pole']
        self.msg.position = [0.0, 0.0]
        self.msg.velocity = [0.0, 0.0]
        self.sub = self.node.create_subscription(WrenchStamped, pong_topic, self._on_pong, qos)
        self.executor = make_executor(self.node)

    def ping(self) -> None:
        """Stamp the ping with the current time and publish it."""
        self.msg.header.stamp = self.clock.now().to_msg()
        self.pub.publish(self.msg)

    def _on_pong(self, reply) -> None:
        if self.recording:
            now = self.clock.now().nanoseconds
            stamp = reply.header.stamp.sec * 1_000_000_000 + reply.header.stamp.nanosec
            self.rtts_us.append((now - stamp) / 1000.0)
        if self._on_reply is not None:
            self._on_reply()

    def wait_matched(self, timeout_s: float) -> None:
        """Spin until the echo process matched both topics (RuntimeError after timeout_s)."""
        deadline = time.monotonic() + timeout_s
        while not _stop and (self.pub.get_subscription_count() < 1
                             or self.sub.get_publisher_count() < 1):
            if time.monotonic() > deadline:
                raise RuntimeError('echo process did not match within %.0f s' % timeout_s)
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Shut the executor down and destroy the node."""
        self.executor.shutdown()
        self.node.destroy_node()


def _ping_rate(rclpy, rate_hz: float, duration_s: float, warmup_s: float,
               match_timeout_s: float) -> Dict[str, object]:
    """Ping at one rate and return the latency statistics of that run."""
    p = _Pinger(rclpy, 'invpend_floor_pinger', PING_TOPIC, PONG_TOPIC, loop_qos())
    sent = 0

    def on_timer() -> None:
        nonlocal sent
        p.ping()
        if p.recording:
            sent += 1

    try:
        p.wait_matched(match_timeout_s)
        timer = p.node.create_timer(1.0 / rate_hz, on_timer)
        t_rec = time.monotonic() + warmup_s
        t_end = t_rec + duration_s
        while not _stop:
            now = time.monotonic()
            if now >= t_end:
                break
            if not p.recording and now >= t_rec:
                p.recording = True
            p.executor.spin_once()   # the timer wakes it at least once a period
        # Let the last replies arrive, without sending more.
        timer.cancel()
        t_drain = time.monotonic() + 0.05
        while not _stop and time.monotonic() < t_drain:
            p.executor.spin_once(timeout_sec=0.01)
    finally:
        p.close()
    rtts_us = p.rtts_us
    return {
        'rate_hz': rate_hz,
        'duration_s': duration_s,
        'sent': sent,
        'received': len(rtts_us),
        'lost': max(0, sent - len(rtts_us)),
        'one_hop_us': percentiles([r / 2.0 for r in rtts_us]),
        'rtt_us': percentiles(rtts_us),
    }


def _closed_loop(rclpy, duration_s: float, warmup_s: float,
                 match_timeout_s: float) -> Dict[str, object]:
    """Ping again as soon as each pong is back (lockstep QoS); round trips per second."""
    p = _Pinger(rclpy, 'invpend_floor_closed_loop', CL_PING_TOPIC, CL_PONG_TOPIC,
                lockstep_qos(), on_reply=lambda: p.ping())
    p.node.create_timer(0.1, lambda: None)   # wakes the loop to look at the clock
    t_start = t_end = time.monotonic()
    try:
        p.wait_matched(match_timeout_s)
        time.sleep(0.2)   # let the reliable match complete on both sides
        p.ping()
        t_rec = time.monotonic() + warmup_s
        while not _stop and time.monotonic() < t_rec:
            p.executor.spin_once()
        p.recording = True
        t_start = time.monotonic()
        t_end = t_start + duration_s
        while not _stop and time.monotonic() < t_end:
            p.executor.spin_once()
        t_end = time.monotonic()
    finally:
        p.close()
    rtts_us = p.rtts_us
    return {
        'duration_s': duration_s,
        'round_trips': len(rtts_us),
        'round_trips_per_s': len(rtts_us) / max(t_end - t_start, 1e-9),
        'one_hop_us': percentiles([r / 2.0 for r in rtts_us]),
        'rtt_us': percentiles(rtts_us),
    }


def measure(rates: Sequence[float], duration_s: float = 5.0, warmup_s: float = 0.5,
            match_timeout_s: float = 15.0,
            closed_loop_s: float = 0.0) -> Dict[str, Dict[str, object]]:
    """Run the ping-pong at each rate against a child echo process.

    Returns ``{str(rate): {'one_hop_us': {'p50', 'p99', 'max'}, 'rtt_us': {...}, 'sent',
    'received', 'lost', ...}}``; latencies in microseconds.  With ``closed_loop_s`` > 0 also
    ``'closed_loop': {'round_trips_per_s', 'one_hop_us', 'rtt_us', ...}``.  Stops early
    (returning what was measured) on SIGINT / SIGTERM.
    """
    _install_signal_handlers()
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    echo = subprocess.Popen([sys.executable, '-m', 'invpend_ros.bench.floor', '--role', 'echo',
                             '--executor', EXECUTOR],
                            env=env, stdin=subprocess.DEVNULL)
    results: Dict[str, Dict[str, object]] = {}
    rclpy = _init_rclpy()
    try:
        for rate in rates:
            if _stop:
                break
            results[str(int(rate)) if float(rate).is_integer() else str(rate)] = _ping_rate(
                rclpy, float(rate), duration_s, warmup_s, match_timeout_s)
        if closed_loop_s > 0 and not _stop:
            results['closed_loop'] = _closed_loop(rclpy, closed_loop_s, warmup_s,
                                                  match_timeout_s)
    finally:
        rclpy.try_shutdown()
        if echo.poll() is None:
            echo.send_signal(signal.SIGTERM)
        try:
            echo.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
    return results


def measure_in_child(rates: Sequence[float], seconds: float, closed_loop_s: float,
                     env: Dict[str, str], log: Callable[[str], None]) -> Dict[str, object]:
    """Run :func:`measure` in a child process (its own rclpy context and signal handling)."""
    cmd = [sys.executable, "-m", "invpend_ros.bench.floor", "--rates",
           *[f"{r:g}" for r in rates], "--duration", f"{seconds:g}",
           "--closed-loop", f"{closed_loop_s:g}"]
    log(f"bench: floor {' '.join(cmd[3:])}")
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=120 + len(rates) * (seconds + 20) + closed_loop_s)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["floor failed"])[-1]}
    return json.loads(proc.stdout)


def main(argv: Optional[List[str]] = None) -> int:
    """Command-line entry point; prints the results as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[200.0, 500.0, 1000.0],
                        help='ping rates in Hz (default: 200 500 1000)')
    parser.add_argument('--duration', type=float, default=5.0,
                        help='measured seconds per rate (default: 5)')
    parser.add_argument('--warmup', type=float, default=0.5,
                        help='unrecorded seconds before each measurement (default: 0.5)')
    parser.add_argument('--closed-loop', type=float, default=0.0, metavar='S',
                        help='also S seconds of lockstep-like closed-loop ping-pong '
                             '(reliable, depth 100, transient local; default 0: off)')
    parser.add_argument('--executor', choices=['rclpy', 'lean'], default=None,
                        help='rclpy: SingleThreadedExecutor (default); lean: the nodes\' '
                             'LeanExecutor')
    parser.add_argument('--role', choices=['pinger', 'echo'], default='pinger',
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    global EXECUTOR
    EXECUTOR = args.executor or EXECUTOR
    if args.role == 'echo':
        return run_echo()
    with stdout_to_stderr():   # Fast DDS logs go to the C stdout: keep it for the JSON
        results = measure(args.rates, args.duration, args.warmup,
                          closed_loop_s=args.closed_loop)
    print(json.dumps(results, indent=2), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
