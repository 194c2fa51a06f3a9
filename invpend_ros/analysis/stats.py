"""Percentiles of sampled signals (latencies, step times), ignoring missing samples.

One definition for the tools and the benchmarks: NumPy's default (linear interpolation
between closest ranks, Hyndman & Fan type 7) over the finite values; ``None`` where there are
none.  Each caller shapes the list into its own output (``{"p50", "p99", "max"}``, …).  No
rclpy.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np


def percentiles(values: Iterable[float | None] | np.ndarray,
                qs: Sequence[float] = (50.0, 99.0)) -> list[float | None]:
    """
    Return the ``qs`` percentiles of the finite values.

    Parameters
    ----------
    values : iterable of float or None
        Samples; NaN, ±inf and ``None`` count as missing.
    qs : sequence of float
        Percentiles in [0, 100]; 100 gives the maximum.

    Returns
    -------
    list of float or None
        One value per ``q`` (type-7 interpolation, ``numpy.percentile``'s default), each
        ``None`` when no sample is finite.
    """
    a = np.asarray([np.nan if v is None else v for v in values]
                   if not isinstance(values, np.ndarray) else values, dtype=float).ravel()
    a = a[np.isfinite(a)]
    if a.size == 0:
        return [None for _ in qs]
    return [float(v) for v in np.percentile(a, list(qs))]
