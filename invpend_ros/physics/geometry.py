"""The pendulum's frames, joints and drawn shapes in 3-D (ROS-free; URDF, markers, Foxglove).

World frame (REP 103): ``x`` along the track (the model's x), ``z`` up (the model's vertical
``y``), ``y`` out of the plane of motion.  The frame ``cart`` sits on the cart's pivot, at
height 0, so a point of the model's plane (x, y) is the world point (x, 0, y).

A rotation by θ about +y maps the up vector (0, 0, 1) to (sin θ, 0, cos θ): the link's top
moves towards +x for θ > 0, as in ``model.py``.  The end of link i is therefore

    p_0 = (x_cart, 0, 0),   p_i = p_{i−1} + L_i (sin θ_i, 0, cos θ_i)        (model.py, x_i, y_i)

The model's angles are absolute; a serial chain of joints adds them up, so the frame at the
end of link i−1 is first turned back by −θ_{i−1} (joint ``pole<i>_level``, a mimic of
``pole<i−1>`` with multiplier −1) before joint ``pole<i>`` turns it by θ_i.  Every joint's
position is then the JointState value of its name (``cart``, ``pole1`` …) and the levelling
joints follow from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from invpend_ros.physics.model import CartPendulum

#: Cart travel bound used where no ``track_limit`` is set (a URDF prismatic joint needs one), m.
UNBOUNDED_TRACK = 1000.0
#: RGBA colours shared by the URDF, the RViz markers and the Foxglove scene.
COLOURS = {"cart": (0.2, 0.4, 0.8, 1.0), "pole": (0.9, 0.5, 0.1, 1.0),
           "force": (0.85, 0.1, 0.1, 1.0), "track": (0.5, 0.5, 0.5, 1.0),
           "setpoint": (0.1, 0.7, 0.2, 1.0)}


@dataclass(frozen=True)
class Shapes:
    """
    Sizes drawn for the cart (box) and the links (cylinders), in m, scaled to the model.

    Parameters
    ----------
    cart_size : tuple of float
        The cart box's (x, y, z) extent.
    pole_radius : float
        The links' cylinder radius.
    """

    cart_size: tuple[float, float, float]
    pole_radius: float


@dataclass(frozen=True)
class Joint:
    """
    One joint of the kinematic chain (the URDF's ``<joint>``).

    Parameters
    ----------
    name : str
        The joint's name (a JointState name, or ``pole<K>_level`` / ``_tip``).
    kind : str
        ``fixed``, ``prismatic`` (along +x) or ``continuous`` (about +y).
    parent, child : str
        The frames it connects.
    origin : tuple of float
        The child's offset in the parent frame at joint position 0 (m).
    mimic : str or None
        The joint whose position, times −1, this one takes (``None``: its own value).
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mimic: str | None = None


@dataclass(frozen=True)
class Body:
    """
    A drawn solid in the world frame.

    Parameters
    ----------
    name : str
        ``cart`` or ``pole<K>``.
    kind : str
        ``box`` or ``cylinder`` (axis along its local z).
    position : numpy.ndarray
        Its centre (m).
    quaternion : tuple of float
        Its orientation (x, y, z, w).
    size : tuple of float
        Its (x, y, z) extent (m; a cylinder's diameter twice, then its length).
    """

    name: str
    kind: str
    position: np.ndarray
    quaternion: tuple[float, float, float, float]
    size: tuple[float, float, float]


def shapes(model: CartPendulum) -> Shapes:
    """
    Sizes drawn for ``model``, proportional to the total link length Σ L_i.

    Parameters
    ----------
    model : CartPendulum
        The model drawn.

    Returns
    -------
    Shapes
        Cart box 0.3 × 0.15 × 0.1 Σ L_i, link radius 0.02 Σ L_i.
    """
    s = float(sum(model.link_lengths))
    return Shapes(cart_size=(0.3 * s, 0.15 * s, 0.1 * s), pole_radius=0.02 * s)


def pitch_quaternion(theta: float) -> tuple[float, float, float, float]:
    """
    Return the quaternion of a turn about +y.

    Parameters
    ----------
    theta : float
        The angle θ (rad).

    Returns
    -------
    tuple of float
        (x, y, z, w) = (0, sin θ/2, 0, cos θ/2).
    """
    return (0.0, math.sin(theta / 2.0), 0.0, math.cos(theta / 2.0))


def link_ends(model: CartPendulum, q: Sequence[float]) -> np.ndarray:
    """
    World positions of the pivot and of the link ends (module docstring, model.py's x_i, y_i).

    Parameters
    ----------
    model : CartPendulum
        The model drawn.
    q : sequence of float
        Generalised coordinates [x, θ1 … θN] (m, rad; absolute angles from the upright).

    Returns
    -------
    numpy.ndarray
        p_0 (pivot) … p_N (end of link N), shape ``(N + 1, 3)``.
    """
    q = np.asarray(q, dtype=float)
    th = q[1:model.n_q]
    L = np.asarray(model.link_lengths)
    steps = np.stack([L * np.sin(th), np.zeros_like(th), L * np.cos(th)], axis=-1)
    start = np.array([[q[0], 0.0, 0.0]])
    return np.concatenate([start, start + np.cumsum(steps, axis=0)])


def bodies(model: CartPendulum, q: Sequence[float]) -> list[Body]:
    """
    Return the solids drawn at configuration ``q``.

    Parameters
    ----------
    model : CartPendulum
        The model drawn.
    q : sequence of float
        Generalised coordinates [x, θ1 … θN] (m, rad; absolute angles from the upright).

    Returns
    -------
    list of Body
        The cart box (top face at the pivot), then one cylinder per link (world frame).
    """
    ends = link_ends(model, q)
    look = shapes(model)
    cart = Body("cart", "box", ends[0] - [0.0, 0.0, look.cart_size[2] / 2],
                (0.0, 0.0, 0.0, 1.0), look.cart_size)
    d = 2 * look.pole_radius
    poles = [Body(f"pole{i + 1}", "cylinder", (ends[i] + ends[i + 1]) / 2,
                  pitch_quaternion(float(q[i + 1])), (d, d, float(model.link_lengths[i])))
             for i in range(model.n_links)]
    return [cart] + poles


def force_arrow(model: CartPendulum, q: Sequence[float], u: float,
                scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Start and end of the force arrow: from the cart's centre along x by ``scale`` · u.

    Parameters
    ----------
    model : CartPendulum
        The model drawn.
    q : sequence of float
        Generalised coordinates [x, θ1 … θN] (m, rad; absolute angles from the upright).
    u : float
        The force on the cart (N).
    scale : float, optional
        Arrow length per force, m/N; by default Σ L_i / 20 N (a 20 N force is as long as
        the pendulum).

    Returns
    -------
    tuple of numpy.ndarray
        (start, end) in the world frame.
    """
    if scale is None:
        scale = sum(model.link_lengths) / 20.0
    start = link_ends(model, q)[0] - [0.0, 0.0, shapes(model).cart_size[2] / 2]
    return start, start + [scale * float(u), 0.0, 0.0]


def rail_height(model: CartPendulum) -> float:
    """
    Height of the track (the cart's bottom face) in the world frame.

    Parameters
    ----------
    model : CartPendulum
        The model drawn.

    Returns
    -------
    float
        z of the rail (m, negative: below the pivot).
    """
    return -shapes(model).cart_size[2]


def track_lines(model: CartPendulum, track_limit: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """
    Segments of the track ±track_limit and of its two end stops (up to the pivot height).

    Parameters
    ----------
    model : CartPendulum
        The model drawn.
    track_limit : float
        Cart travel bound (m); ≤ 0: no limit.

    Returns
    -------
    list of tuple of numpy.ndarray
        (start, end) of the rail and of each end stop; empty without a limit.
    """
    if track_limit <= 0:
        return []
    z = rail_height(model)
    ends = [np.array([s * track_limit, 0.0, z]) for s in (-1.0, 1.0)]
    return [(ends[0], ends[1])] + [(e, e + [0.0, 0.0, -z]) for e in ends]


def setpoint_position(model: CartPendulum, setpoint: float) -> np.ndarray:
    """
    Where the cart's setpoint is drawn.

    Parameters
    ----------
    model : CartPendulum
        The model drawn.
    setpoint : float
        The cart position setpoint (m).

    Returns
    -------
    numpy.ndarray
        The point on the track at x = setpoint.
    """
    return np.array([float(setpoint), 0.0, rail_height(model)])


def chain(model: CartPendulum) -> list[Joint]:
    """
    Joints from ``world`` to every ``pole<K>_tip`` frame (see the module docstring).

    Parameters
    ----------
    model : CartPendulum
        The model drawn.

    Returns
    -------
    list of Joint
        ``base``, ``cart``, then per link ``pole<K>_level`` (from K = 2), ``pole<K>`` and
        ``pole<K>_tip``.
    """
    joints = [Joint("base", "fixed", "world", "base_link"),
              Joint("cart", "prismatic", "base_link", "cart")]
    parent = "cart"
    for k in range(1, model.n_links + 1):
        if k > 1:
            joints.append(Joint(f"pole{k}_level", "continuous", parent, f"pole{k}_level",
                                mimic=f"pole{k - 1}"))
            parent = f"pole{k}_level"
        joints.append(Joint(f"pole{k}", "continuous", parent, f"pole{k}"))
        joints.append(Joint(f"pole{k}_tip", "fixed", f"pole{k}", f"pole{k}_tip",
                            origin=(0.0, 0.0, float(model.link_lengths[k - 1]))))
        parent = f"pole{k}_tip"
    return joints


def joint_transforms(model: CartPendulum, q: Sequence[float]
                     ) -> list[tuple[Joint, np.ndarray, tuple[float, float, float, float]]]:
    """
    Each joint of :func:`chain` with its child's pose in the parent frame at ``q``.

    Parameters
    ----------
    model : CartPendulum
        The model drawn.
    q : sequence of float
        Generalised coordinates [x, θ1 … θN] (m, rad; absolute angles from the upright).

    Returns
    -------
    list of tuple
        (joint, translation (m), quaternion (x, y, z, w)) per joint.
    """
    value = dict(zip(model.joint_names(), np.asarray(q, dtype=float).tolist()))
    out = []
    for joint in chain(model):
        t = np.array(joint.origin)
        rot = (0.0, 0.0, 0.0, 1.0)
        if joint.kind == "prismatic":
            t = t + [value[joint.name], 0.0, 0.0]
        elif joint.kind == "continuous":
            rot = pitch_quaternion(-value[joint.mimic] if joint.mimic else value[joint.name])
        out.append((joint, t, rot))
    return out
