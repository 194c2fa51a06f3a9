"""What a Monte-Carlo campaign varies in the truth (the plant) and how the values are drawn.

``NAME=SPEC``: NAME a plant physical parameter, ``actuator_gain``, ``actuation_delay`` or a noise
scale (``Vd``, ``Vn``); SPEC ``20%`` draws each element uniformly within ±20 % of its nominal
value, ``a..b`` each element uniformly in [a, b].  Only the truth varies: the estimator and
controller keep believing the nominal model.  Every sample also gets its own plant ``seed``.
Draws come from ``numpy.random.default_rng(seed)`` sample by sample, NAME by NAME, element by
element, so a case list depends only on the seed, never on how the samples are distributed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.params.schema import default
from invpend_ros.params.settings import model_from_params

PHYSICAL = ("cart_mass", "link_masses", "link_lengths", "link_com", "link_inertias",
            "cart_friction", "joint_friction", "gravity")
ACTUATION = ("actuator_gain", "actuation_delay")
NOISE = ("Vd", "Vn")
NAMES = PHYSICAL + ACTUATION + NOISE
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RELATIVE = re.compile(rf"^({_NUMBER})%$")
_ABSOLUTE = re.compile(rf"^({_NUMBER})\.\.({_NUMBER})$")


class VaryError(ValueError):
    """A ``--vary`` item is invalid; the message is one line naming it."""


@dataclass(frozen=True)
class Vary:
    """
    One varied parameter of the plant.

    Parameters
    ----------
    name : str
        The plant parameter (one of :data:`NAMES`).
    kind : str
        ``"relative"``: uniform in nominal·(1 ± a); ``"absolute"``: uniform in [a, b].
    a : float
        The relative spread (a fraction in (0, 1)), or the lower bound.
    b : float
        The upper bound (``absolute`` only).
    """

    name: str
    kind: str
    a: float
    b: float = 0.0

    def draw(self, rng: np.random.Generator, nominal: Sequence[float]) -> list[float]:
        """One value per element of ``nominal``.

        Relative: nominal·(1 + e), e ~ U(−a, a) per element; absolute: U(a, b), the nominal
        giving only the count.

        Parameters
        ----------
        rng : numpy.random.Generator
            Random stream the values are drawn from (one uniform draw per element).
        nominal : sequence of float
            The parameter's nominal values, in its unit (e.g. kg for ``link_masses``).

        Returns
        -------
        list of float
            The drawn values, same length and unit as ``nominal``.
        """
        nom = np.asarray(nominal, dtype=float)
        if self.kind == "relative":
            return [float(v) for v in nom * (1.0 + rng.uniform(-self.a, self.a, nom.size))]
        return [float(v) for v in rng.uniform(self.a, self.b, nom.size)]


def parse_vary(item: str) -> Vary:
    """
    Parse a ``--vary`` item (see the module docstring).

    Parameters
    ----------
    item : str
        ``NAME=P%`` (±P % around the nominal) or ``NAME=a..b`` (a uniform range).

    Returns
    -------
    Vary
        The parsed item.

    Raises
    ------
    VaryError
        With a one-line reason naming the item.
    """
    name, eq, spec = (s.strip() for s in item.partition("="))
    if not eq or not name:
        raise VaryError(f"--vary {item!r}: expected NAME=SPEC, e.g. link_masses=20%")
    if name not in NAMES:
        raise VaryError(f"--vary {item!r}: unknown NAME {name!r} (one of {', '.join(NAMES)})")
    rel, ab = _RELATIVE.match(spec), _ABSOLUTE.match(spec)
    if rel:
        frac = float(rel.group(1)) / 100.0
        if not 0.0 < frac < 1.0:
            raise VaryError(f"--vary {item!r}: a relative spread must lie in (0 %, 100 %)")
        return Vary(name, "relative", frac)
    if ab:
        a, b = float(ab.group(1)), float(ab.group(2))
        if not a <= b:
            raise VaryError(f"--vary {item!r}: expected a..b with a <= b")
        return Vary(name, "absolute", a, b)
    raise VaryError(f"--vary {item!r}: bad SPEC {spec!r} (use P% for ±P % around the nominal "
                    "or a..b for a uniform range)")


def nominal_value(name: str, plant: Mapping[str, Any]) -> list[float]:
    """
    Return the plant's nominal value of a varied parameter as a flat list.

    Parameters
    ----------
    name : str
        The parameter (one of :data:`NAMES`).
    plant : mapping
        The plant's parameters (``/**`` and its section).

    Returns
    -------
    list of float
        The value, one entry per element (the model's or the schema's default if unset).
    """
    if name in PHYSICAL:
        return [float(v) for v in np.atleast_1d(getattr(model_from_params(plant), name))]
    if name in NOISE:
        n = model_from_params(plant).n_x
        zeros = [0.0] * (n if name == "Vd" else len(plant.get("measured") or default("measured")))
        given = plant.get(name)
        return [float(v) for v in (given if given is not None and len(given) else zeros)]
    return [float(plant.get(name, default(name)))]


def as_parameter(name: str, values: list[float]) -> Any:
    """
    Return the value as the plant parameter takes it.

    Parameters
    ----------
    name : str
        The parameter.
    values : list of float
        Its drawn elements.

    Returns
    -------
    float or list of float
        A float for the scalar parameters, else the list.
    """
    scalar = name in ("cart_mass", "cart_friction", "gravity") + ACTUATION
    return values[0] if scalar else values


def plant_seed(seed: int, i: int) -> int:
    """
    Plant noise seed of one sample, independent of the other samples'.

    Parameters
    ----------
    seed : int
        The campaign's seed.
    i : int
        The sample's index.

    Returns
    -------
    int
        A non-negative seed that fits a ROS integer parameter (``numpy.random.SeedSequence``).
    """
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0])


def draw_cases(varies: Sequence[Vary], plant: Mapping[str, Any], samples: int,
               seed: int) -> list[dict[str, Any]]:
    """
    Plant overrides of every sample of a campaign.

    Parameters
    ----------
    varies : sequence of Vary
        The varied parameters, drawn in this order from one generator.
    plant : mapping
        The plant's nominal parameters.
    samples : int
        The number of samples.
    seed : int
        The campaign's seed.

    Returns
    -------
    list of dict
        Per sample, the drawn value of every varied parameter and the plant's ``seed``
        (:func:`plant_seed`).
    """
    nominal = {v.name: nominal_value(v.name, plant) for v in varies}
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(samples):
        case = {v.name: as_parameter(v.name, v.draw(rng, nominal[v.name])) for v in varies}
        case["seed"] = plant_seed(seed, i)
        cases.append(case)
    return cases
