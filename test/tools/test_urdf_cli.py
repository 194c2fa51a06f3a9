"""The ``urdf`` tool: the URDF of a params file's model; bad input is one line and exit 2."""

from pathlib import Path
import subprocess
import sys

import pytest
import yourdfpy

from invpend_ros.physics.model import default_model
from invpend_ros.tools.urdf import main as urdf_main

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = {1: 'single.yaml', 2: 'double.yaml', 3: 'triple.yaml'}


def _load(xml: str, tmp_path: Path) -> yourdfpy.URDF:
    path = tmp_path / 'robot.urdf'
    path.write_text(xml)
    return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)


@pytest.mark.parametrize('n', [1, 2, 3])
def test_executable_prints_the_config_model(n, tmp_path, capsys):
    """`urdf --params-file config/<model>.yaml` prints the URDF of that file's model."""
    assert urdf_main(['--params-file', str(ROOT / 'config' / CONFIGS[n])]) == 0
    robot = _load(capsys.readouterr().out, tmp_path)
    assert robot.actuated_joint_names == default_model(n).joint_names()


def test_executable_reads_plant_section(tmp_path, capsys):
    """Model from `/**`, physical parameters and track limit from `/**/plant`."""
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    model: double\n'
                      '/**/plant:\n  ros__parameters:\n    cart_mass: 2.5\n'
                      '    link_lengths: [0.4, 0.6]\n    track_limit: 1.5\n'
                      '/**/controller:\n  ros__parameters:\n    cart_mass: 9.0\n')
    assert urdf_main(['--params-file', str(params)]) == 0
    robot = _load(capsys.readouterr().out, tmp_path)
    assert robot.link_map['cart'].inertial.mass == pytest.approx(2.5)
    assert robot.joint_map['pole2_tip'].origin[2, 3] == pytest.approx(0.6)
    assert robot.joint_map['cart'].limit.upper == pytest.approx(1.5)


@pytest.mark.parametrize('content, words', [
    (None, 'No such file'),
    ('/**:\n  ros__parameters:\n    model: quad\n', 'model: must be one of'),
    ('/**/plant:\n  ros__parameters:\n    track_limit: -1.0\n', 'track_limit'),
    ('a: [\n', 'expected'),
])
def test_executable_bad_input_one_line_exit_2(content, words, tmp_path):
    """Missing file, bad parameter, malformed YAML: one line naming it on stderr, exit 2."""
    path = tmp_path / 'bad.yaml'
    if content is not None:
        path.write_text(content)
    proc = subprocess.run([sys.executable, '-m', 'invpend_ros.tools.urdf', '--params-file',
                           str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ''
    assert len(proc.stderr.strip().splitlines()) == 1 and words in proc.stderr, proc.stderr
