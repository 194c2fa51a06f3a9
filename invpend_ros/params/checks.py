"""Checks of single parameter values: each returns the value it accepts or raises ConfigError.

Every check raises :class:`ConfigError` with a one-line message ``"<parameter>: <reason>"``
(``name`` is the parameter as the user spelled it, e.g. ``Q`` or ``link_masses[1]``).  The
settings builders of :mod:`invpend_ros.params.settings` and the other core modules' validations are
made of these; a node refuses a configuration, or a live change, with the message.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np


class ConfigError(ValueError):
    """A parameter value is invalid; the message names the parameter and the reason."""


# ---------------------------------------------------------------- matrices
def as_matrix(name: str, values: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    """Read an n×n matrix given as a diagonal (n numbers) or row-major (n² numbers).

    Parameters
    ----------
    name : str
        Parameter name for the message, e.g. ``Q``.
    values : Sequence[float] or numpy.ndarray
        n finite numbers (the diagonal) or n² (the full matrix, row-major or n × n).
    n : int
        Size of the matrix.

    Returns
    -------
    numpy.ndarray
        The n × n matrix (a copy).
    """
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):     # ragged nesting or text
        raise ConfigError(f"{name}: expected a list of numbers") from None
    if a.ndim == 2:
        a = a.ravel()
    if a.ndim != 1:
        raise ConfigError(f"{name}: expected a list of numbers")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: contains NaN or inf")
    if a.size == n:
        return np.diag(a)
    if a.size == n * n:
        return a.reshape(n, n).copy()
    if n == 1:
        raise ConfigError(f"{name}: expected 1 number, got {a.size}")
    raise ConfigError(f"{name}: expected {n} numbers (diagonal) or {n * n} (full {n}x{n} "
                      f"row-major matrix), got {a.size}")


def check_symmetric(name: str, M: np.ndarray) -> None:
    """Symmetric to a relative tolerance of 1e-9.

    Parameters
    ----------
    name : str
        Parameter name for the message.
    M : numpy.ndarray
        Square matrix to check.
    """
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(M).max()))):
        raise ConfigError(f"{name}: must be symmetric")


def check_psd(name: str, M: np.ndarray) -> None:
    """Symmetric positive semidefinite (e.g. the weight Q, the intensity Vd: seed 002 eqs 19, 23).

    Parameters
    ----------
    name : str
        Parameter name for the message.
    M : numpy.ndarray
        Square matrix to check; its smallest eigenvalue may be 0 (to a relative 1e-10).
    """
    check_symmetric(name, M)
    lam = np.linalg.eigvalsh(M)
    if lam.min() < -1e-10 * max(1.0, float(np.abs(lam).max())):
        raise ConfigError(f"{name}: must be positive semidefinite "
                          f"(smallest eigenvalue {lam.min():.3g})")


def check_pd(name: str, M: np.ndarray) -> None:
    """Symmetric positive definite (e.g. the weight R, the covariance Vn: seed 002 eqs 19, 23).

    Parameters
    ----------
    name : str
        Parameter name for the message.
    M : numpy.ndarray
        Square matrix to check; its smallest eigenvalue must exceed 1e-12 of the largest.
    """
    check_symmetric(name, M)
    lam = np.linalg.eigvalsh(M)
    if lam.min() <= 1e-12 * max(1.0, float(np.abs(lam).max())):
        raise ConfigError(f"{name}: must be positive definite (smallest eigenvalue "
                          f"{lam.min():.3g})")


# ---------------------------------------------------------------- numbers
def finite(name: str, value: Any) -> float:
    """Return value as a finite number.

    Parameters
    ----------
    name : str
        Parameter name for the message.
    value : Any
        Anything ``float()`` accepts.

    Returns
    -------
    float
        The value.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name}: must be finite, got {v}")
    return v


def positive(name: str, value: Any) -> float:
    """Return value as a finite number > 0.

    Parameters
    ----------
    name : str
        Parameter name for the message.
    value : Any
        Anything ``float()`` accepts.

    Returns
    -------
    float
        The value.
    """
    v = finite(name, value)
    if v <= 0:
        raise ConfigError(f"{name}: must be positive, got {v:g}")
    return v


def gap_threshold(name: str, value: Any, period: float) -> float:
    """Return a stream-gap threshold in s: finite and at least two control periods.

    Parameters
    ----------
    name : str
        Parameter name for the message, e.g. ``reinit_gap``.
    value : Any
        Threshold in s.
    period : float
        Control period T in s.

    Returns
    -------
    float
        The threshold in s, ≥ 2T.
    """
    gap = positive(name, value)
    if gap < 2 * period:
        raise ConfigError(f"{name}: {gap:g} s is shorter than two control periods "
                          f"({2 * period:g} s)")
    return gap


def non_negative(name: str, value: Any) -> float:
    """Return value as a finite number >= 0.

    Parameters
    ----------
    name : str
        Parameter name for the message.
    value : Any
        Anything ``float()`` accepts.

    Returns
    -------
    float
        The value.
    """
    v = finite(name, value)
    if v < 0:
        raise ConfigError(f"{name}: must be non-negative, got {v:g}")
    return v


def choice(name: str, value: Any, options: Sequence[str]) -> str:
    """Check that value is one of options (ConfigError otherwise).

    Parameters
    ----------
    name : str
        Parameter name for the message.
    value : Any
        The value given.
    options : Sequence[str]
        The accepted values.

    Returns
    -------
    str
        The value.
    """
    if value not in options:
        raise ConfigError(f"{name}: must be one of {', '.join(options)}; got {value!r}")
    return str(value)


def is_set(params: Mapping[str, Any], key: str) -> bool:
    """Whether ``params`` gives ``key`` a value: unset is None or an empty list.

    Parameters
    ----------
    params : Mapping[str, Any]
        Plain parameter values, as a node reads them.
    key : str
        Parameter name.

    Returns
    -------
    bool
        True when the value is neither None nor empty (the builder then takes it, not the
        default).
    """
    v = params.get(key)
    return v is not None and not (isinstance(v, (list, tuple, np.ndarray)) and len(v) == 0)
