"""Truth and belief: where the plant simulates another system than its peers believe (no rclpy).

Every loop node reads ``/**`` and then its own section.  A physical parameter set in the
plant's section therefore changes the simulated system (the *truth*) and leaves the system the
estimator and controller design for (the *belief*) as it was.  :func:`differing` lists those
parameters; the plant reports them (``truth_differs``) from its own ``--params-file``
arguments resolved for its controller (:func:`params_files`, :mod:`invpend_ros.params.files`),
and the harness from the scenario's files.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from invpend_ros.params import files as paramfile
from invpend_ros.params.schema import default

#: Parameters of the physical system the truth and the belief both describe.
PHYSICAL = ("model", "cart_mass", "link_masses", "link_lengths", "link_com", "link_inertias",
            "cart_friction", "joint_friction", "gravity", "actuation_delay", "actuation")
#: Plant-only parameters the belief takes at their schema default.
PLANT_ONLY = ("actuator_gain",)


def _normal(value: Any) -> Any:
    """One form for equal values: unset (None, NaN, []) → None, numbers → float tuples."""
    if value is None or value == [] or value == ():
        return None
    if isinstance(value, (list, tuple)):
        return tuple(float(v) if isinstance(v, (int, float)) else v for v in value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    return None if math.isnan(value) else float(value)


def differing(truth: Mapping[str, Any], belief: Mapping[str, Any]) -> dict[str, list]:
    """Return ``{name: [truth value, belief value]}`` for the physical parameters that differ.

    ``truth``: the plant's parameters; ``belief``: the controller's (missing names take the
    schema default; plant-only names compare with their default).

    Parameters
    ----------
    truth : Mapping[str, Any]
        The plant's parameter values.
    belief : Mapping[str, Any]
        The controller's parameter values.

    Returns
    -------
    dict[str, list]
        Differing physical parameters, each ``[truth value, belief value]``.
    """
    out: dict[str, list] = {}
    for name in PHYSICAL + PLANT_ONLY:
        t = _normal(truth.get(name, default(name)))
        b = _normal(default(name) if name in PLANT_ONLY else belief.get(name, default(name)))
        if t != b:
            out[name] = [_plain(t), _plain(b)]
    return out


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def describe(diff: Mapping[str, Sequence]) -> str:
    """One line: ``link_masses [0.9] (belief [1.0]); actuator_gain 1.1 (belief 1.0)`` or none.

    Parameters
    ----------
    diff : Mapping[str, Sequence]
        Result of :func:`differing`.

    Returns
    -------
    str
        The line, ``none`` when ``diff`` is empty.
    """
    if not diff:
        return "none"
    return "; ".join(f"{n} {_text(t)} (belief {_text(b)})" for n, (t, b) in diff.items())


def _text(v: Any) -> str:
    return "unset" if v is None else str(v)


def params_files(argv: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` arguments of a command line, in order.

    Parameters
    ----------
    argv : Sequence[str]
        Command-line arguments.

    Returns
    -------
    list[str]
        Parameter file paths.
    """
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def belief_from_files(files: Sequence[str], namespace: str) -> dict[str, Any]:
    """Return what ``files`` give the controller of ``namespace`` (ParamFileError if bad).

    Parameters
    ----------
    files : Sequence[str]
        Parameter file paths, in command-line order.
    namespace : str
        Namespace of the controller node.

    Returns
    -------
    dict[str, Any]
        The controller's parameter values from the files.
    """
    return paramfile.node_params([paramfile.load(f) for f in files], "controller", namespace)


def truth_report(plant: Mapping[str, Any], argv: Sequence[str], namespace: str) -> str:
    """Return the plant's ``truth_differs``: :func:`describe` against its files' belief.

    Parameters
    ----------
    plant : Mapping[str, Any]
        The plant's parameter values.
    argv : Sequence[str]
        The plant's command line, whose ``--params-file`` arguments give the belief.
    namespace : str
        Namespace of the controller node.

    Returns
    -------
    str
        The :func:`describe` line, or ``unknown (...)`` when a file cannot be read.
    """
    try:
        belief = belief_from_files(params_files(argv), namespace)
    except paramfile.ParamFileError as exc:
        return f"unknown ({exc})"
    return describe(differing(plant, belief))
