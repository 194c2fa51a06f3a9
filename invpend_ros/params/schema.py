"""The parameter schema: one row per parameter of every node, ROS-free.

Each :class:`Param` row names a parameter, its type, its default, its unit, whether it can be
changed live, the node(s) that declare it and a one-line description.  The nodes declare
their parameters from these rows (``invpend_ros.nodes.ros.parameters``), the validation in
:mod:`invpend_ros.params.settings` reads its defaults here, and the one parameter table, in
docs/interface.md, is generated from it (:func:`markdown_table`; test/params/test_schema.py).

``default=None`` means *unset: the core default*, which depends on the model or on another
parameter (``cart_mass``, ``Q``, ``physics_rate``…).  A new parameter is one new row here, a
field in the matching configuration (``config.py``, ``simulation.py`` or
``node_configs.py``) and one row in each documentation table.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from invpend_ros.physics.model import STANDARD_GRAVITY

#: Parameter types, as declared to ROS.
TYPES = ("bool", "int", "float", "str", "float[]", "str[]")

LOOP_NODES = ("plant", "estimator", "controller")
NODES = LOOP_NODES + ("monitor",)


@dataclass(frozen=True)
class Param:
    """One parameter: ``name`` of ``type`` (see :data:`TYPES`) declared by ``nodes``.

    ``default`` is ``None`` for "unset: the core default"; ``live`` False means read-only
    (rclpy refuses a change); ``unit`` is empty for dimensionless values.

    Parameters
    ----------
    name : str
        ROS parameter name.
    type : str
        One of :data:`TYPES`.
    default : Any
        Schema default; None: unset, a core default applies.
    unit : str
        Unit, empty for dimensionless values.
    live : bool
        Whether the parameter may change at run time.
    nodes : tuple[str, ...]
        Nodes that declare it, from :data:`NODES`.
    description : str
        One-line description for docs/interface.md.
    """

    name: str
    type: str
    default: Any
    unit: str
    live: bool
    nodes: tuple[str, ...]
    description: str

    def __post_init__(self) -> None:
        """Check the row itself (a typo in the table fails at import)."""
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: unknown type {self.type!r}")
        if not self.nodes or not set(self.nodes) <= set(NODES):
            raise ValueError(f"{self.name}: unknown nodes {self.nodes!r}")
        if self.default is None and self.type not in ("float", "float[]"):
            raise ValueError(f"{self.name}: only float and float[] rows can be unset (NaN, [])")


_ALL = LOOP_NODES
_P, _E, _C, _M = ("plant",), ("estimator",), ("controller",), ("monitor",)

PARAMETERS: tuple[Param, ...] = (
    # shared by the three loop nodes (config section /**)
    Param("model", "str", "single", "", False, _ALL, "pendulum: single, double or triple"),
    Param("cart_mass", "float", None, "kg", False, _ALL, "cart mass m0 (unset: model default)"),
    Param("link_masses", "float[]", None, "kg", False, _ALL, "link masses, bottom first"),
    Param("link_lengths", "float[]", None, "m", False, _ALL, "link lengths pivot to pivot"),
    Param("link_com", "float[]", None, "m", False, _ALL,
          "pivot to centre of mass (unset: L/2)"),
    Param("link_inertias", "float[]", None, "kg m^2", False, _ALL,
          "inertia about the centre of mass (unset: mL^2/12)"),
    Param("strict_parameters", "bool", False, "", False, NODES,
          "refuse to start (exit 2) on a parameter name this node does not declare"),
    Param("autostart", "bool", True, "", False, _ALL,
          "configure and activate at start (false: wait for the lifecycle services)"),
    Param("cart_friction", "float", None, "N s/m", False, _ALL,
          "viscous cart friction (unset: model default)"),
    Param("joint_friction", "float[]", None, "N m s/rad", False, _ALL,
          "viscous joint friction on the relative joint rates (unset: 0)"),
    Param("gravity", "float", STANDARD_GRAVITY, "m/s^2", False, _ALL, "gravity"),
    Param("measured", "str[]", ("cart_position",), "", False, _ALL,
          "measured channels: cart_position, poleK_angle, cart_velocity, poleK_velocity"),
    Param("control_rate", "float", 100.0, "Hz", False, _ALL, "control (sampling) rate"),
    Param("time_mode", "str", "realtime", "", False, _ALL, "realtime or lockstep"),
    Param("actuation_delay", "float", 0.0, "s", False, _ALL,
          "transport delay before a force takes effect, both time modes (set in /**: known "
          "to the design; in the plant's section only: unknown)"),
    Param("actuation", "str", "on_arrival", "", False, _ALL,
          "realtime: a force takes effect on_arrival (when the plant receives it) or "
          "next_tick (the tick after it arrives)"),
    Param("track_limit", "float", 0.0, "m", True, _ALL,
          "track end: |x| beyond it is the plant's failure and law mpc's soft bound (0: none)"),
    # plant
    Param("physics_rate", "float", None, "Hz", False, _P,
          "RK4 rate, a whole multiple of control_rate (unset: control_rate)"),
    Param("initial_state", "float[]", None, "m, rad, m/s, rad/s", True, _P,
          "x0 = [x, th1.., xdot, th1dot..], taken at start and at reset (unset: zeros)"),
    Param("Vd", "float[]", None, "units^2/s", True, _P,
          "true process noise intensity (diagonal n or full n^2; zeros allowed)"),
    Param("Vn", "float[]", None, "units^2", True, _P,
          "true measurement noise covariance per sample (zeros allowed)"),
    Param("seed", "int", 0, "", False, _P, "random seed (default_rng); reset re-seeds"),
    Param("force_limit", "float", 0.0, "N", True, _P, "actuator limit (0: none)"),
    Param("actuator_gain", "float", 1.0, "", False, _P,
          "applied force = actuator_gain x command, after force_limit"),
    Param("disturbance_duration", "float", 0.1, "s", False, _P,
          "how long a push on the disturbance topic is held"),
    Param("fall_angle", "float", 0.0, "rad", True, _P,
          "|theta| beyond this is a fall (0: none)"),
    Param("watchdog_timeout", "float", 0.2, "s", True, _P,
          "realtime: zero force once the newest force is older than this"),
    Param("lockstep_timeout", "float", 1.0, "s", True, _P,
          "lockstep: step with the last force after this long without one (wall time)"),
    Param("fall_policy", "str", "stop", "", True, _P,
          "stop (freeze, no force until reset) or continue"),
    Param("visualization_rate", "float", 30.0, "Hz", False, _P,
          "visualization markers per second of stamps (0: off)"),
    Param("observers", "int", 0, "", False, _P,
          "extra true_state subscribers (recorder, monitor) to wait for before sample 0"),
    # estimator
    Param("Vd", "float[]", None, "units^2/s", True, _E,
          "assumed process noise intensity (diagonal n or full n^2; unset: 1e-4)"),
    Param("Vn", "float[]", None, "units^2", True, _E,
          "assumed measurement noise covariance per sample (unset: 1e-4)"),
    Param("filter", "str", "kf", "", False, _E, "kf (linear, upright model) or ekf (nonlinear)"),
    Param("initial_estimate", "float[]", None, "m, rad, m/s, rad/s", True, _E,
          "prior x0 at (re)initialisation, measured channels from y (unset: zeros; "
          "th1 = 3.14 to start hanging)"),
    Param("reinit_gap", "float", 0.1, "s", True, _E,
          "re-initialise from the next measurement after a longer gap (>= 2 periods)"),
    # controller
    Param("Q", "float[]", None, "", True, _C,
          "LQR state weight, diagonal (n) or full row-major (n^2) (unset: per model)"),
    Param("R", "float[]", None, "", True, _C, "LQR input weight, 1 value (unset: 1)"),
    Param("integral", "str", "none", "", True, _C, "integral action: none, seed or lqi"),
    Param("K_I", "float[]", None, "", True, _C,
          "seed integral gains, one per state (unset: seed values)"),
    Param("Qi", "float", 1.0, "", True, _C,
          "LQI weight on the integral of the cart position error"),
    Param("setpoint", "float", 0.0, "m", True, _C,
          "cart position setpoint (also the setpoint topic)"),
    Param("force_limit", "float", 0.0, "N", True, _C,
          "saturation of the commanded force, with anti-windup (0: none)"),
    Param("design", "str", "discrete", "", True, _C,
          "LQR design: discrete (dlqr on the ZOH model) or continuous"),
    Param("mode", "str", "balance", "", False, _C,
          "balance, or swingup (energy swing-up, then balance; single pendulum only)"),
    Param("law", "str", "lqr", "", False, _C,
          "balance law: lqr (LQR/LQI, saturated) or mpc (constrained MPC on the same model)"),
    Param("mpc_horizon", "int", 20, "steps", True, _C, "law mpc: prediction horizon H"),
    Param("mpc_track_weight", "float", 1.0e4, "", True, _C,
          "law mpc: weight rho of the track bound's slack s, cost rho (s + s^2) per step"),
    Param("mpc_track_margin", "float", 0.01, "m", True, _C,
          "law mpc: the plan keeps |x| <= track_limit minus this (estimate and model error)"),
    Param("mpc_time_budget", "float", None, "s", True, _C,
          "law mpc, realtime: a longer solve falls back to saturated LQR (unset: half the "
          "period; lockstep: none)"),
    Param("mpc_solver", "str", "osqp", "", True, _C, "law mpc: QP solver, osqp or proxsuite"),
    Param("reset_gap", "float", 0.05, "s", True, _C,
          "clear the integrator when estimates resume after a longer gap (>= 2 periods)"),
    Param("swingup_energy_gain", "float", 5.0, "(m/s^2)/J", True, _C,
          "swing-up energy gain k of eq S2"),
    Param("swingup_accel_limit", "float", 2.5, "m/s^2", True, _C,
          "swing-up cart acceleration limit a_max of eq S2"),
    Param("swingup_centring_gain", "float", 0.5, "1/s^2", True, _C,
          "swing-up cart centring gain k_x of eq S2"),
    Param("swingup_centring_damping", "float", 1.5, "1/s", True, _C,
          "swing-up cart damping k_v of eq S2"),
    Param("swingup_catch_angle", "float", 0.0, "rad", True, _C,
          "catch set |th| < this (eq S3; 0 with catch_rate 0: automatic, from the balance "
          "loop's region of attraction)"),
    Param("swingup_catch_rate", "float", 0.0, "rad/s", True, _C,
          "catch set |thdot + slope th| < this (eq S3; 0: automatic)"),
    Param("swingup_catch_slope", "float", -1.0, "1/s", True, _C,
          "catch set slope (negative: w0 = sqrt(g h1 / D11))"),
    Param("swingup_release_factor", "float", 2.0, "", True, _C,
          "balance hands back to swing-up outside this multiple (>= 1) of the catch set"),
    Param("swingup_track_limit", "float", 0.0, "m", True, _C,
          "cart bound for the automatic catch set's region of attraction (0: none)"),
    Param("excitation", "str", "none", "", False, _C,
          "known test signal added to the force after the law: none, prbs or chirp "
          "(docs/identification.md)"),
    Param("excitation_amplitude", "float", 1.0, "N", False, _C, "test signal amplitude"),
    Param("excitation_band", "float[]", (0.2, 5.0), "Hz", False, _C,
          "[f_lo, f_hi] of the test signal (prbs: hold 1/(2 f_hi); chirp: sweep over 10 s)"),
    Param("excitation_seed", "int", 0, "", False, _C, "seed of the prbs"),
    # monitor (read at start)
    Param("refresh_rate", "float", 4.0, "Hz", False, _M, "screen refreshes per second"),
    Param("rate_window", "float", 1.0, "s", False, _M, "window of the topic rates"),
    Param("once", "bool", False, "", False, _M,
          "print one complete snapshot, then exit (also --once)"),
    Param("plain", "bool", False, "", False, _M,
          "one plain line per refresh instead of the screen (also --plain)"),
    Param("timeout", "float", 0.0, "s", False, _M,
          "with once: give up after this long (0: never; also --timeout)"),
)


def for_node(node: str) -> tuple[Param, ...]:
    """Return the rows that ``node`` declares, in table order.

    Parameters
    ----------
    node : str
        One of :data:`NODES`.

    Returns
    -------
    tuple of Param
        Shared rows (``/**``) and the node's own.

    Raises
    ------
    KeyError
        For an unknown node.
    """
    if node not in NODES:
        raise KeyError(f"unknown node {node!r}; nodes: {', '.join(NODES)}")
    return tuple(p for p in PARAMETERS if node in p.nodes)


def _defaults() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in PARAMETERS:
        if p.name in out and out[p.name] != p.default:
            raise ValueError(f"{p.name}: rows disagree on the default")
        out[p.name] = p.default
    return out


#: Default per parameter name (rows of one name in several nodes share it).
DEFAULTS: dict[str, Any] = _defaults()


def default(name: str) -> Any:
    """Return the schema default of ``name`` (``None``: unset, a core default applies).

    Parameters
    ----------
    name : str
        Parameter name of :data:`PARAMETERS`.

    Returns
    -------
    Any
        The default value, or None when unset.
    """
    return DEFAULTS[name]


def with_defaults(node: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Return ``values`` over the schema defaults of ``node``'s rows (what a node declares).

    Parameters
    ----------
    node : str
        One of :data:`NODES`.
    values : Mapping[str, Any]
        Parameter values by name (a params file's, a node's); they win over the defaults.

    Returns
    -------
    dict[str, Any]
        Every row of ``node`` (``None``: unset), then ``values``.
    """
    return {**{p.name: p.default for p in for_node(node)}, **values}


#: Parameters rclpy itself gives every node: never reported as unknown.
ROS_OWN = ("use_sim_time", "start_type_description_service")


def unknown_parameters(names: Iterable[str], node: str) -> list[str]:
    """One line per name in ``names`` that ``node`` does not declare, saying why.

    A name another node of the package reads says which node reads it; any other name says
    that no node declares it and gives the closest known name (:func:`difflib.get_close_matches`),
    so a typo (``Qq`` for ``Q``) is not silently the default.

    Parameters
    ----------
    names : Iterable[str]
        The parameter names the node was given (params files and ``-p``).
    node : str
        One of :data:`NODES`.

    Returns
    -------
    list[str]
        ``"<name>: <reason>"`` lines, sorted by name; empty when every name is known.
    """
    mine = {p.name for p in for_node(node)}
    readers: dict[str, list[str]] = {}
    for p in PARAMETERS:
        known = readers.setdefault(p.name, [])
        known.extend(n for n in p.nodes if n not in known)
    out = []
    for name in sorted(set(names)):
        if name in mine or name in ROS_OWN or name.startswith("qos_overrides."):
            continue
        if name in readers:
            out.append(f"{name}: read by the {' and '.join(readers[name])}, not by the "
                       f"{node}; set it in that node's section or in /**")
            continue
        close = difflib.get_close_matches(name, list(readers), n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        out.append(f"{name}: no node of invpend_ros declares it (ignored){hint}")
    return out


def _cell(p: Param) -> str:
    if p.default is None:
        return "unset"
    if isinstance(p.default, tuple):
        return "[" + ", ".join(map(str, p.default)) + "]"
    return str(p.default).lower() if isinstance(p.default, bool) else str(p.default)


def markdown_table() -> str:
    """Return the parameter table of docs/interface.md: a line per :data:`PARAMETERS` row.

    Returns
    -------
    str
        Markdown table with a header, ending in a newline.
    """
    lines = ["| node | name | type | default | unit | live | description |",
             "|---|---|---|---|---|---|---|"]
    for p in PARAMETERS:
        where = "/**" if p.nodes == LOOP_NODES else ", ".join(p.nodes)
        text = p.description.replace("|", "\\|")
        lines.append(f"| {where} | `{p.name}` | {p.type} | `{_cell(p)}` | {p.unit} | "
                     f"{'yes' if p.live else 'no'} | {text} |")
    return "\n".join(lines) + "\n"
