"""Region of attraction: PIC/DPIC regions and largest angles, growing with the force limit.

The batched loops themselves: test_batch.py; the ``roa`` tool: test/tools/test_roa_cli.py.
"""

import numpy as np

from invpend_ros.physics.model import default_double, default_single
from invpend_ros.analysis.attraction import largest_angles, sweep_plane
from invpend_ros.analysis.batch import Criteria
from support.closed_loops import loop_for


def test_stronger_force_limit_gives_larger_region():
    model = default_single()
    crit = Criteria(horizon=5.0)
    grids = [sweep_plane(loop_for(model, f), crit, grid=21) for f in (20.0, 50.0, 0.0)]
    fractions = [g.fraction for g in grids]
    assert 0.0 < fractions[0] < fractions[1] < fractions[2]
    assert not np.any(grids[0].stabilised & ~grids[1].stabilised)   # nested
    angles = [largest_angles(loop_for(model, f), crit, 1.5, points=51)["theta1"]
              for f in (20.0, 50.0, 0.0)]
    assert 0.0 < angles[0] < angles[1] < angles[2]


def test_dpic_region_is_non_empty_and_smaller_than_pic():
    crit = Criteria(horizon=5.0)
    dpic = sweep_plane(loop_for(default_double()), crit, grid=15, spans=(0.6, 0.6))
    assert 0.0 < dpic.fraction < 1.0
    assert dpic.stabilised[7, 7]               # the origin
    d_angles = largest_angles(loop_for(default_double()), crit, 0.6, points=41)
    p_angle = largest_angles(loop_for(default_single()), crit, 1.5, points=51)["theta1"]
    assert 0.0 < d_angles["antisymmetric"] <= d_angles["symmetric"] < p_angle
