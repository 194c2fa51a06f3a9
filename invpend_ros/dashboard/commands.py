"""
Validate what the dashboard page sends before any of it reaches a node (no rclpy here).

The page sends one JSON object per WebSocket message::

    {"op": "setpoint", "value": 0.5}
    {"op": "push", "direction": -1}                       # or +1
    {"op": "params", "values": {"controller.Q": "1, 10, 10, 100", "estimator.Vn": "1e-4"}}
    {"op": "reset"}
    {"op": "pause"}                                       # or "resume"

:func:`parse` turns it into a :class:`Command` or raises :class:`CommandError` with a one-line
reason naming the field.  Only finite numbers within bounds and the four live parameters below
get through; the nodes then apply their own validation (shape, symmetry, definiteness) and
refuse with a reason of their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import re
from typing import Any

#: Page parameter names → (node, parameter).
PARAMS = {"controller.Q": ("controller", "Q"), "controller.R": ("controller", "R"),
          "estimator.Vd": ("estimator", "Vd"), "estimator.Vn": ("estimator", "Vn")}
MAX_MESSAGE = 4096       # bytes of one WebSocket message
MAX_NUMBERS = 64         # a full 8 × 8 matrix (the triple's state)
MAX_SETPOINT = 100.0     # m; the controller checks its own, tighter, limits
MAX_PARAM_VALUE = 1e12
_SEPARATORS = re.compile(r"[\s,;\[\]]+")


class CommandError(ValueError):
    """A page message refused before it reached a node (the message says which field, why)."""

    def __init__(self, reason: str, op: str = "?") -> None:
        """``op``: the operation refused, when known."""
        super().__init__(reason)
        self.op = op


@dataclass(frozen=True)
class Command:
    """One validated request: ``op`` and its arguments."""

    op: str
    value: float = 0.0
    direction: int = 0
    params: dict[tuple[str, str], list[float]] = field(default_factory=dict)


def _finite(name: str, v: Any, bound: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CommandError(f"{name}: expected a number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise CommandError(f"{name}: must be finite, got {f}")
    if abs(f) > bound:
        raise CommandError(f"{name}: must be within ±{bound:g}, got {f:g}")
    return f


def numbers(name: str, text: Any) -> list[float]:
    """Parse ``"1, 10, 10, 100"`` (or ``[1, 10]``, or a JSON list) into finite floats."""
    if isinstance(text, str):
        if len(text) > 16 * MAX_NUMBERS:
            raise CommandError(f"{name}: too long ({len(text)} characters)")
        parts = [p for p in _SEPARATORS.split(text) if p]
        try:
            values: list[Any] = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise CommandError(f"{name}: not a number: {bad[:20]!r}") from None
    elif isinstance(text, list):
        values = text
    else:
        raise CommandError(f"{name}: expected numbers, got {type(text).__name__}")
    if not 1 <= len(values) <= MAX_NUMBERS:
        raise CommandError(f"{name}: expected 1 to {MAX_NUMBERS} numbers, got {len(values)}")
    return [_finite(name, v, MAX_PARAM_VALUE) for v in values]


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse(raw: str | bytes) -> Command:
    """Validate one page message; return the :class:`Command` or raise :class:`CommandError`."""
    if len(raw) > MAX_MESSAGE:
        raise CommandError(f"message: too long ({len(raw)} bytes, at most {MAX_MESSAGE})")
    try:
        msg = json.loads(raw)
    except ValueError:
        raise CommandError("message: not JSON") from None
    if not isinstance(msg, dict):
        raise CommandError("message: expected a JSON object")
    op = msg.get("op")
    try:
        return _command(op, msg)
    except CommandError as exc:
        raise CommandError(str(exc), op if op in OPS else "?") from None


OPS = ("setpoint", "push", "reset", "params", "pause", "resume")


def _command(op: Any, msg: dict[str, Any]) -> Command:
    if op == "setpoint":
        return Command("setpoint", value=_finite("setpoint", msg.get("value"), MAX_SETPOINT))
    if op == "push":
        direction = msg.get("direction")
        if direction not in (-1, 1) or isinstance(direction, bool):
            raise CommandError(f"direction: expected -1 or 1, got {direction!r}")
        return Command("push", direction=int(direction))
    if op in ("reset", "pause", "resume"):
        return Command(op)
    if op == "params":
        values = msg.get("values")
        if not isinstance(values, dict) or not values:
            raise CommandError("values: expected an object of parameters")
        unknown = sorted(set(values) - set(PARAMS))
        if unknown:
            raise CommandError(f"{str(unknown[0])[:40]}: not a live parameter of the dashboard "
                               f"(one of {', '.join(PARAMS)})")
        return Command("params", params={PARAMS[k]: numbers(k, v) for k, v in values.items()})
    raise CommandError(f"op: unknown operation {str(op)[:40]!r}")
