"""Shared pytest configuration: DDS on loopback, one domain per session, no silent skips.

Domain: ``INVPEND_TEST_DOMAIN_ID`` when set (parallel sessions on one machine must each set
their own), otherwise one drawn from the pid and the clock, so that two sessions started
without it rarely meet; each pytest-xdist worker shifts it by its number
(:func:`session_domain`); the nodes and probes of one worker share it through the environment.

Test helpers live in ``test/support`` (this directory is on ``sys.path``: pytest inserts a
rootdir conftest's directory), its fixtures are imported here.

``INVPEND_NO_SKIP=1`` (set by ``.ci/run``) turns the environment skips of :func:`require`
(root/iproute2, colcon, ament_index, rclpy) into failures: in CI a missing tool is an error.
"""

import json
import os
from pathlib import Path
import time
import warnings

import pytest
# The fixtures every test may use (factories whose teardown stops what they started).
from support.fixtures import open_probe, start_loop, start_node  # noqa: F401

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def session_domain(given, worker, pid, now_ms):
    """Return this pytest process's ROS_DOMAIN_ID, 1..101 (never 0; FastDDS' safe range).

    ``given`` (``INVPEND_TEST_DOMAIN_ID``) or one drawn from the pid and the clock, shifted by
    the pytest-xdist worker's number (``gw<k>``, ``PYTEST_XDIST_WORKER``): each worker of one
    session has a domain of its own, so that a test's loop never hears another worker's.
    """
    base = int(given) - 1 if given else pid * 7919 + now_ms
    k = int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0
    return (base + 17 * k) % 101 + 1


os.environ['ROS_DOMAIN_ID'] = str(session_domain(
    os.environ.get('INVPEND_TEST_DOMAIN_ID', ''), os.environ.get('PYTEST_XDIST_WORKER', ''),
    os.getpid(), time.time_ns() // 10**6))


def no_skip():
    """Return True when environment skips must fail instead (``INVPEND_NO_SKIP=1``)."""
    return os.environ.get('INVPEND_NO_SKIP', '') not in ('', '0')


def require(condition, reason):
    """Skip the calling test unless condition holds; fail instead under ``INVPEND_NO_SKIP``."""
    if condition:
        return
    if no_skip():
        pytest.fail(f'{reason} (INVPEND_NO_SKIP is set: environment skips are failures)',
                    pytrace=False)
    pytest.skip(reason)


def fallback(reason):
    """Allow a substitute tool locally (with a warning); under ``INVPEND_NO_SKIP`` fail."""
    require(not no_skip(), reason)
    warnings.warn(f'{reason}: using a substitute', stacklevel=2)


def require_import(module):
    """Import module; if it is missing, :func:`require` decides between skip and failure."""
    try:
        return __import__(module, fromlist=['_'])
    except ImportError as exc:
        require(False, f'{module} is not importable ({exc})')


def pytest_configure(config):
    """Register the project's markers."""
    config.addinivalue_line('markers', 'linter: static code checks (flake8, pep257)')
    config.addinivalue_line('markers', 'ros: tests that start rclpy / DDS participants')
    config.addinivalue_line('markers', 'flake8: flake8 check')
    config.addinivalue_line('markers', 'pep257: pep257 check')
    config.addinivalue_line('markers', 'slow: tests that take more than a few seconds')
    config.addinivalue_line('markers', 'wallclock: a realtime loop judged against its deadlines; '
                            'scripts/test.sh runs these one at a time, nothing beside them')


#: Measured wall seconds per test module (``test/module_seconds.json``, written by
#: ``scripts/module_seconds.py`` from a junit XML): only the order in which the xdist
#: workers get the modules; a stale or missing entry costs time, never a result.
MODULE_SECONDS = Path(__file__).with_name('module_seconds.json')
#: What a module with a ``slow`` test but no measurement counts as (a new module).
UNMEASURED_SLOW_S = 10.0


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items):
    """On pytest-xdist workers, the longest modules first (longest-processing-time order).

    ``--dist loadfile --no-loadscope-reorder`` (scripts/test.sh) hands out whole modules in
    collection order; a long module drawn last (the bench smoke, ~80 s) leaves the other
    worker idle meanwhile.  Runs after pytest-randomly's shuffle; a stable sort, so modules
    of equal weight (the short ones) keep its order, and every worker sorts the same
    collection the same way (xdist requires it).
    """
    if not os.environ.get('PYTEST_XDIST_WORKER'):
        return
    try:
        measured = json.loads(MODULE_SECONDS.read_text())
    except (OSError, ValueError):
        measured = {}
    slow = {item.nodeid.split('::')[0] for item in items if item.get_closest_marker('slow')}

    def weight(item):
        module = item.nodeid.split('::')[0]
        return measured.get(module, UNMEASURED_SLOW_S if module in slow else 0.0)
    items.sort(key=lambda item: -weight(item))


def pytest_report_header(config):
    """Name the DDS domain and the skip policy in the session header."""
    return [f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, "
            f"INVPEND_NO_SKIP={'1' if no_skip() else '0'}"]


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Print pytest-randomly's seed at the end, also under ``-q`` (which hides the header)."""
    seed = getattr(config.option, 'randomly_seed', None)
    if config.pluginmanager.hasplugin('randomly') and isinstance(seed, int):
        terminalreporter.write_line(f'random order: rerun it with -p randomly '
                                    f'--randomly-seed={seed}')
