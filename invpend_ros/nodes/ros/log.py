"""Throttled logging that costs a dict lookup, for refusal warnings at the loop rate."""

from __future__ import annotations

import math
import sys
import time
from typing import Any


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


class ThrottledLogging:
    """Mixin for a ``Node`` subclass: ``get_logger()`` returns a :class:`ThrottledLogger`.

    Put it before ``Node`` in the bases.  rclpy's own uses of the node's logger are untouched.
    """

    _throttled: ThrottledLogger | None = None

    def get_logger(self) -> Any:
        """Return the node's logger, wrapped once in a :class:`ThrottledLogger`."""
        if self._throttled is None:
            self._throttled = ThrottledLogger(super().get_logger())  # type: ignore[misc]
        return self._throttled
