# Single inverted pendulum of seed 002 (as single.yaml) with all four state channels measured.
# Realtime; for lockstep add a layer with
#   /**: {ros__parameters: {time_mode: lockstep, use_sim_time: true}}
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
    measured: [cart_position, pole1_angle, cart_velocity, pole1_velocity]
    control_rate: 100.0
    time_mode: realtime

# "/**/plant" (not "plant") so that the sections also apply inside a namespace (-r __ns:=/x).
/**/plant:
  ros__parameters:
    physics_rate: 400.0
    # state [x, th1, xdot, th1dot]; th1 = 0.1 rad from upright
    initial_state: [0.0, 0.1, 0.0, 0.0]
    # true noise, kept modest: cart-only LQG has no margin to spare for large disturbances
    Vd: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    Vn: [1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6]
    seed: 2
    # a real cart's drive saturates: 40 N (peak 28 N from the initial state, lockstep)
    force_limit: 40.0
    track_limit: 0.0
    fall_angle: 1.0
    fall_policy: stop
    watchdog_timeout: 0.2
    lockstep_timeout: 1.0

/**/estimator:
  ros__parameters:
    # assumed noise: Vn matches the plant; Vd larger than the truth (robust to model error)
    Vd: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Vn: [1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6]
    filter: kf

/**/controller:
  ros__parameters:
    Q: [1.0, 10.0, 10.0, 100.0]
    R: [1.0]
    # lqi, not none: with only the cart measured, an unmodelled constant force on the cart
    # (bias, friction error) makes plain LQG drift away without bound (about 33 m in 10 s for
    # 0.2 N in a core-only simulation) while the integral of the cart position error brings
    # the cart back (Qi = 10: about 0.1 m; |th| < 0.01 rad after 10 s without disturbance).
    integral: lqi
    Qi: 10.0
    setpoint: 0.0
    # the actuator's limit, known to the controller (anti-windup)
    force_limit: 40.0
    design: discrete
