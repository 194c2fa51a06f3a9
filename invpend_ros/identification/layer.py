"""The identified belief as a params-file layer (``--params-file`` after the belief's file).

Only the commanded-force-to-motion map matters to the design, and the peers of the plant
have no ``actuator_gain`` (a plant-only parameter): the layer writes the equivalent model
with g_a = 1, every mass, inertia and friction coefficient divided by the identified g_a
(the scale of the equations, :mod:`~invpend_ros.identification.unknowns`).  An estimate
below a parameter's lower limit (friction, inertia or delay slightly negative within its
noise) is written as the limit.  Everything goes to ``/**``, so the layer changes the
belief only when a plant's section holds the truth (docs/identification.md).
"""

from __future__ import annotations

from typing import Any, Mapping

from invpend_ros.identification.unknowns import SCALE
from invpend_ros.params.schema import default

_WRITTEN = ("cart_mass", "link_masses", "link_lengths", "link_com", "link_inertias",
            "cart_friction", "joint_friction", "actuation_delay")


def belief_values(estimates: Mapping[str, Any]) -> dict[str, Any]:
    """Return the parameters of the layer: the estimates with g_a moved into the masses.

    Parameters
    ----------
    estimates : Mapping[str, Any]
        ``estimates`` of the result (every parameter, estimated or fixed).

    Returns
    -------
    dict
        Parameter name → value (lists for list-valued ones), non-negative.
    """
    g = float(estimates.get("actuator_gain", default("actuator_gain")))
    out: dict[str, Any] = {}
    for name in _WRITTEN:
        if name not in estimates:
            continue
        v = estimates[name]
        k = 1.0 / g if name in SCALE else 1.0
        out[name] = ([max(0.0, float(x) * k) for x in v] if isinstance(v, list)
                     else max(0.0, float(v) * k))
    return out


def layer_text(estimates: Mapping[str, Any], source: str) -> str:
    """Return the YAML text of the layer.

    Parameters
    ----------
    estimates : Mapping[str, Any]
        ``estimates`` of the result.
    source : str
        The recording, named in the header comment.

    Returns
    -------
    str
        A ROS 2 params file with one ``/**`` section.
    """
    values = belief_values(estimates)
    gain = float(estimates.get("actuator_gain", default("actuator_gain")))
    lines = [f"# Identified by `identify` from {source}.",
             f"# actuator_gain {gain:.6g} is folded into the masses, inertias and friction "
             "(g_a = 1 here).",
             "/**:", "  ros__parameters:"]
    for name, v in values.items():
        text = "[" + ", ".join(repr(float(x)) for x in v) + "]" if isinstance(v, list) \
            else repr(float(v))
        lines.append(f"    {name}: {text}")
    return "\n".join(lines) + "\n"
