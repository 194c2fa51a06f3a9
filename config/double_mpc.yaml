# Double inverted pendulum on a cart (DPIC of Bogdanov 2004: the core defaults, uniform rods,
# m0 1.5 kg, m1 0.5 kg, m2 0.75 kg, L 0.5 m, 0.75 m).  Cart and both angles measured.
# The balance law is the constrained MPC (law: mpc, invpend_ros/laws/mpc.py) on the LQI
# design of double.yaml, under the shipped 20 N drive and a +-0.5 m track (track_limit in
# /**: the plant's end stop and the controller's constraint); where neither binds it is that
# LQI law exactly.  Horizon 50 steps (0.5 s): the DPIC's regulator is ~1 s, a shorter
# horizon than the single's (see docs/benchmarks.md for the solve times).
# Realtime; for lockstep add a layer with
#   /**: {ros__parameters: {time_mode: lockstep, use_sim_time: true}}
/**:
  ros__parameters:
    model: double
    measured: [cart_position, pole1_angle, pole2_angle]
    control_rate: 100.0
    time_mode: realtime
    track_limit: 0.5

/**/plant:
  ros__parameters:
    physics_rate: 400.0
    # [x, th1, th2, xdot, th1dot, th2dot]
    initial_state: [0.0, 0.05, 0.05, 0.0, 0.0, 0.0]
    Vd: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    Vn: [1.0e-6, 1.0e-6, 1.0e-6]
    seed: 2
    fall_angle: 1.0
    # a real cart's drive saturates: 20 N (peak ~11 N from the initial state, lockstep)
    force_limit: 20.0
    fall_policy: stop

/**/estimator:
  ros__parameters:
    Vd: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Vn: [1.0e-6, 1.0e-6, 1.0e-6]
    filter: kf

/**/controller:
  ros__parameters:
    # heavier than the core default Q: slowest regulator mode ~1 s instead of ~1.3 s
    Q: [100.0, 1000.0, 1000.0, 10.0, 10.0, 10.0]
    R: [1.0]
    # lqi for the same reason as single.yaml: brings the cart back under a constant force
    integral: lqi
    Qi: 10.0
    design: discrete
    # the actuator's limit, known to the controller (anti-windup)
    force_limit: 20.0
    law: mpc
    mpc_horizon: 50
    mpc_track_weight: 10000.0
    mpc_track_margin: 0.01
