"""Follow another node's parameters: read them once it answers, then every change it announces.

The controller's margins need the estimator's Vd and Vn.  They stay the estimator's
parameters (one owner; ``ros2 param set /estimator Vd …`` retunes the filter), and the
controller follows them: :class:`PeerParameters` asks the peer's parameter service as soon as
it is up (polled on a steady timer, so it works whichever node starts first), and listens on
``/parameter_events``, where rclpy announces every declaration and every accepted change.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_parameter_events

from invpend_ros.nodes.ros.diagnostics import steady_clock
from invpend_ros.nodes.ros.parameters import plain

#: Seconds between looks for the peer's parameter service until it answered.
POLL_S = 0.5


class PeerParameters:
    """The values of ``names`` on the node ``peer`` of the same namespace.

    ``on_change(values)`` is called (in the executor's thread) with all of ``names`` once they
    are known, then after every change of one of them.  Empty arrays read as unset (None).
    """

    def __init__(self, node: Node, peer: str, names: Sequence[str],
                 on_change: Callable[[dict[str, Any]], None]) -> None:
        """Subscribe to ``/parameter_events`` and start looking for the peer's service."""
        ns = node.get_namespace().rstrip("/")
        self.peer = f"{ns}/{peer}"
        self.names = tuple(names)
        self.values: dict[str, Any] = {}
        self._on_change = on_change
        self._client = AsyncParameterClient(node, self.peer)
        self._future: Any = None
        node.create_subscription(ParameterEvent, "/parameter_events", self._on_event,
                                 qos_profile_parameter_events)
        self._timer = node.create_timer(POLL_S, self._poll, clock=steady_clock())

    def _poll(self) -> None:
        """Ask once the service is up; take the reply on a later tick.

        No done-callback: the nodes' executor runs timers and subscriptions itself, not the
        tasks rclpy would schedule for one.
        """
        if self._future is None:
            if self._client.services_are_ready():
                self._future = self._client.get_parameters(list(self.names))
            return
        if not self._future.done():
            return
        response, self._future = self._future.result(), None
        if response is not None and len(response.values) == len(self.names):
            self._timer.cancel()
            self._update({n: parameter_value_to_python(v)
                          for n, v in zip(self.names, response.values)})

    def _on_event(self, msg: ParameterEvent) -> None:
        if msg.node != self.peer:
            return
        self._update({p.name: parameter_value_to_python(p.value)
                      for p in (*msg.new_parameters, *msg.changed_parameters)
                      if p.name in self.names})

    def _update(self, changed: dict[str, Any]) -> None:
        new = {**self.values, **{n: plain(v) for n, v in changed.items()}}
        new = {n: (None if isinstance(v, list) and not v else v) for n, v in new.items()}
        if set(new) == set(self.names) and new != self.values:
            self.values = new
            self._on_change(dict(new))
        elif set(new) != set(self.names):
            self.values = new
