"""Managed (lifecycle) loop nodes: what configure, activate, deactivate and cleanup do.

A loop node subclasses :class:`ManagedNode` (an ``rclpy.lifecycle.LifecycleNode``) and writes
its set-up as ``configure()``: declare and read its parameters (``LiveConfig``), validate and
design, create its publishers, subscriptions, services and timers, and hand its diagnostics
report to :meth:`ManagedNode.diagnose`.  The transitions (``lifecycle_msgs`` services
``<node>/change_state``, ``get_state``, ``get_available_transitions``…, events on
``<node>/transition_event``; ``ros2 lifecycle`` drives them):

* **configure** runs ``configure()``.  A :class:`~invpend_ros.params.checks.ConfigError` (a bad
  parameter, an unstable design) releases what was created, logs the reason in one line and
  refuses the transition: the node stays *unconfigured*, the reason on ``/diagnostics``
  (``lifecycle_refused``).  Parameters stay declared, so a live one can be corrected with
  ``ros2 param set`` before configuring again.
* **activate** enables the publishers and the callbacks: every publisher created by
  ``configure()`` is a lifecycle publisher, and every subscription and timer created from
  then on runs its callback only while active (except the topics in ``ALWAYS_LISTENING``).
  Then the node's ``resume()`` hook runs.
* **deactivate** runs ``pause()``, then silences the publishers and callbacks: an inactive
  controller publishes no force (the plant's watchdog then applies zero force in realtime;
  lockstep steps with the last force after ``lockstep_timeout``), an inactive estimator no
  estimate.
* **cleanup** and **shutdown** destroy everything ``configure()`` created and drop its
  parameter callbacks; a later configure builds afresh from the current parameter values.

``autostart`` (default true) configures and activates in the constructor, so ``ros2 run``
and the harness work as before; a refused configure then raises the ConfigError, which
:func:`~invpend_ros.nodes.ros.runtime.run` prints as one line before exiting with 2.  The node's
``<node>: loop`` status is published in every state (:class:`Diagnostics`); outside
inactive/active its loop values are empty strings.
"""

from __future__ import annotations

import functools
from typing import Any, Callable

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from invpend_ros import interface as ifc
from invpend_ros.params.checks import ConfigError
from invpend_ros.nodes.ros.diagnostics import Diagnostics, Report
from invpend_ros.nodes.ros.log import ThrottledLogging
from invpend_ros.nodes.ros.parameters import check_unknown, declare_table
from invpend_ros.params.schema import PARAMETERS

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
AUTOSTART = next(p for p in PARAMETERS if p.name == "autostart")
STRICT = next(p for p in PARAMETERS if p.name == "strict_parameters")


class ManagedNode(ThrottledLogging, LifecycleNode):
    """A loop node whose ``configure()`` runs on the lifecycle's configure transition."""

    NODE_NAME = ""
    #: Topics whose subscription callbacks run in every state (the node gates them itself).
    ALWAYS_LISTENING: tuple[str, ...] = ()

    def __init__(self) -> None:
        """Create the lifecycle services and diagnostics; configure and activate if autostart.

        With ``autostart`` a refused configure raises its ConfigError.
        """
        super().__init__(self.NODE_NAME)
        self.active = False
        self.configured = False
        self.transitions = 0
        self.refused = ""
        self._loop_report: Report | None = None
        self._configuring = False
        self._crash: Exception | None = None
        declare_table(self, [AUTOSTART, STRICT])
        keys = ifc.DIAGNOSTICS_KEYS[self.NODE_NAME]
        self._loop_keys = keys[:-len(ifc.LIFECYCLE_KEYS)]
        Diagnostics(self, self._status, keys)
        self._baseline = self._entities()
        if self.get_parameter(AUTOSTART.name).value:
            self._autostart = True
            if self.trigger_configure() != SUCCESS:
                if self._crash is not None:
                    raise self._crash
                raise ConfigError(self.refused)
            self.trigger_activate()
        self._autostart = False

    # ------------------------------------------------------------- node hooks
    def configure(self) -> None:
        """Declare, validate, design and create the interfaces (ConfigError: refused)."""
        raise NotImplementedError

    def resume(self) -> None:
        """Just activated (also the first time): restart what a deactivate paused."""

    def pause(self) -> None:
        """About to deactivate."""

    def diagnose(self, report: Report) -> None:
        """Publish ``report(dt)`` as the ``<node>: loop`` values while configured."""
        self._loop_report = report

    # ------------------------------------------------------------ transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Run ``configure()``; a ConfigError releases it and refuses the transition."""
        self._configuring = True
        try:
            check_unknown(self, self.NODE_NAME)
            self.configure()
        except ConfigError as exc:
            self._release()
            self.refused = str(exc)
            if not getattr(self, "_autostart", False):   # autostart: run() prints it
                self.get_logger().error(f"configure refused: {exc}")
            return FAILURE
        except Exception as exc:  # noqa: B902 - a bug or an rcl error: raised again at start
            self._release()
            self._crash = exc
            self.get_logger().error(f"configure failed: {type(exc).__name__}: {exc}")
            return TransitionCallbackReturn.ERROR
        self.configured, self.refused = True, ""
        return self._done(super().on_configure(state))

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the publishers and callbacks, then ``resume()``."""
        result = super().on_activate(state)
        self.active = result == SUCCESS
        if self.active:
            self.resume()
        return self._done(result)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """``pause()``, then silence the publishers and callbacks."""
        self.pause()
        self.active = False
        return self._done(super().on_deactivate(state))

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy what ``configure()`` created."""
        self._release()
        return self._done(super().on_cleanup(state))

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything (from any state)."""
        self.active = False
        self._release()
        return self._done(super().on_shutdown(state))

    def _done(self, result: TransitionCallbackReturn) -> TransitionCallbackReturn:
        self.transitions += result == SUCCESS
        return result

    # ----------------------------------------------------- owned entities
    def _entities(self) -> dict[str, set]:
        return {"publishers": set(self.publishers), "subscriptions": set(self.subscriptions),
                "services": set(self.services), "timers": set(self.timers),
                "clients": set(self.clients),
                "on_set": set(self._on_set_parameters_callbacks),
                "post_set": set(self._post_set_parameters_callbacks)}

    def _release(self) -> None:
        """Destroy every entity and parameter callback created since the constructor."""
        self._configuring = self.active = self.configured = False
        self._loop_report = None
        now, base = self._entities(), self._baseline
        for timer in now["timers"] - base["timers"]:
            self.destroy_timer(timer)
        for sub in now["subscriptions"] - base["subscriptions"]:
            self.destroy_subscription(sub)
        for srv in now["services"] - base["services"]:
            self.destroy_service(srv)
        for client in now["clients"] - base["clients"]:
            self.destroy_client(client)
        for pub in now["publishers"] - base["publishers"]:
            self.destroy_lifecycle_publisher(pub)
        for cb in now["on_set"] - base["on_set"]:
            self.remove_on_set_parameters_callback(cb)
        for cb in now["post_set"] - base["post_set"]:
            self.remove_post_set_parameters_callback(cb)

    # ------------------------------------------------- gated entity creation
    def create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        """From ``configure()`` on: a lifecycle publisher (publishes only while active)."""
        if not getattr(self, "_configuring", False):
            return super().create_publisher(*args, **kwargs)
        pub = self.create_lifecycle_publisher(*args, **kwargs)
        if self.active:   # created by an active node: enabled at once
            pub.on_activate(None)
        return pub

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                            *args: Any, **kwargs: Any) -> Any:
        """From ``configure()`` on: the callback runs only while active."""
        if getattr(self, "_configuring", False) and topic not in self.ALWAYS_LISTENING:
            callback = self._gated(callback)
        return super().create_subscription(msg_type, topic, callback, *args, **kwargs)

    def create_timer(self, period: float, callback: Callable[[], Any], *args: Any,
                     **kwargs: Any) -> Any:
        """From ``configure()`` on: the callback runs only while active."""
        if getattr(self, "_configuring", False):
            callback = self._gated(callback)
        return super().create_timer(period, callback, *args, **kwargs)

    def _gated(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(callback)   # same signature: rclpy passes (msg, info) if it takes two
        def gated(*args: Any) -> Any:
            if self.active:
                return callback(*args)
            return None
        return gated

    # ------------------------------------------------------------ diagnostics
    @property
    def state_label(self) -> str:
        """Return the current lifecycle state: unconfigured, inactive, active or finalized."""
        return self._state_machine.current_state[1]

    def _status(self, dt: float) -> tuple[int, str, dict[str, Any]]:
        state = self.state_label
        if self._loop_report is not None:
            level, message, values = self._loop_report(dt)
            if state != "active":
                level, message = max(level, ifc.WARN), f"{state} ({message})"
        else:
            values = dict.fromkeys(self._loop_keys, "")
            level = ifc.ERROR if self.refused else ifc.WARN
            message = f"{state}: configure refused: {self.refused}" if self.refused else state
        return level, message, {**values, ifc.LIFECYCLE_STATE: state,
                                ifc.LIFECYCLE_TRANSITIONS: self.transitions,
                                ifc.LIFECYCLE_REFUSED: self.refused}
