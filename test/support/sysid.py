"""Recordings the identification tests use: the lockstep loop of the nodes, without ROS.

:func:`loop_recording` runs the plant simulation, the estimator's filter and the controller's
law of a params file in the order the lockstep nodes run them (measurement → estimate →
force → step), with the excitation added as the controller node adds it.  Fast (about
0.4 s for 20 s), so the calibration can run over many seeds.
"""

import numpy as np

from invpend_ros.assembly.designed_loop import build_controller, build_estimator, make_controller
from invpend_ros.estimation.filters import make_estimator
from invpend_ros.identification.recording import Recording
from invpend_ros.laws.excitation import Excitation
from invpend_ros.params import files as paramfile
from invpend_ros.params.schema import with_defaults
from invpend_ros.plant.simulation import build_plant, Simulation

#: The issue's truth: pole mass +30 %, cart friction x2, actuator gain 0.9.
TRUTH = {'link_masses': [1.3], 'cart_friction': 2.0, 'actuator_gain': 0.9}


def node_values(params, plant=None, controller=None):
    """Return the three nodes' values of a params file, lockstep, with overrides."""
    docs = paramfile.load(params)
    out = {n: paramfile.node_params(docs, n) for n in ('plant', 'estimator', 'controller')}
    for v in out.values():
        v['time_mode'] = 'lockstep'
    out['plant'].update(plant or {})
    out['controller'].update(controller or {})
    return out


def loop_recording(params, seconds=20.0, plant=None, excitation=('prbs', 2.0), seed=None,
                   controller=None, pushes=()):
    """Run the loop; return the Recording (with true_state) and the plant's values.

    ``pushes``: (start s, force N) held for the plant's disturbance_duration.
    """
    values = node_values(params, plant, controller)
    if seed is not None:
        values['plant']['seed'] = seed
    cfg = build_plant(with_defaults('plant', values['plant']))
    sim = Simulation(cfg)
    est_cfg = build_estimator(values['estimator'])
    kf = make_estimator(est_cfg.model, est_cfg.settings, est_cfg.timing.period,
                        delay=est_cfg.delay)
    ctl_cfg = build_controller(with_defaults('controller', values['controller']))
    law = make_controller(ctl_cfg)
    T = cfg.timing.period
    exc = Excitation(excitation[0], excitation[1], (0.2, 5.0), 7, T)
    n = int(round(seconds / T))
    T_ns = sim.period_ns
    for start, force in pushes:
        sim.push(force, 0.0, int(round(start * 1e9)), 0)
    y, u, push, xs = [], [], [], []
    u_prev = 0.0
    for k in range(n):
        yk = sim.sample()
        xs.append(sim.x.copy())
        x_hat = kf.step(yk, u_prev)
        uk, _ = exc.add(law.step(x_hat), k * T_ns, ctl_cfg.settings.force_limit)
        sim.step(uk)
        y.append(yk)
        u.append(uk)
        push.append(sim.push_mean)
        u_prev = uk
    rec = Recording(T, tuple(cfg.settings.channels), np.array(y), np.array(u),
                    np.array(push), bool(pushes), np.array(xs))
    return rec, values


def write_rosbags_bag(path, rec, n_links=1):
    """Write measurement and force of ``rec`` as a rosbag2 MCAP bag with the rosbags writer.

    An independent writer (not mcap-ros2-support): its own CDR serialiser and message
    definitions; only the two topics a real rig records.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    JointState, Wrench = ts.types['sensor_msgs/msg/JointState'], ts.types[
        'geometry_msgs/msg/WrenchStamped']
    Header, Time = ts.types['std_msgs/msg/Header'], ts.types['builtin_interfaces/msg/Time']
    V3, W = ts.types['geometry_msgs/msg/Vector3'], ts.types['geometry_msgs/msg/Wrench']
    names = ['cart'] + [f'pole{i + 1}' for i in range(n_links)]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cm = w.add_connection('/measurement', JointState.__msgtype__, typestore=ts)
        cf = w.add_connection('/force', Wrench.__msgtype__, typestore=ts)
        T_ns = int(round(rec.period * 1e9))
        for k in range(rec.n):
            ns = k * T_ns
            hdr = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id='')
            pos = np.full(len(names), np.nan)
            vel = np.full(len(names), np.nan)
            for j, c in enumerate(rec.channels):   # cart-only or full-state layouts
                joint = 0 if c.startswith('cart') else int(c[4])
                (vel if c.endswith('velocity') else pos)[joint] = rec.y[k, j]
            has_vel = any(c.endswith('velocity') for c in rec.channels)
            msg = JointState(header=hdr, name=names, position=pos,
                             velocity=vel if has_vel else np.zeros(0),
                             effort=np.zeros(0))
            w.write(cm, ns + 1000, ts.serialize_cdr(msg, JointState.__msgtype__))
            wrench = W(force=V3(x=float(rec.u[k]), y=0.0, z=0.0), torque=V3(x=0.0, y=0.0, z=0.0))
            f = Wrench(header=hdr, wrench=wrench)
            w.write(cf, ns + 2000, ts.serialize_cdr(f, Wrench.__msgtype__))
