"""Restart resilience: each loop node SIGKILLed and restarted while the others run, both modes.

One loop per time mode; in it the controller, then the estimator, then the plant is killed
and replaced by a warm spare (a supervisor's restart without Python's start-up), 0.3 s later.
The loop must resume, judged on the stamps: a force answering a sample after the outage
(lockstep: the next force stamp after the last one before the kill, or sample 0 of the new
run after a plant restart), then an unbroken run of samples (lockstep: every period).  The
counters must say what happened: a restarted plant is one new run for the estimator and the
controller (realtime: the estimator; the controller sees a gap and clears its integrator); a
restarted estimator or controller is none (their peers' replayed history is refused as out of
order).  The pendulum must be balanced after each outage (realtime: where the outage
allows it; a pole that fell in a long outage on a loaded machine is reset first), and the
monitor (``--plain``) must follow the new run (lockstep: its time restarts) and exit
cleanly.  The outages (wall s; lockstep also the periods stepped with the last force
meanwhile) are printed for docs/faults.md.
"""

import time

import numpy as np
import pytest

from support.loops import assert_clean_exit, LoopRun
from support.nodes import CONFIG, lockstep_layer, NODES, SLOW_POLE

pytestmark = [pytest.mark.ros, pytest.mark.slow]
FULL = CONFIG / 'single_full_state.yaml'
PERIOD = 0.01
BALANCED = 0.05   # rad, over the last 0.5 s of stamps
SPARE_DELAY = 0.3  # s between the kill and the spare's release
ORDER = ('controller', 'estimator', 'plant')
FALL_ANGLE = 1.0   # single_full_state.yaml, fall_policy stop


def _counter(run, node, key, after):
    """Return ``key`` of ``node``'s first diagnostics received after wall ``after``."""
    entry = run.wait_diag(node, lambda lv, m, v: key in v and v[key] != '', 10.0, after=after)
    assert entry is not None, f'no diagnostics of {node} after the restart'
    return int(float(entry[2][key]))


def _restart(run, name, spare, lockstep):
    """Kill ``name``, release its spare, wait until the loop is back; return a report."""
    timeouts0 = run.value('plant', 'timeouts')
    wall_kill = time.monotonic()
    run.kill(name)
    t_kill = time.time()   # once dead: no sample of the old plant is stamped later
    run.spin_for(SPARE_DELAY)   # drains what the probe had queued before the kill
    last_force = max(f[0] for f in run.forces)
    run.release(name, spare)

    def back():
        after = [f for f in run.forces if f[2] > wall_kill]
        if name == 'plant' and lockstep:   # the new run's sample 0
            return next((f for f in after if f[0] == 0.0), None)
        if not lockstep:                    # stamps are the system clock
            return next((f for f in after if f[0] > t_kill), None)
        return next((f for f in after if f[0] > last_force), None)
    assert run.spin_until(lambda: back() is not None, 60.0), \
        f'{name}: the loop did not resume (exited: {run.exited()}, diagnostics: {run.diag})'
    first = back()
    report = {'outage_s': (first[0] - t_kill) if not lockstep else (first[2] - wall_kill)}

    def since():   # from the answered sample on, in arrival order.  Lockstep: the first
        # force may answer the sample the plant published just before the kill (the old
        # controller's last force stepped it; the new one is handed the estimator's last
        # estimate), which the probe received before wall_kill: look 1 s further back (a
        # stamp is unique there: the plant's new run starts at 0 long after its old one did)
        x = run.x(wall_kill - 1.0)
        hit = np.flatnonzero(x[:, 0] == first[0]) if len(x) else []
        if len(hit):
            return x[hit[-1]:]
        # the probe never got that sample: a new plant's first samples can go out before the
        # probe has matched its writer (realtime: best effort; lockstep under load: the
        # writer's 100-sample history had moved on — seen with two of these tests at once);
        # judge from the samples it got after that force (the old plant was long dead)
        later = run.x(first[2])
        return later[later[:, 0] >= first[0]] if len(later) else later

    def settled():   # 5 s of stamps after the outage (a restarted plant: from 0.1 rad), and
        x = since()      # then balanced, fallen, or 30 s of stamps
        if not len(x) or x[-1, 0] - first[0] < 5.0:
            return False
        end = np.abs(x[x[:, 0] > x[-1, 0] - 0.5, 2]).max()
        return end < BALANCED or np.abs(x[:, 2]).max() >= FALL_ANGLE or x[-1, 0] - first[0] > 30

    def five_seconds():
        assert run.spin_until(settled, 180.0), \
            f'{name}: the loop stopped after resuming (exited: {run.exited()}, answered ' \
            f'{first}, states since: {len(since())}, last: {run.states[-1]})'
        return since()
    x = five_seconds()
    report['fell'] = bool(np.abs(x[:, 2]).max() >= FALL_ANGLE)
    if report['fell']:   # realtime, an outage longer than the pole stands: reset, then judge
        assert not lockstep, report
        assert run.reset('plant').success
        t_reset = time.monotonic()
        assert run.spin_until(lambda: any(f[2] > t_reset for f in run.forces), 30.0)
        first = next(f for f in run.forces if f[2] > t_reset)
        x = five_seconds()
    stamps = x[:, 0]
    assert np.all(np.diff(stamps) > 0), f'{name}: stamps not increasing after the restart'
    if lockstep:   # every period, none skipped (the probe's reader is reliable)
        assert np.allclose(np.diff(stamps), PERIOD, atol=1e-9), f'{name}: lost steps'
    outage = run.x(wall_kill)
    report['max_theta_rad'] = float(np.abs(outage[:, 2]).max())   # from the kill on
    report['max_theta_after_rad'] = float(np.abs(x[:, 2]).max())
    report['theta_end_rad'] = float(np.abs(x[stamps > stamps[-1] - 0.5, 2]).max())
    wall_back = first[2]
    report['new_runs'] = {n: _counter(run, n, 'new_runs', wall_back)
                          for n in ('estimator', 'controller')}
    if name != 'plant' and lockstep:
        report['held_force_periods'] = (_counter(run, 'plant', 'timeouts', wall_back)
                                        - int(timeouts0))
    report['integrator_resets'] = _counter(run, 'controller', 'integrator_resets', wall_back)
    return report


@pytest.mark.parametrize('mode', ('lockstep',
                                  pytest.param('realtime', marks=pytest.mark.wallclock)))
def test_every_single_node_restart_resumes_the_loop(tmp_path, mode):
    lockstep = mode == 'lockstep'
    slow = tmp_path / 'slow.yaml'
    slow.write_text(SLOW_POLE)
    params = [FULL, lockstep_layer(tmp_path)] if lockstep else [FULL, slow]
    run = LoopRun(params, tmp_path, mode, names=NODES + ('monitor',),
                  args={'monitor': ('--plain',)}, compose=False)   # each node is killed
    monitor_log = run.procs['monitor'].stdout_path
    reports = {}
    try:
        spares = {name: run.start(name, '_restarted', standby=True) for name in ORDER}
        run.wait_started()
        t = run.states[-1][0]
        run.spin_until(lambda: run.states[-1][0] > t + 2.0, 60.0)
        for name in ORDER:
            reports[name] = _restart(run, name, spares[name], lockstep)
            print(mode, name, reports[name])
    finally:
        codes = run.stop()
    print(mode, reports)
    for name, r in reports.items():
        assert r['theta_end_rad'] < BALANCED, (name, r)
    # the controller and the estimator restarted: no new run anywhere (the peers' replayed
    # history, lockstep, is out of order); the plant restarted: one (realtime: the estimator)
    assert reports['controller']['new_runs'] == {'estimator': 0, 'controller': 0}
    assert reports['estimator']['new_runs'] == {'estimator': 0, 'controller': 0}
    assert reports['plant']['new_runs'] == {'estimator': 1, 'controller': 1 if lockstep else 0}
    if not lockstep:   # realtime: the controller sees a gap in the estimates, clears it
        assert reports['plant']['integrator_resets'] >= 1
    # the monitor follows the new run (lockstep: its time axis restarts) and exits cleanly
    shown = [float(w[2:]) for line in monitor_log.read_text().splitlines()
             for w in line.split()[:1] if w.startswith('t=') and w[2:] not in ('', 'n/a', '–')]
    assert shown, 'the monitor printed no time'
    if lockstep:
        assert any(b < a - 1.0 for a, b in zip(shown, shown[1:])), 'monitor: no restart seen'
    assert_clean_exit(codes)
