# Swing-up of the single pendulum of single.yaml (1 kg bob at 2 m on a 5 kg cart) from hanging
# at rest, then balance at the centre.  Controller mode swingup: Åström-Furuta energy
# swing-up (invpend_ros/laws/swingup.py), hand-over to the LQI balance law of single.yaml inside a
# catch set derived from its region of attraction under the 20 N limit.
#   python -m invpend_ros.tools.harness --params-file config/single_swingup.yaml \
#       --duration 20 --time-mode lockstep
# Realtime works the same way (drop --time-mode; the file says realtime).
# Every float is written as a float (1.0, not 1): the parameter types are static.
/**:
  ros__parameters:
    model: single
    cart_mass: 5.0
    link_masses: [1.0]
    link_lengths: [2.0]
    link_com: [2.0]
    link_inertias: [0.0]
    cart_friction: 1.0
    # Cart position only, as in single.yaml.  It works because the estimator is told that
    # the pendulum starts hanging (initial_estimate below): the angle is observable through
    # the cart's motion, and the EKF (nonlinear model) tracks it through the swings.  Without
    # the prior the filter starts at θ = 0 (upright), the controller sees a pendulum in its
    # catch set and tries to balance one that is hanging (test_swingup.py shows that case).
    measured: [cart_position]
    control_rate: 100.0
    time_mode: realtime

/**/plant:
  ros__parameters:
    physics_rate: 400.0
    # state [x, th1, xdot, th1dot]: hanging (π = 3.14159) at rest, 0.04 rad off
    initial_state: [0.0, 3.1, 0.0, 0.0]
    Vd: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    Vn: [1.0e-6]
    seed: 2
    force_limit: 20.0
    # the swing-up moves the cart by up to about 2 m
    track_limit: 3.0
    # 0: no fall detection (hanging is the starting point, not a fall)
    fall_angle: 0.0
    fall_policy: stop
    watchdog_timeout: 0.2
    lockstep_timeout: 1.0

/**/estimator:
  ros__parameters:
    # ekf: the swing-up goes through every angle, far from the upright linearisation of kf
    filter: ekf
    Vd: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Vn: [1.0e-6]
    # prior: hanging at rest (the cart position comes from the first measurement)
    initial_estimate: [0.0, 3.14159, 0.0, 0.0]

/**/controller:
  ros__parameters:
    mode: swingup
    # balance law of single.yaml
    Q: [1.0, 10.0, 10.0, 100.0]
    R: [1.0]
    integral: lqi
    Qi: 10.0
    setpoint: 0.0
    force_limit: 20.0
    design: discrete
    # swing-up: 4 m/s² pumps in about 7 s (2.5 m/s²: 13 s, the cart stays within 1.3 m)
    swingup_accel_limit: 4.0
    swingup_energy_gain: 5.0
    swingup_centring_gain: 0.5
    swingup_centring_damping: 1.5
    # catch set 0/0: automatic, from the region of attraction with the cart within 2 m
    swingup_catch_angle: 0.0
    swingup_catch_rate: 0.0
    swingup_track_limit: 2.0
    swingup_release_factor: 2.0
