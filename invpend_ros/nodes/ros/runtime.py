"""A node process's main: init rclpy, build the node(s), spin until a signal, tear down."""

from __future__ import annotations

import os
import sys
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from invpend_ros.params.checks import ConfigError
from invpend_ros.nodes.ros.shutdown import install as install_signal_watcher

RCLError = _rclpy.RCLError


def _first_line(exc: BaseException) -> str:
    lines = [line for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM; return the exit code.

    A :class:`ConfigError` while building prints ``[<node>] <param>: <reason>`` on stderr and
    returns 2; so does an rcl error while starting (``[<node>] cannot start: <first line>``,
    e.g. a bad ``--ros-args`` or DDS security requested but unavailable).  SIGINT and SIGTERM
    are taken by the :class:`~invpend_ros.nodes.ros.shutdown.SignalWatcher` (not by rclpy's
    signal thread, which races with the teardown: see that module): either makes the spin
    return, then this thread shuts the context down and destroys the executor and the node,
    and the node exits with 0.  Meant as a process's main (it keeps the watcher's signal handlers).
    """
    return run_nodes([node_factory], args)


def _name(factory: Callable[[], Node]) -> str:
    return getattr(factory, "NODE_NAME", getattr(factory, "__name__", "node"))


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
              name: str | None = None) -> int:
    """:func:`run` for several nodes in one process, one context, one executor (composition).

    The nodes are built in order, each from its own section of the parameter files (they
    have their own names); a ConfigError of one prints ``[<that node>] <param>: <reason>``
    and returns 2 (the ones already built are torn down).  ``name`` is what an rcl error at
    start-up is printed under (default: the first node's).
    """
    if os.environ.get("INVPEND_TIMER_SLACK", "1") != "default":
        from invpend_ros.nodes.ros.executor import tighten_timer_slack
        tighten_timer_slack()   # before rclpy.init: the DDS threads inherit it
    name = name or _name(factories[0])
    watcher = install_signal_watcher()  # normally done already by the console script
    watcher.arm()
    context = rclpy.get_default_context()
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # malformed --ros-args, security enabled without a keystore…
        print(f"[{name}] cannot start: {_first_line(exc)}", file=sys.stderr, flush=True)
        return 2
    nodes: list[Node] = []
    executor: Any = None
    code = 0
    try:
        for factory in factories:
            if watcher.received is not None:
                break
            name = _name(factory)
            try:
                nodes.append(factory())
            except RCLError as exc:  # e.g. ROS_SECURITY_ENABLE with a DDS without security
                raise ConfigError(f"cannot start: {_first_line(exc)}") from None
        if watcher.received is None:
            from invpend_ros.nodes.ros.executor import make_executor
            executor = make_executor(*nodes)   # rclpy's semantics, less overhead (benchmarks.md)
            watcher.attach(executor.request_stop)
            executor.spin()
    except ConfigError as exc:
        print(f"[{name}] {exc}", file=sys.stderr, flush=True)
        code = 2
    except ExternalShutdownException:
        pass
    finally:
        # This thread alone tears down, context first: destroying a node on a live context
        # makes rmw update the graph, which can spin for tens of seconds after a peer was
        # SIGKILLed; after rcl_shutdown the node is finalised locally, at once.
        rclpy.try_shutdown(context=context)
        if executor is not None:  # its guard conditions go before the nodes
            _quiet_shutdown(executor)
        for node in reversed(nodes):
            node.destroy_node()
    return code


def _quiet_shutdown(executor: Any) -> None:
    """Shut an executor down at exit; a handle the context already released is fine."""
    try:
        executor.shutdown()
    except Exception:  # noqa: B902 - InvalidHandle/RCLError once the context is gone
        pass
