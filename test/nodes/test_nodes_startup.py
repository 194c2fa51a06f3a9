"""Node start-up: topics answer, YAML parameters arrive, bad configs exit 2, signals exit 0.

Every node runs as its own OS process (``python -m invpend_ros.nodes.start <node>``, the console
scripts' path) in a namespace of its own, on the session's DDS domain (see conftest.py).
"""

from concurrent.futures import ThreadPoolExecutor
import signal
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from invpend_ros.nodes.ros.qos import loop_qos
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from support.nodes import (CONFIG, DISCOVERY, fresh_namespace, node_lines, NODES, Probe,
                           run_config_error, start, stop_all)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
SINGLE = CONFIG / 'single.yaml'
TOPICS = {'measurement': JointState, 'true_state': JointState, 'state_estimate': JointState,
          'state_covariance': Float64MultiArray, 'force': WrenchStamped}


@pytest.fixture(scope='module')
def running(tmp_path_factory):
    """Run the three nodes on single.yaml (realtime), with a probe on their topics."""
    ns = fresh_namespace()
    probe = Probe(ns)
    got, diag = {}, {}
    for topic, msg_type in TOPICS.items():
        probe.node.create_subscription(msg_type, topic, lambda m, t=topic: got.setdefault(t, m),
                                       loop_qos('realtime'))
    probe.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: [diag.setdefault(s.hardware_id, s) for s in m.status], 10)
    procs = start(ns, [SINGLE], tmp_path_factory.mktemp('startup'))
    try:
        yield {'ns': ns, 'probe': probe, 'got': got, 'diag': diag, 'procs': procs}
    finally:
        stop_all(procs)
        probe.close()


def test_each_node_answers_on_its_topics(running):
    probe, got, diag, ns = running['probe'], running['got'], running['diag'], running['ns']
    ids = {f'{ns}/{n}' for n in NODES}
    assert probe.spin_until(lambda: len(got) == len(TOPICS) and ids <= set(diag), DISCOVERY), \
        (sorted(got), sorted(diag))
    assert list(got['measurement'].name) == ['cart']
    assert len(got['measurement'].position) == 1 and len(got['measurement'].velocity) == 0
    assert list(got['true_state'].name) == ['cart', 'pole1']
    assert len(got['true_state'].position) == 2 and len(got['true_state'].velocity) == 2
    assert list(got['state_estimate'].name) == ['cart', 'pole1']
    dims = got['state_covariance'].layout.dim
    assert [(d.label, d.size) for d in dims] == [('rows', 4), ('cols', 4)]
    assert len(got['state_covariance'].data) == 16
    assert got['force'].header.frame_id == 'cart'
    for n in NODES:
        assert diag[f'{ns}/{n}'].name == f'{n}: loop'


def test_yaml_parameters_reach_the_nodes(running):
    probe, ns = running['probe'], running['ns']
    ctl = probe.get(f'{ns}/controller', ['Q', 'R', 'integral', 'Qi', 'K_I', 'model'])
    assert list(ctl['Q']) == [1.0, 10.0, 10.0, 100.0]
    assert list(ctl['R']) == [1.0]
    assert ctl['integral'] == 'lqi' and ctl['Qi'] == 10.0 and ctl['model'] == 'single'
    assert list(ctl['K_I']) == []  # unset array (empty): the core default applies
    plant = probe.get(f'{ns}/plant', ['initial_state', 'physics_rate', 'seed', 'link_com',
                                      'measured', 'time_mode', 'joint_friction'])
    assert list(plant['initial_state']) == [0.0, 0.1, 0.0, 0.0]
    assert plant['physics_rate'] == 400.0 and plant['seed'] == 2
    assert list(plant['link_com']) == [2.0] and list(plant['joint_friction']) == []
    assert list(plant['measured']) == ['cart_position'] and plant['time_mode'] == 'realtime'
    est = probe.get(f'{ns}/estimator', ['Vn', 'filter'])
    assert list(est['Vn']) == [1e-6] and est['filter'] == 'kf'


def test_read_only_parameters_are_refused_by_rclpy(running):
    probe, ns = running['probe'], running['ns']
    (result,) = probe.set(f'{ns}/plant', [Parameter('model', value='double')])
    assert not result.successful and 'read-only' in result.reason
    (result,) = probe.set(f'{ns}/estimator', [Parameter('filter', value='ekf')])
    assert not result.successful and 'read-only' in result.reason


def test_reset_services_and_setpoint_topic(running):
    probe, ns = running['probe'], running['ns']
    for node in NODES:
        client = probe.node.create_client(Trigger, f'{ns}/{node}/reset')
        assert client.wait_for_service(timeout_sec=DISCOVERY), node
        response = probe.call(client.call_async(Trigger.Request()))
        assert response.success, (node, response.message)
    pub = probe.node.create_publisher(Float64, 'setpoint', 10)
    assert probe.spin_until(lambda: pub.get_subscription_count() > 0, DISCOVERY)
    pub.publish(Float64(data=0.25))

    def moved():
        return probe.get(f'{ns}/controller', ['setpoint'])['setpoint'] == 0.25
    assert probe.spin_until(moved, DISCOVERY)
    pub.publish(Float64(data=0.0))


def _bad(tmp_path, name, text):
    path = tmp_path / f'{name}.yaml'
    path.write_text(text)
    return path


def test_bad_configs_exit_2_with_one_line_naming_the_parameter(tmp_path):
    q = _bad(tmp_path, 'q', '/**/controller:\n  ros__parameters:\n    Q: [' +
             ', '.join(f'{v}.0' for v in range(1, 17)) + ']\n')
    q_int = _bad(tmp_path, 'q_int', '/**/controller:\n  ros__parameters:\n'
                 '    Q: [1, 10, 10, 100]\n')
    policy = _bad(tmp_path, 'policy', '/**/plant:\n  ros__parameters:\n'
                  '    fall_policy: explode\n')
    cases = [('controller', [SINGLE, q], (), 'Q'),
             ('controller', [SINGLE, q_int], (), 'Q'),
             ('plant', [SINGLE], ('-p', 'model:=quad'), 'model'),
             ('estimator', [SINGLE], ('-p', 'measured:=[pole1_angle]'), 'measured'),
             ('plant', [SINGLE, policy], (), 'fall_policy')]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda c: run_config_error(c[0], c[1], c[2]), cases))
    for (node, _, _, param), (code, err, _seconds) in zip(cases, results):
        assert code == 2, (node, param, code, err)   # exited by itself (None: hung)
        assert 'Traceback' not in err, err
        lines = node_lines(err, node)
        assert len(lines) == 1 and lines[0].startswith(f'[{node}] {param}: '), err


def test_sigint_and_sigterm_exit_0_without_traceback(open_probe, start_node):
    cases = [(n, s) for n in NODES for s in (signal.SIGINT, signal.SIGTERM)]
    ns = {c: fresh_namespace() for c in cases}
    probe = open_probe('/')
    procs = {c: start_node(c[0], ns[c], [SINGLE]) for c in cases}
    # up = its node-private reset service is visible in the graph
    names = {c: f'{ns[c]}/{c[0]}/reset' for c in cases}

    def all_up():
        services = {n for n, _ in probe.node.get_service_names_and_types()}
        return all(v in services for v in names.values())
    assert probe.spin_until(all_up, 2 * DISCOVERY)   # six processes start at once
    for c, p in procs.items():
        code, err = p.stop(c[1])
        assert code == 0, (c, code, err)
        assert 'Traceback' not in err, (c, err)


def _watcher_installed(pid, timeout=20.0):
    """Wait until process pid catches SIGTERM (Python alone does not: the watcher is in)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with open(f'/proc/{pid}/status') as f:
                caught = next(int(line.split()[1], 16) for line in f
                              if line.startswith('SigCgt:'))
        except (OSError, StopIteration):
            return False
        if caught >> (signal.SIGTERM - 1) & 1:
            return True
        time.sleep(0.005)
    return False


@pytest.mark.parametrize('node,sig', [('estimator', signal.SIGINT), ('plant', signal.SIGTERM)])
def test_signal_during_start_up_exits_0_without_traceback(start_node, node, sig):
    """A signal at any moment of the start-up (imports, rclpy.init, node build) is a clean exit.

    "Any moment" counts from the console script's first line, which installs the signal
    watcher (before that, Python itself is starting).  With rclpy's own handlers such a signal
    could be lost, leaving the node spinning (invpend_ros/nodes/ros/shutdown.py).  The delays span
    the imports (about a second) and the node build.
    """
    procs, timers = [], []
    try:
        for k, delay in enumerate((0.0, 0.3, 0.7, 1.1, 1.6, 2.4)):
            p = start_node(node, fresh_namespace(), [SINGLE], tag=f'_{k}')
            procs.append((delay, p))
            assert _watcher_installed(p.proc.pid)
            timers.append(threading.Timer(delay, p.send, (sig,)))
            timers[-1].start()
    finally:
        for t in timers:
            t.join()
    for delay, p in procs:
        code, err = p.stop(sig)
        assert code == 0, (delay, code, err)
        assert 'Traceback' not in err, (delay, err)
