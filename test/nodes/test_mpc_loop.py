"""law mpc through the real nodes, lockstep: a push the saturated LQR cannot keep on the track.

config/single_mpc.yaml (20 N, +-0.5 m track in ``/**``): a stamped 60 N push for 0.1 s at
t = 1 s drives the saturated LQI (``law: lqr``) past the track end (the plant reports
``track limit``), while the MPC on the same design keeps |x| <= 0.5 m throughout with
|F| <= 20 N, and its diagnostics report the solver (measured: LQR 0.5025 m and the end stop,
MPC 0.4900 m: its plan bound is track_limit - mpc_track_margin; 0-2 fallbacks of ~500
solves at OSQP's iteration limit, counted in /diagnostics).
"""

import signal

from geometry_msgs.msg import WrenchStamped
from invpend_ros import interface as ifc
from invpend_ros.nodes.ros.messages import set_stamp
from invpend_ros.nodes.ros.qos import DEFAULT_QOS
from support.loops import assert_clean_exit, LoopRun, record_qos
from support.nodes import CONFIG, DISCOVERY, lockstep_layer
import numpy as np
import pytest
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow]
MPC = CONFIG / 'single_mpc.yaml'
PUSH_F, PUSH_START, STEPS = 60.0, 1.0, 500


def _pushed_run(tmp_path, law):
    """One lockstep run of ``law`` with the stamped push; returns states, forces, diag."""
    layer = tmp_path / f'{law}.yaml'
    layer.write_text('/**/plant:\n  ros__parameters:\n    observers: 2\n'
                     f'/**/controller:\n  ros__parameters:\n    law: {law}\n')
    loop = LoopRun([MPC, lockstep_layer(tmp_path), layer], tmp_path, 'lockstep')
    try:
        pub = loop.node.create_publisher(WrenchStamped, 'disturbance', DEFAULT_QOS)
        assert loop.spin_until(lambda: pub.get_subscription_count() > 0, DISCOVERY)
        m = WrenchStamped()
        m.wrench.force.x = PUSH_F
        set_stamp(m.header.stamp, int(round(PUSH_START * 1e9)))
        pub.publish(m)
        loop.spin_for(0.3)
        loop.node.create_subscription(JointState, 'true_state', lambda _m: None,
                                      record_qos('lockstep'))
        plant = loop.wait_diag('plant', lambda _l, _m, v: int(v['step']) >= STEPS
                               or v[ifc.FAILURE] != 'none', 120.0)
        assert plant is not None
        ctrl = loop.wait_diag('controller', lambda _l, _m, v: int(v['steps']) > 0, 20.0)
    finally:
        # SIGINT, as Ctrl-C: OSQP installs a SIGINT handler of its own for each solve, and
        # until the nodes blocked the signal in every thread (nodes/ros/shutdown.py) a
        # SIGINT that landed in a solve was lost: the loop spun on until it was killed 60 s
        # later (twice in full-suite runs); it must exit with 0 at once
        codes = loop.stop(signal.SIGINT)
    assert_clean_exit(codes)
    states = np.array([r[:-1] for r in loop.states])
    forces = np.array([r[1] for r in loop.forces])
    return states, forces, plant[2], ctrl[2]


def test_mpc_keeps_the_track_where_saturated_lqr_hits_its_end(tmp_path):
    x_lqr, f_lqr, plant_lqr, ctrl_lqr = _pushed_run(tmp_path, 'lqr')
    assert plant_lqr[ifc.FAILURE] == 'track limit', plant_lqr
    assert ctrl_lqr[ifc.LAW] == 'lqr' and ctrl_lqr[ifc.MPC_SOLVES] == '0'
    x_mpc, f_mpc, plant_mpc, ctrl_mpc = _pushed_run(tmp_path, 'mpc')
    print(f"max |x|: lqr {np.abs(x_lqr[:, 1]).max():.4f} m, mpc {np.abs(x_mpc[:, 1]).max():.4f}"
          f" m; max |F|: lqr {np.abs(f_lqr).max():.3f} N, mpc {np.abs(f_mpc).max():.3f} N; "
          f"mpc solve p50 {ctrl_mpc[ifc.MPC_SOLVE_P50_US]} us p99 "
          f"{ctrl_mpc[ifc.MPC_SOLVE_P99_US]} us, fallbacks {ctrl_mpc[ifc.MPC_FALLBACKS]}")
    assert plant_mpc[ifc.FAILURE] == 'none', plant_mpc
    assert len(x_mpc) >= STEPS and np.abs(x_mpc[:, 1]).max() <= 0.5
    assert np.abs(x_mpc[-50:, 2]).max() < 0.05                  # still balancing
    assert np.abs(f_mpc).max() <= 20.0 and np.abs(f_lqr).max() <= 20.0
    assert ctrl_mpc[ifc.LAW] == 'mpc' and int(ctrl_mpc[ifc.MPC_SOLVES]) > 0
    assert int(ctrl_mpc[ifc.MPC_ACTIVE]) >= 0 and float(ctrl_mpc[ifc.MPC_SOLVE_P99_US]) > 0
