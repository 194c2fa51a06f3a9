"""The controller's robustness report: margins of the designed loop at every (re)design.

At start, after a live redesign, and when the estimator's Vd or Vn change, the controller
node hands its design to :class:`MarginsWorker`, which runs
:func:`invpend_ros.analysis.margins.analyse` on
:func:`invpend_ros.analysis.sampled_loop.sampled_loop` of the believed model (delay known: the loop
as designed) in a background thread.  The analysis takes 30-70 ms (single to triple), several
control periods, so it never runs in the control step: the new gain is swapped in first and the
margins follow when ready.  While it runs the GIL switch interval is lowered to
:data:`SWITCH_INTERVAL_S`, so the control step's callback is not held for Python's 5 ms.

The filter's Vd and Vn belong to the estimator; the controller reads them from it
(``nodes/peer_params.py``).  Until it has, the margins use the schema defaults and
:attr:`Margins.noise` says so, so a margin is never silently computed on stale noise.

Warnings (:func:`warnings`): the delay margin below the measured sensor-to-actuation latency
p99 (realtime), or Ms > :data:`MS_LIMIT` (|S| = 6 is a return difference of 1/6: 17 % gain or
about 10° of phase from instability).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Mapping

from invpend_ros.analysis.margins import analyse, Robustness
from invpend_ros.analysis.sampled_loop import sampled_loop
from invpend_ros.assembly.designed_loop import build_estimator
from invpend_ros.design.lqr import Design

#: Ms above this warns.
MS_LIMIT = 6.0

#: GIL switch interval while an analysis runs: the control step waits at most this long for
#: the interpreter (Python's default 5 ms made the step's p99 3.8 ms during an analysis).
SWITCH_INTERVAL_S = 2e-4

#: :attr:`Margins.noise` when the estimator's Vd/Vn were read, and before.
FROM_ESTIMATOR = "estimator"
FROM_DEFAULTS = "schema defaults (estimator not heard yet)"


@dataclass(frozen=True)
class Margins:
    """The robustness of one design, where its noise came from, and how long it took.

    Parameters
    ----------
    robustness : Robustness
        Delay, gain and phase margins and the sensitivity peak Ms of the sampled loop.
    design_delay : float
        Input delay (s) the design compensates.
    noise : str
        Where Vd/Vn came from (:data:`FROM_ESTIMATOR` or :data:`FROM_DEFAULTS`).
    seconds : float
        Wall time of the analysis (s).
    """

    robustness: Robustness
    design_delay: float
    noise: str
    seconds: float


def design_margins(values: Mapping[str, Any], design: Design,
                   noise: Mapping[str, Any] | None) -> Margins:
    """Analyse the loop the controller's ``values`` describe with the estimator's ``noise``.

    Parameters
    ----------
    values : Mapping[str, Any]
        The controller's parameter values (model rows, ``measured``).
    design : Design
        The gains in use (``design.delay`` the delay designed for).
    noise : Mapping[str, Any] or None
        The estimator's ``Vd`` and ``Vn`` (``None``: not heard, the schema defaults).

    Returns
    -------
    Margins
        The robustness of the loop (LQR/LQI gains of seed 002 with the Kalman filter of
        seed 002 §5), the design delay, the noise source and the analysis time.
    """
    t0 = time.perf_counter()
    est = build_estimator({**values, **(noise or {})})
    r = analyse(sampled_loop(est.model, est.settings, design))
    return Margins(r, design.delay, FROM_DEFAULTS if noise is None else FROM_ESTIMATOR,
                   time.perf_counter() - t0)


def _ms(v: float | None) -> str:
    return "inf" if v is None else f"{1e3 * v:.3g} ms"


def summary_line(m: Margins) -> str:
    """One log line: delay margin, gain margins, phase margin, Ms.

    Parameters
    ----------
    m : Margins
        Result of :func:`design_margins`.

    Returns
    -------
    str
        The line, without a newline.
    """
    r = m.robustness
    lo, hi = ("inf" if g is None else f"{g:.3g}" for g in r.gain_margin)
    return (f"margins (design delay {1e3 * m.design_delay:.3g} ms, Vd/Vn from {m.noise}): "
            f"delay {_ms(r.delay_margin_s)}, gain {lo}..{hi}, phase {r.phase_margin_deg:.3g} "
            f"deg, Ms {r.sensitivity_peak:.3g} (any controller >= "
            f"{r.fundamental_sensitivity_bound:.3g}); analysed in {1e3 * m.seconds:.0f} ms")


def diagnostics_values(m: Margins | None, error: str | None = None) -> dict[str, Any]:
    """Return the margins' keys of ``controller: loop`` (NaN before any analysis; inf: none).

    ``margins_noise`` says where Vd/Vn came from, or why there are no margins (``error``).

    Parameters
    ----------
    m : Margins or None
        Result of :func:`design_margins`; None before any analysis or after a failed one.
    error : str or None, optional
        Why there are no margins, reported as ``margins_noise`` when ``m`` is None.

    Returns
    -------
    dict[str, Any]
        ``delay_margin_s``, ``gain_margin_lower``, ``gain_margin_upper``,
        ``sensitivity_peak`` and ``margins_noise``.
    """
    if m is None:
        nan = math.nan
        return {"delay_margin_s": nan, "gain_margin_lower": nan, "gain_margin_upper": nan,
                "sensitivity_peak": nan, "margins_noise": error or "not analysed yet"}
    r = m.robustness
    lo, hi = (math.inf if g is None else float(g) for g in r.gain_margin)
    return {"delay_margin_s": math.inf if r.delay_margin_s is None else r.delay_margin_s,
            "gain_margin_lower": lo, "gain_margin_upper": hi,
            "sensitivity_peak": r.sensitivity_peak, "margins_noise": m.noise}


def delay_warning(delay_margin: float | None, latency_p99: float,
                  unknown_delay: float = 0.0) -> str | None:
    """Return the warning when the delay the design does not know exceeds its delay margin.

    The delay the loop has but the design does not compensate is the measured
    sensor-to-actuation latency (realtime ``on_arrival``: a force acts when it arrives) plus
    any ``actuation_delay`` only the plant has.  Beyond the delay margin the loop is unstable
    (docs/robustness.md), so the line says what to do.

    Parameters
    ----------
    delay_margin : float or None
        Delay margin of the designed loop, s (None: infinite).
    latency_p99 : float
        Measured sensor-to-actuation latency p99, s (NaN: not measured, or not a delay here).
    unknown_delay : float, optional
        Further input delay the design does not know, s (a plant-only ``actuation_delay``).

    Returns
    -------
    str or None
        One line, or None when the margin covers the delay.
    """
    latency = latency_p99 if math.isfinite(latency_p99) else 0.0
    total = latency + unknown_delay
    if delay_margin is None or not total > delay_margin:
        return None
    parts = ([f"measured sensor-to-actuation latency p99 {_ms(latency)}"] if latency else []) + \
        ([f"actuation delay the design does not know {_ms(unknown_delay)}"]
         if unknown_delay else [])
    return (f"delay margin {_ms(delay_margin)} < {' + '.join(parts)}: this loop cannot balance "
            f"here; use lockstep, or measure an angle (docs/limits.md)")


def warnings(m: Margins | None, latency_p99: float) -> list[str]:
    """Reasons to warn: delay margin below the latency p99 (s; NaN: not measured), Ms > 6.

    Parameters
    ----------
    m : Margins or None
        Result of :func:`design_margins`; None: nothing to warn about.
    latency_p99 : float
        Measured sensor-to-actuation latency p99 (s); NaN when not measured.

    Returns
    -------
    list[str]
        One message per reason (:func:`delay_warning`; Ms), empty when none applies.
    """
    if m is None:
        return []
    r = m.robustness
    delay = delay_warning(r.delay_margin_s, latency_p99)
    out = [] if delay is None else [delay]
    if r.sensitivity_peak > MS_LIMIT:
        out.append(f"Ms {r.sensitivity_peak:.3g} > {MS_LIMIT:g} (fragile: a small model or "
                   f"gain error destabilises)")
    return out


class MarginsWorker:
    """Runs :func:`design_margins` in one background thread; :attr:`latest` is the newest.

    A result of an older request than the newest one submitted is dropped, so a slow analysis
    of a replaced design can never overwrite the margins of the design in use.
    """

    def __init__(self) -> None:
        """Start with no result and an idle worker thread."""
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="margins")
        self._lock = threading.Lock()
        self._submitted = 0
        self.latest: Margins | None = None
        self.error: str | None = None

    def submit(self, values: Mapping[str, Any], design: Design,
               noise: Mapping[str, Any] | None) -> Future:
        """Queue the analysis of ``design``; returns at once (the future of its run).

        The mappings are copied now, so the caller may change them afterwards.

        Parameters
        ----------
        values : Mapping[str, Any]
            The controller's parameter values, as for :func:`design_margins`.
        design : Design
            The gains in use.
        noise : Mapping[str, Any] or None
            The estimator's ``Vd`` and ``Vn``; ``None``: the schema defaults.

        Returns
        -------
        concurrent.futures.Future
            Done (with result None) when the run has stored its :class:`Margins` in
            :attr:`latest`, or its error text in :attr:`error` (unless a newer request
            came in meanwhile).
        """
        with self._lock:
            self._submitted += 1
            ticket = self._submitted
        return self._pool.submit(self._run, ticket, dict(values), design,
                                 None if noise is None else dict(noise))

    def _run(self, ticket: int, values: dict, design: Design, noise: dict | None) -> None:
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, SWITCH_INTERVAL_S))
        try:
            result, error = design_margins(values, design, noise), None
        except Exception as exc:  # a refused Vd/Vn, a singular loop: reported, not raised
            result, error = None, f"{type(exc).__name__}: {exc}"
        finally:
            sys.setswitchinterval(switch)
        with self._lock:
            if ticket == self._submitted:
                self.latest, self.error = result, error

    def close(self) -> None:
        """Stop the thread (a running analysis finishes first)."""
        self._pool.shutdown(wait=True, cancel_futures=True)
