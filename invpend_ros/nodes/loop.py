"""Composed mode: the plant, estimator and controller nodes in one process (``loop``).

The ROS 2 composition idiom for rclpy: one process, one context, one
:class:`~invpend_ros.nodes.ros.executor.LeanExecutor` spinning the three loop nodes in its
thread.  They stay three nodes with their own names (``plant``, ``estimator``,
``controller``), parameters (each reads its own sections of the ``--params-file`` files),
lifecycle (managed nodes, autostart as usual), services and diagnostics, and they still talk
over the loop topics — through Fast DDS's intra-process path instead of shared memory
between processes: the same messages, QoS and determinism, fewer wake-ups and no process
switch per hop.  ``ros2 run invpend_ros loop --ros-args --params-file config/single.yaml``;
the harness's ``--compose`` runs it.  A bad parameter of any node exits 2 with that node's
one line (``[controller] Q: …``); SIGINT or SIGTERM ends all three, exit 0.
"""

from __future__ import annotations

from invpend_ros.nodes.controller import ControllerNode
from invpend_ros.nodes.estimator import EstimatorNode
from invpend_ros.nodes.plant import PlantNode
from invpend_ros.nodes.ros.runtime import run_nodes

#: The nodes, in the order they are built (the plant last waits for its peers anyway).
COMPOSED = (PlantNode, EstimatorNode, ControllerNode)


def main(args: list[str] | None = None) -> None:
    """Console entry point ``loop``."""
    raise SystemExit(run_nodes(COMPOSED, args, name="loop"))


if __name__ == "__main__":
    main()
