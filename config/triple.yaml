# Triple inverted pendulum on a cart (core default: the DPIC plus a 0.5 kg, 0.5 m top rod).
# Cart and three angles measured.  The loop gains are large (|K| > 1000), so measurement noise
# is amplified strongly: the angle encoders are taken as 1e-4 rad (Vn = 1e-8); with 1e-3 rad
# the poles wobble by about 0.05 rad in a core-only simulation.
# Realtime; for lockstep add a layer with
#   /**: {ros__parameters: {time_mode: lockstep, use_sim_time: true}}
/**:
  ros__parameters:
    model: triple
    measured: [cart_position, pole1_angle, pole2_angle, pole3_angle]
    control_rate: 100.0
    time_mode: realtime

/**/plant:
  ros__parameters:
    physics_rate: 400.0
    # [x, th1, th2, th3, xdot, th1dot, th2dot, th3dot]
    initial_state: [0.0, 0.05, 0.05, 0.05, 0.0, 0.0, 0.0, 0.0]
    Vd: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    Vn: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    seed: 2
    fall_angle: 1.0
    # a real cart's drive saturates: 20 N (peak ~9 N from the initial state, lockstep)
    force_limit: 20.0
    fall_policy: stop

/**/estimator:
  ros__parameters:
    Vd: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Vn: [1.0e-8, 1.0e-8, 1.0e-8, 1.0e-8]
    filter: kf

/**/controller:
  ros__parameters:
    Q: [100.0, 1000.0, 1000.0, 1000.0, 10.0, 10.0, 10.0, 10.0]
    R: [1.0]
    # none: the triple's margins are small and the integrator adds a slow mode (~3 s)
    integral: none
    design: discrete
    # the actuator's limit, known to the controller (anti-windup)
    force_limit: 20.0
