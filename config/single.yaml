# Single inverted pendulum of seed 002: point-mass bob (1 kg at 2 m on a massless rod) on a
# 5 kg cart, cart position measured only (LQG).  Realtime; for lockstep add a layer with
#   /**: {ros__parameters: {time_mode: lockstep, use_sim_time: true}}
# What it tolerates (linear analysis: `robustness --params-file config/single.yaml`,
# docs/robustness.md): with only the cart measured no controller gets Ms below 23.6; this
# design has Ms 151, an actuator-gain margin of 0.986 .. 1.007 (-1.4 % / +0.7 %) and 7.8 ms
# of unknown delay; the loop stays stable (rho < 1) for a true pole mass of 1.0 .. 1.2 kg
# only (0.95 and 1.3 kg diverge).
# So: lockstep balances; realtime counts the force's arrival latency as actuation delay
# (actuation: on_arrival), and on a loaded machine (latency p50 5 ms, p99 > 40 ms) it falls
# within a second -- use single_full_state.yaml for realtime runs.  No force limit: seed 002
# has none (with a limit the falling cases of the campaign tables would differ).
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
    measured: [cart_position]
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
    Vn: [1.0e-6]
    seed: 2
    force_limit: 0.0
    track_limit: 0.0
    fall_angle: 1.0
    fall_policy: stop
    watchdog_timeout: 0.2
    lockstep_timeout: 1.0

/**/estimator:
  ros__parameters:
    # assumed noise: Vn matches the plant; Vd larger than the truth (robust to model error)
    Vd: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Vn: [1.0e-6]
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
    force_limit: 0.0
    design: discrete
