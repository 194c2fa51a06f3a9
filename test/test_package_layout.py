"""Check that the package is a valid ament_python package and installs its console scripts."""

import configparser
import os
from pathlib import Path
import shutil
import subprocess

from conftest import require, require_import
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _console_scripts():
    """Return the console script names declared in setup.py."""
    import ast
    tree = ast.parse((ROOT / 'setup.py').read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                ' = invpend_ros.' in node.value:
            names.append(node.value.split('=')[0].strip())
    return names


def test_colcon_list_reports_ament_python():
    """`colcon list` identifies the repository root as an ament_python package."""
    colcon = shutil.which('colcon')
    require(colcon is not None, 'colcon is not installed (run scripts/setup.sh)')
    proc = subprocess.run([colcon, '--log-base', os.devnull, 'list', '--base-paths', str(ROOT)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = [line.split() for line in proc.stdout.splitlines() if line.strip()]
    assert ['invpend_ros', '.', '(ros.ament_python)'] in lines or \
        ['invpend_ros', str(ROOT), '(ros.ament_python)'] in lines, proc.stdout


def test_console_scripts_installed():
    """Every declared console script is installed into lib/invpend_ros of the install prefix."""
    ament_index_python = require_import('ament_index_python')
    try:
        prefix = Path(ament_index_python.get_package_prefix('invpend_ros'))
    except ament_index_python.PackageNotFoundError:
        pytest.fail('invpend_ros not found in AMENT_PREFIX_PATH=%r (source scripts/env.sh)'
                    % os.environ.get('AMENT_PREFIX_PATH'))
    lib = prefix / 'lib' / 'invpend_ros'
    names = _console_scripts()
    assert len(names) == 12, names
    missing = [n for n in names if not (lib / n).is_file()]
    assert not missing, 'missing in %s: %s' % (lib, missing)
    share = Path(ament_index_python.get_package_share_directory('invpend_ros'))
    assert (share / 'package.xml').is_file()


def test_setup_cfg_script_dirs():
    """setup.cfg routes scripts to lib/<package>, as ros2 run expects."""
    cfg = configparser.RawConfigParser()
    cfg.read(ROOT / 'setup.cfg')
    assert cfg.get('develop', 'script_dir') == '$base/lib/invpend_ros'
    assert cfg.get('install', 'install_scripts') == '$base/lib/invpend_ros'


def test_console_entry_makes_blas_single_threaded_unless_chosen():
    """Set before numpy loads: BLAS threads livelock under SCHED_FIFO (entry.py)."""
    from invpend_ros.nodes.start import BLAS_THREAD_VARIABLES, single_thread_blas
    env = {'OMP_NUM_THREADS': '4'}
    single_thread_blas(env)
    assert env == {**dict.fromkeys(BLAS_THREAD_VARIABLES, '1'), 'OMP_NUM_THREADS': '4'}


def test_no_module_over_400_lines():
    """docs/architecture.md: one idea per module, none over 400 lines (issue 11)."""
    sizes = {str(p.relative_to(ROOT)): len(p.read_text().splitlines())
             for p in (ROOT / 'invpend_ros').rglob('*.py')}
    assert sizes and not {p: n for p, n in sizes.items() if n > 400}, \
        {p: n for p, n in sizes.items() if n > 400}
