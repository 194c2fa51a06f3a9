"""Parameters of a node: declared from the schema, read as plain values, changed live.

Declaring
---------
Each node declares the rows of :mod:`invpend_ros.params.schema` that name it, statically typed,
with the description (and unit) as the ParameterDescriptor.  Unset means "use the core default" and
is spelt so that every parameter still has a value (rclpy's GetParameters answers
*nothing* for a whole request that names an uninitialised parameter, which would break
``ros2 param get/dump``):

* unset ``float[]`` rows hold an empty double array.  rclpy 7 cannot take that as a default:
  ``declare_parameter(name, [])`` infers ``BYTE_ARRAY`` from ``[]`` (and then refuses double
  overrides), and ``declare_parameter(name, Parameter.Type.DOUBLE_ARRAY)`` leaves the
  parameter uninitialised.  So the type is declared with ``Parameter.Type.DOUBLE_ARRAY`` and,
  when no YAML/command-line override gave a value, the empty double array is set the way
  rclpy sets a declared default (its declare path, which skips the read-only check), see
  :func:`_set_empty_array`;
* unset ``float`` rows (``cart_mass``…) hold NaN.

Both read back as ``None``, which the core builders take as "not given".  NaN in any other
float row is kept, so validation refuses it (``setpoint: must be finite, got nan``).

Live changes
------------
:class:`LiveConfig` registers an ``on_set_parameters`` callback that builds a *candidate*
configuration from the current values plus the new ones through the core builders.  An
invalid candidate is refused with the :class:`~invpend_ros.params.checks.ConfigError` message
as the reason (the node keeps its old values); a valid one is committed by a
``post_set_parameters`` callback (only once rclpy has stored the values) and the node swaps
it in whole at its next control-step boundary (:meth:`LiveConfig.take`).  Rows that are not
live are declared ``read_only=True``, so rclpy refuses them with its own reason before the
callback runs.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Generic, Iterable, Mapping, Sequence, TypeVar

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from invpend_ros.params.checks import ConfigError
from invpend_ros.params.schema import Param, unknown_parameters

T = TypeVar("T")
_TYPE_NAMES = {"bool": "bool", "int": "integer", "float": "double", "str": "string",
               "float[]": "double array", "str[]": "string array"}


def _unset_is_nan(p: Param) -> bool:
    return p.default is None and p.type == "float"


def ros_default(p: Param) -> Any:
    """Return the value (or, for an unset array, the type) that ``p`` is declared with."""
    if p.default is None:
        return math.nan if p.type == "float" else Parameter.Type.DOUBLE_ARRAY
    return list(p.default) if isinstance(p.default, tuple) else p.default


def descriptor(p: Param) -> ParameterDescriptor:
    """Return the descriptor of ``p``: description with the unit, read-only unless live."""
    unit = f" [{p.unit}]" if p.unit else ""
    return ParameterDescriptor(description=p.description + unit, read_only=not p.live)


def declare_table(node: Node, table: Iterable[Param]) -> None:
    """Declare every row not declared yet; a wrongly typed or invalid override is a ConfigError.

    (A managed node declares ``autostart`` before it configures, and keeps its parameters
    declared over a cleanup, so a second configure reads the current values.)
    """
    for p in table:
        if node.has_parameter(p.name):
            continue
        desc = descriptor(p)
        try:
            param = node.declare_parameter(p.name, ros_default(p), desc)
        except InvalidParameterTypeException:
            hint = " (write floats as 1.0, not 1)" if p.type.startswith("float") else ""
            raise ConfigError(f"{p.name}: expected {_TYPE_NAMES[p.type]}, got another "
                              f"type{hint}") from None
        except InvalidParameterValueException as exc:
            raise ConfigError(f"{p.name}: {exc}") from None
        if param.type_ == Parameter.Type.NOT_SET:
            _set_empty_array(node, p.name, desc)


def check_unknown(node: Node, node_key: str) -> None:
    """Warn once per parameter name the node was given but does not declare (schema's reason).

    ``strict_parameters: true`` makes the first such name a ConfigError (the node refuses to
    start, exit 2).  The names given are rclpy's overrides of the node (params files, ``-p``):
    rclpy keeps them in ``Node._parameter_overrides`` and has no public getter, so a future
    rclpy without that attribute makes this check see no names (never a false warning).
    """
    given = getattr(node, "_parameter_overrides", {})
    lines = unknown_parameters(given, node_key)
    if not lines:
        return
    strict = node.has_parameter("strict_parameters") and \
        bool(node.get_parameter("strict_parameters").value)
    if strict:
        raise ConfigError(f"{lines[0]} (strict_parameters: true)")
    for line in lines:
        node.get_logger().warning(f"unknown parameter {line}")


def _set_empty_array(node: Node, name: str, desc: ParameterDescriptor) -> None:
    """Give a declared, still uninitialised DOUBLE_ARRAY parameter the value ``[]``.

    Uses the call rclpy itself makes to store a declared default (``Node.declare_parameter``
    → ``_declare_parameter_common``), so read-only parameters get their value too.  Should
    that private method go away, the parameter stays uninitialised: it still reads as unset.
    """
    declare_common = getattr(node, "_declare_parameter_common", None)
    if declare_common is not None:
        declare_common([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])], {name: desc})


def plain(value: Any, nan_is_unset: bool = True) -> Any:
    """Return a parameter value as a plain Python value (arrays → list; unset → None).

    NaN reads as ``None`` ("core default") only where ``nan_is_unset`` (the rows whose default
    is unset); anywhere else it stays NaN, so that validation refuses it as not finite.
    """
    if nan_is_unset and isinstance(value, float) and math.isnan(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return list(value)


def read_table(node: Node, table: Iterable[Param]) -> dict[str, Any]:
    """Read the current values as a plain dict for the core builders (unset → None)."""
    return {p.name: plain(node.get_parameter_or(p.name).value, _unset_is_nan(p))
            for p in table}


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
        self._nan_unset = {p.name: _unset_is_nan(p) for p in table}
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
