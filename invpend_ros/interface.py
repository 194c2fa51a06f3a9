"""The ROS interface contract of docs/interface.md as plain values (ROS-free).

Topic names, the QoS of each topic per time mode (as reliability / durability / depth;
``invpend_ros.nodes.ros.qos`` builds the rclpy profiles from them), the stamp conventions, the
time modes and the key/values of each node's ``<node>: loop`` diagnostic status.  Producers
and consumers import these names instead of spelling the strings.
"""

from __future__ import annotations

from dataclasses import dataclass

# ------------------------------------------------------------------ topics
MEASUREMENT = "measurement"
TRUE_STATE = "true_state"
STATE_ESTIMATE = "state_estimate"
STATE_COVARIANCE = "state_covariance"
FORCE = "force"
SETPOINT = "setpoint"
#: Pushes on the plant (geometry_msgs/WrenchStamped; QoS :data:`DEFAULT_QOS`, as a user's
#: ``ros2 topic pub`` or the dashboard publishes).
DISTURBANCE = "disturbance"
#: The push the plant applied over the period ending at the stamp (mean; published only for
#: periods a push acted in).
APPLIED_DISTURBANCE = "applied_disturbance"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
#: The plant's URDF (``std_msgs/String``, :data:`DESCRIPTION_QOS`) and markers (BEST_EFFORT).
ROBOT_DESCRIPTION = "robot_description"
VISUALIZATION = "visualization"
#: Topics of the loop, published every control period (relative names: a namespace works).
LOOP_TOPICS = (TRUE_STATE, STATE_ESTIMATE, STATE_COVARIANCE, MEASUREMENT, FORCE)
#: Every topic of the contract.
TOPICS = LOOP_TOPICS + (SETPOINT, DISTURBANCE, APPLIED_DISTURBANCE, DIAGNOSTICS, CLOCK,
                        ROBOT_DESCRIPTION, VISUALIZATION)

# -------------------------------------------------------------- time modes
REALTIME = "realtime"
LOCKSTEP = "lockstep"
TIME_MODES = (REALTIME, LOCKSTEP)


# --------------------------------------------------------------------- QoS
@dataclass(frozen=True)
class Qos:
    """
    A QoS as the contract states it: KEEP_LAST ``depth``.

    Parameters
    ----------
    reliability : str
        ``"reliable"`` or ``"best_effort"``.
    durability : str
        ``"volatile"`` or ``"transient_local"``.
    depth : int
        History depth.
    """

    reliability: str
    durability: str
    depth: int


#: Loop topics per time mode.  realtime: a stale sample is worth nothing, a lost one is
#: superseded one period later.  lockstep: every step must arrive (determinism); the depth
#: lets a recorder fall 100 samples behind; TRANSIENT_LOCAL hands a reader that matches late
#: (discovery race, restart) the samples written before, so the first measurement and the
#: first force are never lost.
LOOP_QOS = {REALTIME: Qos("best_effort", "volatile", 1),
            LOCKSTEP: Qos("reliable", "transient_local", 100)}
#: ``setpoint`` and ``/diagnostics``: the ROS default.
DEFAULT_QOS = Qos("reliable", "volatile", 10)
#: ``/clock``: matches the BEST_EFFORT subscription of rclpy/rclcpp time sources too.
CLOCK_QOS = Qos("reliable", "volatile", 1)
#: ``robot_description``: latched, as robot_state_publisher publishes it.
DESCRIPTION_QOS = Qos("reliable", "transient_local", 1)
#: ``visualization``: a lost marker array is superseded by the next one.
VISUALIZATION_QOS = Qos("best_effort", "volatile", 1)

# ------------------------------------------------------------------ stamps
#: Every loop message is stamped with the sample time t_k of the measurement it derives
#: from (true_state, measurement: t_k; state_estimate: its measurement's; force: its
#: estimate's).  In lockstep t_k = k·T in integer ns from 0.
#: A stamp more than this far ahead of the receiving node's clock is refused (``future_stamp``).
FUTURE_TOLERANCE_NS = 100_000_000
#: A force beyond this magnitude (N) is refused like NaN (``rejected_force``).
ABSURD_FORCE = 1e6
#: ``header.frame_id`` of ``force``.
FORCE_FRAME = "cart"
#: ``disturbance``: ``wrench.force.x`` N on the cart, ``wrench.torque.z`` N·m about pole 1's
#: pivot read in the model's plane (x along the track, y up, z = x × y towards the viewer):
#: counter-clockwise positive, which tilts pole 1 towards −x, so the model's τ (positive like
#: θ1) is ``TORQUE_Z_SIGN`` × torque.z.  Same limit as a force (:data:`ABSURD_FORCE`).
TORQUE_Z_SIGN = -1.0

# ------------------------------------------------------------- diagnostics
#: Diagnostic levels (diagnostic_msgs/DiagnosticStatus).
OK, WARN, ERROR = 0, 1, 2
#: Period of the diagnostics, wall seconds.
DIAGNOSTICS_PERIOD = 1.0


def status_name(node: str) -> str:
    """
    Name of a node's loop status on ``/diagnostics``.

    Parameters
    ----------
    node : str
        The node's name (``plant``, ``estimator``, ``controller``).

    Returns
    -------
    str
        ``"<node>: loop"``.
    """
    return f"{node}: loop"


# Keys that tools read, by name (each is in its producer's tuple below).
FAILURE = "failure"
WATCHDOG_ACTIVE = "watchdog_active"
LATENCY_P50_US = "latency_p50_us"
LATENCY_P99_US = "latency_p99_us"
#: The controller's delay margin of the designed loop, s (inf: none; NaN: not analysed yet).
DELAY_MARGIN_S = "delay_margin_s"
#: Where the margins' Vd/Vn came from, or why there are none (``not analysed yet`` at first).
MARGINS_NOISE = "margins_noise"
LATENCY_RUN_P50_US = "latency_run_p50_us"
LATENCY_RUN_P99_US = "latency_run_p99_us"
LATENCY_MAX_US = "latency_max_us"
LATENCY_SAMPLES = "latency_samples"
SKIPPED_PERIODS = "skipped_periods"
NO_FRESH_FORCE_SHARE = "no_fresh_force_share"
SATURATION_SHARE = "saturation_share"
FORCE_LIMIT = "force_limit"
CONFIG_CHANGES = "config_changes"
STEP = "step"
TIMEOUTS = "timeouts"
WATCHDOG = "watchdog"
REINIT = "reinit"
#: Estimator and controller: new runs of the plant recognised (``invpend_ros.plant.runs``).
NEW_RUNS = "new_runs"

#: Counters of the plant (also published).
PLANT_COUNTERS = ("rejected_force", "stale_force", TIMEOUTS, WATCHDOG, "saturated", "falls",
                  "disturbances", "rejected_disturbance")
#: Plant key: the physical parameters where the plant's truth differs from its peers' belief.
TRUTH_DIFFERS = "truth_differs"
#: Every key of ``plant: loop``.
PLANT_KEYS = (WATCHDOG_ACTIVE, "time_mode", STEP, "sim_time_s", "steps_per_s",
              "real_time_factor", LATENCY_P50_US, LATENCY_P99_US, LATENCY_RUN_P50_US,
              LATENCY_RUN_P99_US, LATENCY_MAX_US, LATENCY_SAMPLES, SKIPPED_PERIODS,
              NO_FRESH_FORCE_SHARE, SATURATION_SHARE, "actuation") + PLANT_COUNTERS + (
                  TRUTH_DIFFERS, FAILURE, CONFIG_CHANGES)
#: Counters of the estimator (also published).
ESTIMATOR_COUNTERS = ("estimates", "rejected_measurement", "out_of_order",
                      "non_finite_measurement", "rejected_force", "stale_force",
                      "force_missing", REINIT, "future_stamp", NEW_RUNS)
#: Every key of ``estimator: loop``.
ESTIMATOR_KEYS = ("filter", "rate_hz", "nis_p50", "nis_p99", "nis_expected",
                  "trace_P") + ESTIMATOR_COUNTERS + (CONFIG_CHANGES,)
#: The controller's balance law (``lqr`` or ``mpc``) and the MPC's solver statistics (NaN or 0
#: for the LQR law): solve time percentiles over the last 1000 solves, mean ADMM iterations
#: per solve, solves, fallbacks to the saturated LQR, active constraints of the last plan.
LAW = "law"
MPC_SOLVE_P50_US = "mpc_solve_p50_us"
MPC_SOLVE_P99_US = "mpc_solve_p99_us"
MPC_ITERATIONS = "mpc_iterations_mean"
MPC_SOLVES = "mpc_solves"
MPC_FALLBACKS = "mpc_fallbacks"
MPC_ACTIVE = "mpc_active_constraints"
MPC_KEYS = (LAW, MPC_SOLVE_P50_US, MPC_SOLVE_P99_US, MPC_ITERATIONS, MPC_SOLVES, MPC_FALLBACKS,
            MPC_ACTIVE)
#: Counters of the controller (also published).
CONTROLLER_COUNTERS = ("steps", "rejected_estimate", "out_of_order", "saturated",
                       "integrator_resets", "rejected_setpoint", "future_stamp", NEW_RUNS)
#: Every key of ``controller: loop``.
CONTROLLER_KEYS = ("rate_hz", "K", "k_z", "K_I", "integral", "closed_loop_max_abs_eig",
                   "design", "setpoint", FORCE_LIMIT, "integrator_z", "mode",
                   "mode_switches", SATURATION_SHARE) + CONTROLLER_COUNTERS + (
                       CONFIG_CHANGES, "K_u", "design_delay_s", DELAY_MARGIN_S,
                       "gain_margin_lower", "gain_margin_upper", "sensitivity_peak",
                       MARGINS_NOISE, "control_latency_p99_us",
                       "excitation", "excitation_amplitude", "excitation_signal") + MPC_KEYS
#: Lifecycle keys of every loop node (``nodes/managed.py``): the state label (unconfigured,
#: inactive, active, finalized), the transitions completed, and why the last one was refused.
LIFECYCLE_STATE = "lifecycle_state"
LIFECYCLE_TRANSITIONS = "lifecycle_transitions"
LIFECYCLE_REFUSED = "lifecycle_refused"
LIFECYCLE_KEYS = (LIFECYCLE_STATE, LIFECYCLE_TRANSITIONS, LIFECYCLE_REFUSED)
#: Keys per producing node: its loop keys, then the lifecycle keys.
DIAGNOSTICS_KEYS = {"plant": PLANT_KEYS + LIFECYCLE_KEYS,
                    "estimator": ESTIMATOR_KEYS + LIFECYCLE_KEYS,
                    "controller": CONTROLLER_KEYS + LIFECYCLE_KEYS}
