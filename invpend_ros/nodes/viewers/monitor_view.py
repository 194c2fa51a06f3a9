"""What the monitor shows, ROS-free: a :class:`Snapshot` of the loop and its rendering.

Positions are shown in m, angles in degrees (velocities in m/s and deg/s).  On a TTY
:func:`render` redraws the screen (ANSI home + clear); otherwise it is one line ``t=<true_state
stamp> x=… θ1=… u=… sat=<at limit> err=<position errors per joint> hz=<true_state rate>
lat_p50=… lat_p99=… plant=<level>``.  The keys read from the diagnostics are the contract's
(:mod:`invpend_ros.interface`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Sequence

from invpend_ros import interface as ifc

#: Topics that a snapshot needs before ``once`` prints it.
REQUIRED = (ifc.TRUE_STATE, ifc.STATE_ESTIMATE, ifc.FORCE)
#: Plant keys shown next to its level (watchdog and failure state).
WATCH_KEYS = (ifc.WATCHDOG_ACTIVE, ifc.TIMEOUTS, ifc.WATCHDOG, ifc.FAILURE)
HOME_CLEAR = '\x1b[H\x1b[2J'
NA = '–'
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
SAT_PLAIN = {None: NA, True: 'LIMIT', False: 'ok'}
SAT_TTY = {None: 'unknown', True: 'YES', False: 'no'}


@dataclass
class Status:
    """
    One node's ``<node>: loop`` diagnostic status.

    Parameters
    ----------
    level : int
        ``interface.OK``, ``WARN`` or ``ERROR`` (3: stale).
    message : str
        The status message.
    values : dict of str to str
        Its key/values (``interface.DIAGNOSTICS_KEYS`` of the node).
    """

    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)


@dataclass
class Snapshot:
    """
    Everything one refresh shows; NaN or empty mean *not received (yet)*.

    Parameters
    ----------
    t : float
        Stamp of the newest ``true_state`` (s).
    joints : list of str
        Joint names (``cart``, ``pole1`` …).
    true_pos, true_vel : list of float
        The true positions (m, rad) and velocities.
    est_pos, est_vel : list of float
        The estimate's positions and velocities.
    sigma : list of float
        √diag(P) in the state order [x, θ1..θN, ẋ, θ̇1..θ̇N].
    force : float
        The newest ``force`` (N).
    rates : dict of str to float
        Arrival rate per loop topic (Hz).
    diagnostics : dict of str to Status
        The newest loop status by node name.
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


def _val(values: dict[str, str], key: str) -> str:
    """Value of ``key`` followed by the unit its suffix names (``_us``…), or ``NA``."""
    v = values.get(key)
    if v is None or v.strip().lower() in ('nan', 'inf', '-inf', ''):
        return NA
    unit = key.rpartition('_')[2]
    return v + (unit if unit in ('us', 'ms', 's', 'hz') else '')


def at_limit(force: float, controller: Status | None) -> bool | None:
    """
    Whether the force is at the controller's limit.

    Parameters
    ----------
    force : float
        The force (N).
    controller : Status or None
        The controller's loop status.

    Returns
    -------
    bool or None
        ``|force| >= force_limit`` when the controller reports ``force_limit`` (0: no limit,
        never at it); ``None`` if the controller doesn't say or the force is not finite.
    """
    values = controller.values if controller else {}
    try:
        limit = float(values[ifc.FORCE_LIMIT])
    except (KeyError, ValueError):
        return None
    if limit <= 0 or not math.isfinite(limit):
        return False  # 0: no limit
    return bool(abs(force) >= limit * (1 - 1e-9)) if math.isfinite(force) else None


def _law(values: dict[str, str]) -> str:
    """Return the controller's law and, for mpc, its solve p50/p99 µs and fallbacks."""
    law = values.get(ifc.LAW, NA)
    if law != 'mpc':
        return law
    return (f'mpc(solve_p50={_val(values, ifc.MPC_SOLVE_P50_US)},'
            f'p99={_val(values, ifc.MPC_SOLVE_P99_US)},'
            f'fallbacks={_val(values, ifc.MPC_FALLBACKS)})')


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
    """
    Render one refresh of the monitor.

    Parameters
    ----------
    s : Snapshot
        What to show.
    tty : bool
        True: the full screen (ANSI redraw, fixed-width table); False: one plain line.

    Returns
    -------
    str
        The text to write.
    """
    plant = s.diagnostics.get('plant')
    pv = plant.values if plant else {}
    ctrl = s.diagnostics.get('controller')
    lim = at_limit(s.force, ctrl)
    state = LEVELS.get(plant.level, str(plant.level)) if plant else NA
    p50, p99 = _val(pv, ifc.LATENCY_P50_US), _val(pv, ifc.LATENCY_P99_US)
    rows = _joint_rows(s)
    law = _law(ctrl.values if ctrl else {})
    if not tty:
        pos = rows[:len(s.joints)]
        return ' '.join([f't={_num(s.t, ".3f")}'] + [
            f'{"x" if u == "m" else "θ" + name[4:]}={_num(v[0], unit=u)}'
            for name, u, v in pos] + [
            f'u={_num(s.force, ".3f", "N")}', f'sat={SAT_PLAIN[lim]}',
            f'err={",".join(_num(v[2]) for _, _, v in pos) or NA}',
            f'hz={_num(s.rates.get(ifc.TRUE_STATE), ".1f")}', f'lat_p50={p50}', f'lat_p99={p99}',
            f'plant={state}' + (f'({plant.message})' if plant and plant.level else ''),
            f'law={law}'])
    watch = [f'{k}={pv[k]}' for k in WATCH_KEYS if k in pv]
    lines = [f'invpend monitor   t = {_num(s.t, ".3f")} s   (positions m, angles deg)', '',
             f'{"joint":<12}{"unit":<7}{"true":>11}{"estimate":>11}{"error":>11}{"±σ":>11}']
    lines += [f'{name:<12}{u:<7}' + ''.join(f'{_num(v):>11}' for v in vals)
              for name, u, vals in rows]
    lines += ['', f'force        {_num(s.force, ".3f", " N")}   at limit: {SAT_TTY[lim]}   '
              f'saturation share {_val(ctrl.values if ctrl else {}, ifc.SATURATION_SHARE)}',
              'rates [Hz]' + ''.join(f'{t:>17}' for t in ifc.LOOP_TOPICS),
              ' ' * 10 + ''.join(f'{_num(s.rates.get(t), ".1f"):>17}' for t in ifc.LOOP_TOPICS),
              f'latency      p50 {p50}   p99 {p99}',
              f'law          {law}',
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
