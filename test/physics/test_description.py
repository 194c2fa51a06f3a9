"""URDF generator: parsed by yourdfpy, its forward kinematics against the model's geometry."""

import math
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from invpend_ros.physics.model import default_model, point_masses
from invpend_ros.physics.description import model_from_urdf, urdf_xml


def _load(xml: str, tmp_path: Path) -> yourdfpy.URDF:
    path = tmp_path / 'robot.urdf'
    path.write_text(xml)
    return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)


def _tips(lengths, q):
    """Link ends in the model's plane, written out from model.py's docstring, as (x, 0, z)."""
    x, z, out = q[0], 0.0, []
    for L, th in zip(lengths, q[1:]):
        x, z = x + L * math.sin(th), z + L * math.cos(th)
        out.append((x, 0.0, z))
    return np.array(out)


def _coms(model, q):
    """Centres of mass x_i, y_i of model.py's docstring, as (x, 0, z)."""
    out = []
    for i, (l_i, th) in enumerate(zip(model.link_com, q[1:])):
        base = _tips(model.link_lengths, q)[i - 1] if i else np.array([q[0], 0.0, 0.0])
        out.append(base + [l_i * math.sin(th), 0.0, l_i * math.cos(th)])
    return np.array(out)


def _configurations(n):
    rng = np.random.default_rng(n)
    fixed = [np.zeros(n + 1), np.r_[0.3, np.full(n, math.pi / 2)],
             np.r_[-0.2, np.full(n, math.pi)]]
    return fixed + [np.r_[rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi, n)] for _ in range(5)]


@pytest.mark.parametrize('n', [1, 2, 3])
def test_forward_kinematics_matches_model(n, tmp_path):
    """Tips and centres of mass from yourdfpy's FK equal the model's formulas for several q."""
    model = default_model(n)
    robot = _load(urdf_xml(model), tmp_path)
    assert robot.actuated_joint_names == model.joint_names()
    for q in _configurations(n):
        robot.update_cfg(dict(zip(model.joint_names(), q)))
        tips = np.array([robot.get_transform(f'pole{k}_tip', 'world')[:3, 3]
                         for k in range(1, n + 1)])
        np.testing.assert_allclose(tips, _tips(model.link_lengths, q), atol=1e-12)
        coms = []
        for k in range(1, n + 1):
            link = robot.link_map[f'pole{k}']
            coms.append((robot.get_transform(f'pole{k}', 'world') @ link.inertial.origin)[:3, 3])
        np.testing.assert_allclose(coms, _coms(model, q), atol=1e-12)
        # the model's own potential energy V = g Σ m_i y_i from the URDF's masses and heights
        V = model.gravity * sum(robot.link_map[f'pole{k}'].inertial.mass * coms[k - 1][2]
                                for k in range(1, n + 1))
        assert V == pytest.approx(float(model.potential_energy(np.r_[q, np.zeros(n + 1)])))


def test_positive_angle_moves_the_tip_towards_plus_x(tmp_path):
    """θ > 0 leans the link towards +x, the model's convention (docstring of model.py)."""
    model = default_model(1)
    robot = _load(urdf_xml(model), tmp_path)
    robot.update_cfg({'cart': 0.0, 'pole1': 0.1})
    assert robot.get_transform('pole1_tip', 'world')[0, 3] > 0


@pytest.mark.parametrize('n', [1, 2, 3])
def test_masses_inertias_and_limits_read_back(n, tmp_path):
    """Masses, centre-of-mass offsets and inertias about y are the parameters; limits too."""
    base = default_model(n)
    model = base.with_parameters(link_inertias=tuple(0.01 * (k + 1) for k in range(n)),
                                 link_com=tuple(0.4 * L for L in base.link_lengths))
    robot = _load(urdf_xml(model, track_limit=0.8, force_limit=25.0), tmp_path)
    assert robot.link_map['cart'].inertial.mass == pytest.approx(model.cart_mass)
    for k in range(n):
        inertial = robot.link_map[f'pole{k + 1}'].inertial
        assert inertial.mass == pytest.approx(model.link_masses[k])
        assert inertial.origin[:3, 3] == pytest.approx([0, 0, model.link_com[k]])
        assert inertial.inertia[1, 1] == pytest.approx(model.link_inertias[k])
    cart = robot.joint_map['cart']
    assert (cart.type, cart.limit.lower, cart.limit.upper, cart.limit.effort) == \
        ('prismatic', -0.8, 0.8, 25.0)
    assert all(robot.joint_map[f'pole{k + 1}'].type == 'continuous' for k in range(n))


def test_point_masses_have_zero_inertia(tmp_path):
    """A point-mass model (I = 0) still gives a loadable URDF with its masses at the tips."""
    model = point_masses(1.0, [0.2, 0.3], [0.5, 0.4])
    robot = _load(urdf_xml(model), tmp_path)
    assert robot.link_map['pole2'].inertial.inertia[1, 1] == 0.0
    assert robot.link_map['pole2'].inertial.origin[2, 3] == pytest.approx(0.4)


@pytest.mark.parametrize('n', [1, 2, 3])
def test_model_from_urdf_round_trip(n):
    """Masses, lengths, centres of mass and inertias survive URDF and back."""
    base = default_model(n)
    model = base.with_parameters(link_com=tuple(0.45 * L for L in base.link_lengths),
                                 link_inertias=tuple(0.003 * (k + 1) for k in range(n)))
    back = model_from_urdf(urdf_xml(model, track_limit=1.0))
    for field in ('cart_mass', 'link_masses', 'link_lengths', 'link_com', 'link_inertias'):
        assert getattr(back, field) == pytest.approx(getattr(model, field)), field


@pytest.mark.parametrize('xml, words', [
    ('<robot', 'not XML'),
    ('<robot name="r"><link name="cart"/></robot>', 'no links cart and pole1'),
    ('<robot name="r"><link name="cart"/><link name="pole1"/></robot>', 'incomplete'),
])
def test_model_from_urdf_rejects_other_urdfs(xml, words):
    """Not XML, not this package's URDF, or missing inertials: ValueError naming it."""
    with pytest.raises(ValueError, match=f'^robot_description: {words}'):
        model_from_urdf(xml)
