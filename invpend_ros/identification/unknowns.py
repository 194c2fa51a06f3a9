"""The physical parameters to identify: names, slots, scales, bounds, and θ → models.

A *slot* is one number: a scalar parameter (``cart_mass``) or one entry of a list-valued one
(``link_masses[0]``).  The optimiser works on scaled deviations p = (θ − θ_belief)/s, s the
slot's typical size, so that every column of the Jacobian has a comparable norm.

**The scale of the equations.**  Multiplying every mass and inertia, the friction
coefficients and ``actuator_gain`` by one factor λ multiplies D, C, G, F and H·g_a of eq 2.6
by λ and leaves q̈ unchanged: from the commanded force and the motion alone they are known up
to λ (:data:`SCALE`).  A known push on the cart (not scaled by g_a) fixes λ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.physics.model import CartPendulum

#: Every parameter the identification knows, in the order of preference of the default set
#: (the first ones are kept when the data cannot separate them from later ones).
NAMES = ("link_masses", "cart_friction", "actuator_gain", "joint_friction", "actuation_delay",
         "link_com", "cart_mass", "link_inertias", "link_lengths")
#: List-valued parameters (one slot per link).
LISTS = ("link_masses", "link_lengths", "link_com", "link_inertias", "joint_friction")
#: Parameters that the scale λ multiplies (module docstring).
SCALE = ("cart_mass", "link_masses", "link_inertias", "cart_friction", "joint_friction",
         "actuator_gain")


@dataclass(frozen=True)
class Slot:
    """One identified number.

    Parameters
    ----------
    name : str
        Parameter name (:data:`NAMES`).
    index : int or None
        Entry of a list-valued parameter, None for a scalar.
    belief : float
        Value in the belief (the starting point).
    scale : float
        Typical size s of the slot (p = (θ − belief)/s).
    lower : float
        Lower bound of θ.
    """

    name: str
    index: int | None
    belief: float
    scale: float
    lower: float

    @property
    def label(self) -> str:
        """Return ``name`` or ``name[i]``."""
        return self.name if self.index is None else f"{self.name}[{self.index}]"


def belief_values(model: CartPendulum, actuator_gain: float, delay: float) -> dict[str, Any]:
    """Return the belief's value of every parameter in :data:`NAMES` (lists as tuples).

    Parameters
    ----------
    model : CartPendulum
        The believed model.
    actuator_gain : float
        Believed actuator gain.
    delay : float
        Believed actuation delay, s.

    Returns
    -------
    dict[str, Any]
        Values by name.
    """
    v = {n: getattr(model, n) for n in ("cart_mass", "link_masses", "link_lengths", "link_com",
                                        "link_inertias", "cart_friction", "joint_friction")}
    return {**v, "actuator_gain": float(actuator_gain), "actuation_delay": float(delay)}


def slots_for(names: Sequence[str], values: Mapping[str, Any], period: float) -> list[Slot]:
    """Return the slots of ``names`` with their scales and lower bounds.

    Parameters
    ----------
    names : Sequence[str]
        Parameter names from :data:`NAMES`.
    values : Mapping[str, Any]
        Belief values (:func:`belief_values`).
    period : float
        Control period T, s (the scale of the delay).

    Returns
    -------
    list of Slot
        One per scalar, one per link for a list.
    """
    m = np.asarray(values["link_masses"], float)
    L = np.asarray(values["link_lengths"], float)
    typical = {"cart_mass": float(values["cart_mass"]), "cart_friction": 1.0,
               "actuator_gain": 1.0, "actuation_delay": period}
    per_link = {"link_masses": m, "link_lengths": L, "link_com": L / 2,
                "link_inertias": m * L ** 2 / 12, "joint_friction": 0.01 * m * L ** 2}
    out = []
    for name in NAMES:
        if name not in names:
            continue
        if name in LISTS:
            for i, b in enumerate(values[name]):
                out.append(_slot(name, i, float(b), float(per_link[name][i])))
        else:
            out.append(_slot(name, None, float(values[name]), typical[name]))
    return out


def _slot(name: str, index: int | None, belief: float, typical: float) -> Slot:
    scale = abs(belief) if belief != 0.0 else abs(typical) or 1.0
    positive = name in ("cart_mass", "link_masses", "link_lengths", "link_com", "actuator_gain")
    return Slot(name, index, belief, scale, 1e-3 * scale if positive else 0.0)


def apply(values: Mapping[str, Any], slots: Sequence[Slot], theta: np.ndarray) -> dict[str, Any]:
    """Return ``values`` with the slots set to ``theta``.

    Parameters
    ----------
    values : Mapping[str, Any]
        Belief values by name.
    slots : Sequence[Slot]
        The identified slots.
    theta : numpy.ndarray
        One value per slot.

    Returns
    -------
    dict[str, Any]
        New values (lists as tuples).
    """
    out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}
    for s, t in zip(slots, theta):
        if s.index is None:
            out[s.name] = float(t)
        else:
            out[s.name][s.index] = float(t)
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in out.items()}


def model_of(model: CartPendulum, values: Mapping[str, Any]) -> CartPendulum:
    """Return ``model`` with the physical values of ``values``.

    Parameters
    ----------
    model : CartPendulum
        The believed model (gravity, number of links).
    values : Mapping[str, Any]
        Values by name (:func:`apply`).

    Returns
    -------
    CartPendulum
        The model with those masses, lengths, inertias and frictions.
    """
    keys = ("cart_mass", "link_masses", "link_lengths", "link_com", "link_inertias",
            "cart_friction", "joint_friction")
    return model.with_parameters(**{k: values[k] for k in keys})


def scale_direction(slots: Sequence[Slot]) -> np.ndarray:
    """Return the unit direction of p along which the scale λ moves (zero if none).

    Parameters
    ----------
    slots : Sequence[Slot]
        The identified slots.

    Returns
    -------
    numpy.ndarray
        θ_belief/s on the :data:`SCALE` slots, 0 elsewhere, normalised.
    """
    v = np.array([s.belief / s.scale if s.name in SCALE else 0.0 for s in slots])
    norm = np.linalg.norm(v)
    return v / norm if norm > 0 else v
