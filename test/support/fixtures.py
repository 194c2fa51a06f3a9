"""Fixtures that start node processes, loops and probes; their teardown stops what they started.

Registered in ``test/conftest.py``.  Each fixture is a factory, so that a test passes its
params files and mode: ``run = start_loop([CONFIG / 'single.yaml', layer], 'lockstep')``.  A
test may stop what it started itself (for the exit codes, say); the teardown then finds it
stopped.  rclpy is imported only when a fixture is used, so collecting the ROS-free tests
needs no ROS.  Module-scoped fixtures use the ``with`` forms of :class:`~support.loops.LoopRun`,
:class:`~support.nodes.NodeProcess` and :class:`~support.nodes.Probe` instead.
"""

import pytest


@pytest.fixture
def start_node(tmp_path):
    """Return ``start(name, namespace, params, **kw)`` -> a started NodeProcess (logs: tmp_path).

    The keywords are :class:`~support.nodes.NodeProcess`'s (``log_dir``, ``args``, ``ros_args``,
    ``tag``, ``standby``).  Teardown stops every process still running.
    """
    from support.nodes import NodeProcess, stop_all
    started = []

    def start(name, namespace, params, log_dir=None, **kw):
        started.append(NodeProcess(name, namespace, params, log_dir or tmp_path, **kw))
        return started[-1]
    yield start
    stop_all(dict(enumerate(started)))      # signals them all first, then waits


@pytest.fixture
def start_loop(tmp_path):
    """Return ``start(params, mode, **kw)`` -> a running LoopRun (logs: tmp_path).

    The keywords are :class:`~support.loops.LoopRun`'s (``log_dir``, ``names``, ``ros_args``,
    ``args``).  Teardown stops every loop not stopped yet.
    """
    from support.loops import LoopRun
    runs = []

    def start(params, mode, log_dir=None, **kw):
        runs.append(LoopRun(params, log_dir or tmp_path, mode, **kw))
        return runs[-1]
    yield start
    errors = []
    for run in runs:
        try:
            run.stop()
        except Exception as exc:    # stop the others still; report the first failure
            errors.append(exc)
    if errors:
        raise errors[0]


@pytest.fixture
def open_probe():
    """Return ``open(namespace)`` -> a Probe; teardown closes every probe opened."""
    from support.nodes import Probe
    probes = []

    def open_(namespace):
        probes.append(Probe(namespace))
        return probes[-1]
    yield open_
    for probe in probes:
        probe.close()
