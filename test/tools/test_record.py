"""Per-step table, CSV and MCAP round trips from in-process ROS messages."""

import json
import math
import os
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from mcap_ros2._dynamic import serialize_dynamic
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from invpend_ros.tools.harness_parts import mcap_io
from invpend_ros.tools.harness_parts import recorder as r
from invpend_ros.tools.harness_parts import table as tb

T_NS = 10_000_000  # 100 Hz


def _stamp(msg, ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)


def _joint_state(ns, pos, vel, effort=()):
    m = JointState(name=["cart", "pole1"], position=list(pos), velocity=list(vel),
                   effort=list(effort))
    _stamp(m, ns)
    return m


def _samples(steps=20, origin=0, drop_cov_at=5):
    """Messages as the nodes would send them (true, meas, estimate, cov, force)."""
    out = {k: [] for k in r.message_types()}
    wall = 1_700_000_000_000_000_000
    for k in range(steps):
        ns = origin + k * T_NS
        x = [0.01 * k, 0.1 - 0.004 * k, 0.01, -0.4]
        pub = wall + k * T_NS
        out["true_state"].append(r.Sample(pub + 100_000, pub, _joint_state(
            ns, x[:2], x[2:], [float(k), 0.0])))
        meas = _joint_state(ns, [x[0] + 0.001, float("nan")], [])
        meas.name = ["cart"]
        meas.position = [x[0] + 0.001]
        out["measurement"].append(r.Sample(pub + 120_000, pub + 10_000, meas))
        est = _joint_state(ns, [x[0] + 0.002, x[1] - 0.001], [x[2], x[3] + 0.01])
        out["state_estimate"].append(r.Sample(pub + 400_000, pub + 300_000, est))
        if k != drop_cov_at:
            cov = Float64MultiArray(data=list(np.diag([1.0, 2.0, 3.0, 4.0]).ravel() * (k + 1)))
            cov.layout.dim = [MultiArrayDimension(label="rows", size=4, stride=16),
                              MultiArrayDimension(label="cols", size=4, stride=4)]
            out["state_covariance"].append(r.Sample(pub + 410_000, pub + 301_000, cov))
        f = WrenchStamped()
        _stamp(f, ns)
        f.header.frame_id = "cart"
        f.wrench.force.x = -2.0 * k
        out["force"].append(r.Sample(pub + 900_000, pub + 800_000, f))
    out["setpoint"].append(r.Sample(wall + 10 * T_NS + 1, wall + 10 * T_NS, Float64(data=0.5)))
    d = DiagnosticArray()
    d.status = [DiagnosticStatus(level=b"\x00", name="plant: loop", message="ok",
                                 values=[KeyValue(key="latency_p50_us", value="812.5")])]
    out["/diagnostics"].append(r.Sample(wall + 5, wall + 4, d))
    return out


def test_table_joins_by_stamp():
    samples = _samples()
    # out-of-order arrival and a duplicate must not matter
    samples["state_estimate"].reverse()
    samples["true_state"].append(samples["true_state"][3])
    table = tb.build_table(samples, setpoint=0.0)
    assert tb.table_state_names(table) == ["cart_position", "pole1_angle", "cart_velocity",
                                           "pole1_velocity"]
    assert np.allclose(table["t"], np.arange(20) * 0.01)
    assert np.allclose(table["true_pole1_angle"], 0.1 - 0.004 * np.arange(20))
    assert np.allclose(table["est_cart_position"] - table["true_cart_position"], 0.002)
    assert np.allclose(table["meas_cart_position"] - table["true_cart_position"], 0.001)
    assert "meas_pole1_angle" not in table
    assert np.allclose(table["force"], -2.0 * np.arange(20))
    assert np.allclose(table["applied_force"], np.arange(20))
    var = table["var_pole1_velocity"]
    assert np.isnan(var[5])
    assert np.allclose(np.delete(var, 5), 4.0 * np.delete(np.arange(20) + 1, 5))
    assert np.allclose(table["latency_ms"], 0.89)  # force recv − measurement publish
    assert np.allclose(table["setpoint"][:10], 0.0) and np.allclose(table["setpoint"][10:], 0.5)
    assert np.allclose(table["wall_t"], np.arange(20) * 0.01)


def test_table_origin_for_wall_stamps_and_empty():
    table = tb.build_table(_samples(origin=1_700_000_000_000_000_000))
    assert table["t"][0] == 0.0 and table["t"][-1] == pytest.approx(0.19)
    empty = tb.build_table({})
    assert empty["t"].size == 0 and "true_pole1_angle" in empty


def test_csv_round_trip(tmp_path):
    table = tb.build_table(_samples(origin=1_700_000_000_123_456_789))
    path = tb.write_csv(tmp_path / "run.csv", table)
    back = tb.read_csv(path)
    assert list(back) == list(table)
    assert back["stamp_ns"].dtype == np.int64
    assert np.array_equal(back["stamp_ns"], table["stamp_ns"])
    for c in table:
        assert np.allclose(back[c], table[c], equal_nan=True, rtol=0, atol=0), c


@pytest.mark.parametrize("use_files", [True, False])
def test_msgdef_encodes_like_rclpy(use_files):
    samples = _samples()
    for key, msg_type in r.message_types().items():
        name, text = mcap_io.msgdef_text(msg_type, use_files=use_files)
        assert name.count("/") == 2
        encode = serialize_dynamic(name, text)[name]
        for s in samples[key][:3]:
            data = encode(mcap_io.to_plain(s.msg))
            # byte-identical up to CDR padding: rclpy decodes it back to an equal message
            assert len(data) <= len(serialize_message(s.msg))
            back = deserialize_message(data, msg_type)
            assert _same(back, s.msg), key


def _same(a, b):
    if hasattr(a, "get_fields_and_field_types"):
        return all(_same(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types())
    if isinstance(a, (list, tuple)) or hasattr(a, "typecode"):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def test_mcap_round_trip(tmp_path):
    samples = _samples()
    names = {"true_state": "/ns/true_state"}
    path = mcap_io.write_mcap(tmp_path / "run.mcap", samples, names, {"time_mode": "lockstep"})
    got = list(mcap_io.read_mcap(path))
    assert len(got) == sum(len(v) for v in samples.values())
    logs = [g[1] for g in got]
    assert logs == sorted(logs)
    topics = {g[0] for g in got}
    assert topics == {"/ns/true_state", "/measurement", "/state_estimate", "/state_covariance",
                      "/force", "/setpoint", "/diagnostics"}
    forces = [g for g in got if g[0] == "/force"]
    assert [f[3].wrench.force.x for f in forces] == [-2.0 * k for k in range(20)]
    assert forces[0][3].header.frame_id == "cart"
    assert forces[0][2] == samples["force"][0].source_ns
    assert forces[0][1] == samples["force"][0].recv_ns
    true = [g[3] for g in got if g[0] == "/ns/true_state"]
    assert list(true[4].position) == list(samples["true_state"][4].msg.position)
    assert true[4].header.stamp.nanosec == 4 * T_NS
    diag = [g[3] for g in got if g[0] == "/diagnostics"][0]
    assert diag.status[0].values[0].key == "latency_p50_us"
    assert diag.status[0].level == 0
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        meta = list(make_reader(f).iter_metadata())
    assert meta[0].metadata == {"time_mode": "lockstep"}


@pytest.mark.ros
def test_recorder_node_receives_in_process(monkeypatch):
    """The recorder subscribes with the contract's QoS and keeps DDS timestamps."""
    from support.nodes import fresh_namespace
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))  # set by conftest
    ns = fresh_namespace()
    try:
        rec = r.make_recorder(ctx, "lockstep", namespace=ns)
        pub_node = rclpy.create_node("fake_plant", namespace=ns, context=ctx)
        pub = pub_node.create_publisher(JointState, "true_state", r.loop_qos("lockstep"))
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rec)
        ex.add_node(pub_node)
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        for k in range(5):
            pub.publish(_joint_state(k * T_NS, [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]))
        while len(rec.samples["true_state"]) < 5 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        got = rec.samples["true_state"]
        assert len(got) == 5
        assert all(s.source_ns > 0 and s.recv_ns >= s.source_ns for s in got)
        assert rec.topic_names["true_state"] == f"{ns}/true_state"
        assert rec.topic_names["/diagnostics"] == "/diagnostics"
        json.dumps({k: len(v) for k, v in rec.samples.items()})
        ex.shutdown()
        rec.destroy_node()
        pub_node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_plot_cli_redraws_from_csv(tmp_path, capsys):
    """``plot run.csv -o fig.png`` draws a PNG (force limit and verdict from summary.json)."""
    from invpend_ros.tools import plot
    table = tb.build_table(_samples(steps=300))
    csv_path = tb.write_csv(tmp_path / "run.csv", table)
    (tmp_path / "summary.json").write_text(json.dumps({"force_limit": 50.0, "stabilised": True}))
    assert plot.main([str(csv_path), "-o", str(tmp_path / "fig.png")]) == 0
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"
    assert plot.main([str(csv_path)]) == 0 and (tmp_path / "run.png").is_file()
    assert plot.main([str(tmp_path / "missing.csv")]) == 1
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    assert plot.main([str(tmp_path / "other.csv")]) == 1
    assert "not a run CSV" in capsys.readouterr().err


def test_table_has_the_applied_disturbance():
    """applied_disturbance goes to its step's row (stamp); steps without a push hold 0."""
    samples = _samples()
    for k, (force, torque) in {3: (20.0, 0.0), 4: (5.0, -1.5)}.items():
        w = WrenchStamped()
        _stamp(w, k * T_NS)
        w.wrench.force.x, w.wrench.torque.z = force, torque
        samples["applied_disturbance"].append(r.Sample(1, 1, w))
    table = tb.build_table(samples)
    expected = np.zeros(20)
    expected[3], expected[4] = 20.0, 5.0
    assert np.array_equal(table["disturbance_force"], expected)
    assert table["disturbance_torque"][4] == -1.5 and np.count_nonzero(
        table["disturbance_torque"]) == 1
    assert np.array_equal(tb.build_table(_samples())["disturbance_force"], np.zeros(20))


@pytest.mark.ros
@pytest.mark.parametrize("mode", ("lockstep", "realtime"))
def test_recorder_ends_the_record_at_a_new_run_of_the_plant(monkeypatch, mode):
    """A restarted plant (a new true_state writer) ends the record: one record, one run.

    Lockstep the new run's stamps restart at 0; realtime they go on forward (the new plant's
    clock), so only the new writer tells.  Nothing of the new run is kept.
    """
    from support.nodes import fresh_namespace
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))  # set by conftest
    ns = fresh_namespace()
    origin = 0 if mode == "lockstep" else 1_800_000_000 * 10 ** 9
    try:
        rec = r.make_recorder(ctx, mode, namespace=ns, period_ns=T_NS)
        pub_node = rclpy.create_node("fake_plant", namespace=ns, context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rec)
        ex.add_node(pub_node)
        deadline = time.monotonic() + 20

        def run_of(first, steps):
            pub = pub_node.create_publisher(JointState, "true_state", r.loop_qos(mode))
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
            for k in range(first, first + steps):
                pub.publish(_joint_state(origin + k * T_NS, [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]))
            return pub
        old = run_of(0, 5)
        while len(rec.samples["true_state"]) < 5 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert rec.new_run is None
        pub_node.destroy_publisher(old)   # the plant died; a new one starts
        run_of(0 if mode == "lockstep" else 500, 5)
        while rec.new_run is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        ex.spin_once(timeout_sec=0.2)
        assert rec.new_run is not None and "record ended" in rec.new_run, rec.new_run
        stamps = [s.msg.header.stamp.nanosec for s in rec.samples["true_state"]]
        assert len(stamps) == 5 and stamps == sorted(stamps), stamps
        ex.shutdown()
        rec.destroy_node()
        pub_node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
