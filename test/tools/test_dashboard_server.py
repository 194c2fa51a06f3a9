"""The dashboard's validation and web server without ROS: a fake node records what reaches it.

The Host allow-list and the token (DNS rebinding) are checked on real sockets with raw
requests, so every header is the test's own; one test opens the token URL in Chromium
(skipped without Playwright or Debian's chromium) to show the cookie reaches the WebSocket.
"""

import asyncio
import json
import math
from pathlib import Path
import shutil
import socket

from aiohttp.test_utils import TestClient, TestServer
import pytest

from invpend_ros.dashboard import commands
from invpend_ros.dashboard.commands import CommandError, parse
from invpend_ros.dashboard.page import page_html
from invpend_ros.dashboard.guard import Guard, guard_for, is_loopback
from invpend_ros.dashboard.server import Dashboard, parse_args, serve


@pytest.mark.parametrize('raw, reason', [
    ('not json', 'message: not JSON'),
    ('[1, 2]', 'message: expected a JSON object'),
    ('{"op": "fly"}', "op: unknown operation 'fly'"),
    ('{"op": "setpoint", "value": "0.5"}', 'setpoint: expected a number, got str'),
    ('{"op": "setpoint", "value": true}', 'setpoint: expected a number, got bool'),
    ('{"op": "setpoint", "value": 1e400}', 'setpoint: must be finite, got inf'),
    ('{"op": "setpoint", "value": 500}', 'setpoint: must be within ±100'),
    ('{"op": "push", "direction": 2}', 'direction: expected -1 or 1, got 2'),
    ('{"op": "push", "direction": true}', 'direction: expected -1 or 1, got True'),
    ('{"op": "params", "values": {}}', 'values: expected an object of parameters'),
    ('{"op": "params", "values": {"plant.seed": "1"}}', 'plant.seed: not a live parameter'),
    ('{"op": "params", "values": {"controller.Q": "1, nan"}}', 'controller.Q: must be finite'),
    ('{"op": "params", "values": {"controller.Q": "1, x"}}', "controller.Q: not a number: 'x'"),
    ('{"op": "params", "values": {"controller.R": ""}}', 'controller.R: expected 1 to 64'),
    ('{"op": "params", "values": {"controller.R": {"a": 1}}}', 'controller.R: expected numbers'),
    ('{"op": "params", "values": {"estimator.Vd": "' + ', '.join(['1'] * 65) + '"}}',
     'estimator.Vd: expected 1 to 64 numbers, got 65'),
    ('{"op": "params", "values": {"estimator.Vn": [1, "2"]}}', 'estimator.Vn: expected a number'),
    (json.dumps({'op': 'reset', 'pad': 'x' * 5000}), 'message: too long'),
])
def test_bad_page_input_is_refused_with_its_field(raw, reason):
    with pytest.raises(CommandError) as err:
        parse(raw)
    assert str(err.value).startswith(reason), str(err.value)


def test_good_page_input_is_parsed():
    assert parse('{"op": "setpoint", "value": -0.25}').value == -0.25
    assert parse('{"op": "push", "direction": -1}').direction == -1
    assert parse('{"op": "reset"}').op == 'reset'
    c = parse(json.dumps({'op': 'params', 'values': {'controller.Q': '[1, 10; 10 100]',
                                                     'estimator.Vn': [1e-4]}}))
    assert c.params == {('controller', 'Q'): [1.0, 10.0, 10.0, 100.0],
                        ('estimator', 'Vn'): [1e-4]}
    assert set(commands.PARAMS) == {'controller.Q', 'controller.R', 'estimator.Vd',
                                    'estimator.Vn'}


class FakeNode:
    """Stands for DashboardNode: a fixed snapshot; records every request that reaches it."""

    push_force = 20.0

    def __init__(self):
        self.calls = []

    def snapshot(self):
        return {'joints': ['cart', 'pole1'], 't': 1.0, 'true': [0.1, 0.02, 0.0, 0.0],
                'estimate': [0.1, 0.02, 0.0, 0.0], 'force': 1.5, 'setpoint': 0.0,
                'lengths': [2.0], 'latency_p50_ms': 1.0, 'latency_p99_ms': 2.0,
                'diagnostics': {}}

    def publish_setpoint(self, value):
        self.calls.append(('setpoint', value))

    def push(self, direction):
        self.calls.append(('push', direction))

    def reset(self):
        self.calls.append(('reset',))
        return None   # no plant: "service not available"

    def set_parameters(self, node, values):
        self.calls.append(('set', node, values))
        return None

    def get_parameters(self, node, names):
        return None


async def _session(check, guard=None):
    node = FakeNode()
    client = TestClient(TestServer(Dashboard(node, 25.0, guard).app, host='127.0.0.1'))
    await client.start_server()
    try:
        await check(client, node)
    finally:
        await client.close()


def _run(check, guard=None):
    asyncio.run(_session(check, guard))


def test_page_is_self_contained_and_has_the_test_hooks():
    html = page_html()
    assert 'http://' not in html and 'https://' not in html and '<link' not in html
    assert '<script src' not in html
    for hook in ('data-action="push-left"', 'data-action="push-right"', 'data-action="reset"',
                 'data-action="apply-params"', 'data-param="controller.Q"',
                 'data-param="controller.R"', 'data-param="estimator.Vd"',
                 'data-param="estimator.Vn"', 'data-field="last_error"', 'data-field="force"',
                 'data-field="latency_p99_ms"'):
        assert hook in html, hook

    async def check(client, node):
        r = await client.get('/')
        assert r.status == 200 and (await r.text()) == html
        assert "default-src 'self'" in r.headers['Content-Security-Policy']
    _run(check)


def test_websocket_streams_states_and_validates_before_the_node():
    async def check(client, node):
        ws = await client.ws_connect('/ws')
        states = []
        while len(states) < 3:
            m = json.loads((await ws.receive()).data)
            if m['type'] == 'state':
                states.append(m)
        assert states[0]['true'] == [0.1, 0.02, 0.0, 0.0]
        results = []
        for req in ({'op': 'setpoint', 'value': math.inf}, {'op': 'push', 'direction': 0},
                    {'op': 'params', 'values': {'controller.Q': '1, inf'}},
                    {'op': 'setpoint', 'value': 0.5}, {'op': 'push', 'direction': 1},
                    {'op': 'reset'}):
            await ws.send_str(json.dumps(req, allow_nan=True))
            while True:
                m = json.loads((await ws.receive()).data)
                if m['type'] == 'result':
                    results.append(m)
                    break
        assert [r['ok'] for r in results] == [False, False, False, True, True, False]
        assert results[0]['op'] == 'setpoint' and 'must be finite' in results[0]['reason']
        assert results[5]['reason'] == 'plant/reset: service not available'
        assert node.calls == [('setpoint', 0.5), ('push', 1), ('reset',)]
        await ws.close()
    _run(check)


def test_cross_origin_websocket_is_refused():
    async def check(client, node):
        r = await client.get('/ws', headers={'Origin': 'http://evil.example',
                                             'Upgrade': 'websocket', 'Connection': 'Upgrade',
                                             'Sec-WebSocket-Version': '13',
                                             'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ=='})
        assert r.status == 403
    _run(check)


@pytest.mark.parametrize('argv, reason', [
    (['--port', '70000'], '--port: must be 0-65535'),
    (['--rate', '5'], '--rate: must be 20-60 per s'),
    (['--push-force', '-1'], '--push-force: must be in (0, 1000] N'),
])
def test_bad_options_exit_2_with_one_line(argv, reason, capsys):
    with pytest.raises(SystemExit) as done:
        parse_args(argv)
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert reason in err and err.count('\n') == 1


def test_installed_package_ships_the_page():
    """The colcon install tree has page.html beside the dashboard modules (package_data)."""
    ament = pytest.importorskip('ament_index_python')
    prefix = Path(ament.get_package_prefix('invpend_ros'))
    pages = list(prefix.glob('lib/python*/site-packages/invpend_ros/dashboard/page.html'))
    assert pages, f'no page.html under {prefix} (rerun scripts/setup.sh)'
    assert (prefix / 'lib' / 'invpend_ros' / 'dashboard').is_file()


@pytest.mark.parametrize('host, loopback', [('127.0.0.1', True), ('::1', True),
                                            ('localhost', True), ('0.0.0.0', False),
                                            ('192.168.1.4', False), ('example.org', False)])
def test_only_loopback_hosts_bind_without_a_warning(host, loopback):
    assert is_loopback(host) is loopback


WS_KEY = 'dGhlIHNhbXBsZSBub25jZQ=='


async def _raw(port, host, path='/', origin=None, websocket=False, cookie=None, http='1.1'):
    """Send one GET to 127.0.0.1:port with exactly these headers; return (status, head, body).

    ``host=None`` sends no Host header at all.  A WebSocket upgrade that is accepted (101) is
    closed at once: its status line is what is measured.
    """
    reader, writer = await asyncio.open_connection('127.0.0.1', port)
    lines = [f'GET {path} HTTP/{http}'] + ([f'Host: {host}'] if host is not None else [])
    if origin is not None:
        lines.append(f'Origin: {origin}')
    if cookie is not None:
        lines.append(f'Cookie: {cookie}')
    if websocket:
        lines += ['Upgrade: websocket', 'Connection: Upgrade', 'Sec-WebSocket-Version: 13',
                  f'Sec-WebSocket-Key: {WS_KEY}']
    else:
        lines.append('Connection: close')
    writer.write(('\r\n'.join(lines) + '\r\n\r\n').encode())
    await writer.drain()
    head = (await asyncio.wait_for(reader.readuntil(b'\r\n\r\n'), 10.0)).decode('latin-1')
    status = int(head.split()[1])
    body = b''
    if status != 101:   # an upgrade refused keeps the connection: read Content-Length bytes
        length = next((int(h.split(':', 1)[1]) for h in head.split('\r\n')
                       if h.lower().startswith('content-length:')), None)
        body = await asyncio.wait_for(reader.read() if length is None
                                      else reader.readexactly(length), 10.0)
    writer.close()
    return status, head, body.decode('utf-8', 'replace')


def test_dns_rebinding_requests_are_refused():
    """A page on attacker.example re-bound to 127.0.0.1: its GET and its WebSocket get 403."""
    async def check(client, node):
        port = client.port
        status, _, body = await _raw(port, f'attacker.example:{port}')
        assert status == 403, status
        assert body.count('\n') == 1 and "Host 'attacker.example:" in body, body
        assert '--allow-host' in body
        status, _, body = await _raw(port, f'attacker.example:{port}', '/ws',
                                     origin=f'http://attacker.example:{port}', websocket=True)
        assert status == 403 and body.count('\n') == 1, (status, body)
        assert node.calls == []
    _run(check)


@pytest.mark.parametrize('name, ok', [
    ('127.0.0.1:{port}', True), ('localhost:{port}', True), ('[::1]:{port}', True),
    ('LOCALHOST:{port}', True),
    ('127.0.0.1', False),          # no port: a browser sends one for any port but 80
    ('localhost:1', False),        # another port
    ('127.0.0.1.attacker.example:{port}', False), ('attacker.example', False),
    (None, False),                 # no Host header at all
])
def test_only_loopback_host_names_are_let_in(name, ok):
    async def check(client, node):
        host = None if name is None else name.format(port=client.port)
        status, _, _ = await _raw(client.port, host, http='1.1' if host else '1.0')
        assert status == (200 if ok else 403), (host, status)
    _run(check)


def test_the_page_websocket_with_its_own_host_and_origin_is_accepted():
    async def check(client, node):
        port = client.port
        for host in (f'127.0.0.1:{port}', f'localhost:{port}'):
            status, head, _ = await _raw(port, host, '/ws', origin=f'http://{host}',
                                         websocket=True)
            assert status == 101, (host, head)
        # Host allowed, Origin another site's: the Origin check still refuses it
        status, _, _ = await _raw(port, f'127.0.0.1:{port}', '/ws',
                                  origin=f'http://attacker.example:{port}', websocket=True)
        assert status == 403
    _run(check)


def test_allow_host_lets_a_named_host_in():
    guard = Guard('127.0.0.1', ['mybox.lan', 'Tunnel.Example:443', '[fd00::5]'])

    async def check(client, node):
        port = client.port
        for host, want in ((f'mybox.lan:{port}', 200), (f'MYBOX.lan:{port}', 200),
                           ('tunnel.example:443', 200), (f'[fd00::5]:{port}', 200),
                           ('mybox.lan:1', 403), (f'tunnel.example:{port}', 403),
                           (f'attacker.example:{port}', 403), (f'127.0.0.1:{port}', 200)):
            status, _, _ = await _raw(port, host)
            assert status == want, (host, status)
        status, _, _ = await _raw(port, f'mybox.lan:{port}', '/ws',
                                  origin=f'http://mybox.lan:{port}', websocket=True)
        assert status == 101
    _run(check, guard)


async def _serve_wide(argv, capsys):
    """Start :func:`serve` as ``main`` would for ``argv``; return (task, stop, port, line)."""
    args = parse_args(argv)
    dashboard = Dashboard(FakeNode(), 25.0, guard_for(args))
    stop = asyncio.Event()
    task = asyncio.create_task(serve(dashboard, args.host, args.port, stop))
    out = ''
    for _ in range(500):
        out += capsys.readouterr().out
        if out.endswith('\n') or task.done():
            break
        await asyncio.sleep(0.01)
    assert out.startswith('dashboard: http://'), out
    line = out.splitlines()[0]
    port = int(line.split('//', 1)[1].split('/', 1)[0].rsplit(':', 1)[1])
    return task, stop, port, line


def test_bound_beyond_loopback_the_printed_token_is_required(capsys):
    """Bound to 0.0.0.0 (reached here through 127.0.0.1 with the machine's name as Host)."""
    machine = socket.gethostname()

    async def check():
        task, stop, port, line = await _serve_wide(['--host', '0.0.0.0', '--port', '0'],
                                                   capsys)
        try:
            prefix = f'dashboard: http://{machine}:{port}/?token='
            assert line.startswith(prefix), line
            token = line[len(prefix):]
            assert len(token) >= 40, token
            host = f'{machine}:{port}'
            status, _, body = await _raw(port, host)
            assert status == 403 and body.startswith('dashboard: token required'), body
            assert token not in body
            assert (await _raw(port, host, '/?token=' + token[:-1] + 'x'))[0] == 403
            assert (await _raw(port, f'127.0.0.1:{port}'))[0] == 403   # loopback too
            status, head, _ = await _raw(port, host, '/?token=' + token)
            assert status == 303, head
            cookie = next(h for h in head.split('\r\n') if h.lower().startswith('set-cookie:'))
            assert f'invpend_dashboard_token_{port}={token}' in cookie
            assert 'HttpOnly' in cookie and 'SameSite=Strict' in cookie
            assert '\r\nLocation: /\r\n' in head   # the token leaves the address bar
            jar = f'invpend_dashboard_token_{port}={token}'
            assert (await _raw(port, host, cookie=jar))[0] == 200
            status, _, _ = await _raw(port, host, '/ws', origin=f'http://{host}',
                                      websocket=True)
            assert status == 403
            status, _, _ = await _raw(port, host, '/ws', origin=f'http://{host}',
                                      websocket=True, cookie=jar)
            assert status == 101
            status, _, _ = await _raw(port, host, '/ws?token=' + token,
                                      origin=f'http://{host}', websocket=True)
            assert status == 101
            # the rebinding page: its name, no cookie (the browser keeps none for that name)
            status, _, _ = await _raw(port, f'attacker.example:{port}', '/ws',
                                      origin=f'http://attacker.example:{port}', websocket=True)
            assert status == 403
        finally:
            stop.set()
            await task
    asyncio.run(check())


def test_no_token_beyond_loopback_falls_back_to_the_allow_list(capsys):
    async def check():
        task, stop, port, line = await _serve_wide(
            ['--host', '0.0.0.0', '--port', '0', '--no-token', '--allow-host', 'mybox.lan'],
            capsys)
        try:
            assert '?token=' not in line
            assert (await _raw(port, f'mybox.lan:{port}'))[0] == 200
            assert (await _raw(port, f'127.0.0.1:{port}'))[0] == 200
            assert (await _raw(port, f'0.0.0.0:{port}'))[0] == 403
            assert (await _raw(port, f'attacker.example:{port}'))[0] == 403
        finally:
            stop.set()
            await task
    asyncio.run(check())


@pytest.mark.parametrize('argv, token', [
    ([], False), (['--host', 'localhost'], False), (['--host', '::1'], False),
    (['--host', '0.0.0.0'], True), (['--host', '192.168.1.4'], True),
    (['--host', 'mybox.lan', '--allow-host', 'mybox'], True),
    (['--host', '0.0.0.0', '--no-token', '--allow-host', 'mybox'], False),
])
def test_a_token_exactly_when_bound_beyond_loopback(argv, token):
    guard = guard_for(parse_args(argv))
    assert (guard.token is not None) is token
    if token:
        assert guard.token != guard_for(parse_args(argv)).token   # fresh at every start


@pytest.mark.parametrize('argv, reason', [
    (['--host', '0.0.0.0', '--no-token'], '--no-token: binding 0.0.0.0 without a token needs '
     '--allow-host'),
    (['--allow-host', 'a/b'], '--allow-host: expected NAME or NAME:PORT'),
    (['--allow-host', '*'], '--allow-host: expected NAME or NAME:PORT'),
    (['--allow-host', ''], '--allow-host: expected NAME or NAME:PORT'),
])
def test_unsafe_or_bad_host_options_exit_2_with_one_line(argv, reason, capsys):
    with pytest.raises(SystemExit) as done:
        parse_args(argv)
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert reason in err and err.count('\n') == 1, err


def test_chromium_carries_the_token_cookie_to_the_websocket(capsys):
    """Open the printed URL in Chromium: redirected to /, the page goes live over /ws."""
    async_api = pytest.importorskip('playwright.async_api', reason='playwright not installed')
    chromium = shutil.which('chromium') or '/usr/bin/chromium'
    if not Path(chromium).is_file():
        pytest.skip('Debian chromium is not installed (scripts/setup.sh installs it as root)')

    async def check():
        task, stop, port, line = await _serve_wide(['--host', '0.0.0.0', '--port', '0'],
                                                   capsys)
        token = line.split('?token=', 1)[1]
        try:
            async with async_api.async_playwright() as pw:
                browser = await pw.chromium.launch(executable_path=chromium)
                try:
                    page = await browser.new_page()
                    answer = await page.goto(f'http://127.0.0.1:{port}/')
                    assert answer.status == 403
                    answer = await page.goto(f'http://127.0.0.1:{port}/?token={token}')
                    assert answer.status == 200 and page.url == f'http://127.0.0.1:{port}/'
                    await page.wait_for_function(
                        'document.getElementById("conn").textContent === "live"',
                        timeout=15000)
                    await page.wait_for_function(
                        'document.querySelector(\'[data-field="force"]\').textContent'
                        '.startsWith("1.5")', timeout=15000)
                    cookies = await page.context.cookies()
                    assert [(c['httpOnly'], c['sameSite']) for c in cookies] == [
                        (True, 'Strict')]
                finally:
                    await browser.close()
        finally:
            stop.set()
            await task
    asyncio.run(check())
