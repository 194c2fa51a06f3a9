"""Foxglove live view: a WebSocket client checks the advertised channels and the data it gets."""

import asyncio
import base64
import json
import math
import struct

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import websockets

from invpend_ros.physics.model import default_model
from invpend_ros.nodes.viewers.foxglove_view import TOPICS, FoxgloveView

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
TIMEOUT = 20.0  # s, only to fail instead of hanging; no result depends on it


def _decoder(channel):
    """Payload → dict (json) or protobuf message, from the schema the server advertised."""
    if channel['encoding'] == 'json':
        return json.loads
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel['schema']))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel['schemaName']))
    return cls.FromString


async def _session(view, feed):
    """Connect, read the advertisements, subscribe to all, call feed(), keep each topic's first."""
    url = f'ws://127.0.0.1:{view.port}'
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS) as ws:
        channels = {}
        while set(channels) != set(TOPICS):
            msg = json.loads(await asyncio.wait_for(ws.recv(), TIMEOUT))
            if msg['op'] == 'advertise':
                channels.update({c['topic']: c for c in msg['channels']})
        by_sub = dict(enumerate(channels.values()))
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': c['id']} for i, c in by_sub.items()]}))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + TIMEOUT
        while view.subscribed() != set(TOPICS) and loop.time() < deadline:
            await asyncio.sleep(0.01)
        feed()
        data = {}
        while set(data) != set(TOPICS):
            raw = await asyncio.wait_for(ws.recv(), TIMEOUT)
            if isinstance(raw, bytes) and raw[0] == 0x01:  # opcode 1: message data
                sub, _ = struct.unpack_from('<IQ', raw, 1)
                channel = by_sub[sub]
                data.setdefault(channel['topic'], _decoder(channel)(raw[13:]))
        return channels, data


def _run(view, feed):
    try:
        return asyncio.run(_session(view, feed))
    finally:
        view.close()


def _ends(model, q):
    """Pivot and link ends from model.py: x += L sin θ, height += L cos θ (world z)."""
    pts = [np.array([q[0], 0.0, 0.0])]
    for L, th in zip(model.link_lengths, q[1:]):
        pts.append(pts[-1] + [L * math.sin(th), 0.0, L * math.cos(th)])
    return pts


def _world_position(transforms, frame):
    """Compose the advertised FrameTransforms from ``world`` down to ``frame``."""
    parent = {t.child_frame_id: t for t in transforms}
    position, rotation = np.zeros(3), Rotation.identity()
    chain = []
    while frame != 'world':
        chain.append(parent[frame])
        frame = parent[frame].parent_frame_id
    for t in reversed(chain):
        r = t.rotation
        position = position + rotation.apply([t.translation.x, t.translation.y, t.translation.z])
        rotation = rotation * Rotation.from_quat([r.x, r.y, r.z, r.w])
    return position


@pytest.mark.parametrize('n', [1, 2, 3])
def test_channels_and_values(n):
    """Every channel is advertised with its schema; subscribed data arrive with the fed values."""
    model = default_model(n)
    x = np.r_[0.3, np.linspace(0.2, -0.9, n), np.arange(n + 1) * 0.1 + 0.05]
    xhat = x + 0.01
    sigma = np.linspace(0.001, 0.02, 2 * (n + 1))
    diag = {'plant: loop': (1, 'watchdog', {'latency_p50_us': '120'})}
    view = FoxgloveView(model, port=0, track_limit=0.8, setpoint=0.1)

    def feed():
        view.on_true_state(1.25, x, 3.5)
        view.on_estimate(1.25, xhat, sigma)
        view.on_force(1.25, -2.0)
        view.on_latency(2.0, 120.0, 480.0)
        view.on_diagnostics(2.0, diag)

    channels, data = _run(view, feed)
    assert channels['/scene']['schemaName'] == 'foxglove.SceneUpdate'
    assert channels['/tf']['schemaName'] == 'foxglove.FrameTransforms'
    assert all(channels[t]['encoding'] == 'json' for t in TOPICS if t not in ('/scene', '/tf'))
    names = model.joint_names()
    true = data['/true_state']
    assert true['name'] == names and true['header']['stamp'] == {'sec': 1, 'nanosec': 250000000}
    assert true['position'] == pytest.approx(x[:n + 1]) and true['effort'][0] == 3.5
    est = data['/state_estimate']
    assert est['position_lower'] == pytest.approx(xhat[:n + 1] - 2 * sigma[:n + 1])
    assert est['velocity_upper'] == pytest.approx(xhat[n + 1:] + 2 * sigma[n + 1:])
    assert data['/force']['wrench']['force']['x'] == -2.0
    assert (data['/latency']['p50_us'], data['/latency']['p99_us']) == (120.0, 480.0)
    assert data['/diagnostics']['status'] == [
        {'name': 'plant: loop', 'level': 1, 'message': 'watchdog',
         'values': {'latency_p50_us': '120'}}]
    ends = _ends(model, x[:n + 1])
    (entity,) = data['/scene'].entities
    assert entity.frame_id == 'world' and len(entity.cylinders) == n
    for i, cyl in enumerate(entity.cylinders):
        p = cyl.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], (ends[i] + ends[i + 1]) / 2, atol=1e-12)
        assert cyl.size.z == pytest.approx(model.link_lengths[i])
    assert entity.cubes[0].pose.position.x == pytest.approx(0.3)
    arrow = entity.arrows[0]
    assert arrow.shaft_length + arrow.head_length == pytest.approx(
        3.5 * sum(model.link_lengths) / 20)
    assert entity.spheres[0].pose.position.x == pytest.approx(0.1)
    tf = data['/tf'].transforms
    for k in range(1, n + 1):
        np.testing.assert_allclose(_world_position(tf, f'pole{k}_tip'), ends[k], atol=1e-12)


def test_non_finite_values_become_null():
    """A NaN is not JSON: a NaN velocity arrives as null, the finite rest unchanged."""
    model = default_model(1)
    view = FoxgloveView(model, port=0)
    x = np.array([0.1, 0.2, math.nan, 0.0])
    _, data = _run(view, lambda: (view.on_true_state(0.0, x, 0.0), view.on_estimate(
        0.0, x, np.zeros(4)), view.on_force(0.0, 0.0), view.on_latency(0.0, math.nan, 1.0),
        view.on_diagnostics(0.0, {})))
    assert data['/true_state']['velocity'] == [None, 0.0]
    assert data['/latency']['p50_us'] is None


def test_binds_loopback_only():
    """The listening socket is on 127.0.0.1 (checked in /proc/net/tcp), not on all addresses."""
    view = FoxgloveView(default_model(1), port=0)
    try:
        port = f'{view.port:04X}'
        with open('/proc/net/tcp') as fh:
            listening = [line.split()[1] for line in fh.readlines()[1:]
                         if line.split()[3] == '0A' and line.split()[1].endswith(':' + port)]
    finally:
        view.close()
    assert listening == ['0100007F:' + port]


def test_feed_from_ros_messages():
    """The feed turns the monitor's ROS messages into the view's channels."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from invpend_ros.nodes.viewers.foxglove_feed import FoxgloveFeed
    from invpend_ros.physics.description import urdf_xml

    model = default_model(1).with_parameters(link_lengths=(1.5,))
    view = FoxgloveView(None, port=0)
    feed = FoxgloveFeed(view)
    assert feed.robot_description(String(data='<robot name="x"/>')).startswith(
        'robot_description: no links')
    assert feed.robot_description(String(data=urdf_xml(model))) is None
    true = JointState(name=model.joint_names(), position=[0.1, 0.2], velocity=[0.3, 0.4],
                      effort=[5.0, 0.0])
    true.header.stamp.sec, true.header.stamp.nanosec = 3, 500_000_000
    P = np.diag([0.01, 0.04, 0.09, 0.16])
    est = JointState(name=model.joint_names(), position=[0.11, 0.19], velocity=[0.3, 0.4])
    force = WrenchStamped()
    force.wrench.force.x = -1.5
    status = DiagnosticStatus(name='plant: loop', level=DiagnosticStatus.WARN, message='w',
                              values=[KeyValue(key='latency_p50_us', value='150.5'),
                                      KeyValue(key='latency_p99_us', value='900')])

    def run():
        feed.true_state(true)
        feed.state_covariance(Float64MultiArray(data=P.ravel().tolist()))
        feed.state_estimate(est)
        feed.force(force)
        feed.diagnostics(DiagnosticArray(status=[status]))

    _, data = _run(view, run)
    assert data['/true_state']['position'] == [0.1, 0.2]
    assert data['/true_state']['effort'][0] == 5.0
    assert data['/state_estimate']['sigma'] == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert data['/state_estimate']['position_upper'] == pytest.approx([0.31, 0.59])
    assert data['/force']['wrench']['force']['x'] == -1.5
    assert data['/diagnostics']['status'][0]['level'] == 1
    assert data['/latency'] == {**data['/latency'], 'p50_us': 150.5, 'p99_us': 900.0}
    assert data['/latency']['header']['stamp'] == {'sec': 3, 'nanosec': 500000000}
    (pole,) = data['/scene'].entities[0].cylinders  # the model from robot_description
    assert pole.size.z == pytest.approx(1.5)
    assert pole.pose.position.z == pytest.approx(0.75 * math.cos(0.2))


def test_without_model_no_scene_until_set():
    """Before the model is known the state flows but /scene and /tf stay silent."""
    view = FoxgloveView(None, port=0)
    x = np.array([0.1, 0.2, 0.0, 0.0])

    def feed():
        view.on_true_state(0.0, x, 0.0)
        view.set_model(default_model(1))
        view.on_true_state(0.01, x, 0.0)
        view.on_estimate(0.01, x, np.zeros(4))
        view.on_force(0.01, 0.0)
        view.on_latency(0.01, 1.0, 2.0)
        view.on_diagnostics(0.01, {})

    _, data = _run(view, feed)
    assert data['/true_state']['header']['stamp']['nanosec'] == 0  # the first, before the model
    assert data['/scene'].entities[0].timestamp.nanos == 10_000_000
