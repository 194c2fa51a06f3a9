"""Reference tests for N = 3: D(θ) and G(θ) written out by hand, energy, and the node loop.

The triple's equations are not in the seeds; the entries below are derived here from the
centre-of-mass positions (θ from the upward vertical, link i's centre at l_i from its pivot)

    x_1 = x + l1 s1,              y_1 = l1 c1
    x_2 = x + L1 s1 + l2 s2,      y_2 = L1 c1 + l2 c2
    x_3 = x + L1 s1 + L2 s2 + l3 s3,   y_3 = L1 c1 + L2 c2 + l3 c3

T = ½ m0 ẋ² + Σ ½ m_i (ẋ_i² + ẏ_i²) + ½ I_i θ̇_i² = ½ q̇ᵀ D q̇ and V = g Σ m_i y_i, so

    D_00 = m0 + m1 + m2 + m3
    D_01 = (m1 l1 + (m2 + m3) L1) cos θ1
    D_02 = (m2 l2 + m3 L2) cos θ2
    D_03 = m3 l3 cos θ3
    D_11 = I1 + m1 l1² + L1² (m2 + m3)
    D_22 = I2 + m2 l2² + L2² m3
    D_33 = I3 + m3 l3²
    D_12 = L1 (m2 l2 + m3 L2) cos(θ1 − θ2)
    D_13 = L1 m3 l3 cos(θ1 − θ3)
    D_23 = L2 m3 l3 cos(θ2 − θ3)
    G_1 = −g (m1 l1 + (m2 + m3) L1) sin θ1,  G_2 = −g (m2 l2 + m3 L2) sin θ2,
    G_3 = −g m3 l3 sin θ3.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

from invpend_ros.physics.integrate import rk4_step
from invpend_ros.physics.model import CartPendulum, default_triple
from invpend_ros.tools.harness_parts import mcap_io
from invpend_ros.tools.harness_parts import table as run_table
from invpend_ros.tools.harness_parts.processes import with_package_path
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Every parameter distinct, so that a swapped index shows.
ODD = CartPendulum(cart_mass=2.3, link_masses=(0.7, 0.55, 0.4), link_lengths=(0.9, 0.6, 0.45),
                   link_com=(0.35, 0.28, 0.3), link_inertias=(0.03, 0.02, 0.011),
                   gravity=9.81)


def hand_mass_matrix(p, th):
    m0, (m1, m2, m3) = p.cart_mass, p.link_masses
    L1, L2, _ = p.link_lengths
    l1, l2, l3 = p.link_com
    I1, I2, I3 = p.link_inertias
    t1, t2, t3 = th
    c = np.cos
    D = np.zeros((4, 4))
    D[0, 0] = m0 + m1 + m2 + m3
    D[0, 1] = (m1 * l1 + (m2 + m3) * L1) * c(t1)
    D[0, 2] = (m2 * l2 + m3 * L2) * c(t2)
    D[0, 3] = m3 * l3 * c(t3)
    D[1, 1] = I1 + m1 * l1 ** 2 + L1 ** 2 * (m2 + m3)
    D[2, 2] = I2 + m2 * l2 ** 2 + L2 ** 2 * m3
    D[3, 3] = I3 + m3 * l3 ** 2
    D[1, 2] = L1 * (m2 * l2 + m3 * L2) * c(t1 - t2)
    D[1, 3] = L1 * m3 * l3 * c(t1 - t3)
    D[2, 3] = L2 * m3 * l3 * c(t2 - t3)
    return np.triu(D) + np.triu(D, 1).T


def hand_gravity(p, th):
    m1, m2, m3 = p.link_masses
    L1, L2, _ = p.link_lengths
    l1, l2, l3 = p.link_com
    s, g = np.sin, p.gravity
    return np.array([0.0, -g * (m1 * l1 + (m2 + m3) * L1) * s(th[0]),
                     -g * (m2 * l2 + m3 * L2) * s(th[1]), -g * m3 * l3 * s(th[2])])


def com_velocities(p, q, qd):
    """Centre-of-mass velocities of the three links from the positions above, by hand."""
    _, t1, t2, t3 = q
    xd, d1, d2, d3 = qd
    L1, L2, _ = p.link_lengths
    l1, l2, l3 = p.link_com
    c, s = np.cos, np.sin
    v1 = (xd + l1 * c(t1) * d1, -l1 * s(t1) * d1)
    v2 = (xd + L1 * c(t1) * d1 + l2 * c(t2) * d2, -L1 * s(t1) * d1 - l2 * s(t2) * d2)
    v3 = (xd + L1 * c(t1) * d1 + L2 * c(t2) * d2 + l3 * c(t3) * d3,
          -L1 * s(t1) * d1 - L2 * s(t2) * d2 - l3 * s(t3) * d3)
    return v1, v2, v3


@pytest.mark.parametrize('model', [default_triple(), ODD], ids=['default', 'distinct'])
def test_mass_matrix_and_gravity_match_the_hand_derivation(model):
    rng = np.random.default_rng(7)
    for th in rng.uniform(-np.pi, np.pi, size=(25, 3)):
        q = np.concatenate([[0.4], th])
        np.testing.assert_allclose(model.mass_matrix(q), hand_mass_matrix(model, th),
                                   rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(model.gravity_vector(q), hand_gravity(model, th),
                                   rtol=1e-13, atol=1e-13)


def test_kinetic_energy_is_the_sum_over_the_bodies():
    """½ q̇ᵀ D q̇ equals the kinetic energy summed body by body from the CoM velocities."""
    p = ODD
    rng = np.random.default_rng(8)
    for x in rng.normal(scale=2.0, size=(25, 8)):
        q, qd = x[:4], x[4:]
        vs = com_velocities(p, q, qd)
        T = 0.5 * p.cart_mass * qd[0] ** 2 + sum(
            0.5 * m * (vx ** 2 + vy ** 2) + 0.5 * inertia * w ** 2
            for m, inertia, (vx, vy), w in zip(p.link_masses, p.link_inertias, vs, qd[1:]))
        assert 0.5 * qd @ hand_mass_matrix(p, q[1:]) @ qd == pytest.approx(T, rel=1e-12)
        assert float(p.kinetic_energy(x)) == pytest.approx(T, rel=1e-12)


def test_energy_conserved_through_chaotic_large_motion():
    """Frictionless and unforced, E stays constant to 1e-8 through chaotic large motion.

    Chaotic: two starts 1e-9 rad apart end 1e-3 rad or more apart (measured 0.03 rad).
    """
    model = ODD.with_parameters(cart_friction=0.0, joint_friction=(0.0, 0.0, 0.0))
    x0 = np.array([0.0, 2.0, 2.4, 2.8, 0.5, 1.5, -1.0, 2.0])
    h, steps = 5e-4, 16000                                    # 8 s
    x = np.stack([x0, x0 + np.r_[0.0, 0.0, 0.0, 1e-9, np.zeros(4)]])
    energy = [model.energy(x)]
    angles = [x[0, 1:4]]
    for k in range(1, steps + 1):
        x = rk4_step(model.dynamics, x, np.zeros(2), h)
        if k % 10 == 0:
            energy.append(model.energy(x))
            angles.append(x[0, 1:4])
    energy, angles = np.array(energy), np.array(angles)
    scale = model.upright_energy() + float(np.abs(model.kinetic_energy(x0)))
    drift = np.abs(energy - energy[0]).max(axis=0) / scale
    assert drift.max() < 1e-8, drift
    assert np.ptp(angles, axis=0).min() > 2.0                # every link swings widely
    assert np.ptp(angles, axis=0).max() > 2 * np.pi          # and the top one turns over
    separation = np.abs(x[0, 1:4] - x[1, 1:4]).max()
    assert separation > 1e-3, separation                      # 1e-9 grew by > 10^6: chaos


@pytest.mark.ros
@pytest.mark.slow
def test_lockstep_triple_balances_in_the_nodes(tmp_path):
    """config/triple.yaml in lockstep: KF from cart and three angles, 0.05 rad start."""
    out = tmp_path / 'run'
    env = with_package_path(os.environ)
    p = subprocess.run([sys.executable, '-m', 'invpend_ros.tools.harness', '--params-file',
                        str(ROOT / 'config' / 'triple.yaml'), '--duration', '8',
                        '--time-mode', 'lockstep', '--compose', '--out', str(out), '--no-plot',
                        '--json'], capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    s = json.loads(p.stdout)
    assert s['completed'] and s['stabilised'], s['stabilised_reason']
    table = run_table.read_csv(out / 'run.csv')
    th = np.stack([table[f'true_pole{i}_angle'] for i in (1, 2, 3)], axis=1)
    assert np.allclose(th[0], 0.05)
    assert np.abs(th).max() < 0.2
    late = table['t'] >= 6.0
    assert np.abs(th[late]).max() < 0.02
    assert s['rms_estimation_error']['pole3_angle'] < 1e-3
    names = {}
    for topic, _t, _p, msg in mcap_io.read_mcap(out / 'run.mcap'):
        if topic in ('/measurement', '/true_state', '/state_estimate') and topic not in names:
            names[topic] = list(msg.name)
    joints = ['cart', 'pole1', 'pole2', 'pole3']
    assert names == {'/measurement': joints, '/true_state': joints, '/state_estimate': joints}
    print(f"\nlockstep triple: settled (|θ| ≤ 0.02 rad) at {s['settling_time_s']:.2f} s, "
          f"peak |force| {s['peak_abs_force_N']:.2f} N, real-time factor "
          f"{s['real_time_factor']:.2f}")
