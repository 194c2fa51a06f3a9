"""``monitor --foxglove PORT``: a WebSocket client sees the live view of a running lockstep loop.

The monitor runs as its own process on a free port next to the three nodes; the client
(helpers of test_foxglove_view.py) checks that every channel is advertised, subscribes, and
decodes data from the loop: the joint names of ``true_state``, an estimate with its ±2σ
band, the plant's status among the diagnostics, and a scene in ``world`` (drawn once the
plant's ``robot_description`` has given the view its model).
"""

import asyncio
import json
import socket
import struct
import time

from invpend_ros.nodes.viewers.foxglove_view import TOPICS
import pytest
from test_foxglove_view import _decoder, SUBPROTOCOLS, TIMEOUT
import websockets

from support.nodes import CONFIG, lockstep_layer

pytestmark = pytest.mark.ros


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def _connect(port, deadline):
    while True:
        try:
            return await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=SUBPROTOCOLS)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def _session(port, wanted):
    """Subscribe to every channel; return (channels, {topic: [decoded…]}) once each has data."""
    ws = await _connect(port, time.monotonic() + 60.0)
    async with ws:
        channels = {}
        while set(channels) != set(TOPICS):
            msg = json.loads(await asyncio.wait_for(ws.recv(), TIMEOUT))
            if msg['op'] == 'advertise':
                channels.update({c['topic']: c for c in msg['channels']})
        by_sub = dict(enumerate(channels.values()))
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': c['id']} for i, c in by_sub.items()]}))
        data = {}
        while any(len(data.get(t, ())) < wanted for t in TOPICS):
            raw = await asyncio.wait_for(ws.recv(), TIMEOUT)
            if isinstance(raw, bytes) and raw[0] == 0x01:  # opcode 1: message data
                sub, _ = struct.unpack_from('<IQ', raw, 1)
                channel = by_sub[sub]
                data.setdefault(channel['topic'], []).append(_decoder(channel)(raw[13:]))
        return channels, data


def test_monitor_serves_the_running_loop(tmp_path, start_loop, start_node):
    port = _free_port()
    run = start_loop([CONFIG / 'single.yaml', lockstep_layer(tmp_path)], 'lockstep')
    monitor = start_node('monitor', run.ns, [CONFIG / 'single.yaml'],
                         args=('--plain', '--foxglove', str(port)))
    run.wait_started()
    channels, data = asyncio.run(_session(port, 3))
    code, err = monitor.stop()
    codes = run.stop()
    assert code == 0 and 'Traceback' not in err, err
    assert f'ws://127.0.0.1:{port}' in err
    assert all(c == 0 for c, _ in codes.values()), codes
    state = data['/true_state'][-1]
    assert state['name'] == ['cart', 'pole1'] and len(state['position']) == 2
    est = data['/state_estimate'][-1]
    assert all(lo <= x <= hi for lo, x, hi in zip(est['position_lower'], est['position'],
                                                  est['position_upper']))
    names = {s['name'] for d in data['/diagnostics'] for s in d['status']}
    assert 'plant: loop' in names
    scene = data['/scene'][-1]
    assert scene.entities[0].frame_id == 'world' and scene.entities[0].cubes
