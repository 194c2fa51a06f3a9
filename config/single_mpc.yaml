# Single pendulum of seed 002 (5 kg cart, 1 kg at 2 m), full state measured, on a bench rig's
# limits: a 20 N drive and a +-0.5 m track.  The balance law is the constrained MPC (law: mpc,
# invpend_ros/laws/mpc.py) on the LQI design of single_full_state.yaml: where neither bound
# binds it is that LQI law exactly; a push that drives the saturated LQI past the track end
# (a 60 N push for 0.1 s: 0.58 m, test/nodes/test_mpc_loop.py) it absorbs within +-0.5 m.
# track_limit sits in /**: one value is the plant's end stop and the controller's constraint.
# Horizon: this pendulum is slow (sqrt(g/l) = 2.2 rad/s), and the track bound must be seen
# about a second ahead; a core simulation of that push measured 20 and 50 steps falling,
# 80 and 100 steps holding the track, so 100 steps (1 s at 100 Hz).  The plan keeps
# |x| <= track_limit - mpc_track_margin (0.49 m): riding the bound itself, the linear plan on
# a nonlinear plant and an estimate crossed 0.5 m by < 1e-4 m (tightened bound, stated).
# Realtime; for lockstep add a layer with
#   /**: {ros__parameters: {time_mode: lockstep, use_sim_time: true}}
/**:
  ros__parameters:
    model: single
    cart_mass: 5.0
    link_masses: [1.0]
    link_lengths: [2.0]
    link_com: [2.0]
    link_inertias: [0.0]
    cart_friction: 1.0
    measured: [cart_position, pole1_angle, cart_velocity, pole1_velocity]
    control_rate: 100.0
    time_mode: realtime
    track_limit: 0.5

/**/plant:
  ros__parameters:
    physics_rate: 400.0
    initial_state: [0.0, 0.0, 0.0, 0.0]
    Vd: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    Vn: [1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6]
    seed: 2
    force_limit: 20.0
    fall_angle: 1.0
    fall_policy: stop
    watchdog_timeout: 0.2
    lockstep_timeout: 1.0
    disturbance_duration: 0.1

/**/estimator:
  ros__parameters:
    Vd: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Vn: [1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6]
    filter: kf

/**/controller:
  ros__parameters:
    Q: [1.0, 10.0, 10.0, 100.0]
    R: [1.0]
    integral: lqi
    Qi: 10.0
    setpoint: 0.0
    force_limit: 20.0
    design: discrete
    law: mpc
    mpc_horizon: 100
    mpc_track_weight: 10000.0
    mpc_track_margin: 0.01
