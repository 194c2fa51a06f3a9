"""Whiteness of the innovations: autocorrelation, ±1.96/√N bounds and the Ljung–Box test.

When the model structure is right, the innovations of the optimal predictor are white
(Ljung 1999 §16.6).  Per channel: the normalised autocorrelation r_k for k = 1 … L, the 95 %
bounds ±1.96/√N of a white sequence, and the Ljung–Box statistic
Q = N(N + 2) Σ r_k²/(N − k), χ²(L) under whiteness (Ljung & Box 1978).  A channel passes when
the p-value is at least :data:`ALPHA`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.stats import chi2

#: Lags tested.
LAGS = 25
#: Significance level of the Ljung–Box test per channel.
ALPHA = 0.01


def autocorrelation(e: np.ndarray, lags: int = LAGS) -> np.ndarray:
    """Return the normalised autocorrelation r_0 … r_lags of one residual sequence.

    Parameters
    ----------
    e : numpy.ndarray
        Residuals, shape ``(N,)``.
    lags : int, optional
        Largest lag L.

    Returns
    -------
    numpy.ndarray
        r_k for k = 0 … L (r_0 = 1).
    """
    e = np.asarray(e, float) - np.mean(e)
    c0 = float(e @ e)
    return np.array([1.0] + [float(e[k:] @ e[:-k]) / c0 for k in range(1, lags + 1)])


def test(residuals: np.ndarray, channels: Sequence[str], lags: int = LAGS) -> dict[str, Any]:
    """Return the whiteness test of every channel and whether all pass.

    Parameters
    ----------
    residuals : numpy.ndarray
        Innovations, shape ``(N, m)``.
    channels : Sequence[str]
        Channel names of the columns.
    lags : int, optional
        Largest lag L.

    Returns
    -------
    dict
        ``white`` (bool), ``alpha``, ``lags``, ``bound`` (1.96/√N) and per channel
        ``ljung_box_q``, ``p_value``, ``outside_bounds`` (lags beyond the bound) and
        ``white``.
    """
    N = residuals.shape[0]
    out: dict[str, Any] = {"alpha": ALPHA, "lags": lags, "bound": 1.96 / np.sqrt(N),
                           "channels": {}}
    for j, name in enumerate(channels):
        r = autocorrelation(residuals[:, j], lags)[1:]
        k = np.arange(1, lags + 1)
        q = float(N * (N + 2) * np.sum(r ** 2 / (N - k)))
        p = float(chi2.sf(q, lags))
        out["channels"][name] = {"ljung_box_q": q, "p_value": p, "white": p >= ALPHA,
                                 "outside_bounds": int(np.sum(np.abs(r) > out["bound"]))}
    out["white"] = all(c["white"] for c in out["channels"].values())
    return out
