"""Campaign variations: NAME=SPEC parsing, nominal values, reproducible draws."""

import numpy as np
import pytest

from invpend_ros.analysis.variation import (NAMES, VaryError, draw_cases, nominal_value,
                                            parse_vary, plant_seed)

PLANT = {"model": "single", "cart_mass": 5.0, "link_masses": [1.0], "link_lengths": [2.0],
         "link_com": [2.0], "link_inertias": [0.0], "Vd": [1e-8, 1e-8, 1e-8, 1e-8],
         "Vn": [1e-6], "measured": ["cart_position"]}


@pytest.mark.parametrize("item, message", [
    ("masses=20%", "unknown NAME 'masses'"),
    ("link_masses", "expected NAME=SPEC"),
    ("link_masses=20", "bad SPEC '20'"),
    ("link_masses=1..x", "bad SPEC"),
    ("link_masses=150%", "(0 %, 100 %)"),
    ("link_masses=2..1", "a <= b"),
])
def test_bad_vary_is_one_line_naming_it(item, message):
    """Unknown NAME or bad SPEC: VaryError whose one-line message names the item."""
    with pytest.raises(VaryError) as exc:
        parse_vary(item)
    assert message in str(exc.value) and item in str(exc.value)
    assert "\n" not in str(exc.value)


def test_names_cover_physics_actuation_and_noise():
    """Every physical parameter, the actuator and the noise scales can vary."""
    assert {"cart_mass", "link_masses", "gravity", "actuator_gain", "actuation_delay",
            "Vd", "Vn"} <= set(NAMES)


def test_nominal_values_come_from_the_plant_or_its_defaults():
    """Given values as given; unset ones as the plant derives them (1 / 0 for the actuator)."""
    assert nominal_value("link_masses", PLANT) == [1.0]
    assert nominal_value("cart_friction", PLANT) == [1.0]  # the single model's default
    assert nominal_value("Vd", PLANT) == [1e-8] * 4
    assert nominal_value("actuator_gain", PLANT) == [1.0]
    assert nominal_value("actuation_delay", PLANT) == [0.0]


def test_relative_and_absolute_draws_stay_in_range_and_repeat():
    """20 % draws lie within ±20 % of nominal, a..b within [a, b]; same seed, same cases."""
    varies = [parse_vary("link_masses=20%"), parse_vary("actuation_delay=0..0.02"),
              parse_vary("Vd=50%")]
    cases = draw_cases(varies, PLANT, 200, seed=7)
    m = np.array([c["link_masses"][0] for c in cases])
    d = np.array([c["actuation_delay"] for c in cases])
    vd = np.array([c["Vd"] for c in cases])
    assert m.min() >= 0.8 and m.max() <= 1.2 and m.max() - m.min() > 0.3
    assert d.min() >= 0.0 and d.max() <= 0.02 and isinstance(cases[0]["actuation_delay"], float)
    assert vd.shape == (200, 4) and vd.min() >= 0.5e-8 and vd.max() <= 1.5e-8
    assert draw_cases(varies, PLANT, 200, seed=7) == cases
    assert draw_cases(varies, PLANT, 200, seed=8) != cases
    assert [c["seed"] for c in cases[:3]] == [plant_seed(7, i) for i in range(3)]
    assert len({c["seed"] for c in cases}) == 200
