"""Tests of the live monitor: pure rendering, and the node against fake DDS publishers."""

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from conftest import require_import
import pytest

from invpend_ros.nodes.viewers.monitor_view import at_limit, HOME_CLEAR, render, Snapshot, Status
from invpend_ros.tools.harness_parts.processes import with_package_path

ROOT = Path(__file__).resolve().parents[2]


def _snapshot() -> Snapshot:
    return Snapshot(
        t=12.345, joints=['cart', 'pole1'], true_pos=[0.1234, 0.05], true_vel=[0.2, -0.01],
        est_pos=[0.1244, 0.052], est_vel=[0.19, -0.011], sigma=[0.001, 0.002, 0.01, 0.02],
        force=1.5, rates={'true_state': 100.0, 'force': 99.0},
        diagnostics={'plant': Status(0, 'running', {'latency_p50_us': '850',
                                                    'latency_p99_us': '2100',
                                                    'watchdog': 'ok'}),
                     'controller': Status(0, 'ok', {'force_limit': '5.0'})})


def test_render_tty_full_screen():
    """The TTY screen redraws with ANSI home + clear and shows every quantity, angles in deg."""
    text = render(_snapshot(), tty=True)
    assert text.startswith(HOME_CLEAR)
    for needle in ('12.345', '0.1234', '2.8648', 'deg/s', '±σ', '0.1146', '1.500 N',
                   'at limit: no', 'p99 2100us', 'watchdog=ok', 'running'):
        assert needle in text, needle
    header, rates = next((a, b) for a, b in zip(text.splitlines(), text.splitlines()[1:])
                         if a.startswith('rates'))
    assert header.split()[2:4] == ['true_state', 'state_estimate']
    assert rates.split()[:2] == ['100.0', '–']
    assert max(len(line) for line in text.splitlines()) <= 99


def test_render_plain_one_line_without_escapes():
    """A non-TTY render is one line of key=value fields and no escape codes."""
    text = render(_snapshot(), tty=False)
    assert '\x1b' not in text and '\n' not in text
    assert text.startswith('t=12.345 x=0.1234m θ1=2.8648deg u=1.500N sat=ok err=0.0010,0.1146')
    assert 'lat_p99=2100us' in text and 'plant=OK' in text and 'hz=100.0' in text


@pytest.mark.parametrize('tty', [True, False])
def test_render_shows_the_law_and_its_solve_time(tty):
    """Show law lqr as such, law mpc with its solve p50/p99 and fallbacks."""
    s = _snapshot()
    s.diagnostics['controller'] = Status(0, 'ok', {'law': 'lqr'})
    assert ('law          lqr' if tty else 'law=lqr') in render(s, tty)
    s.diagnostics['controller'] = Status(0, 'ok', {
        'law': 'mpc', 'mpc_solve_p50_us': '310.5', 'mpc_solve_p99_us': '950.0',
        'mpc_fallbacks': '2'})
    assert 'mpc(solve_p50=310.5us,p99=950.0us,fallbacks=2)' in render(s, tty)


@pytest.mark.parametrize('tty', [True, False])
def test_render_missing_and_nan(tty):
    """Empty snapshots and NaN / short arrays render as placeholders, never crash."""
    assert '–' in render(Snapshot(), tty)
    s = Snapshot(joints=['cart', 'pole1'], true_pos=[math.nan, 0.1], true_vel=[],
                 est_pos=[0.0], force=math.inf,
                 diagnostics={'plant': Status(2, 'fell', {})})
    text = render(s, tty)
    assert 'nan' not in text.lower() and 'inf' not in text.lower()
    assert ('ERROR' in text) and ('fell' in text)
    assert ('n/a' in text or '–' in text)


def test_angle_error_wraps():
    """An estimate across ±π from the true angle shows a small error, not ~360°."""
    s = Snapshot(joints=['cart', 'pole1'], true_pos=[0.0, -3.1], est_pos=[0.0, 3.1])
    assert f'{math.degrees(6.2 - 2 * math.pi):.4f}' in render(s, True)


def test_at_limit_sources():
    """Force limit from the controller's diagnostics: force_limit, else unknown."""
    assert at_limit(5.0, Status(0, '', {'force_limit': '5.0'})) is True
    assert at_limit(-4.0, Status(0, '', {'force_limit': '5.0'})) is False
    assert at_limit(1.0, Status(0, '', {'force_limit': '0'})) is False  # no limit
    assert at_limit(1.0, Status(0, '', {'saturated': '1', 'saturation_share': '0.3'})) is None
    assert at_limit(1.0, None) is None


# ---------------------------------------------------------------- DDS
@pytest.fixture(scope='module')
def fake_loop():
    """Publish fake loop topics in a fresh namespace, yielded (true_state RELIABLE, others not)."""
    rclpy = require_import('rclpy')
    from support.nodes import fresh_namespace
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from invpend_ros.nodes.ros.qos import loop_qos

    ns = fresh_namespace()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('fake_loop', namespace=ns, context=ctx)
    pubs = {'true_state': node.create_publisher(JointState, 'true_state', loop_qos('lockstep')),
            'state_estimate': node.create_publisher(JointState, 'state_estimate',
                                                    loop_qos('realtime')),
            'state_covariance': node.create_publisher(Float64MultiArray, 'state_covariance',
                                                      loop_qos('realtime')),
            'force': node.create_publisher(WrenchStamped, 'force', loop_qos('realtime')),
            'diag': node.create_publisher(DiagnosticArray, '/diagnostics',
                                          QoSProfile(depth=10,
                                                     reliability=ReliabilityPolicy.RELIABLE))}
    stop = threading.Event()

    def status(name, fq, level, msg, **kv):
        return DiagnosticStatus(level=bytes([level]), name=f'{name}: loop', message=msg,
                                hardware_id=fq,
                                values=[KeyValue(key=k, value=v) for k, v in kv.items()])

    def loop():
        k = 0
        while not stop.is_set():
            t = 7.0 + 0.02 * k
            js = JointState(name=['cart', 'pole1'], position=[0.1234, 0.05],
                            velocity=[0.2, -0.01], effort=[1.5, 0.0])
            js.header.stamp.sec, js.header.stamp.nanosec = int(t), int(round(t % 1 * 1e9))
            pubs['true_state'].publish(js)
            est = JointState(name=['cart', 'pole1'], position=[0.1244, 0.052],
                             velocity=[0.19, -0.011], header=js.header)
            pubs['state_estimate'].publish(est)
            pubs['state_covariance'].publish(Float64MultiArray(
                data=[float(v) for v in (1e-6, 0, 0, 0, 0, 4e-6, 0, 0,
                                         0, 0, 1e-4, 0, 0, 0, 0, 4e-4)]))
            f = WrenchStamped(header=js.header)
            f.header.frame_id = 'cart'
            f.wrench.force.x = 1.5
            pubs['force'].publish(f)
            if k % 5 == 0:
                pubs['diag'].publish(DiagnosticArray(status=[
                    status('plant', f'{ns}/plant', 0, 'running', latency_p50_us='850',
                           latency_p99_us='2100'),
                    status('controller', f'{ns}/controller', 0, 'ok', force_limit='5.0'),
                    status('plant', '/other/plant', 2, 'other namespace fell')]))
            k += 1
            time.sleep(0.02)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    yield ns
    stop.set()
    thread.join(2)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _monitor(ns, *extra, ros=()):
    cmd = [sys.executable, '-m', 'invpend_ros.nodes.start', 'monitor', *extra,
           '--ros-args', '-r', f'__ns:={ns}', *ros]
    env = with_package_path(os.environ)
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.ros
def test_monitor_once_prints_published_values(fake_loop):
    """``once:=true`` prints one plain line with the published values and exits 0."""
    proc = _monitor(fake_loop, ros=('-p', 'once:=true', '-p', 'timeout:=10.0'))
    out, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    lines = [ln for ln in out.splitlines() if 'RTPS_' not in ln]  # FastDDS's own log lines
    assert len(lines) == 1 and '\x1b' not in lines[0], out
    for needle in ('x=0.1234m', 'θ1=2.8648deg', 'u=1.500N', 'sat=ok', 'err=0.0010,0.1146',
                   'lat_p50=850us', 'lat_p99=2100us', 'plant=OK'):
        assert needle in lines[0], (needle, lines[0])
    assert 7.0 <= float(lines[0].split()[0][2:]) < 60.0  # the true_state stamp
    assert 'Traceback' not in err  # and plant=OK: the /other namespace's ERROR was ignored


@pytest.mark.ros
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_monitor_plain_stream_and_clean_exit(fake_loop, sig):
    """``--plain`` prints a line per refresh; SIGINT / SIGTERM end it with 0, no traceback."""
    proc = _monitor(fake_loop, '--plain')
    lines = []
    deadline = time.monotonic() + 10
    while len(lines) < 3 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if 'x=0.1234m' in line:
            lines.append(line)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=10)
    assert len(lines) == 3, err
    assert proc.returncode == 0, err
    assert 'Traceback' not in err
