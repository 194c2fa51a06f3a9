"""The dashboard in a real browser: Debian's Chromium driven by Playwright, on a live loop.

The three nodes run in lockstep (deterministic, unaffected by the machine's load) in a fresh
namespace, with the dashboard beside them; the page is opened in the system Chromium
(``executable_path``, no browser download) and used through its test hooks (``data-field``,
``data-action``, ``data-param``).  ``DASHBOARD_SCREENSHOT=<png>`` also saves a screenshot of
the live page (docs/figures/dashboard.png is made that way).
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import threading
import time
from urllib.parse import urlsplit

from geometry_msgs.msg import WrenchStamped
from invpend_ros.nodes.ros.messages import stamp_ns
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy

from support.loops import LoopRun
from support.nodes import CONFIG, DISCOVERY, lockstep_layer, node_env, ROOT

playwright = pytest.importorskip('playwright.sync_api', reason='playwright is not installed '
                                 '(requirements-py.txt: run scripts/setup.sh)')
CHROMIUM = shutil.which('chromium') or '/usr/bin/chromium'
if not Path(CHROMIUM).is_file():
    pytest.skip('Debian chromium is not installed (scripts/setup.sh installs it as root)',
                allow_module_level=True)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PUSH_FORCE = 50.0   # N, on the 5 kg cart


def _layer(tmp):
    """Start 0.1 rad off upright and stay there after a reset (reset check)."""
    path = tmp / 'dashboard.yaml'
    path.write_text('/**/plant:\n  ros__parameters:\n    initial_state: [0.0, 0.1, 0.0, 0.0]\n')
    return path


class DashboardProcess:
    """``python -m invpend_ros.dashboard.server`` in the loop's namespace, on a free port."""

    def __init__(self, namespace, log_dir):
        self.log = Path(log_dir) / 'dashboard.err'
        self._err = open(self.log, 'w')
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'invpend_ros.dashboard.server', '--port', '0',
             '--push-force', str(PUSH_FORCE), '--ros-args', '-r', f'__ns:={namespace}'],
            stdout=subprocess.PIPE, stderr=self._err, text=True, env=node_env(), cwd=ROOT)
        line = []
        reader = threading.Thread(target=lambda: line.append(self.proc.stdout.readline()))
        reader.start()
        reader.join(60.0)
        assert line and line[0].startswith('dashboard: http://127.0.0.1:'), (
            line, self.log.read_text())
        self.url = line[0].split()[-1]

    def stop(self):
        """SIGINT; return (exit code, stderr)."""
        self.proc.send_signal(2)
        try:
            code = self.proc.wait(20.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        self._err.close()
        return code, self.log.read_text()


@pytest.fixture(scope='module')
def live(tmp_path_factory):
    """Start the loop, the dashboard and a browser; yield (loop, dashboard, browser)."""
    tmp = tmp_path_factory.mktemp('dashboard')
    params = [CONFIG / 'single_full_state.yaml', lockstep_layer(tmp), _layer(tmp)]
    loop = LoopRun(params, tmp, 'lockstep')
    dash = None
    try:
        loop.wait_started()
        dash = DashboardProcess(loop.ns, tmp)
        with playwright.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM)
            try:
                yield loop, dash, browser
            finally:
                browser.close()
    finally:
        code, err = dash.stop() if dash else (0, '')
        loop.stop()
        assert code == 0 and 'Traceback' not in err, err[-3000:]


class Page:
    """One browser page on the dashboard; every request and WebSocket it makes is recorded."""

    def __init__(self, browser, url):
        self.context = browser.new_context(viewport={'width': 1220, 'height': 760})
        self.requests, self.blocked = [], []
        self.context.route('**/*', self._route)
        self.page = self.context.new_page()
        self.page.on('request', lambda r: self.requests.append(r.url))
        self.page.on('websocket', lambda ws: self.requests.append(ws.url))
        self.page.goto(url)

    def _route(self, route):
        host = urlsplit(route.request.url).hostname
        if host == '127.0.0.1':
            route.continue_()
        else:
            self.blocked.append(route.request.url)
            route.abort()

    def text(self, name):
        return self.page.locator(f'[data-field="{name}"]').inner_text()

    def number(self, name, timeout=30.0):
        """Wait for the field to show a number; return it."""
        self.page.wait_for_function(
            'n => { const e = document.querySelector(`[data-field="${n}"]`);'
            ' return e && isFinite(parseFloat(e.textContent)); }', arg=name,
            timeout=timeout * 1000)
        return float(self.text(name))

    def wait_text(self, name, needle, timeout=30.0):
        """Wait for ``needle`` in the field's text; return the text."""
        self.page.wait_for_function(
            '([n, s]) => { const e = document.querySelector(`[data-field="${n}"]`);'
            ' return e && e.textContent.includes(s); }', arg=[name, needle],
            timeout=timeout * 1000)
        return self.text(name)

    def apply(self, param, text):
        self.page.fill(f'[data-param="{param}"]', text)
        self.page.click('[data-action="apply-params"]')

    def close(self):
        self.context.close()


@pytest.fixture
def page(live):
    p = Page(live[2], live[1].url)
    yield p
    p.close()


def test_live_values_change(live, page):
    """The true state, the force, latency and every node's diagnostics arrive and move."""
    first = {n: page.number(n) for n in ('cart_position', 'pole1_angle', 'force', 't')}
    page.wait_text('diag.controller', 'controller: ')
    for node in ('plant', 'estimator'):
        assert page.text(f'diag.{node}').startswith(f'{node}: ')
    assert page.number('latency_p99_ms') > 0
    page.page.wait_for_function('t0 => parseFloat(document.querySelector(\'[data-field="t"]\')'
                                '.textContent) > t0 + 1.0', arg=first['t'], timeout=60_000)
    later = {n: float(page.text(n)) for n in ('cart_position', 'pole1_angle', 'force')}
    assert later != {n: first[n] for n in later}
    assert page.text('pole1_velocity') != '–' and page.text('cart_velocity') != '–'
    shot = os.environ.get('DASHBOARD_SCREENSHOT')
    if shot:
        page.page.wait_for_timeout(4000)   # let the strip charts fill
        page.page.screenshot(path=shot, full_page=True)


def test_bad_q_shows_the_node_refusal(live, page):
    """A Q of the wrong size reaches the controller, which refuses it with its reason."""
    loop = live[0]
    before = loop.probe.get('controller', ['Q'])['Q']
    page.number('t')
    page.apply('controller.Q', '1, 2')
    reason = page.wait_text('last_error', 'controller.Q: Q: expected 4 numbers')
    assert 'got 2' in reason
    assert loop.probe.get('controller', ['Q'])['Q'] == before


def test_non_finite_q_is_stopped_by_the_dashboard(live, page):
    """Not a number: refused by the dashboard's own validation, the node keeps its Q."""
    loop = live[0]
    before = loop.probe.get('controller', ['Q'])['Q']
    page.number('t')
    page.apply('controller.Q', '1, 10, nan, 100')
    page.wait_text('last_error', 'controller.Q: must be finite')
    assert loop.probe.get('controller', ['Q'])['Q'] == before


def test_good_q_is_applied(live, page):
    """A valid Q is set on the controller (read back through its parameter service)."""
    loop = live[0]
    page.number('t')
    page.apply('controller.Q', '2, 20, 20, 200')
    page.wait_text('last_result', 'params: ok applied controller.Q')
    assert list(loop.probe.get('controller', ['Q'])['Q']) == [2.0, 20.0, 20.0, 200.0]
    assert page.text('last_error') == ''


def test_setpoint_slider_moves_the_controller_setpoint(live, page):
    """The slider publishes ``setpoint``; the controller takes it as its parameter."""
    loop = live[0]
    page.number('t')
    page.page.fill('[data-control="setpoint"]', '0.5')
    page.wait_text('last_result', 'setpoint: ok setpoint 0.5 m published')
    assert loop.spin_until(lambda: loop.probe.get('controller', ['setpoint'])['setpoint'] == 0.5,
                           20.0, every=0.5)
    page.page.fill('[data-control="setpoint"]', '0')
    page.wait_text('last_result', 'setpoint: ok setpoint 0 m published')


def test_reset_restores_the_initial_state(live, page):
    """After the loop settles, reset puts the pendulum back at initial_state θ = 0.1 rad."""
    loop = live[0]
    assert loop.spin_until(lambda: len(loop.states) > 10 and abs(loop.states[-1][2]) < 0.02,
                           90.0), 'the loop did not settle'
    n = len(loop.states)
    page.number('t')
    page.page.click('[data-action="reset"]')
    page.wait_text('last_result', 'reset: ok')
    assert loop.spin_until(lambda: any(abs(r[2] - 0.1) < 0.005 for r in loop.states[n:]),
                           30.0), 'no state near θ = 0.1 rad after the reset'


def test_pause_and_resume_drive_the_lifecycle(live, page):
    """Pause deactivates plant, controller, estimator (the loop stops); resume reactivates."""
    loop = live[0]
    page.number('t')
    button = page.page.locator('[data-action="pause"]')
    assert button.is_enabled() and button.inner_text().strip() == 'pause'
    button.click()
    try:
        page.wait_text('last_result', 'pause: ok plant, controller, estimator inactive')
        page.page.wait_for_function('() => document.querySelector(\'[data-action="pause"]\')'
                                    '.textContent.trim() === "resume"', timeout=30_000)
        # paused = the states stop: none for 1 s (a trailing probe drains what was in flight
        # first, which took over 0.5 s on a slow VM); a plant that kept publishing never is
        assert loop.spin_until(lambda: time.monotonic() - loop.states[-1][-1] > 1.0, 30.0), \
            'the plant still publishes while paused'
        n = len(loop.states)
        assert page.wait_text('diag.plant', 'inactive')
    finally:
        button.click()
    page.wait_text('last_result', 'resume: ok estimator, controller, plant active')
    assert loop.spin_until(lambda: len(loop.states) > n + 100, 30.0), 'no states after resume'
    page.page.wait_for_function('() => document.querySelector(\'[data-action="pause"]\')'
                                '.textContent.trim() === "pause"', timeout=30_000)


def test_no_request_leaves_loopback(live, page):
    """Everything the page loads or opens is on 127.0.0.1 (the route would block the rest)."""
    page.number('cart_position')
    page.page.click('[data-action="push-left"]')
    page.wait_text('last_result', 'push: ok')
    assert page.requests and not page.blocked, page.blocked
    hosts = {urlsplit(u).hostname for u in page.requests}
    assert hosts == {'127.0.0.1'}, page.requests
    assert any(u.startswith('ws://127.0.0.1:') for u in page.requests)


def test_push_deflects_the_true_state(live, page):
    """A click on push-right pushes the plant: its echo says +F N, the cart takes F·T/M.

    The dashboard publishes ``disturbance`` (WrenchStamped, force.x = +F N, stamp zero); the
    plant holds it from its next period for ``disturbance_duration`` and echoes each period it
    acted in on ``applied_disturbance``, stamped at the period's end t_e.  Over that first
    period [t_e − T, t_e) the push adds F·T/M_eff to the cart velocity on top of what the
    controller was doing (the force for that period was computed before the push), so the
    second difference of ẋ at t_e is F·T/M_eff = 50 N · 0.01 s / 5 kg = 0.1 m/s: with the
    point-mass pole upright and at rest, (M + m)ẍ + m l θ̈ = F and l θ̈ = −ẍ give M_eff = M.
    Stamps, not arrival order, pick the samples: the lockstep probe may trail the plant by
    seconds.
    """
    loop = live[0]
    assert loop.spin_until(lambda: loop.node.count_subscribers(f'{loop.ns}/disturbance') > 0,
                           DISCOVERY), 'nobody subscribes to disturbance (the plant should)'
    echoes = []
    # VOLATILE: no replay of the writer's history (the pushes of the module's other tests);
    # matched before the click, so this push's echoes all arrive
    sub = loop.node.create_subscription(
        WrenchStamped, 'applied_disturbance',
        lambda m: echoes.append((stamp_ns(m.header.stamp), m.wrench.force.x)),
        QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        assert loop.spin_until(lambda: sub.get_publisher_count() > 0, DISCOVERY)
        page.number('t')
        page.page.click('[data-action="push-right"]')
        page.wait_text('last_result', f'disturbance {PUSH_FORCE:+g} N published')
        assert loop.spin_until(lambda: any(f > 0 for _, f in echoes), 60.0), \
            'no applied_disturbance echo of the push'
    finally:
        loop.node.destroy_subscription(sub)
    t_e, force = min(e for e in echoes if e[1] > 0)
    assert force == pytest.approx(PUSH_FORCE, abs=1e-9)
    stamps = np.array([round(r[0] * 1e9) for r in loop.states])
    T = int(np.median(np.diff(stamps[-100:])))
    assert loop.spin_until(lambda: round(loop.states[-1][0] * 1e9) >= t_e, 60.0)
    by_stamp = {round(r[0] * 1e9): r[3] for r in loop.states}   # cart velocity ẋ
    v = [by_stamp[t_e - j * T] for j in (2, 1, 0)]
    kick = (v[2] - v[1]) - (v[1] - v[0])
    assert 0.085 < kick < 0.115, json.dumps({'T_ns': T, 'xdot': v, 'kick': kick})
