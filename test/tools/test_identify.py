"""The identify tool on recordings the nodes made (lockstep harness) and on a rosbags bag.

One module fixture records 20 s of config/single_full_state.yaml through the three nodes
against a plant that is not its model (pole mass +30 %, cart friction x2, actuator gain 0.9,
plant-only), with a 2 N PRBS on the force, and identifies it once; the tests read that.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import yaml

from invpend_ros.analysis.margins import analyse
from invpend_ros.assembly.designed_loop import configured_loop
from invpend_ros.params import files as paramfile
from invpend_ros.tools.harness_parts import mcap_io
from invpend_ros.tools.harness_parts.processes import with_package_path
from support.sysid import loop_recording, write_rosbags_bag

ROOT = Path(__file__).resolve().parents[2]
FULL = ROOT / 'config' / 'single_full_state.yaml'
SINGLE = ROOT / 'config' / 'single.yaml'
TRUTH = {'link_masses': [1.3], 'cart_friction': 2.0, 'actuator_gain': 0.9, 'cart_mass': 5.0,
         'link_com': [2.0], 'link_inertias': [0.0], 'joint_friction': [0.0],
         'actuation_delay': 0.0}


def _sets(values, node='plant'):
    out = []
    for k, v in values.items():
        out += ['--set', f'{node}.{k}={json.dumps(v)}']
    return out


def _run(module, *args, timeout=900):
    return subprocess.run([sys.executable, '-m', module, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=with_package_path(os.environ),
                          cwd=ROOT)


def _identify(*args):
    return _run('invpend_ros.tools.entry', 'identify', *args)


@pytest.fixture(scope='module')
def identified(tmp_path_factory):
    """Record through the nodes, identify with the default set; (dir, result)."""
    out = tmp_path_factory.mktemp('sysid')
    p = _run('invpend_ros.tools.harness', '--params-file', FULL, '--time-mode', 'lockstep',
             '--compose', '--duration', '20', '--namespace', f'/sysid{os.getpid()}', '--no-plot',
             '--out', out / 'run', *_sets(TRUTH),
             *_sets({'excitation': 'prbs', 'excitation_amplitude': 2.0}, 'controller'))
    assert p.returncode == 0, p.stdout + p.stderr
    p = _identify(out / 'run' / 'run.mcap', '--params-file', FULL, '--json',
                  '--write', out / 'identified.yaml', '--out', out / 'id')
    assert p.returncode == 0, p.stdout + p.stderr
    return out, json.loads(p.stdout)


@pytest.mark.ros
@pytest.mark.slow
def test_node_recording_identified_within_2_percent(identified):
    out, r = identified
    for key in ('estimates', 'std_errors', 'ci95', 'unidentifiable', 'whiteness'):
        assert key in r
    est = r['estimates']
    for name, t in (('link_masses', [1.3]), ('cart_friction', 2.0), ('actuator_gain', 0.9),
                    ('link_com', [2.0])):
        assert np.allclose(est[name], t, rtol=0.02), (name, est[name])
        lo, hi = np.array(r['ci95'][name]).reshape(2)
        assert lo < np.ravel(est[name])[0] < hi
    assert abs(est['joint_friction'][0]) < 0.05 and abs(est['actuation_delay']) < 1e-3
    assert r['whiteness']['white'], r['whiteness']
    assert [u['kind'] for u in r['unidentifiable']] == ['scale', 'combination', 'no_effect']
    assert r['fixed'] == {'cart_mass': 5.0, 'link_inertias': [0.0], 'link_lengths': [2.0]}
    assert (out / 'id' / 'fit.png').stat().st_size > 10_000
    assert json.loads((out / 'id' / 'identify.json').read_text())['estimates'] == est


@pytest.mark.ros
@pytest.mark.slow
def test_excitation_is_in_the_recorded_diagnostics(identified):
    out, _ = identified
    for topic, _t, _p, msg in mcap_io.read_mcap(out / 'run' / 'run.mcap'):
        if topic == '/diagnostics':
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name == 'controller: loop' and 'excitation' in values:
                    assert values['excitation'] == 'prbs'
                    assert float(values['excitation_amplitude']) == 2.0
                    assert abs(float(values['excitation_signal'])) in (0.0, 2.0)
                    return
    pytest.fail('no controller diagnostics with the excitation in run.mcap')


def _loops(belief_files):
    docs = [paramfile.load(f) for f in belief_files]
    v = {n: {**paramfile.node_params(docs, n), 'time_mode': 'lockstep'}
         for n in ('plant', 'estimator', 'controller')}
    return v


@pytest.mark.ros
@pytest.mark.slow
def test_identified_belief_restores_the_margins_and_balances_single_yaml(identified):
    """Restore single.yaml: nominal belief unstable against the truth, identified one balances.

    With the identified layer the margins are the nominal design's again (linear analysis)
    and the three nodes balance the true plant.
    """
    out, _ = identified
    layer = out / 'identified.yaml'
    nominal = _loops([SINGLE])
    ident = _loops([SINGLE, layer])
    truth = {**nominal['plant'], **TRUTH}
    base = analyse(configured_loop(nominal['controller'], nominal['estimator']).loop)
    wrong = analyse(configured_loop(nominal['controller'], nominal['estimator'], truth).loop)
    fixed = analyse(configured_loop(ident['controller'], ident['estimator'], truth).loop)
    assert wrong.spectral_radius > 1.0 > fixed.spectral_radius
    for a, b in zip(fixed.gain_margin, base.gain_margin):
        assert 0.5 < abs(a - 1.0) / abs(b - 1.0) < 2.0, (fixed.gain_margin, base.gain_margin)
    assert 0.5 < fixed.delay_margin_s / base.delay_margin_s < 2.0
    merged = yaml.safe_load(SINGLE.read_text())
    merged['/**']['ros__parameters'].update(
        yaml.safe_load(layer.read_text())['/**']['ros__parameters'])
    (out / 'single_identified.yaml').write_text(yaml.safe_dump(merged))
    p = _run('invpend_ros.tools.harness', '--params-file', out / 'single_identified.yaml',
             '--time-mode', 'lockstep', '--compose', '--duration', '10', '--no-plot', '--json',
             '--namespace', f'/sysid{os.getpid()}b', '--out', out / 'balanced',
             '--require-stable', *_sets(TRUTH))
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert json.loads(p.stdout)['stabilised']


def test_rosbags_bag_with_measurement_and_force_only(tmp_path):
    """An independent writer, the cart-only config, no true_state, no pushes."""
    rec, _ = loop_recording(SINGLE, 20.0, plant={'seed': 5}, excitation=('prbs', 1.0))
    write_rosbags_bag(tmp_path / 'bag', rec)
    p = _identify(tmp_path / 'bag', '--params-file', SINGLE, '--json',
                  '--estimate', 'link_masses,cart_friction')
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert np.allclose(r['estimates']['link_masses'], [1.0], rtol=0.02)
    assert np.allclose(r['estimates']['cart_friction'], 1.0, rtol=0.02)
    assert 'state_error_rms' not in r and not r['known_push']


def test_bad_inputs_are_one_line_and_exit_2(tmp_path):
    rec, _ = loop_recording(SINGLE, 0.5)
    write_rosbags_bag(tmp_path / 'bag', rec)
    p = _identify(tmp_path / 'bag', '--params-file', SINGLE, '--estimate', 'pole_mass')
    assert p.returncode == 2 and "unknown parameter 'pole_mass'" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and 'Traceback' not in p.stderr
    (tmp_path / 'only').mkdir()
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'only' / 'b', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection('/measurement', 'sensor_msgs/msg/JointState', typestore=ts)
    p = _identify(tmp_path / 'only' / 'b', '--params-file', SINGLE)
    assert p.returncode == 2 and "no 'measurement' topic" in p.stderr, p.stderr
    p = _identify(tmp_path / 'missing.mcap', '--params-file', SINGLE)
    assert p.returncode == 2 and 'no such file' in p.stderr
