"""A parameter name no node declares is not silent: one warning line, or a refusal if strict.

Cases (issue 20 §10): a typo in a node's own section (``Qq`` for ``Q``) names the closest known
name; a name another node reads, given in this node's section, says which node reads it;
``strict_parameters: true`` in ``/**`` turns either into a refusal to start (exit 2, one line).
"""

import os
import signal
import subprocess
import sys
import time

from invpend_ros.params.schema import unknown_parameters
import pytest

from support.nodes import CONFIG, DISCOVERY, fresh_namespace, node_env, node_lines, ROOT, \
    run_config_error


def test_schema_names_the_reason_and_the_closest_name():
    """Pure: a typo gets the closest schema name; another node's row names its reader."""
    lines = unknown_parameters(['Qq', 'Q', 'use_sim_time', 'Vd', 'zzz_nothing'], 'controller')
    assert lines == [
        'Qq: no node of invpend_ros declares it (ignored); did you mean Q?',
        "Vd: read by the plant and estimator, not by the controller; set it in that node's "
        'section or in /**',
        'zzz_nothing: no node of invpend_ros declares it (ignored)']
    assert unknown_parameters(['Q', 'R', 'autostart', 'strict_parameters'], 'controller') == []
    assert unknown_parameters(['qos_overrides./force.publisher.depth'], 'plant') == []


def _layer(tmp_path, text):
    path = tmp_path / 'layer.yaml'
    path.write_text(text)
    return path


def _warnings_of(node, layer, want):
    """Start ``node`` on single_full_state.yaml + ``layer``; return its stderr up to ``want``."""
    cmd = [sys.executable, '-m', 'invpend_ros.nodes.start', node, '--ros-args',
           '-r', f'__ns:={fresh_namespace()}', '--params-file',
           str(CONFIG / 'single_full_state.yaml'), '--params-file', str(layer)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=node_env(), cwd=ROOT)
    seen, end = [], time.monotonic() + DISCOVERY
    try:
        os.set_blocking(proc.stderr.fileno(), False)
        while time.monotonic() < end and not any(want in line for line in seen):
            line = proc.stderr.readline()
            if line:
                seen.append(line.rstrip())
            elif proc.poll() is not None:
                break
            else:
                time.sleep(0.05)
        alive = proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    return seen, alive


@pytest.mark.ros
@pytest.mark.slow
def test_a_typo_warns_with_the_closest_name_and_the_node_runs(tmp_path):
    """``Qq`` in the controller's section: one warning naming Q; the node keeps running."""
    layer = _layer(tmp_path, '/**/controller:\n  ros__parameters:\n    Qq: [1.0, 1.0, 1.0, 1.0]\n')
    seen, alive = _warnings_of('controller', layer, 'unknown parameter Qq')
    hits = [line for line in seen if 'unknown parameter' in line]
    assert len(hits) == 1 and 'did you mean Q?' in hits[0], seen
    assert alive, seen


@pytest.mark.ros
@pytest.mark.slow
def test_another_nodes_name_says_which_node_reads_it(tmp_path):
    """``Q`` in the plant's section: the warning says the controller reads it."""
    layer = _layer(tmp_path, '/**/plant:\n  ros__parameters:\n    Q: [1.0, 1.0, 1.0, 1.0]\n')
    seen, alive = _warnings_of('plant', layer, 'unknown parameter Q')
    hits = [line for line in seen if 'unknown parameter' in line]
    assert len(hits) == 1 and 'read by the controller, not by the plant' in hits[0], seen
    assert alive, seen


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('node, section, line, name', [
    ('controller', 'controller', 'Qq: [1.0, 1.0, 1.0, 1.0]', 'Qq'),
    ('estimator', 'estimator', 'Q: [1.0, 1.0, 1.0, 1.0]', 'Q'),
])
def test_strict_parameters_refuses_to_start(tmp_path, node, section, line, name):
    """``strict_parameters: true`` in ``/**``: exit 2 and one line naming the parameter."""
    layer = _layer(tmp_path, f'/**:\n  ros__parameters:\n    strict_parameters: true\n'
                             f'/**/{section}:\n  ros__parameters:\n    {line}\n')
    code, err, _ = run_config_error(node, [CONFIG / 'single_full_state.yaml', layer])
    lines = node_lines(err, node)
    assert code == 2, err
    assert 'Traceback' not in err
    assert len(lines) == 1 and lines[0].startswith(f'[{node}] {name}: '), err
    assert 'strict_parameters: true' in lines[0]
