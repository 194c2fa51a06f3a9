"""The dashboard in a real browser: Debian's Chromium driven by Playwright, on a live loop.

The three nodes run in lockstep (deterministic, unaffected by the machine's load) in a fresh
namespace, with the dashboard beside them; the page is opened in the system Chromium
(``executable_path``, no browser download) and used through its test hooks (``data-field``,
``data-action``, ``data-param``; every text a canvas draws is in its ``data-labels``).  One
test runs a realtime loop of its own, first (before the lockstep loop starts): the time shown
must be seconds since that loop started, not the wall-clock stamps.
``DASHBOARD_SCREENSHOT=<png>`` saves a 1440×900 screenshot of the live page
(docs/figures/dashboard.png is made that way).
"""

import json
import math
import os
from pathlib import Path
import re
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

from sensor_msgs.msg import JointState
from support.loops import LoopRun, record_qos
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
def browser():
    """One Chromium for the module (Playwright's sync API allows one driver at a time)."""
    with playwright.sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=CHROMIUM)
        try:
            yield chromium
        finally:
            chromium.close()


# ------------------------------------------------------------------ reading what is drawn
NUMBER = re.compile(r'[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?')
#: Epoch seconds are ~1.8e9: no number on the page comes near (the largest honest ones are
#: microsecond latencies and step counts).
EPOCH_SCALE = 1e8


def numbers(text):
    """Every number in ``text`` (``−`` read as a minus)."""
    return [float(m) for m in NUMBER.findall(text.replace('\u2212', '-'))]


def drawn(page):
    """Wait for two samples in the charts; return the title, t and every canvas's texts.

    ``{'clock': title text, 't': t, 'body': the page's text, 'canvases': [{'id', 'w', 'h',
    'labels': [{'kind', 'text', 'x0', 'x1', 'y0', 'y1'}…]}…]}``, read in one go (one frame).
    """
    page.page.wait_for_function('() => samples.length >= 2 && [...document.querySelectorAll('
                                '"canvas")].every(c => c.dataset.labels)', timeout=60_000)
    page.page.wait_for_timeout(200)   # a frame drawn since
    return page.page.evaluate(
        '() => ({clock: document.querySelector(\'[data-field="clock"]\').innerText,'
        ' t: parseFloat(document.querySelector(\'[data-field="t"]\').textContent),'
        ' body: document.body.innerText,'
        ' canvases: [...document.querySelectorAll("canvas")].map(c => ({id: c.id,'
        ' w: c.clientWidth, h: c.clientHeight, labels: JSON.parse(c.dataset.labels)}))})')


def check_time_axes(view, mode):
    """Check the title and every chart's ticks: seconds since the start, nothing cut off."""
    assert re.fullmatch(rf't = \d+\.\d s \({mode}\)', view['clock'].strip()), view['clock']
    t = view['t']
    assert 0.0 <= t < 1e6
    for c in view['canvases']:
        texts = [lab['text'] for lab in c['labels']]
        for lab in c['labels']:      # inside the canvas: no tick cut off
            assert 0 <= lab['x0'] and lab['x1'] <= c['w'] + 0.5, (c['id'], lab)
            assert 0 <= lab['y0'] and lab['y1'] <= c['h'] + 0.5, (c['id'], lab)
            assert all(abs(v) < 1e6 for v in numbers(lab['text'])), (c['id'], lab)
        if c['id'] == 'scene':
            continue
        assert 't [s]' in texts, texts
        xticks = [float(lab['text']) for lab in c['labels'] if lab['kind'] == 'xtick']
        assert len(xticks) >= 4, (c['id'], texts)
        # the last 10 s (0-10 s until then) of the loop's time, t the newest
        lo = max(0.0, t - 10.0) - 0.5
        assert all(lo <= v <= max(10.0, t) + 0.5 for v in xticks), (t, c['id'], xticks)
    assert all(abs(v) < EPOCH_SCALE for v in numbers(view['body'])), \
        [v for v in numbers(view['body']) if abs(v) >= EPOCH_SCALE]


def sig3(v):
    """``v`` to three significant digits (the margins panel's precision)."""
    return float(f'{v:.3g}')


def shown(text):
    """Read the number a margins field shows (``172 ms`` as 172, ∞ as inf)."""
    text = text.replace(' ms', '').strip()
    return math.inf if text == '∞' else float(text)


def margins_match(loop, page):
    """Whether the margins panel shows the controller's /diagnostics values (3 digits).

    Returns (ok, what was compared) for the newest status the probe holds.
    """
    entry = loop.diag.get('controller')
    if entry is None:
        return False, 'no controller status yet'
    level, message, values = entry
    f = page.page.evaluate('() => Object.fromEntries([...document.querySelectorAll('
                           '\'[data-field^="margin."]\')].map(e => [e.dataset.field.slice(7),'
                           ' e.textContent]))')
    try:
        lower, upper = (shown(v) for v in f['gain_margin'].split(' … '))
        got = {'delay_margin': shown(f['delay_margin']), 'gain_margin_lower': lower,
               'gain_margin_upper': upper, 'sensitivity_peak': shown(f['sensitivity_peak']),
               'design_delay': shown(f['design_delay']), 'margins_noise': f['margins_noise'],
               'warning': f['warning']}
    except ValueError:       # not shown yet ('–')
        return False, f
    want = {'delay_margin': sig3(1e3 * float(values['delay_margin_s'])),
            'gain_margin_lower': sig3(float(values['gain_margin_lower'])),
            'gain_margin_upper': sig3(float(values['gain_margin_upper'])),
            'sensitivity_peak': sig3(float(values['sensitivity_peak'])),
            'design_delay': sig3(1e3 * float(values['design_delay_s'])),
            'margins_noise': values['margins_noise'],
            'warning': message if level >= 1 else ''}
    ok = all(got[k] == want[k] if isinstance(want[k], str) or math.isinf(want[k])
             else got[k] == pytest.approx(want[k], rel=5e-3, abs=1e-12) for k in want)
    return ok, {'want': want, 'got': got}


def check_margins(loop, page, timeout=60.0):
    """Check the panel equals the controller's values and has the colour its ratio calls for."""
    seen = {}

    def match():
        ok, seen['last'] = margins_match(loop, page)
        return ok
    assert loop.spin_until(match, timeout, every=0.5), json.dumps(seen['last'], default=str)
    panel = page.page.evaluate(
        '() => { const p = document.querySelector(\'[data-field="margins"]\');'
        ' return {verdict: p.dataset.verdict, colour: getComputedStyle(p).borderLeftColor,'
        ' ratio: p.querySelector(\'[data-field="margin.ratio"]\').textContent,'
        ' dm: p.querySelector(\'[data-field="margin.delay_margin"]\').textContent,'
        ' p99: p.querySelector(\'[data-field="latency_p99_ms"]\').textContent,'
        ' line: p.querySelector(\'[data-field="margin.line"]\').textContent}; }')
    dm, p99 = shown(panel['dm']), float(panel['p99'])
    if math.isinf(dm):
        assert panel['verdict'] == 'none', panel
        return panel
    ratio = float(numbers(panel['ratio'])[0])
    assert ratio == pytest.approx(dm / p99, rel=2e-2), panel     # of the numbers shown
    verdict = 'ok' if ratio >= 2 else 'tight' if ratio >= 1 else 'exceeded'
    colour = {'ok': 'rgb(26, 127, 55)', 'tight': 'rgb(212, 160, 0)',
              'exceeded': 'rgb(198, 40, 40)'}[verdict]
    assert (panel['verdict'], panel['colour']) == (verdict, colour), panel
    assert panel['dm'] in panel['line'] and panel['line'], panel
    return panel


def test_realtime_time_is_seconds_since_the_loop_started(tmp_path, browser):
    """Realtime: the title and the axes count from the loop's first sample, not 1.8e9 s.

    The stamps are wall-clock (the plant's clock: sample j at t0 + j·T).  The dashboard is
    started seconds after the loop, so "since the dashboard first heard a stamp" would read
    low: the page must show a stamp − t0 (t0 the first stamp the probe recorded) of a sample
    published after the dashboard started (it hears no older one) and before the page was
    read — no bound on how far the page lags behind, which is the machine's load, not the
    page's arithmetic.  Runs first, with a loop of its own, before the module's lockstep loop.
    """
    loop = LoopRun([CONFIG / 'single_full_state.yaml'], tmp_path, 'realtime')
    dash = page = None
    try:
        loop.wait_started()
        t0 = loop.states[0][0]
        loop.spin_for(max(0.0, 4.0 - (time.time() - t0)))
        started = time.time() - t0         # the dashboard hears no stamp older than this
        assert started > 4.0
        dash = DashboardProcess(loop.ns, tmp_path)
        page = Page(browser, dash.url)
        page.number('t', timeout=60.0)
        view = drawn(page)
        since = time.time() - t0
        check_time_axes(view, 'realtime, since the loop started')
        # shown with one decimal; one period (10 ms) of stamp granularity besides
        assert started - 0.1 <= view['t'] <= since + 0.1, (started, view['t'], since)
        assert 'since start' in page.page.locator('dd[data-key="sim_time_s"]').inner_text()
        check_margins(loop, page)
    finally:
        code, err = _close(page, dash, loop)
    assert code == 0 and 'Traceback' not in err, err[-3000:]


def _close(page, dash, loop):
    """Close the page (if opened), stop the dashboard (if started), then the loop.

    Returns the dashboard's (exit code, stderr); (0, '') when it never started.
    """
    if page is not None:
        page.close()
    code, err = dash.stop() if dash else (0, '')
    loop.stop()
    return code, err


def test_a_restarted_plant_is_a_new_run_on_the_page(tmp_path, browser):
    """Lockstep, the plant SIGKILLed and replaced: the page's time starts again (issue 19).

    The new plant's run starts at t = 0: the title's t falls back below the old run's (20 s
    in), the charts drop the old run's samples (none newer than the title's t) and the axes read
    seconds since the start; the dashboard stays up and exits cleanly.
    """
    loop = LoopRun([CONFIG / 'single_full_state.yaml', lockstep_layer(tmp_path)], tmp_path,
                   'lockstep', compose=False)   # the plant is killed
    dash = page = None
    try:
        spare = loop.start('plant', '_restarted', standby=True)
        loop.wait_started()
        dash = DashboardProcess(loop.ns, tmp_path)
        page = Page(browser, dash.url)
        # the probe is spun meanwhile: a lockstep plant does not outrun its reliable readers
        shown = '() => parseFloat(document.querySelector(\'[data-field="t"]\').textContent)'
        assert loop.spin_until(lambda: page.page.evaluate(shown) > 20, 180.0, every=0.5), \
            'the page never showed t > 20 s'   # the dashboard hears the new run well before
        before = drawn(page)['t']
        # every change of the title's t, as it happens (the new run passes any window a
        # poll could wait for in a fraction of a second): the first fall of more than 1 s,
        # with the charts' newest sample at that moment (the observer runs after the
        # frame's handler has updated the samples)
        page.page.evaluate(
            '() => { const e = document.querySelector(\'[data-field="t"]\');'
            ' window.__drop = null; let prev = parseFloat(e.textContent);'
            ' new MutationObserver(() => { const t = parseFloat(e.textContent);'
            ' if (window.__drop === null && t < prev - 1) window.__drop = [prev, t,'
            ' samples.length, samples.length ? samples[samples.length - 1].t : null];'
            ' prev = t; }).observe(e, {childList: true, characterData: true, subtree: true});'
            ' }')
        loop.swap_in('plant', spare, delay=0.3)
        assert loop.spin_until(lambda: page.page.evaluate('() => window.__drop !== null'),
                               120.0, every=0.5), ('the page time did not fall back',
                                                   page.page.evaluate(shown), before)
        old, t, n, newest = page.page.evaluate('() => window.__drop')
        # the old run's time, then the new run's from its start; the charts hold only the
        # new run's samples (a kept old one would be newer than t)
        assert old >= before and n >= 1 and newest <= t + 1e-9, (old, t, n, newest)
        page.page.wait_for_function('() => samples.length >= 2', timeout=60_000)
        check_time_axes(drawn(page), 'lockstep, simulated')
        assert dash.proc.poll() is None, 'the dashboard died at the new run'
    finally:
        code, err = _close(page, dash, loop)
    assert code == 0 and 'Traceback' not in err, err[-3000:]


# ------------------------------------------------------------------ the node's logic, no ROS
def test_margins_view_colours_the_delay_margin_against_the_latency():
    """≥ 2× p99 green (ok), ≥ 1× amber (tight), below red (exceeded); inf: none; NaN: unknown."""
    from invpend_ros.dashboard.node import margins_view
    values = {'delay_margin_s': '0.0783', 'gain_margin_lower': '0.5', 'gain_margin_upper': 'inf',
              'sensitivity_peak': '1.23456', 'design_delay_s': '0.01',
              'margins_noise': 'estimator'}
    cases = {0.030: 'ok', 0.05: 'tight', 0.0783: 'tight', 0.1: 'exceeded'}
    for p99, verdict in cases.items():
        m = margins_view(values, 0, 'running', p99, 'realtime')
        assert m['verdict'] == verdict and m['ratio'] == pytest.approx(0.0783 / p99), m
        assert m['note'] == '' and m['warning'] == ''
    assert m['fields'] == {'delay_margin': '78.3 ms', 'gain_margin': '0.5 … ∞',
                           'sensitivity_peak': '1.23', 'design_delay': '10 ms',
                           'margins_noise': 'estimator', 'latency_p99': '100 ms'}
    assert m['line'].startswith('latency p99 100 ms > delay margin 78.3 ms')
    warned = margins_view(values, 1, 'delay margin 78.3 ms < measured …', 0.1, 'realtime')
    assert warned['warning'] == 'delay margin 78.3 ms < measured …'
    assert margins_view({**values, 'delay_margin_s': 'inf'}, 0, '', 0.1, None)['verdict'] == \
        'none'
    nan = margins_view({**values, 'delay_margin_s': 'nan'}, 0, '', 0.1, 'lockstep')
    assert nan['verdict'] == 'unknown' and nan['fields']['delay_margin'] == '–'
    assert 'does not delay the simulated loop' in nan['note']
    assert margins_view({}, 0, '', None, None)['verdict'] == 'unknown'
    json.dumps(margins_view({}, 2, 'x', None, None), allow_nan=False)   # what the server sends


def test_loop_time_counts_from_the_first_sample():
    """Lockstep: the stamp; realtime: stamp − (newest stamp − (step + skipped)·T), kept."""
    from invpend_ros.dashboard.node import LoopTime
    clock = LoopTime()
    assert clock.since_start(5.0) is None                 # no mode yet
    clock.mode = 'lockstep'
    assert clock.since_start(12.34) == 12.34
    rt = LoopTime()
    rt.period = 0.01
    epoch = 1_797_874_461.0
    rt.heard(epoch + 3.0, {'time_mode': 'realtime', 'step': '290', 'skipped_periods': '10'})
    assert rt.since_start(epoch + 3.5) == pytest.approx(3.5, abs=1e-6)
    rt.heard(epoch + 4.02, {'time_mode': 'realtime', 'step': '390', 'skipped_periods': '10'})
    assert rt.since_start(epoch + 5.0) == pytest.approx(5.0, abs=1e-6)   # kept, not jittered
    rt.heard(epoch + 100.0, {'time_mode': 'realtime', 'step': '50', 'skipped_periods': '0'})
    assert rt.since_start(epoch + 100.0) == pytest.approx(0.5, abs=1e-6)  # a new plant run


@pytest.fixture(scope='module')
def live(tmp_path_factory, browser):
    """Start the loop and the dashboard; yield (loop, dashboard, browser)."""
    tmp = tmp_path_factory.mktemp('dashboard')
    params = [CONFIG / 'single_full_state.yaml', lockstep_layer(tmp), _layer(tmp)]
    loop = LoopRun(params, tmp, 'lockstep')
    dash = None
    try:
        loop.wait_started()
        dash = DashboardProcess(loop.ns, tmp)
        yield loop, dash, browser
    finally:
        code, err = dash.stop() if dash else (0, '')
        loop.stop()
        assert code == 0 and 'Traceback' not in err, err[-3000:]


class Page:
    """One browser page on the dashboard; every request and WebSocket it makes is recorded."""

    def __init__(self, browser, url, width=1220, height=760):
        self.context = browser.new_context(viewport={'width': width, 'height': height})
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
        """Close the page's WebSocket first (a close frame, no reconnect), then the page.

        A page torn down with its socket open can land the server's next state frame on a
        closing transport (aiohttp's ``ClientConnectionResetError``, logged with a traceback).
        """
        try:
            self.page.evaluate('() => { if (ws) { ws.onclose = null; ws.close(); } }')
            self.page.wait_for_function('() => !ws || ws.readyState === WebSocket.CLOSED',
                                        timeout=5_000)
        except playwright.Error:
            pass     # the page is gone already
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
    assert page.text('law') == 'lqr' and page.text('mpc_solve') == '–'   # the law, no MPC
    page.page.wait_for_function('t0 => parseFloat(document.querySelector(\'[data-field="t"]\')'
                                '.textContent) > t0 + 1.0', arg=first['t'], timeout=60_000)
    later = {n: float(page.text(n)) for n in ('cart_position', 'pole1_angle', 'force')}
    assert later != {n: first[n] for n in later}
    assert page.text('pole1_velocity') != '–' and page.text('cart_velocity') != '–'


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
    # A reader of its own, from just before the reset: the probe's recording reader can hold
    # a backlog of 10 000 lockstep states from the tests that drove the page without spinning
    # it, and a composed lockstep loop (5-6x real time) outruns its draining, so the reset's
    # own states would be pushed out of that queue before the probe reached them.
    theta = []
    sub = loop.node.create_subscription(JointState, 'true_state',
                                        lambda m: theta.append(m.position[1]),
                                        record_qos('lockstep'))
    try:
        page.number('t')
        page.page.click('[data-action="reset"]')
        page.wait_text('last_result', 'reset: ok')
        assert loop.spin_until(lambda: any(abs(th - 0.1) < 0.005 for th in theta), 120.0), \
            'no state near θ = 0.1 rad after the reset'
    finally:
        loop.node.destroy_subscription(sub)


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
    seconds.  On a loaded machine the probe can lose a state the plant's writer history (100
    deep) no longer holds; then the push is made again, 3 s later (at most three times).
    """
    loop = live[0]
    assert loop.spin_until(lambda: loop.node.count_subscribers(f'{loop.ns}/disturbance') > 0,
                           DISCOVERY), 'nobody subscribes to disturbance (the plant should)'
    page.number('t')
    tries = []
    for _ in range(3):
        tries.append(_push_once(loop, page))
        if tries[-1]['xdot'] is not None:
            break
        loop.spin_for(3.0)     # the controller brings the pendulum back to rest first
    found = tries[-1]
    assert found['xdot'] is not None, json.dumps(tries)
    v = found['xdot']
    kick = (v[2] - v[1]) - (v[1] - v[0])
    assert 0.085 < kick < 0.115, json.dumps({**found, 'kick': kick})


def _push_once(loop, page):
    """Click push-right; return the first echo's stamp t_e, T and ẋ at t_e − 2T, − T, t_e.

    ``xdot`` is None when the probe lost one of those states.
    """
    echoes = []
    # VOLATILE: no replay of the writer's history (the pushes of the module's other tests);
    # matched before the click, so this push's echoes all arrive
    sub = loop.node.create_subscription(
        WrenchStamped, 'applied_disturbance',
        lambda m: echoes.append((stamp_ns(m.header.stamp), m.wrench.force.x)),
        QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        assert loop.spin_until(lambda: sub.get_publisher_count() > 0, DISCOVERY)
        page.page.click('[data-action="push-right"]')
        page.wait_text('last_result', f'disturbance {PUSH_FORCE:+g} N published')
        assert loop.spin_until(lambda: any(f > 0 for _, f in echoes), 60.0), \
            'no applied_disturbance echo of the push'
        loop.spin_for(0.3)                      # the rest of this push's echoes
    finally:
        loop.node.destroy_subscription(sub)
    t_e, force = min(e for e in echoes if e[1] > 0)
    assert force == pytest.approx(PUSH_FORCE, abs=1e-9)
    stamps = np.array([round(r[0] * 1e9) for r in loop.states])
    T = int(np.median(np.diff(stamps[-100:])))
    assert loop.spin_until(lambda: round(loop.states[-1][0] * 1e9) >= t_e, 60.0)
    by_stamp = {round(r[0] * 1e9): r[3] for r in loop.states}   # cart velocity ẋ
    wanted = [t_e - j * T for j in (2, 1, 0)]
    xdot = [by_stamp[t] for t in wanted] if all(t in by_stamp for t in wanted) else None
    return {'t_e_ns': t_e, 'T_ns': T, 'xdot': xdot}


def test_title_and_axes_read_seconds_since_the_start(live, page):
    """Lockstep: t is simulated time (the stamps k·T), named so; ticks readable, not cut off.

    These tests come last: they do not spin the probe, whose recording the ones above read.
    """
    view = drawn(page)
    check_time_axes(view, 'lockstep, simulated')
    # the plant's own clock as the page shows it (sim_time_s = k·T, its 1 Hz status; the
    # probe's recording may trail the loop by many seconds on a loaded machine).  The status
    # is up to a wall second or so old, i.e. real_time_factor (same status) × that in
    # simulated time: 3 wall s of it allowed (composed, lockstep runs at 5-6x real time)
    t, sim, rtf = page.page.evaluate(
        '() => [\'[data-field="t"]\', \'dd[data-key="sim_time_s"]\','
        ' \'dd[data-key="real_time_factor"]\'].map('
        's => parseFloat(document.querySelector(s).textContent))')
    assert math.isfinite(rtf) and rtf > 0, rtf
    assert sim - 0.1 <= t <= sim + 3.0 * max(rtf, 1.0), (t, sim, rtf)


def test_margins_panel_shows_the_controller_diagnostics(live, page):
    """Delay margin, gain margins, Ms, design delay as the controller's /diagnostics say.

    Compared to three significant digits with the probe's newest ``controller: loop`` status;
    the colour follows delay margin / latency p99 of the numbers shown (≥ 2 green, ≥ 1 amber,
    else red); lockstep says the latency does not delay the simulated loop.
    """
    loop = live[0]
    page.number('t')
    assert loop.spin_until(lambda: loop.value('controller', 'margins_noise', str) == 'estimator',
                           60.0), 'the controller never analysed with the estimator\'s Vd/Vn'
    check_margins(loop, page)
    assert 'lockstep: the latency does not delay' in page.text('margin.note')


@pytest.mark.parametrize('width', [1280, 1920])
def test_layout_holds_at_1280_and_1920(live, width):
    """The grid: no horizontal overflow, panels aligned, diagnostics open, scene fits the model.

    Scene beside the numbers, charts beside the controls (same tops and bottoms), the
    diagnostics across both; every node's keys visible without a click; the single pendulum's
    canvas as tall as the pole needs (tip near the top, track near the bottom).
    """
    page = Page(live[2], live[1].url, width, 900)
    try:
        page.number('t')
        page.wait_text('diag.controller', 'delay_margin_s')
        drawn(page)
        box = page.page.evaluate(
            '() => { const r = s => { const b = document.querySelector(s)'
            '.getBoundingClientRect(); return [b.left, b.top, b.right, b.bottom]; };'
            ' return {scroll: document.documentElement.scrollWidth, inner: innerWidth,'
            ' scene: r("#scene-card"), side: r(".side"), charts: r(".charts"),'
            ' controls: r(".controls"), diag: r(".diag"),'
            ' nodes: [...document.querySelectorAll("#diag .node")].map(n => {'
            '   const b = n.getBoundingClientRect(); return {top: b.top, right: b.right,'
            '   text: n.innerText, dd: Math.max(...[...n.querySelectorAll("dd")].map('
            '   d => d.getBoundingClientRect().right))}; }),'
            ' details: document.querySelectorAll("details").length,'
            ' overflow: [...document.querySelectorAll(".card")].filter('
            '   c => c.scrollWidth > c.clientWidth + 1).map(c => c.className),'
            ' scene_view: JSON.parse(document.getElementById("scene").dataset.scene)}; }')
        assert box['scroll'] <= box['inner'] == width, box
        assert not box['overflow'], box['overflow']
        L, T, R, B = range(4)
        close = lambda a, b: abs(a - b) <= 1.0   # noqa: E731
        assert close(box['scene'][T], box['side'][T]) and close(box['scene'][B], box['side'][B])
        assert close(box['charts'][T], box['controls'][T])
        assert close(box['charts'][B], box['controls'][B])
        assert close(box['scene'][L], box['charts'][L])
        assert close(box['side'][L], box['controls'][L])
        assert close(box['diag'][L], box['scene'][L]) and close(box['diag'][R], box['side'][R])
        assert box['diag'][T] >= box['charts'][B]
        assert box['scene'][R] < box['side'][L]
        nodes = box['nodes']
        assert [n['text'].split(':')[0] for n in nodes] == ['plant', 'estimator', 'controller']
        assert len({round(n['top']) for n in nodes}) == 1, nodes    # side by side
        assert box['details'] == 0
        for n, key in zip(nodes, ('latency_p99_us', 'nis_p99', 'delay_margin_s')):
            assert key in n['text'] and n['dd'] <= n['right'] + 0.5, n
        v = box['scene_view']
        assert 220 <= v['H'] <= 340 and not v['hanging'], v
        assert 0 <= v['top'] < 0.15 * v['H'], v          # the upright pole's tip near the top
        assert v['trackY'] > 0.8 * v['H'], v             # the track near the bottom
        assert v['view'][0] < -1.5 and v['view'][1] > 1.5, v   # the slider's range in view
    finally:
        page.close()


def test_screenshot(live):
    """``DASHBOARD_SCREENSHOT=<png>``: save the live page at 1440×900, charts filled.

    The whole page (the diagnostics below the fold too); skipped without the variable.
    """
    shot = os.environ.get('DASHBOARD_SCREENSHOT')
    if not shot:
        pytest.skip('set DASHBOARD_SCREENSHOT=<png> to save a screenshot')
    page = Page(live[2], live[1].url, 1440, 900)
    try:
        page.wait_text('diag.controller', 'delay_margin_s')
        page.page.wait_for_function('() => samples.length && samples[samples.length - 1].t - '
                                    'samples[0].t > 9.5', timeout=120_000)
        page.page.screenshot(path=shot, full_page=True)
    finally:
        page.close()
