"""Helpers shared by the tests: node processes, a probe, a recorded loop, lifecycle clients.

:mod:`support.nodes` (node processes, the probe, parameter layers), :mod:`support.loops` (a
running loop recorded by a probe), :mod:`support.lifecycle` (``ros2 lifecycle``'s calls),
:mod:`support.closed_loops` (ROS-free batched LQR loops) and :mod:`support.fixtures` (pytest
fixtures whose teardown stops what they started, registered by ``test/conftest.py``).
Processes are the harness's own (:mod:`invpend_ros.tools.harness_parts.processes`), not a
copy.
"""
