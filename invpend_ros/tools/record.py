"""
Record a run: the in-process recorder node, the per-step table, and the CSV / MCAP files.

The :class:`Recorder` node keeps every received message with its DDS source (publish) and
receive timestamps.  :func:`build_table` joins them into one row per control step, keyed by the
``true_state`` stamp t_k (``measurement``, ``state_estimate`` and ``force`` carry the same stamp
per ``docs/interface.md``; a ``state_covariance``, which has no header, belongs to the
``state_estimate`` published just before it by the same node).  :func:`write_mcap` stores the raw
messages with the ``mcap-ros2-support`` writer; :func:`read_mcap` decodes them back.
"""

from __future__ import annotations

import csv
import importlib
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

LOOP_TOPICS = ("true_state", "measurement", "state_estimate", "state_covariance", "force")
OTHER_TOPICS = ("setpoint", "/diagnostics")
SEP = "=" * 80
_PRIMITIVE = {"double": "float64", "float": "float32", "octet": "byte", "boolean": "bool",
              "long double": "float64"}


@dataclass
class Sample:
    """One received message with its DDS source (publish) and receive times in ns."""

    recv_ns: int
    source_ns: int
    msg: Any


def stamp_ns(stamp: Any) -> int:
    """Convert a ``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def loop_qos(time_mode: str, depth: int = 100) -> Any:
    """
    Return the recorder's QoS for the loop topics (reliability per contract §QoS).

    realtime: BEST_EFFORT, VOLATILE; lockstep: RELIABLE, VOLATILE.  The contract's KEEP_LAST
    depth (1 realtime, 10 lockstep) is the nodes' choice; a reader's depth does not take part
    in QoS matching, so the recorder keeps a deeper queue (``depth``) and loses nothing in a
    burst without changing what the nodes see.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    if time_mode not in ("realtime", "lockstep"):
        raise ValueError(f"time_mode: must be realtime or lockstep, got {time_mode!r}")
    reliability = (ReliabilityPolicy.RELIABLE if time_mode == "lockstep"
                   else ReliabilityPolicy.BEST_EFFORT)
    return QoSProfile(reliability=reliability, history=HistoryPolicy.KEEP_LAST, depth=depth,
                      durability=DurabilityPolicy.VOLATILE)


def message_types() -> dict[str, type]:
    """ROS message class of every recorded topic (imported lazily: rclpy not needed before)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray
    return {"true_state": JointState, "measurement": JointState, "state_estimate": JointState,
            "state_covariance": Float64MultiArray, "force": WrenchStamped, "setpoint": Float64,
            "/diagnostics": DiagnosticArray}


def make_recorder(context: Any, time_mode: str, namespace: str = "",
                  name: str = "harness_recorder") -> Any:
    """Create the recorder node (a :class:`rclpy.node.Node`) in ``context``."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    class Recorder(Node):
        """Subscribe to every loop topic, ``setpoint`` and ``/diagnostics``; keep all samples."""

        def __init__(self) -> None:
            super().__init__(name, namespace=namespace or "", context=context)
            self.samples: dict[str, list[Sample]] = {t: [] for t in message_types()}
            self.topic_names: dict[str, str] = {}
            self.subs: dict[str, Any] = {}
            loop = loop_qos(time_mode)
            for topic, msg_type in message_types().items():
                qos = loop if topic in LOOP_TOPICS else QoSProfile(depth=100)
                sub = self.create_subscription(msg_type, topic, self._keeper(topic), qos)
                self.topic_names[topic] = sub.topic_name
                self.subs[topic] = sub

        def matched(self, topic: str) -> int:
            """Count the publishers matched to the recorder's subscription of ``topic``."""
            return self.subs[topic].get_publisher_count()

        def _keeper(self, topic: str) -> Any:
            store = self.samples[topic]

            def keep(msg: Any, info: Mapping[str, Any]) -> None:
                recv = int(info.get("received_timestamp") or 0) or time.time_ns()
                store.append(Sample(recv, int(info.get("source_timestamp") or 0), msg))
            return keep

    return Recorder()


# ------------------------------------------------------------------ the per-step table
def state_names(joints: Sequence[str]) -> list[str]:
    """Channel-style state names: ``cart_position, pole1_angle, …, cart_velocity, …``."""
    pos = [f"{j}_position" if j == "cart" else f"{j}_angle" for j in joints]
    return pos + [f"{j}_velocity" for j in joints]


def _by_stamp(samples: Sequence[Sample]) -> dict[int, Sample]:
    out: dict[int, Sample] = {}
    for s in samples:
        out.setdefault(stamp_ns(s.msg.header.stamp), s)  # keep the first copy of a stamp
    return out


def _joint_vector(msg: Any, joints: Sequence[str]) -> np.ndarray:
    """``[position…, velocity…]`` of a JointState in ``joints`` order (NaN where absent)."""
    n = len(joints)
    out = np.full(2 * n, np.nan)
    index = {j: i for i, j in enumerate(msg.name)}
    pos, vel = list(msg.position), list(msg.velocity)
    for k, j in enumerate(joints):
        i = index.get(j)
        if i is None:
            continue
        if i < len(pos):
            out[k] = pos[i]
        if i < len(vel):
            out[n + k] = vel[i]
    return out


def _pair_covariances(estimates: Sequence[Sample], covs: Sequence[Sample]) -> dict[int, Any]:
    """
    Stamp → covariance message: each covariance goes with the estimate published before it.

    Uses the DDS source timestamps (same publisher process) when present, else receive order.
    """
    out: dict[int, Any] = {}
    if not estimates or not covs:
        return out
    use_source = all(s.source_ns for s in estimates) and all(c.source_ns for c in covs)
    key = (lambda s: s.source_ns) if use_source else (lambda s: s.recv_ns)
    est_sorted = sorted(estimates, key=key)
    est_keys = np.array([key(s) for s in est_sorted], dtype=np.int64)
    for c in covs:
        i = int(np.searchsorted(est_keys, key(c), side="right")) - 1
        if i >= 0:
            out.setdefault(stamp_ns(est_sorted[i].msg.header.stamp), c.msg)
    return out


def _cov_diag(msg: Any, n: int) -> np.ndarray:
    data = np.asarray(msg.data, dtype=float)
    if data.size != n * n:
        return np.full(n, np.nan)
    return np.diag(data.reshape(n, n)).copy()


def build_table(samples: Mapping[str, Sequence[Sample]], setpoint: float = 0.0,
                origin_ns: int | None = None) -> dict[str, np.ndarray]:
    """
    One row per ``true_state`` step (ordered by stamp), columns as in :func:`write_csv`.

    ``t`` is the stamp in s from ``origin_ns``: by default 0 when the stamps are simulated
    time (they start near zero, lockstep) and the first ``true_state`` stamp otherwise.
    """
    true = _by_stamp(samples.get("true_state", ()))
    keys = sorted(true)
    joints = list(true[keys[0]].msg.name) if keys else ["cart", "pole1"]
    names = state_names(joints)
    n_x = len(names)
    if origin_ns is None:
        origin_ns = 0 if not keys or keys[0] < 10 ** 15 else keys[0]
    meas = _by_stamp(samples.get("measurement", ()))
    est = _by_stamp(samples.get("state_estimate", ()))
    force = _by_stamp(samples.get("force", ()))
    covs = _pair_covariances(list(est.values()), samples.get("state_covariance", ()))
    channels = _measured_channels([m.msg for m in meas.values()], joints)
    rows = len(keys)
    table: dict[str, np.ndarray] = {
        "t": np.array([(k - origin_ns) / 1e9 for k in keys]),
        "stamp_ns": np.array(keys, dtype=np.int64),
        "wall_t": np.array([(true[k].recv_ns - true[keys[0]].recv_ns) / 1e9 for k in keys]),
    }
    blocks = {p: np.full((rows, n_x), np.nan) for p in ("true", "est", "var")}
    meas_cols = np.full((rows, len(channels)), np.nan)
    cols = {c: np.full(rows, np.nan) for c in ("force", "applied_force", "latency_ms")}
    for r, k in enumerate(keys):
        msg = true[k].msg
        blocks["true"][r] = _joint_vector(msg, joints)
        if len(msg.effort):
            cols["applied_force"][r] = msg.effort[0]
        if k in est:
            blocks["est"][r] = _joint_vector(est[k].msg, joints)
        if k in covs:
            blocks["var"][r] = _cov_diag(covs[k], n_x)
        if k in meas:
            vec = _joint_vector(meas[k].msg, joints)
            meas_cols[r] = [vec[names.index(c)] for c in channels]
        if k in force:
            cols["force"][r] = force[k].msg.wrench.force.x
            if k in meas and meas[k].source_ns:
                cols["latency_ms"][r] = (force[k].recv_ns - meas[k].source_ns) / 1e6
    for prefix, block in blocks.items():
        for i, name in enumerate(names):
            table[f"{prefix}_{name}"] = block[:, i]
    for i, c in enumerate(channels):
        table[f"meas_{c}"] = meas_cols[:, i]
    table.update(force=cols["force"], applied_force=cols["applied_force"])
    table["setpoint"] = _setpoint_column(samples.get("setpoint", ()),
                                         [true[k].recv_ns for k in keys], setpoint)
    table["latency_ms"] = cols["latency_ms"]
    return table


def _measured_channels(msgs: Sequence[Any], joints: Sequence[str]) -> list[str]:
    """Channels that carry a finite value in some measurement, in state order."""
    names = state_names(joints)
    seen = np.zeros(len(names), dtype=bool)
    for m in msgs:
        seen |= np.isfinite(_joint_vector(m, joints))
    return [n for n, s in zip(names, seen) if s]


def _setpoint_column(msgs: Sequence[Sample], recv_ns: Sequence[int], initial: float) -> np.ndarray:
    out = np.full(len(recv_ns), float(initial))
    for s in sorted(msgs, key=lambda s: s.recv_ns):
        out[np.asarray(recv_ns, dtype=np.int64) >= s.recv_ns] = s.msg.data
    return out


def table_state_names(table: Mapping[str, np.ndarray]) -> list[str]:
    """Return the state names of a table (from its ``true_*`` columns, in order)."""
    return [k[5:] for k in table if k.startswith("true_")]


def state_block(table: Mapping[str, np.ndarray], prefix: str) -> np.ndarray:
    """Return the ``(steps, n_x)`` array of the ``<prefix>_<state>`` columns."""
    names = table_state_names(table)
    return np.column_stack([table[f"{prefix}_{n}"] for n in names]) if names else np.zeros((0, 0))


# ------------------------------------------------------------------------ CSV
def write_csv(path: str | os.PathLike, table: Mapping[str, np.ndarray]) -> Path:
    """
    Write the table: a header row of column names, one row per control step.

    Columns: ``t`` (s), ``stamp_ns`` (integer ROS stamp), ``wall_t`` (s since the first step's
    arrival at the recorder), ``true_<state>``, ``est_<state>``, ``var_<state>`` (covariance
    diagonal), ``meas_<channel>`` (measured channels), ``force`` (controller output for the
    step, N), ``applied_force`` (force the plant applied in the period ending at t_k, N),
    ``setpoint`` (m), ``latency_ms`` (recorder: force arrival − measurement publish time).
    Missing values are empty.
    """
    path = Path(path)
    cols = list(table)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in range(len(table["t"])):
            w.writerow([_cell(table[c][r]) for c in cols])
    return path


def _cell(v: Any) -> str:
    if isinstance(v, (np.integer, int)):
        return str(int(v))
    v = float(v)
    return repr(v) if np.isfinite(v) else ""


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a table written by :func:`write_csv` (``stamp_ns`` as int64, others float)."""
    with Path(path).open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty CSV")
    header, body = rows[0], rows[1:]
    out: dict[str, np.ndarray] = {}
    for i, c in enumerate(header):
        vals = [r[i] if i < len(r) else "" for r in body]
        if c == "stamp_ns":
            out[c] = np.array([int(v) if v else 0 for v in vals], dtype=np.int64)
        else:
            out[c] = np.array([float(v) if v else np.nan for v in vals])
    return out


# ----------------------------------------------------------------------- MCAP
def _type_name(msg_type: type) -> tuple[str, str]:
    """(package, Name) of a generated ROS message class."""
    return msg_type.__module__.split(".")[0], msg_type.__name__


def _msg_class(ref: str) -> type:
    pkg, name = ref.split("/")[0], ref.split("/")[-1]
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _field_type(t: str) -> tuple[str, str | None]:
    """Introspection type (``sequence<double, 3>``…) → (.msg type text, nested type or None)."""
    suffix = ""
    if t.startswith("sequence<"):
        inner = t[len("sequence<"):-1]
        base, _, bound = inner.partition(",")
        t, suffix = base.strip(), (f"[<={bound.strip()}]" if bound else "[]")
    elif t.endswith("]") and "[" in t:
        t, _, size = t[:-1].partition("[")
        suffix = f"[{size}]"
    if t.startswith(("string<", "wstring<")):
        base, _, bound = t[:-1].partition("<")
        return f"{base}<={bound}{suffix}", None
    if "/" in t:
        return f"{t}{suffix}", t
    return f"{_PRIMITIVE.get(t, t)}{suffix}", None


def _msg_file(pkg: str, name: str) -> str | None:
    """Text of ``<share>/<pkg>/msg/<name>.msg`` if installed (ament index, then sys.prefix)."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(get_package_share_directory(pkg))
    except (LookupError, OSError, ValueError):
        pass
    dirs.append(os.path.join(sys.prefix, "share", pkg))
    for d in dirs:
        p = Path(d, "msg", f"{name}.msg")
        if p.is_file():
            return p.read_text()
    return None


def msgdef_text(msg_type: type, use_files: bool = True) -> tuple[str, str]:
    """
    Return (schema name ``pkg/msg/Name``, concatenated ROS 2 message definition) for MCAP.

    The definitions come from the installed ``.msg`` files when found (as rosbag2 writes
    them), else are generated from the class introspection; dependencies follow, each after
    a ``====`` line and ``MSG: pkg/Name``.
    """
    pkg, name = _type_name(msg_type)
    parts: list[str] = []
    done: set[str] = set()
    todo = [(f"{pkg}/{name}", msg_type)]
    while todo:
        ref, cls = todo.pop(0)
        if ref in done:
            continue
        done.add(ref)
        lines, nested = [], []
        for field, ftype in cls.get_fields_and_field_types().items():
            text, sub = _field_type(ftype)
            lines.append(f"{text} {field}")
            if sub:
                nested.append(sub)
        p, n = ref.split("/")
        body = (_msg_file(p, n) if use_files else None) or "\n".join(lines) + "\n"
        parts.append(body if not parts else f"{SEP}\nMSG: {ref}\n{body}")
        todo.extend((s, _msg_class(s)) for s in nested if s not in done)
    return f"{pkg}/msg/{name}", "\n".join(p.rstrip("\n") for p in parts) + "\n"


def to_plain(msg: Any) -> Any:
    """
    Convert a generated ROS message to the nested dicts the mcap-ros2 encoder accepts.

    rclpy keeps ``byte`` fields as 1-byte ``bytes`` and ``byte[]`` as a list of them, which the
    encoder does not take; they become ``int`` and ``bytes``.
    """
    if not hasattr(msg, "get_fields_and_field_types"):
        return msg
    out: dict[str, Any] = {}
    for field, ftype in msg.get_fields_and_field_types().items():
        v = getattr(msg, field)
        if ftype == "octet":
            v = v[0] if isinstance(v, (bytes, bytearray)) else int(v)
        elif "octet" in ftype and not isinstance(v, (bytes, bytearray)):
            v = b"".join(bytes(b) if isinstance(b, (bytes, bytearray)) else bytes([b]) for b in v)
        elif "/" in ftype:
            v = [to_plain(m) for m in v] if isinstance(v, (list, tuple)) else to_plain(v)
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        out[field] = v
    return out


def write_mcap(path: str | os.PathLike, samples: Mapping[str, Sequence[Sample]],
               topic_names: Mapping[str, str] | None = None,
               metadata: Mapping[str, str] | None = None) -> Path:
    """
    Write every sample as a CDR message (log time = receive, publish time = DDS source).

    ``topic_names`` maps the table keys to resolved names (``/ns/true_state``); by default a
    relative topic is stored as ``/<topic>``.
    """
    from mcap_ros2.writer import Writer
    path = Path(path)
    names = dict(topic_names or {})
    types = message_types()
    with path.open("wb") as f:
        writer = Writer(f)
        schemas = {}
        for key, msg_type in types.items():
            if samples.get(key):
                schema_name, text = msgdef_text(msg_type)
                schemas[key] = writer.register_msgdef(schema_name, text)
        merged = sorted(((s.recv_ns, key, s) for key in schemas for s in samples[key]),
                        key=lambda e: e[0])
        seq: dict[str, int] = {}
        for recv, key, s in merged:
            topic = names.get(key) or ("/" + key.lstrip("/"))
            seq[key] = seq.get(key, 0) + 1
            writer.write_message(topic, schemas[key], to_plain(s.msg), log_time=recv,
                                 publish_time=s.source_ns or recv, sequence=seq[key])
        if metadata:
            writer.add_metadata("invpend_ros", {k: str(v) for k, v in metadata.items()})
        writer.finish()
    return path


def read_mcap(path: str | os.PathLike) -> Iterator[tuple[str, int, int, Any]]:
    """Yield ``(topic, log_time_ns, publish_time_ns, decoded message)`` in log-time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with Path(path).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            yield channel.topic, message.log_time, message.publish_time, decoded


# ---------------------------------------------------------------- diagnostics
def diagnostic_values(samples: Sequence[Sample], status_name: str) -> list[dict[str, str]]:
    """Key/values of every ``DiagnosticStatus`` named ``status_name``, in arrival order."""
    out = []
    for s in sorted(samples, key=lambda s: s.recv_ns):
        for st in s.msg.status:
            if st.name == status_name or st.name.lstrip("/") == status_name.lstrip("/"):
                d = {kv.key: kv.value for kv in st.values}
                d["_level"] = str(int.from_bytes(st.level, "little")
                                  if isinstance(st.level, bytes) else int(st.level))
                d["_message"] = st.message
                out.append(d)
    return out
