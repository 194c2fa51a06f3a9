"""visualization MarkerArray: positions against the model's kinematics (model.py docstring)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from visualization_msgs.msg import Marker

from invpend_ros.physics.model import default_model
from invpend_ros.nodes.viewers.markers import marker_array


def _ends(model, q):
    """Pivot and link ends from model.py: x += L sin θ, height += L cos θ (world z)."""
    pts = [np.array([q[0], 0.0, 0.0])]
    for L, th in zip(model.link_lengths, q[1:]):
        pts.append(pts[-1] + [L * math.sin(th), 0.0, L * math.cos(th)])
    return pts


def _xyz(p):
    return np.array([p.x, p.y, p.z])


def _by_type(array, kind):
    return [m for m in array.markers if m.type == kind]


@pytest.mark.parametrize('n', [1, 2, 3])
def test_links_span_the_model_link_ends(n):
    """Each link cylinder runs from the end of the link below to its own end, length L_i."""
    model = default_model(n)
    q = np.r_[0.4, np.linspace(0.3, -1.2, n)]
    x = np.r_[q, np.zeros(n + 1)]
    array = marker_array(model, x, 0.0, 0.0, 0.0, 0)
    ends = _ends(model, q)
    poles = _by_type(array, Marker.CYLINDER)
    assert len(poles) == n
    for i, m in enumerate(poles):
        o = m.pose.orientation
        axis = Rotation.from_quat([o.x, o.y, o.z, o.w]).apply([0.0, 0.0, 1.0])
        centre = _xyz(m.pose.position)
        half = m.scale.z / 2 * axis
        np.testing.assert_allclose(centre - half, ends[i], atol=1e-12)
        np.testing.assert_allclose(centre + half, ends[i + 1], atol=1e-12)
        assert m.scale.z == pytest.approx(model.link_lengths[i])
    (cart,) = _by_type(array, Marker.CUBE)
    assert cart.pose.position.x == pytest.approx(0.4)
    assert cart.pose.position.z + cart.scale.z / 2 == pytest.approx(0.0)  # top face at the pivot


@pytest.mark.parametrize('u', [-7.0, 0.0, 12.5])
def test_force_arrow_length_scales_with_force(u):
    """The arrow starts at the cart and points along x by force_scale · u."""
    model = default_model(1)
    x = np.array([-0.3, 0.1, 0.0, 0.0])
    (arrow,) = _by_type(marker_array(model, x, u, 0.0, 0.0, 0, force_scale=0.05), Marker.ARROW)
    start, end = (_xyz(p) for p in arrow.points)
    assert start[0] == pytest.approx(-0.3)
    np.testing.assert_allclose(end - start, [0.05 * u, 0.0, 0.0], atol=1e-12)


def test_track_limits_and_setpoint():
    """Track segment ±track_limit, two end stops, setpoint on the track; none without a limit."""
    model = default_model(2)
    x = np.zeros(6)
    array = marker_array(model, x, 1.0, 0.8, 0.25, 0)
    (track,) = _by_type(array, Marker.LINE_LIST)
    pts = np.array([_xyz(p) for p in track.points])
    assert len(pts) == 6
    assert sorted(set(np.round(pts[:, 0], 12))) == [-0.8, 0.8]
    (dot,) = _by_type(array, Marker.SPHERE)
    assert dot.pose.position.x == pytest.approx(0.25)
    assert dot.pose.position.z == pytest.approx(pts[0, 2])  # on the rail
    assert not _by_type(marker_array(model, x, 1.0, 0.0, 0.25, 0), Marker.LINE_LIST)


def test_header_ids_and_actions():
    """Every marker carries the stamp and frame, a unique id in one namespace, action ADD."""
    model = default_model(3)
    array = marker_array(model, np.zeros(8), 2.0, 1.0, 0.0, 12_345_000_000_007, frame='odom')
    ids = [m.id for m in array.markers]
    assert len(ids) == len(set(ids)) == 3 + 4
    for m in array.markers:
        assert (m.header.frame_id, m.header.stamp.sec, m.header.stamp.nanosec) == \
            ('odom', 12_345, 7)
        assert m.action == Marker.ADD and m.ns == 'invpend'
        o = m.pose.orientation
        assert o.x ** 2 + o.y ** 2 + o.z ** 2 + o.w ** 2 == pytest.approx(1.0)


def test_throttle_follows_stamps():
    """At 30 Hz over a 100 Hz loop: every 4th sample (≥ 1/30 s of stamps since the last)."""
    from invpend_ros.nodes.viewers.markers import Throttle

    throttle = Throttle(30.0)
    period = 10_000_000
    due = [k for k in range(13) if throttle.due(k * period)]
    # due every 33.33 ms of stamps: the first sample at or after 0, 33.3, 66.7, 100 ms
    assert due == [0, 4, 7, 10]
    after_pause = Throttle(30.0)
    assert after_pause.due(0) and after_pause.due(500_000_000)  # a jump restarts the schedule
    assert not after_pause.due(510_000_000) and after_pause.due(540_000_000)
    assert not any(Throttle(0.0).due(k * period) for k in range(5))
    with pytest.raises(ValueError, match='^visualization_rate: must be >= 0'):
        Throttle(-1.0)
