"""The model a node is configured with: the N-link cart-pendulum and its measured channels.

:func:`model_from_params` builds the :class:`~invpend_ros.model.CartPendulum` of seed 000
(eqs 2.1–2.7, docs/physics.md) from ``model`` and the physical parameters;
:func:`measurement_matrix` the output matrix C of y = Cx (seed 002 eq 16) from the
``measured`` channel names.  Every node builds its model here; a refused value raises
:class:`~invpend_ros.config_checks.ConfigError` naming the parameter.
"""

from __future__ import annotations

import re
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.config_checks import ConfigError, is_set, non_negative, positive
from invpend_ros.model import CartPendulum, default_model
from invpend_ros.params import default

MODELS = {"single": 1, "double": 2, "triple": 3}
_CHANNEL = re.compile(r"^(cart|pole([1-9]\d*))_(position|angle|velocity)$")


def _vector(name: str, values: Any, n: int, check: Any) -> tuple[float, ...]:
    seq = list(np.atleast_1d(np.asarray(values, dtype=object)))
    if len(seq) != n:
        raise ConfigError(f"{name}: expected {n} values (one per link), got {len(seq)}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(seq))


# ------------------------------------------------------------------ model
def model_from_params(params: Mapping[str, Any]) -> CartPendulum:
    """Build the plant model from ``model`` and the physical parameters (defaults per model).

    Link parameters that are not given fall back to the model's defaults; ``link_com`` and
    ``link_inertias`` not given fall back to uniform rods (l = L/2, I = mL²/12, seed 000 §2.1)
    of the given masses and lengths.

    Parameters
    ----------
    params : Mapping[str, Any]
        Parameter values: ``model`` (single, double, triple), ``cart_mass``, ``link_masses``,
        ``link_lengths``, ``link_com``, ``link_inertias``, ``cart_friction``,
        ``joint_friction``, ``gravity``; unset (None or []) takes the default.

    Returns
    -------
    CartPendulum
        The N-link model of seed 000 eqs 2.1–2.7 (docs/physics.md, "Equations of motion").
    """
    n = MODELS.get(params.get("model", default("model")))
    if n is None:
        raise ConfigError(f"model: must be one of {', '.join(MODELS)}; "
                          f"got {params.get('model')!r}")
    base = default_model(n)
    get = {k: (params[k] if is_set(params, k) else None) for k in (
        "cart_mass", "link_masses", "link_lengths", "link_com", "link_inertias",
        "cart_friction", "joint_friction", "gravity")}
    m0 = positive("cart_mass", base.cart_mass if get["cart_mass"] is None else get["cart_mass"])
    m = _vector("link_masses", get["link_masses"] or base.link_masses, n, positive)
    L = _vector("link_lengths", get["link_lengths"] or base.link_lengths, n, positive)
    lc = (_vector("link_com", get["link_com"], n, positive) if get["link_com"] is not None
          else tuple(x / 2 for x in L))
    inertia = (_vector("link_inertias", get["link_inertias"], n, non_negative)
               if get["link_inertias"] is not None
               else tuple(mi * Li ** 2 / 12 for mi, Li in zip(m, L)))
    for i in range(n - 1):
        if lc[i] > L[i]:
            raise ConfigError(f"link_com[{i}]: centre of mass {lc[i]:g} m lies beyond the next "
                              f"joint (link_lengths[{i}] = {L[i]:g} m)")
    b0 = non_negative("cart_friction",
                      base.cart_friction if get["cart_friction"] is None else get["cart_friction"])
    c = (_vector("joint_friction", get["joint_friction"], n, non_negative)
         if get["joint_friction"] is not None else (0.0,) * n)
    g = non_negative("gravity", base.gravity if get["gravity"] is None else get["gravity"])
    return CartPendulum(m0, m, L, lc, inertia, b0, c, g)


# ---------------------------------------------------------------- channels
def channel_index(name: str, n_links: int) -> int:
    """State index of a measured channel such as ``cart_position`` or ``pole2_velocity``.

    Parameters
    ----------
    name : str
        Channel name: ``cart_position``, ``poleK_angle``, ``cart_velocity`` or
        ``poleK_velocity`` with 1 ≤ K ≤ ``n_links``.
    n_links : int
        Number of links N of the model.

    Returns
    -------
    int
        Index into the state [x, θ1..θN, ẋ, θ̇1..θ̇N].
    """
    match = _CHANNEL.match(str(name))
    if not match:
        raise ConfigError(f"measured: unknown channel {name!r} (use cart_position, "
                          f"poleK_angle, cart_velocity, poleK_velocity)")
    body, k, kind = match.group(1), match.group(2), match.group(3)
    j = 0 if body == "cart" else int(k)
    valid_kinds = ("position", "velocity") if body == "cart" else ("angle", "velocity")
    if kind not in valid_kinds or j > n_links:
        raise ConfigError(f"measured: unknown channel {name!r} for a {n_links}-link model")
    n_q = n_links + 1
    return j + (n_q if kind == "velocity" else 0)


def measurement_matrix(channels: Sequence[str], n_links: int) -> np.ndarray:
    """C with one row per measured channel (seed 002 eq 16: ``[cart_position]``).

    Parameters
    ----------
    channels : Sequence[str]
        Measured channels (:func:`channel_index`), at least one, none twice.
    n_links : int
        Number of links N of the model.

    Returns
    -------
    numpy.ndarray
        Measurement matrix C of y = Cx (seed 002 eqs 16, 23), m × 2(N + 1), one 1 per row.
    """
    if len(channels) == 0:
        raise ConfigError("measured: at least one channel must be measured")
    idx = [channel_index(c, n_links) for c in channels]
    if len(set(idx)) != len(idx):
        raise ConfigError("measured: a channel is listed twice")
    C = np.zeros((len(idx), 2 * (n_links + 1)))
    C[np.arange(len(idx)), idx] = 1.0
    return C
