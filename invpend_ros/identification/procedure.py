"""The identification of one recording: choose what the data can identify, fit, test, report.

:func:`identify` takes the recording and the belief (the controller's and the estimator's
parameter values of the params files), checks which of the requested parameters the data
can identify (:mod:`~invpend_ros.identification.identifiability`, at the belief), fits them
(:mod:`~invpend_ros.identification.fit`) and tests the innovations for whiteness
(:mod:`~invpend_ros.identification.whiteness`).  Results by parameter name, list-valued
parameters as lists (a fixed entry has no standard error: None).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.identification import identifiability, unknowns, whiteness
from invpend_ros.identification.fit import Fit, fit, Problem, starting_point
from invpend_ros.identification.recording import Recording
from invpend_ros.params.schema import default
from invpend_ros.params.settings import channel_index, estimator_from_params, model_from_params

#: 97.5 % quantile of the standard normal distribution.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Identified:
    """Everything :func:`identify` found.

    Parameters
    ----------
    problem : Problem
        The fitted problem (data, belief, slots).
    fit : Fit
        The least-squares result.
    result : dict
        The JSON-ready result (estimates, std_errors, ci95, fixed, unidentifiable,
        whiteness, rank, condition…).
    """

    problem: Problem
    fit: Fit
    result: dict


def check_names(names: Sequence[str]) -> None:
    """Refuse an unknown parameter name (ValueError naming it and the known ones).

    Parameters
    ----------
    names : Sequence[str]
        Requested parameter names.
    """
    for n in names:
        if n not in unknowns.NAMES:
            raise ValueError(f"--estimate: unknown parameter {n!r} (known: "
                             f"{', '.join(unknowns.NAMES)})")


def belief_problem(rec: Recording, controller: Mapping[str, Any],
                   estimator: Mapping[str, Any], names: Sequence[str]) -> Problem:
    """Build the problem of ``names`` at the belief.

    Parameters
    ----------
    rec : Recording
        The data.
    controller, estimator : Mapping[str, Any]
        The two nodes' parameter values of the belief's params files.
    names : Sequence[str]
        Parameters to identify.

    Returns
    -------
    Problem
        The problem, its unknowns at the belief.
    """
    model = model_from_params(controller)
    est = estimator_from_params(model, {**estimator, "measured": list(rec.channels)})
    values = unknowns.belief_values(
        model, default("actuator_gain"),
        float(controller.get("actuation_delay") or default("actuation_delay")))
    slots = unknowns.slots_for(names, values, rec.period)
    idx = np.array([channel_index(c, model.n_links) for c in rec.channels])
    weights = 1.0 / np.sqrt(np.diag(est.Vn))
    return Problem(rec, model, values, slots, idx, weights, est.Vd, est.Vn,
                   starting_point(rec, idx, model.n_x))


def identify(rec: Recording, controller: Mapping[str, Any], estimator: Mapping[str, Any],
             names: Sequence[str] | None = None) -> Identified:
    """Identify ``names`` (None: every parameter the data can identify) from the recording.

    Parameters
    ----------
    rec : Recording
        The data.
    controller, estimator : Mapping[str, Any]
        The belief: the two nodes' parameter values.
    names : Sequence[str] or None, optional
        Parameters to estimate; None: :data:`~invpend_ros.identification.unknowns.NAMES`.

    Returns
    -------
    Identified
        Problem, fit and the JSON-ready result.
    """
    names = list(unknowns.NAMES if names is None else names)
    check_names(names)
    full = belief_problem(rec, controller, estimator, names)
    _, J0 = full.jacobian(np.zeros(full.n_unknowns))
    kept, dropped = identifiability.select(J0, full.slots, full.n_phys)
    unseen = identifiability.directions(J0, full.slots, kept, dropped, full.n_phys)
    problem = Problem(rec, full.model, full.values, [full.slots[i] for i in kept],
                      full.state_index, full.weights, full.Vd, full.Vn, full.x0)
    result = fit(problem)
    rank, cols, cond = identifiability.rank_and_condition(result.jacobian[:, :problem.n_phys])
    out = {"estimates": {}, "std_errors": {}, "ci95": {}, "fixed": {},
           "unidentifiable": unseen,
           "whiteness": whiteness.test(result.residuals, rec.channels),
           "rank": rank, "parameters": cols, "condition": cond,
           "requested": names, "samples": rec.n, "residual_variance": result.sigma2,
           "iterations": result.iterations, "predictor_runs": result.evaluations,
           "known_push": rec.has_push, "noise_level_log10": problem.log_q}
    _by_name(out, problem, result, full)
    if rec.true_state is not None:     # a simulation: how well the predictor tracked the state
        _, priors = problem.residuals(result.p[None, :], keep=True)
        err = priors[:, 0, :] - rec.true_state
        out["state_error_rms"] = [float(v) for v in np.sqrt(np.nanmean(err ** 2, axis=0))]
    return Identified(problem, result, out)


def _by_name(out: dict, problem: Problem, result: Fit, full: Problem) -> None:
    """Fill estimates, std_errors, ci95 and fixed by parameter name (lists for lists)."""
    est = unknowns.apply(full.values, problem.slots, result.theta)
    std: dict[str, Any] = {}
    for s, sd in zip(problem.slots, result.std):
        std[(s.name, s.index)] = float(sd)
    for name in dict.fromkeys(s.name for s in full.slots):
        value = est[name]
        if isinstance(value, tuple):
            sds = [std.get((name, i)) for i in range(len(value))]
            out["estimates"][name] = [float(v) for v in value]
            out["std_errors"][name] = sds
            out["ci95"][name] = [None if sd is None else [v - Z95 * sd, v + Z95 * sd]
                                 for v, sd in zip(value, sds)]
            if any(sd is None for sd in sds):
                out["fixed"][name] = [float(v) if sd is None else None
                                      for v, sd in zip(value, sds)]
        else:
            sd = std.get((name, None))
            out["estimates"][name] = float(value)
            out["std_errors"][name] = sd
            out["ci95"][name] = None if sd is None else [value - Z95 * sd, value + Z95 * sd]
            if sd is None:
                out["fixed"][name] = float(value)
