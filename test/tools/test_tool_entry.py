"""The tools' console entry points: a reader that closes the pipe ends a tool quietly."""

import os
import signal
import subprocess
import sys

from invpend_ros.tools import entry
from invpend_ros.tools.harness_parts.processes import with_package_path
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = os.path.join(ROOT, 'config')


def _env():
    return with_package_path(os.environ)


@pytest.mark.parametrize('argv', [
    ['robustness', '--params-file', os.path.join(CONFIG, 'single.yaml')],
    ['urdf', '--params-file', os.path.join(CONFIG, 'triple.yaml')],
])
def test_closed_stdout_exits_141_without_traceback(argv):
    """``tool | head`` where head has already gone: every write fails with EPIPE."""
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, '-m', 'invpend_ros.tools.entry', *argv],
                              stdout=w, stderr=subprocess.PIPE, text=True, env=_env(),
                              cwd=ROOT, timeout=120)
    finally:
        os.close(w)
    assert proc.returncode == 128 + signal.SIGPIPE and proc.stderr == '', proc.stderr


def test_open_stdout_exit_0_and_output():
    proc = subprocess.run([sys.executable, '-m', 'invpend_ros.tools.entry', 'urdf',
                           '--params-file', os.path.join(CONFIG, 'single.yaml')],
                          capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=120)
    assert proc.returncode == 0 and proc.stdout.startswith('<?xml') and proc.stderr == ''


def test_every_tool_module_has_main():
    for module in entry.TOOLS.values():
        assert callable(getattr(__import__(module, fromlist=['main']), 'main')), module
