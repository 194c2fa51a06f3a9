"""URDF robot description of the cart-pendulum model (ROS-free).

The kinematic chain is :func:`invpend_ros.physics.geometry.chain`: ``world`` → ``base_link``
(fixed) → ``cart`` (prismatic along x, limits ±``track_limit``) → ``pole1`` (continuous about y, θ1
from the upward vertical, positive towards +x) → ``pole1_tip`` (fixed, at L1) → ``pole2_level``
(mimic of ``pole1``, multiplier −1, which undoes θ1 because the model's angles are absolute) →
``pole2`` → … → ``poleN_tip``.  The joints ``cart``, ``pole1`` … ``poleN`` carry the names and
values of the ``true_state`` JointState, so ``robot_state_publisher`` drives it directly.

Link ``poleK`` has mass m_K, its centre of mass at l_K along the link and the inertia I_K about
the axis of rotation (y) and about x, ~0 about the link's own axis (a thin rod); the cart has
m_0 and the inertia of a solid box of the drawn size.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from invpend_ros.physics.geometry import COLOURS, UNBOUNDED_TRACK, Joint, chain, shapes
from invpend_ros.physics.model import CartPendulum

#: Effort limit written where no ``force_limit`` is known, N (URDF needs one).
UNBOUNDED_EFFORT = 1e6


def _xyz(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _inertial(link: ET.Element, mass: float, com: tuple[float, float, float],
              diag: tuple[float, float, float]) -> None:
    node = ET.SubElement(link, "inertial")
    ET.SubElement(node, "origin", xyz=_xyz(com), rpy="0 0 0")
    ET.SubElement(node, "mass", value=f"{mass:.9g}")
    ixx, iyy, izz = (f"{v:.9g}" for v in diag)
    ET.SubElement(node, "inertia", ixx=ixx, ixy="0", ixz="0", iyy=iyy, iyz="0", izz=izz)


def _visual(link: ET.Element, xyz: tuple[float, float, float], shape: str, colour: str,
            **size: str) -> None:
    node = ET.SubElement(link, "visual")
    ET.SubElement(node, "origin", xyz=_xyz(xyz), rpy="0 0 0")
    ET.SubElement(ET.SubElement(node, "geometry"), shape, **size)
    ET.SubElement(ET.SubElement(node, "material", name=colour), "color",
                  rgba=_xyz(COLOURS[colour]))


def _links(robot: ET.Element, model: CartPendulum, joints: list[Joint]) -> None:
    look = shapes(model)
    a, b, c = look.cart_size
    cart = ET.SubElement(robot, "link", name="cart")
    m0 = model.cart_mass
    _inertial(cart, m0, (0.0, 0.0, -c / 2),
              (m0 * (b * b + c * c) / 12, m0 * (a * a + c * c) / 12, m0 * (a * a + b * b) / 12))
    _visual(cart, (0.0, 0.0, -c / 2), "box", "cart", size=_xyz(look.cart_size))
    for k in range(model.n_links):
        link = ET.SubElement(robot, "link", name=f"pole{k + 1}")
        L, inertia = model.link_lengths[k], model.link_inertias[k]
        _inertial(link, model.link_masses[k], (0.0, 0.0, model.link_com[k]),
                  (inertia, inertia, 0.0))
        _visual(link, (0.0, 0.0, L / 2), "cylinder", "pole",
                radius=f"{look.pole_radius:.9g}", length=f"{L:.9g}")
    drawn = {"cart"} | {f"pole{k + 1}" for k in range(model.n_links)}
    for name in ["world"] + [j.child for j in joints if j.child not in drawn]:
        ET.SubElement(robot, "link", name=name)


def _joint(robot: ET.Element, joint: Joint, track: float, effort: float) -> None:
    node = ET.SubElement(robot, "joint", name=joint.name, type=joint.kind)
    ET.SubElement(node, "parent", link=joint.parent)
    ET.SubElement(node, "child", link=joint.child)
    ET.SubElement(node, "origin", xyz=_xyz(joint.origin), rpy="0 0 0")
    if joint.kind == "prismatic":
        ET.SubElement(node, "axis", xyz="1 0 0")
        ET.SubElement(node, "limit", lower=f"{-track:.9g}", upper=f"{track:.9g}",
                      effort=f"{effort:.9g}", velocity="1e3")
    elif joint.kind == "continuous":
        ET.SubElement(node, "axis", xyz="0 1 0")
    if joint.mimic:
        ET.SubElement(node, "mimic", joint=joint.mimic, multiplier="-1", offset="0")


def urdf_xml(model: CartPendulum, track_limit: float = 0.0, force_limit: float = 0.0,
             name: str = "invpend") -> str:
    """URDF of ``model`` as an XML string (robot ``name``; see the module docstring).

    Parameters
    ----------
    model : CartPendulum
        The plant's model (``config.model_from_params``).
    track_limit : float
        Cart travel bound ±track_limit in m; 0 writes ±:data:`geometry.UNBOUNDED_TRACK`.
    force_limit : float
        Effort limit of the cart joint in N; 0 writes :data:`UNBOUNDED_EFFORT`.
    name : str
        The robot's name.

    Returns
    -------
    str
        The URDF document: links with the inertials of seed 000 §2.1 (mass m_i, centre of
        mass l_i along the link, inertia I_i), the prismatic cart and revolute pole joints.
    """
    track = track_limit if track_limit > 0 else UNBOUNDED_TRACK
    effort = force_limit if force_limit > 0 else UNBOUNDED_EFFORT
    robot = ET.Element("robot", name=name)
    joints = chain(model)
    _links(robot, model, joints)
    for joint in joints:
        _joint(robot, joint, track, effort)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _read_inertial(link: ET.Element) -> tuple[float, float, float]:
    """(mass, centre-of-mass height along the link, inertia about y) of a URDF link."""
    node = link.find("inertial")
    z = float(node.find("origin").get("xyz").split()[2])
    return float(node.find("mass").get("value")), z, float(node.find("inertia").get("iyy"))


def model_from_urdf(xml: str) -> CartPendulum:
    """Read back the masses and geometry of a URDF written by :func:`urdf_xml`.

    Friction and gravity are not in a URDF: the model has none and standard gravity (for a
    viewer that only draws it, such as the monitor's Foxglove view fed ``robot_description``).

    Parameters
    ----------
    xml : str
        A URDF document.

    Returns
    -------
    CartPendulum
        The cart mass, link masses, lengths, centres of mass and inertias it describes.

    Raises
    ------
    ValueError
        If ``xml`` is not such a URDF (no links ``cart``, ``pole1`` … with inertials and
        ``poleK_tip`` joints).
    """
    try:
        robot = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise ValueError(f"robot_description: not XML ({exc})") from None
    links = {e.get("name"): e for e in robot.iter("link")}
    joints = {e.get("name"): e for e in robot.iter("joint")}
    n = 0
    while f"pole{n + 1}" in links:
        n += 1
    if n == 0 or "cart" not in links:
        raise ValueError("robot_description: no links cart and pole1 (not an invpend URDF)")
    try:
        m, lc, inertia = zip(*(_read_inertial(links[f"pole{k}"]) for k in range(1, n + 1)))
        lengths = tuple(float(joints[f"pole{k}_tip"].find("origin").get("xyz").split()[2])
                        for k in range(1, n + 1))
        cart_mass = _read_inertial(links["cart"])[0]
    except (KeyError, AttributeError, IndexError, ValueError) as exc:
        raise ValueError(f"robot_description: incomplete invpend URDF ({exc!r})") from None
    return CartPendulum(cart_mass, m, lengths, lc, inertia)
