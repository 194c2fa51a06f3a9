"""
Live console monitor of the balancing loop (contract: ``docs/interface.md``).

Only subscribes (never publishes a loop topic), so it coexists with ``ros2 topic echo``. Loop
topics are read BEST_EFFORT / VOLATILE, which matches both the realtime (best-effort) and the
lockstep (reliable) publishers, so one monitor works in either time mode. Positions are shown
in m, angles in degrees (velocities in m/s and deg/s).

On a TTY each refresh redraws the screen (ANSI home + clear); otherwise (or ``--plain`` /
``plain:=true``) it prints one line ``t=<true_state stamp> x=… θ1=… u=… sat=<at limit>
err=<position errors per joint> hz=<true_state rate> lat_p50=… lat_p99=… plant=<level>``.
``--once`` / ``once:=true`` prints one snapshot once the data is complete, then exits.
"""

from __future__ import annotations

import argparse
from collections import deque
from dataclasses import dataclass, field
import math
import sys
import time
from typing import Any, Sequence

import numpy as np

LOOP_TOPICS = ('true_state', 'state_estimate', 'state_covariance', 'measurement', 'force')
REQUIRED = ('true_state', 'state_estimate', 'force')
HOME_CLEAR = '\x1b[H\x1b[2J'
NA = '–'
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
SAT_PLAIN = {None: NA, True: 'LIMIT', False: 'ok'}
SAT_TTY = {None: 'unknown', True: 'YES', False: 'no'}


@dataclass
class Status:
    """One node's ``<node>: loop`` diagnostic status."""

    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)


@dataclass
class Snapshot:
    """
    Everything one refresh shows; NaN or empty mean *not received (yet)*.

    Values as received (m, rad, N); ``sigma`` is √diag(P) in the state order
    [x, θ1..θN, ẋ, θ̇1..θ̇N]; ``rates`` in Hz per topic; ``diagnostics`` by node name.
    """

    t: float = math.nan
    joints: list[str] = field(default_factory=list)
    true_pos: list[float] = field(default_factory=list)
    true_vel: list[float] = field(default_factory=list)
    est_pos: list[float] = field(default_factory=list)
    est_vel: list[float] = field(default_factory=list)
    sigma: list[float] = field(default_factory=list)
    force: float = math.nan
    rates: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, Status] = field(default_factory=dict)


def _num(v: Any, fmt: str = '.4f', unit: str = '') -> str:
    """Format a number (followed by ``unit``), or ``NA`` for a missing / non-finite value."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return NA
    return format(f, fmt) + unit if math.isfinite(f) else NA


def _at(seq: Sequence[float], i: int) -> float:
    return float(seq[i]) if i < len(seq) else math.nan


def _find(values: dict[str, str], *words: str) -> tuple[str, str] | None:
    """First ``(key, value)`` whose key contains every one of ``words`` (case-insensitive)."""
    return next(((k, v) for k, v in values.items() if all(w in k.lower() for w in words)), None)


def _val(values: dict[str, str], *words: str) -> str:
    """Value of :func:`_find` with a unit guessed from the key suffix (``_us``…), or ``NA``."""
    kv = _find(values, *words)
    if kv is None or kv[1].strip().lower() in ('nan', 'inf', '-inf', ''):
        return NA
    unit = kv[0].rpartition('_')[2]
    return kv[1] + (unit if unit in ('us', 'ms', 's', 'hz') else '')


def at_limit(force: float, controller: Status | None) -> bool | None:
    """
    Whether the force is at the controller's limit; ``None`` if the controller doesn't say.

    Uses an ``at_limit`` flag (true/false) if reported, else ``|force| >= force_limit`` when
    the controller reports ``force_limit`` (0: no limit, never at it).
    """
    values = controller.values if controller else {}
    flag = values.get('at_limit', '').strip().lower()
    if flag in ('true', 'false'):
        return flag == 'true'
    try:
        limit = float(values['force_limit'])
    except (KeyError, ValueError):
        return None
    if limit <= 0 or not math.isfinite(limit):
        return False  # 0: no limit
    return bool(abs(force) >= limit * (1 - 1e-9)) if math.isfinite(force) else None


def _joint_rows(s: Snapshot) -> list[tuple[str, str, list[float]]]:
    """Rows ``(label, unit, [true, estimate, error, σ])``: positions, then velocities."""
    rows, n = [], len(s.joints)
    for q, (tv, ev) in enumerate(((s.true_pos, s.est_pos), (s.true_vel, s.est_vel))):
        for i, name in enumerate(s.joints):
            angle = name != 'cart'
            tr, es = _at(tv, i), _at(ev, i)
            err = math.remainder(es - tr, math.tau) if angle and not q else es - tr
            vals = [tr, es, err, _at(s.sigma, q * n + i)]
            rows.append((name + ('.vel' if q else ''), ('deg' if angle else 'm') + '/s' * q,
                         [math.degrees(v) for v in vals] if angle else vals))
    return rows


def render(s: Snapshot, tty: bool) -> str:
    """Render the full screen (``tty``: ANSI redraw, fixed-width table) or one plain line."""
    plant = s.diagnostics.get('plant')
    pv = plant.values if plant else {}
    ctrl = s.diagnostics.get('controller')
    lim = at_limit(s.force, ctrl)
    state = LEVELS.get(plant.level, str(plant.level)) if plant else NA
    p50, p99 = _val(pv, 'latency', 'p50'), _val(pv, 'latency', 'p99')
    rows = _joint_rows(s)
    if not tty:
        pos = rows[:len(s.joints)]
        return ' '.join([f't={_num(s.t, ".3f")}'] + [
            f'{"x" if u == "m" else "θ" + name[4:]}={_num(v[0], unit=u)}'
            for name, u, v in pos] + [
            f'u={_num(s.force, ".3f", "N")}', f'sat={SAT_PLAIN[lim]}',
            f'err={",".join(_num(v[2]) for _, _, v in pos) or NA}',
            f'hz={_num(s.rates.get("true_state"), ".1f")}', f'lat_p50={p50}', f'lat_p99={p99}',
            f'plant={state}' + (f'({plant.message})' if plant and plant.level else '')])
    watch = [f'{k}={v}' for k, v in pv.items()
             if any(w in k.lower() for w in ('watchdog', 'fail', 'fell', 'timeout'))]
    lines = [f'invpend monitor   t = {_num(s.t, ".3f")} s   (positions m, angles deg)', '',
             f'{"joint":<12}{"unit":<7}{"true":>11}{"estimate":>11}{"error":>11}{"±σ":>11}']
    lines += [f'{name:<12}{u:<7}' + ''.join(f'{_num(v):>11}' for v in vals)
              for name, u, vals in rows]
    lines += ['', f'force        {_num(s.force, ".3f", " N")}   at limit: {SAT_TTY[lim]}   '
              f'saturation share {_val(ctrl.values if ctrl else {}, "saturation")}',
              'rates [Hz]' + ''.join(f'{t:>17}' for t in LOOP_TOPICS),
              ' ' * 10 + ''.join(f'{_num(s.rates.get(t), ".1f"):>17}' for t in LOOP_TOPICS),
              f'latency      p50 {p50}   p99 {p99}',
              f'plant        {state}  {plant.message if plant else ""}  ' + '  '.join(watch),
              '', 'diagnostics' + ('' if s.diagnostics else f'  {NA}')]
    for name, st in sorted(s.diagnostics.items()):
        lines.append(f'  {name:<12}{LEVELS.get(st.level, str(st.level)):<6}{st.message}')
        line = ''
        for kv in (f'{k}={v}' for k, v in st.values.items()):
            if line and len(line) + len(kv) > 90:
                lines.append('      ' + line.rstrip())
                line = ''
            line += kv + '  '
        lines += ['      ' + line.rstrip()] if line else []
    return HOME_CLEAR + '\n'.join(lines) + '\n'


def _make_node(plain: bool, once: bool, timeout: float) -> Any:
    """Build the ``monitor`` node (ROS imports here keep :func:`render` ROS-free)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from invpend_ros.nodes.common import steady_clock
    from invpend_ros.nodes.messages import stamp_ns
    from invpend_ros.nodes.qos import loop_qos

    qos = loop_qos('realtime')  # BEST_EFFORT: also matches the RELIABLE lockstep publishers
    qos.depth = 10  # a little slack so the rates count what was published, not what we kept

    class Monitor(Node):
        """Collect the loop topics and ``/diagnostics`` into a :class:`Snapshot`; print it."""

        def __init__(self) -> None:
            """Declare the parameters, subscribe, start the wall-clock refresh timer."""
            super().__init__('monitor')
            rate = float(self.declare_parameter('refresh_rate', 4.0).value)
            self.window = float(self.declare_parameter('rate_window', 1.0).value)
            self.once = once or bool(self.declare_parameter('once', False).value)
            self.tty = not (plain or self.declare_parameter('plain', False).value
                            or not sys.stdout.isatty())
            self.timeout = timeout or float(self.declare_parameter('timeout', 0.0).value)
            self.snap, self.exit_code, self.start = Snapshot(), 0, time.monotonic()
            self.arrivals = {t: deque(maxlen=20000) for t in LOOP_TOPICS}
            types = (JointState, JointState, Float64MultiArray, JointState, WrenchStamped)
            for topic, mtype in zip(LOOP_TOPICS, types):
                self.create_subscription(mtype, topic, self._handler(topic), qos)
            self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, qos)
            self.create_timer(1.0 / max(rate, 0.1), self._refresh, clock=steady_clock())

        def _handler(self, topic: str) -> Any:
            def cb(msg: Any) -> None:
                self.arrivals[topic].append(time.monotonic())
                getattr(self, '_on_' + topic, lambda m: None)(msg)
            return cb

        def _on_true_state(self, m: Any) -> None:
            self.snap.t = stamp_ns(m.header.stamp) * 1e-9
            self.snap.joints = list(m.name)
            self.snap.true_pos, self.snap.true_vel = list(m.position), list(m.velocity)

        def _on_state_estimate(self, m: Any) -> None:
            self.snap.est_pos, self.snap.est_vel = list(m.position), list(m.velocity)
            self.snap.joints = self.snap.joints or list(m.name)

        def _on_state_covariance(self, m: Any) -> None:
            d = np.asarray(m.data, dtype=float)
            n = math.isqrt(d.size)
            if n and n * n == d.size:
                diag = np.diag(d.reshape(n, n))
                self.snap.sigma = list(np.sqrt(np.where(diag >= 0, diag, np.nan)))

        def _on_force(self, m: Any) -> None:
            self.snap.force = float(m.wrench.force.x)

        def _on_diag(self, m: Any) -> None:
            for st in m.status:
                node, _, kind = st.name.partition(': ')
                fq = st.hardware_id if st.hardware_id.startswith('/') else node
                if kind != 'loop' or ('/' in fq and (fq.rpartition('/')[0] or '/')
                                      != self.get_namespace()):
                    continue  # not a loop status, or a node of another namespace
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else st.level
                self.snap.diagnostics[node.rpartition('/')[2]] = Status(
                    int(level), st.message, {kv.key: kv.value for kv in st.values})

        def _refresh(self) -> None:
            now = time.monotonic()
            for topic, q in self.arrivals.items():
                while q and q[0] < now - self.window:
                    q.popleft()
                self.snap.rates[topic] = len(q) / self.window
            if self.once:
                have = all(self.arrivals[t] for t in REQUIRED) and (
                    self.snap.diagnostics or now - self.start > 3.0)  # diagnostics are 1 Hz
                late = self.timeout > 0 and now - self.start > self.timeout
                if not late and not (have and now - self.start >= self.window):
                    return
                if not have:
                    self.exit_code = 1
                    self.get_logger().error(f'no complete data within {self.timeout} s')
            print(render(self.snap, self.tty), end='' if self.tty else '\n', flush=True)
            if self.once:
                raise SystemExit(self.exit_code)  # out of the spin; run() cleans up

    return Monitor()


def main(args: list[str] | None = None) -> int:
    """Run the monitor until Ctrl-C / SIGTERM (or, with ``--once``, one complete snapshot)."""
    from rclpy.utilities import remove_ros_args

    from invpend_ros.nodes.common import run

    p = argparse.ArgumentParser(prog='monitor', description=__doc__.strip().splitlines()[0])
    p.add_argument('--plain', action='store_true', help='one plain line per refresh')
    p.add_argument('--once', action='store_true', help='print one complete snapshot and exit')
    p.add_argument('--timeout', type=float, default=0.0, help='with --once: give up after s')
    opts = p.parse_args(remove_ros_args(sys.argv if args is None else args)[1:])

    def factory() -> Any:
        return _make_node(opts.plain, opts.once, opts.timeout)

    factory.NODE_NAME = 'monitor'  # type: ignore[attr-defined]
    try:
        return run(factory, args)
    except SystemExit as done:  # --once: the snapshot is printed
        return int(done.code or 0)
    except BrokenPipeError:  # e.g. piped into `head`
        return 0


if __name__ == '__main__':
    sys.exit(main())
