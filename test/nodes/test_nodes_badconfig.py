"""Bad configuration at start: the node exits 2 with one line naming the parameter.

Each case is one node process started on ``single.yaml`` plus a YAML layer with the bad
value (a layer, not ``-p``: node sections of a params file override ``-p`` overrides).  All
processes start at once (a few at a time) in a module fixture; each case then checks its own:
exit code 2 (a few seconds unloaded; printed), no traceback, exactly one
``[<node>] <param>: <reason>``.
"""

from concurrent.futures import ThreadPoolExecutor

import pytest

from support.nodes import CONFIG, node_lines, run_config_error

pytestmark = [pytest.mark.ros, pytest.mark.slow]
# (node, YAML line under /**/<node>, parameter the line must name, words of the reason)
CASES = [
    ('controller', 'Q: [1.0, 10.0, 10.0]', 'Q', 'expected 4 numbers'),
    ('controller', 'Q: [1.0, -10.0, 10.0, 100.0]', 'Q', 'positive semidefinite'),
    ('controller', 'R: [0.0]', 'R', 'positive definite'),
    ('controller', 'gravity: 0.0', 'gravity', 'not controllable'),
    ('estimator', 'Vd: [1.0, -1.0, 1.0, 1.0]', 'Vd', 'positive semidefinite'),
    ('estimator', 'Vn: [-1.0e-6]', 'Vn', 'positive definite'),
    ('estimator', 'measured: [pole1_angle]', 'measured', 'observ'),
    ('estimator', 'reinit_gap: 0.015', 'reinit_gap', 'shorter than two control periods'),
    ('controller', 'reset_gap: -1.0', 'reset_gap', 'positive'),
    ('estimator', 'actuation_delay: -0.01', 'actuation_delay', 'non-negative'),
    ('controller', 'actuation_delay: .inf', 'actuation_delay', 'finite'),
    ('controller', 'actuation: sometimes', 'actuation', 'on_arrival, next_tick'),
    # the plant starts fastest; it shares the validators of the others (matrices, numbers)
    ('plant', 'Vd: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, '
     '14.0, 15.0, 16.0]', 'Vd', 'symmetric'),
    ('plant', 'Vn: [1.0, 2.0]', 'Vn', 'expected 1 number'),
    ('plant', 'cart_mass: -5.0', 'cart_mass', 'positive'),
    ('plant', 'link_masses: [1.0, 1.0]', 'link_masses', 'expected 1 values'),
    ('plant', 'link_lengths: [-2.0]', 'link_lengths[0]', 'positive'),
    ('plant', 'model: quadruple', 'model', 'single, double, triple'),
    ('plant', 'time_mode: warp', 'time_mode', 'realtime, lockstep'),
    ('plant', 'measured: [cart_angle]', 'measured', 'unknown channel'),
    ('plant', 'physics_rate: 150.0', 'physics_rate', 'whole multiple'),
    ('plant', 'initial_state: [0.0, .inf, 0.0, 0.0]', 'initial_state', 'NaN or inf'),
    ('plant', 'gravity: .nan', 'gravity', 'finite'),
    ('plant', 'fall_angle: .nan', 'fall_angle', 'finite'),
    ('plant', 'watchdog_timeout: 0.0', 'watchdog_timeout', 'positive'),
    ('plant', 'observers: 1.5', 'observers', 'expected integer'),
    ('plant', 'actuator_gain: 0.0', 'actuator_gain', 'finite number > 0'),
    ('plant', 'actuation_delay: -0.01', 'actuation_delay', 'non-negative'),
    ('plant', 'actuation: later', 'actuation', 'on_arrival, next_tick'),
    ('plant', 'disturbance_duration: -1.0', 'disturbance_duration', 'non-negative'),
]
IDS = [f'{c[0]}-{c[2]}-{i}' for i, c in enumerate(CASES)]
ENCLAVE_FILES = ('identity_ca.cert.pem', 'cert.pem', 'key.pem', 'governance.p7s',
                 'permissions_ca.cert.pem', 'permissions.p7s')


@pytest.fixture(scope='module')
def outcomes(tmp_path_factory):
    """Run every case, four processes at a time; return ({case: (code, err, s)}, [rcl…])."""
    tmp = tmp_path_factory.mktemp('badconfig')
    layers = []
    for i, (node, line, _, _) in enumerate(CASES):
        layers.append(tmp / f'case{i}.yaml')
        layers[-1].write_text(f'/**/{node}:\n  ros__parameters:\n    {line}\n')

    def one(i):
        return run_config_error(CASES[i][0], [CONFIG / 'single.yaml', layers[i]], timeout=60.0)
    # rcl refusing to start: a missing params file; DDS security requested without a
    # keystore, and with a (dummy) enclave: the PyPI Fast DDS has no security plugins, so
    # even a real keystore could not work here (a full ROS install refuses the dummy files).
    enclave = tmp / 'keystore' / 'enclaves' / 'invpend' / 'plant'
    enclave.mkdir(parents=True)
    for f in ENCLAVE_FILES:
        (enclave / f).write_text('not a certificate\n')
    secure = {'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Enforce'}
    starts = [((CONFIG / 'single.yaml', tmp / 'missing.yaml'), (), {}),
              ((CONFIG / 'single.yaml',), (), dict(secure, ROS_SECURITY_KEYSTORE=str(tmp))),
              ((CONFIG / 'single.yaml',), ('--enclave', '/invpend/plant'),
               dict(secure, ROS_SECURITY_KEYSTORE=str(tmp / 'keystore')))]

    def start(i):
        files, args, env = starts[i]
        return run_config_error('plant', list(files), args, timeout=60.0, env=env)
    with ThreadPoolExecutor(max_workers=4) as pool:
        config = pool.map(one, range(len(CASES)))
        rcl = pool.map(start, range(len(starts)))
        return dict(enumerate(config)), list(rcl)


@pytest.mark.parametrize('index', range(len(CASES)), ids=IDS)
def test_bad_config_exits_2_with_one_line(outcomes, index):
    node, line, param, words = CASES[index]
    code, err, seconds = outcomes[0][index]
    assert code == 2, (line, code, err)
    assert 'Traceback' not in err, err
    lines = node_lines(err, node)
    assert len(lines) == 1, err
    assert lines[0].startswith(f'[{node}] {param}: '), lines[0]
    assert words in lines[0], lines[0]
    print(f'{seconds:.1f} s  {lines[0]}')


@pytest.mark.parametrize('index', range(3), ids=['missing_params_file', 'security_no_keystore',
                                                 'security_unavailable'])
def test_rcl_refusing_to_start_exits_2_with_one_line(outcomes, index):
    code, err, _ = outcomes[1][index]
    assert code == 2, (code, err)
    assert 'Traceback' not in err, err
    lines = node_lines(err, 'plant')
    assert len(lines) == 1 and lines[0].startswith('[plant] cannot start: '), err
    print(lines[0])
