"""The dashboard's validation and web server without ROS: a fake node records what reaches it."""

import asyncio
import json
import math
from pathlib import Path

from aiohttp.test_utils import TestClient, TestServer
import pytest

from invpend_ros.dashboard import commands
from invpend_ros.dashboard.commands import CommandError, parse
from invpend_ros.dashboard.page import page_html
from invpend_ros.dashboard.server import _is_loopback, Dashboard, parse_args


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


async def _session(check):
    node = FakeNode()
    client = TestClient(TestServer(Dashboard(node, 25.0).app, host='127.0.0.1'))
    await client.start_server()
    try:
        await check(client, node)
    finally:
        await client.close()


def _run(check):
    asyncio.run(_session(check))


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
    assert _is_loopback(host) is loopback
