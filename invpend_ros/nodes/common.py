"""Plumbing shared by the nodes: ``run`` (main), parameter tables, live changes, diagnostics.

Parameters
----------
Each node declares its parameters from one table of :class:`Param` rows, statically typed.
Unset means "use the core default" and is spelt so that every parameter still has a value
(rclpy's GetParameters answers *nothing* for a whole request that names an uninitialised
parameter, which would break ``ros2 param get/dump``):

* array rows (default :data:`DOUBLE_ARRAY`) hold an empty double array.  rclpy 7 cannot take
  that as a default: ``declare_parameter(name, [])`` infers ``BYTE_ARRAY`` from ``[]`` (and
  then refuses double overrides), and ``declare_parameter(name, Parameter.Type.DOUBLE_ARRAY)``
  leaves the parameter uninitialised.  So the type is declared with
  ``Parameter.Type.DOUBLE_ARRAY`` and, when no YAML/command-line override gave a value, the
  empty double array is set the way rclpy sets a declared default (its declare path, which
  skips the read-only check), see :func:`_set_empty_array`;
* scalar rows that default per model (``cart_mass``…) hold NaN.

Both read back as ``None``, which the core builders take as "not given".  NaN in any other
scalar row is kept, so validation refuses it (``setpoint: must be finite, got nan``).

Live changes
------------
:class:`LiveConfig` registers an ``on_set_parameters`` callback that builds a *candidate*
configuration from the current values plus the new ones through the core builders.  An
invalid candidate is refused with the :class:`~invpend_ros.config.ConfigError` message as the
reason (the node keeps its old values); a valid one is committed by a ``post_set_parameters``
callback (only once rclpy has stored the values) and the node swaps it in whole at its next
control-step boundary (:meth:`LiveConfig.take`).  Read-only rows are declared
``read_only=True``, so rclpy refuses them with its own reason before the callback runs.

"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Generic, Iterable, Mapping, Sequence, TypeVar

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from invpend_ros.config import ConfigError
from invpend_ros.model import STANDARD_GRAVITY
from invpend_ros.nodes.qos import DEFAULT_QOS
from invpend_ros.nodes.shutdown import install as install_signal_watcher

RCLError = _rclpy.RCLError

T = TypeVar("T")
#: Default of an array row: an empty double array ("core default").
DOUBLE_ARRAY = Parameter.Type.DOUBLE_ARRAY
#: Default of a scalar row whose default depends on the model.
DOUBLE = math.nan


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table."""

    name: str
    default: Any
    description: str
    read_only: bool = False


SHARED_PARAMS: tuple[Param, ...] = (
    Param("model", "single", "pendulum: single, double or triple", True),
    Param("cart_mass", DOUBLE, "cart mass m0 in kg (NaN: model default)", True),
    Param("link_masses", DOUBLE_ARRAY, "link masses in kg, bottom first", True),
    Param("link_lengths", DOUBLE_ARRAY, "link lengths pivot to pivot in m", True),
    Param("link_com", DOUBLE_ARRAY, "pivot to centre of mass in m (unset: L/2)", True),
    Param("link_inertias", DOUBLE_ARRAY, "inertia about the CoM in kg m^2 (unset: mL^2/12)",
          True),
    Param("cart_friction", DOUBLE, "viscous cart friction in N s/m (NaN: model default)",
          True),
    Param("joint_friction", DOUBLE_ARRAY, "viscous joint friction in N m s/rad", True),
    Param("gravity", STANDARD_GRAVITY, "gravity in m/s^2", True),
    Param("measured", ["cart_position"], "measured channels, e.g. cart_position, pole1_angle",
          True),
    Param("control_rate", 100.0, "control (sampling) rate in Hz", True),
    Param("time_mode", "realtime", "realtime or lockstep", True),
)


def declare_table(node: Node, table: Iterable[Param]) -> None:
    """Declare every row with a ParameterDescriptor; a wrongly typed override is a ConfigError."""
    for p in table:
        descriptor = ParameterDescriptor(description=p.description, read_only=p.read_only)
        try:
            param = node.declare_parameter(p.name, p.default, descriptor)
        except InvalidParameterTypeException:
            expected = (p.default if p.default is DOUBLE_ARRAY
                        else Parameter.Type.from_parameter_value(p.default))
            hint = " (write floats as 1.0, not 1)" if "DOUBLE" in expected.name else ""
            raise ConfigError(f"{p.name}: expected {_type_name(expected)}, got another "
                              f"type{hint}") from None
        except InvalidParameterValueException as exc:
            raise ConfigError(f"{p.name}: {exc}") from None
        if param.type_ == Parameter.Type.NOT_SET:
            _set_empty_array(node, p.name, descriptor)


def _set_empty_array(node: Node, name: str, descriptor: ParameterDescriptor) -> None:
    """Give a declared, still uninitialised DOUBLE_ARRAY parameter the value ``[]``.

    Uses the call rclpy itself makes to store a declared default (``Node.declare_parameter``
    → ``_declare_parameter_common``), so read-only parameters get their value too.  Should
    that private method go away, the parameter stays uninitialised: it still reads as unset.
    """
    declare_common = getattr(node, "_declare_parameter_common", None)
    if declare_common is not None:
        declare_common([Parameter(name, DOUBLE_ARRAY, [])], {name: descriptor})


def _type_name(t: Parameter.Type) -> str:
    return t.name.lower().replace("_", " ")


def plain(value: Any, nan_is_unset: bool = True) -> Any:
    """Return a parameter value as a plain Python value (arrays → list; unset → None).

    NaN reads as ``None`` ("core default") only where ``nan_is_unset`` (the rows whose default
    is NaN); anywhere else it stays NaN, so that validation refuses it as not finite.
    """
    if nan_is_unset and isinstance(value, float) and math.isnan(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return list(value)


def _nan_default(p: Param) -> bool:
    return isinstance(p.default, float) and math.isnan(p.default)


def read_table(node: Node, table: Iterable[Param]) -> dict[str, Any]:
    """Read the current values as a plain dict for the core builders (unset → None)."""
    return {p.name: plain(node.get_parameter_or(p.name).value, _nan_default(p)) for p in table}


def choice(name: str, value: Any, options: Sequence[str]) -> str:
    """Check that value is one of options (ConfigError otherwise)."""
    if value not in options:
        raise ConfigError(f"{name}: must be one of {', '.join(options)}; got {value!r}")
    return str(value)


class LiveConfig(Generic[T]):
    """Validated configuration built from parameters, with candidate-then-swap live changes.

    Validation and commit are split the way rclpy phases a parameter change: the
    ``on_set_parameters`` callback only builds and checks the candidate (its refusal reason
    is the ConfigError message, prefixed with the changed names when it names another
    parameter); the ``post_set_parameters`` callback, which rclpy calls only once every check
    and every other callback accepted and the values are stored, commits it.  So the values
    the loop runs on never differ from what ``get_parameters`` answers.
    """

    def __init__(self, node: Node, table: Sequence[Param],
                 build: Callable[[Mapping[str, Any]], T]) -> None:
        """Declare ``table``, build the initial configuration (ConfigError propagates)."""
        declare_table(node, table)
        self._nan_unset = {p.name: _nan_default(p) for p in table}
        self._build = build
        self.values = read_table(node, table)
        self.active: T = build(self.values)
        self._pending: T | None = None
        self._proposal: tuple[dict[str, Any], T] | None = None
        self.changes = 0
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_committed)

    def _candidate(self, parameters: list[Parameter]) -> tuple[dict[str, Any], list[str]]:
        candidate = dict(self.values)
        for p in parameters:
            if p.name in self._nan_unset:
                candidate[p.name] = plain(p.value, self._nan_unset[p.name])
        changed = [n for n in candidate if candidate[n] != self.values[n]]
        return candidate, changed

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate only: build the candidate, refuse it with the reason, commit nothing."""
        candidate, changed = self._candidate(parameters)
        self._proposal = None
        if not changed:
            return SetParametersResult(successful=True)
        try:
            built = self._build(candidate)
        except ConfigError as exc:
            reason = str(exc)
            if not any(reason.startswith((f"{n}:", f"{n}[")) for n in changed):
                reason = f"{', '.join(changed)}: {reason}"
            return SetParametersResult(successful=False, reason=reason)
        self._proposal = (candidate, built)
        return SetParametersResult(successful=True)

    def _on_committed(self, parameters: list[Parameter]) -> None:
        """Commit: rclpy stored the values; the candidate is pending for the next step."""
        candidate, changed = self._candidate(parameters)
        proposal, self._proposal = self._proposal, None
        if not changed:
            return
        built = proposal[1] if proposal is not None and proposal[0] == candidate \
            else self._build(candidate)
        self.values = candidate
        self._pending = built

    def take(self) -> T | None:
        """At a step boundary: the accepted candidate to swap in (and make active), or None."""
        built, self._pending = self._pending, None
        if built is not None:
            self.active = built
            self.changes += 1
        return built


class RecentStats:
    """Ring buffer of recent samples for cheap percentiles in diagnostics."""

    def __init__(self, size: int = 1000) -> None:
        """Empty buffer of ``size`` samples."""
        self._buf = np.zeros(size)
        self._n = 0

    def add(self, value: float) -> None:
        """Record one sample."""
        self._buf[self._n % self._buf.size] = value
        self._n += 1

    def percentiles(self, *q: float) -> list[float]:
        """Percentiles of the samples held (NaN when empty)."""
        if self._n == 0:
            return [float("nan")] * len(q)
        return [float(v) for v in np.percentile(self._buf[:min(self._n, self._buf.size)], q)]


class RunHistogram:
    """Run-wide distribution of a latency in 1 µs bins (0 to ``max_s``), plus the exact max.

    ``add`` is one index increment, so it can run every step; percentiles are computed only
    when asked (diagnostics, 1 Hz).  Values beyond ``max_s`` count in the last bin.
    """

    def __init__(self, max_s: float = 0.1) -> None:
        """Empty histogram up to ``max_s`` seconds."""
        self._bins = np.zeros(int(round(max_s * 1e6)) + 1, dtype=np.int64)
        self._last = self._bins.size - 1
        self.count = 0
        self.max = float("nan")

    def add(self, seconds: float) -> None:
        """Record one sample (s)."""
        us = int(seconds * 1e6)
        self._bins[us if 0 <= us < self._last else (0 if us < 0 else self._last)] += 1
        self.count += 1
        if not seconds <= self.max:   # also true while max is NaN
            self.max = seconds

    def percentiles(self, *q: float) -> list[float]:
        """Percentiles in s (upper edge of the 1 µs bin; NaN when empty)."""
        if self.count == 0:
            return [float("nan")] * len(q)
        cum = np.cumsum(self._bins)
        idx = np.searchsorted(cum, [max(1, math.ceil(v / 100.0 * self.count)) for v in q])
        return [float(i + 1) * 1e-6 for i in idx]


def steady_clock() -> Clock:
    """Return a wall (steady) clock for timeouts and diagnostics, whatever use_sim_time says."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class Diagnostics:
    """Publishes one ``<node>: loop`` DiagnosticStatus on ``/diagnostics`` at 1 Hz wall time."""

    def __init__(self, node: Node,
                 report: Callable[[float], tuple[int, str, Mapping[str, Any]]]) -> None:
        """``report(dt)`` returns (level, message, key/values) for the last ``dt`` wall seconds."""
        self._node = node
        self._report = report
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        self._last = time.perf_counter()
        self._timer = node.create_timer(1.0, self._tick, clock=steady_clock())

    def _tick(self) -> None:
        now = time.perf_counter()
        level, message, values = self._report(now - self._last)
        self._last = now
        node = self._node
        status = DiagnosticStatus(level=bytes([level]), name=f"{node.get_name()}: loop",
                                  message=message, hardware_id=node.get_fully_qualified_name())
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.ndarray):
        return " ".join(f"{x:.6g}" for x in v.ravel())
    return str(v)


OK, WARN, ERROR = 0, 1, 2


class ThrottledLogger:
    """A node logger whose ``throttle_duration_sec`` check costs a dict lookup, not ~170 µs.

    rclpy's logger inspects the caller's frame (``inspect.getframeinfo`` and a ``realpath``) on
    *every* call, even one that its throttle then suppresses (docs/benchmarks.md): a refusal
    warning repeated at the loop rate cost more than a DDS hop.  This proxy keeps the last
    time per call site (code object and line) and only passes calls through when the throttle
    lets them; everything else is the wrapped logger's.
    """

    def __init__(self, logger: Any) -> None:
        """Wrap ``logger`` (an ``RcutilsLogger``)."""
        self._logger = logger
        self._last: dict[tuple, float] = {}

    def __getattr__(self, name: str) -> Any:
        """Anything but the level methods: the wrapped logger's."""
        return getattr(self._logger, name)

    def _allowed(self, kwargs: dict) -> bool:
        period = kwargs.pop("throttle_duration_sec", None)
        if not period:
            return True
        frame = sys._getframe(2)
        key = (frame.f_code, frame.f_lineno)
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < period:
            return False
        self._last[key] = now
        return True

    def debug(self, message: str, **kwargs: Any) -> bool:
        """Log at DEBUG (throttled here when asked)."""
        return self._allowed(kwargs) and self._logger.debug(message, **kwargs)

    def info(self, message: str, **kwargs: Any) -> bool:
        """Log at INFO (throttled here when asked)."""
        return self._allowed(kwargs) and self._logger.info(message, **kwargs)

    def warning(self, message: str, **kwargs: Any) -> bool:
        """Log at WARN (throttled here when asked)."""
        return self._allowed(kwargs) and self._logger.warning(message, **kwargs)

    warn = warning

    def error(self, message: str, **kwargs: Any) -> bool:
        """Log at ERROR (throttled here when asked)."""
        return self._allowed(kwargs) and self._logger.error(message, **kwargs)

    def fatal(self, message: str, **kwargs: Any) -> bool:
        """Log at FATAL (throttled here when asked)."""
        return self._allowed(kwargs) and self._logger.fatal(message, **kwargs)


#: A stamp more than this far ahead of the receiving node's own clock is refused
#: (``future_stamp``): accepted, it would make every later message look out of order.
FUTURE_TOLERANCE_NS = 100_000_000


def from_future(node: Node, ns: int) -> bool:
    """Tell whether stamp ``ns`` lies beyond the node's clock plus the tolerance.

    Nodes call it only where a stamp jumps ahead of the stream (first message, or a gap), so
    that the hot path pays nothing.  In lockstep the clock is /clock, which the plant
    publishes with each sample, so a real stamp is never more than a period or two ahead.
    """
    return ns - node.get_clock().now().nanoseconds > FUTURE_TOLERANCE_NS


def _first_line(exc: BaseException) -> str:
    lines = [line for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM; return the exit code.

    A :class:`ConfigError` while building prints ``[<node>] <param>: <reason>`` on stderr and
    returns 2; so does an rcl error while starting (``[<node>] cannot start: <first line>``,
    e.g. a bad ``--ros-args`` or DDS security requested but unavailable).  SIGINT and SIGTERM
    are taken by the :class:`~invpend_ros.nodes.shutdown.SignalWatcher` (not by rclpy's
    signal thread, which races with the teardown: see that module): either makes the spin
    return, then this thread shuts the context down and destroys the executor and the node,
    and the node exits with 0.  Meant as a process's main (it keeps the watcher's signal handlers).
    """
    if os.environ.get("INVPEND_TIMER_SLACK", "1") != "default":
        from invpend_ros.nodes.executor import tighten_timer_slack
        tighten_timer_slack()   # before rclpy.init: the DDS threads inherit it
    name = getattr(node_factory, "NODE_NAME", getattr(node_factory, "__name__", "node"))
    watcher = install_signal_watcher()  # normally done already by the console script
    watcher.arm()
    context = rclpy.get_default_context()
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # malformed --ros-args, security enabled without a keystore…
        print(f"[{name}] cannot start: {_first_line(exc)}", file=sys.stderr, flush=True)
        return 2
    node = None
    executor: Any = None
    code = 0
    try:
        if watcher.received is None:
            try:
                node = node_factory()
            except RCLError as exc:  # e.g. ROS_SECURITY_ENABLE with a DDS without security
                raise ConfigError(f"cannot start: {_first_line(exc)}") from None
        if watcher.received is None:
            node._logger = ThrottledLogger(node.get_logger())   # what get_logger() returns
            from invpend_ros.nodes.executor import make_executor
            executor = make_executor(node)   # rclpy's semantics, less overhead (benchmarks.md)
            watcher.attach(executor.request_stop)
            executor.spin()
    except ConfigError as exc:
        print(f"[{name}] {exc}", file=sys.stderr, flush=True)
        code = 2
    except ExternalShutdownException:
        pass
    finally:
        # This thread alone tears down, context first: destroying the node on a live context
        # had rmw update the graph, and once (after a peer was SIGKILLed) it spun there for
        # more than 20 s; after rcl_shutdown the node is finalised locally, at once.
        rclpy.try_shutdown(context=context)
        if executor is not None:  # its guard conditions go before the node
            _quiet_shutdown(executor)
        if node is not None:
            node.destroy_node()
    return code


def _quiet_shutdown(executor: Any) -> None:
    """Shut an executor down at exit; a handle the context already released is fine."""
    try:
        executor.shutdown()
    except Exception:  # noqa: B902 - InvalidHandle/RCLError once the context is gone
        pass
