"""A test-side client of a managed node's lifecycle services, used as ``ros2 lifecycle`` does.

``ros2 lifecycle set <node> <label>`` asks ``<node>/get_available_transitions`` for the
transitions and sends the one with that label to ``<node>/change_state``; ``ros2 lifecycle
get`` calls ``<node>/get_state``; ``ros2 lifecycle nodes`` lists the nodes that offer
``<node>/get_state`` of type ``lifecycle_msgs/srv/GetState``.
"""

from lifecycle_msgs.msg import TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from support.nodes import DISCOVERY

SERVICES = {'get_state': 'lifecycle_msgs/srv/GetState',
            'change_state': 'lifecycle_msgs/srv/ChangeState',
            'get_available_states': 'lifecycle_msgs/srv/GetAvailableStates',
            'get_available_transitions': 'lifecycle_msgs/srv/GetAvailableTransitions'}


class Lifecycle:
    """Lifecycle services of node ``name`` (relative to the probe's namespace)."""

    def __init__(self, probe, name):
        self.probe, self.name = probe, name
        node = probe.node
        self._get = node.create_client(GetState, f'{name}/get_state')
        self._change = node.create_client(ChangeState, f'{name}/change_state')
        self._transitions = node.create_client(GetAvailableTransitions,
                                               f'{name}/get_available_transitions')
        self.events = []
        node.create_subscription(TransitionEvent, f'{name}/transition_event',
                                 self.events.append, 10)
        for client in (self._get, self._change, self._transitions):
            assert probe.spin_until(client.service_is_ready, DISCOVERY), \
                f'{name}: no {client.srv_name}'

    def state(self):
        """Return the current state's label."""
        return self.probe.call(self._get.call_async(GetState.Request())).current_state.label

    def available(self):
        """Return the labels of the transitions available now."""
        response = self.probe.call(
            self._transitions.call_async(GetAvailableTransitions.Request()))
        return [t.transition for t in response.available_transitions]

    def set(self, label):
        """Trigger the transition ``label`` the way ``ros2 lifecycle set`` does; return success."""
        transition = next((t for t in self.available() if t.label == label), None)
        assert transition is not None, (self.name, label, [t.label for t in self.available()])
        request = ChangeState.Request(transition=transition)
        return self.probe.call(self._change.call_async(request), timeout=30.0).success


def service_types(node, namespace, name):
    """Return {service: types} of ``<namespace>/<name>/...`` as the graph lists them."""
    prefix = f'{namespace}/{name}/'
    return {s[len(prefix):]: types for s, types in node.get_service_names_and_types()
            if s.startswith(prefix)}
