"""The import layers of invpend_ros hold (docs/architecture.md), checked by import-linter.

The contracts are in ``.importlinter`` at the repository root:

* ``layers``: ``interface | blas`` < ``physics`` < ``params`` < ``design`` <
  ``laws | estimation | plant`` < ``analysis`` < ``assembly`` < ``nodes`` <
  ``tools | dashboard`` < ``bench`` (``|``: independent siblings, which import each other
  neither), every child of ``invpend_ros`` placed (exhaustive);
* ``ros-free``: the ROS-free packages import no ROS package and none of nodes, tools,
  dashboard, bench;
* ``tools-only-from-bench``: nothing but bench imports tools.

Function-level imports count.  :func:`test_a_planted_import_breaks_its_contract` shows that
each contract can fail, on a copy of the package with one import added.
"""

import configparser
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / '.importlinter'
CONTRACTS = ('layers', 'ros-free', 'tools-only-from-bench')
#: The packages of invpend_ros that run with ROS: all others are ROS-free.
ROS_PACKAGES = {'invpend_ros.nodes', 'invpend_ros.tools', 'invpend_ros.dashboard',
                'invpend_ros.bench'}


def _contract(contract_id):
    """Return the options of one contract of ``.importlinter``."""
    cfg = configparser.ConfigParser()
    cfg.read(CONFIG)
    return cfg[f'importlinter:contract:{contract_id}']


def _lines(value):
    """Return the non-empty lines of a multi-line option."""
    return [line.strip() for line in value.splitlines() if line.strip()]


#: The ROS-free packages and modules (the sources of the ``ros-free`` contract).
ROS_FREE = _lines(_contract('ros-free')['source_modules'])


def _env(cwd):
    """Return the environment that finds invpend_ros in ``cwd`` first (wide, plain output)."""
    return {**os.environ, 'COLUMNS': '400', 'NO_COLOR': '1',
            'PYTHONPATH': os.pathsep.join([str(cwd), os.environ.get('PYTHONPATH', '')])}


def _lint(cwd, config=CONFIG):
    """Run lint-imports on the invpend_ros found first from ``cwd``.

    Returns
    -------
    tuple of (int, dict, str)
        The exit code, each contract's name mapped to ``'KEPT'`` or ``'BROKEN'``, the output.
    """
    lint_imports = Path(sys.executable).parent / 'lint-imports'
    assert lint_imports.is_file(), f'{lint_imports} missing: pip install import-linter'
    proc = subprocess.run([str(lint_imports), '--no-cache', '--no-logo', str(config)], cwd=cwd,
                          env=_env(cwd), capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    verdicts = dict(re.findall(r'^(.+?) (KEPT|BROKEN)(?: \(.*\))?$', out, re.M))
    return proc.returncode, verdicts, out


def _verdicts_by_id(verdicts):
    """Map each contract id to its verdict (import-linter prints names)."""
    return {cid: verdicts.get(_contract(cid)['name']) for cid in CONTRACTS}


def test_every_contract_is_kept():
    rc, verdicts, out = _lint(ROOT)
    assert _verdicts_by_id(verdicts) == dict.fromkeys(CONTRACTS, 'KEPT'), out
    assert rc == 0, out


def test_the_linter_reads_this_checkout():
    """The analysed package is the source tree, not an installed copy found on the path."""
    code = 'import invpend_ros; print(invpend_ros.__file__)'
    proc = subprocess.run([sys.executable, '-c', code], cwd=ROOT, env=_env(ROOT),
                          capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == str(ROOT / 'invpend_ros' / '__init__.py'), proc


#: (file of the copy, line appended, contracts that must break, text the report must show).
PLANTS = [
    ('physics/model.py', 'import invpend_ros.nodes', ('layers', 'ros-free'),
     'invpend_ros.physics.model -> invpend_ros.nodes'),
    ('laws/feedback.py', 'from invpend_ros.estimation import filters', ('layers',),
     'invpend_ros.laws.feedback -> invpend_ros.estimation.filters'),
    ('analysis/stats.py', 'def _late():\n    import rclpy\n    return rclpy', ('ros-free',),
     'invpend_ros.analysis.stats -> rclpy'),
    ('dashboard/page.py', 'from invpend_ros.tools import plot',
     ('layers', 'tools-only-from-bench'),
     'invpend_ros.dashboard.page -> invpend_ros.tools.plot'),
]


@pytest.mark.parametrize('path, line, broken, chain', PLANTS, ids=[p[0] for p in PLANTS])
def test_a_planted_import_breaks_its_contract(tmp_path, path, line, broken, chain):
    shutil.copytree(ROOT / 'invpend_ros', tmp_path / 'invpend_ros',
                    ignore=shutil.ignore_patterns('__pycache__'))
    shutil.copy(CONFIG, tmp_path / '.importlinter')
    target = tmp_path / 'invpend_ros' / path
    target.write_text(target.read_text() + '\n\n' + line + '\n')
    rc, verdicts, out = _lint(tmp_path, tmp_path / '.importlinter')
    expected = {cid: 'BROKEN' if cid in broken else 'KEPT' for cid in CONTRACTS}
    assert rc != 0, out
    assert _verdicts_by_id(verdicts) == expected, out
    assert chain in out, out


def test_ros_free_packages_are_all_but_the_ros_ones():
    """Each child of invpend_ros is ROS-free or one of the ROS packages: a new one is placed."""
    graph = grimp.build_graph('invpend_ros', cache_dir=None)
    children = graph.find_children('invpend_ros')
    assert set(ROS_FREE) == children - ROS_PACKAGES, sorted(children ^ set(ROS_FREE))
    assert ROS_PACKAGES <= children


def test_no_ros_free_module_reaches_rclpy():
    """A graph walk apart from the contracts: nothing a ROS-free module imports leads to rclpy."""
    graph = grimp.build_graph('invpend_ros', include_external_packages=True, cache_dir=None)
    assert 'rclpy' in graph.modules   # the walk sees rclpy (the nodes import it)
    assert graph.find_upstream_modules('invpend_ros.nodes', as_package=True) >= {'rclpy'}
    chains = {}
    for package in ROS_FREE:
        if 'rclpy' in graph.find_upstream_modules(package, as_package=True):
            chains[package] = graph.find_shortest_chain(package, 'rclpy', as_packages=True)
    assert not chains, chains
