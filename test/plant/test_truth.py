"""Truth vs belief: the physical parameters where the plant differs from its peers' files."""

import math

from invpend_ros.plant.truth import (belief_from_files, describe, differing, params_files,
                                     truth_report)


def test_differing_compares_with_schema_defaults_and_forms():
    """Unset forms (None, NaN, []) agree, ints equal floats, plant-only compare with 1.0."""
    truth = {"model": "single", "link_masses": [1], "cart_mass": math.nan, "joint_friction": [],
             "actuator_gain": 1.1, "actuation_delay": 0.02, "seed": 7}
    belief = {"model": "single", "link_masses": [1.0], "cart_mass": None, "seed": 3}
    assert differing(truth, belief) == {"actuation_delay": [0.02, 0.0],
                                        "actuator_gain": [1.1, 1.0]}
    assert describe({}) == "none"
    assert describe(differing({"link_masses": [0.9]}, {})) == \
        "link_masses [0.9] (belief unset)"


def test_the_plant_section_overrides_the_shared_one_for_the_plant_alone(tmp_path):
    """A file with link_masses in /** and the plant's section: the plant's truth differs."""
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    link_masses: [1.0]\n"
                 "/**/plant:\n  ros__parameters:\n    link_masses: [0.9]\n")
    argv = ["plant", "--ros-args", "-r", "__ns:=/a", "--params-file", str(f)]
    assert params_files(argv) == [str(f)]
    assert belief_from_files([str(f)], "/a")["link_masses"] == [1.0]
    assert truth_report({"link_masses": [0.9]}, argv, "/a") == \
        "link_masses [0.9] (belief [1.0])"
    assert truth_report({}, ["--params-file", str(tmp_path / "missing.yaml")], "/").startswith(
        "unknown (params file")
