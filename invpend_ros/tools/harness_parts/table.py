"""
The per-step table of a recording and its CSV file.

:func:`build_table` joins the recorded samples into one row per control step, keyed by the
``true_state`` stamp t_k (``measurement``, ``state_estimate`` and ``force`` carry the same stamp
per ``docs/interface.md``; a ``state_covariance``, which has no header, belongs to the
``state_estimate`` published just before it by the same node).  No rclpy.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.nodes.ros.messages import stamp_ns
from invpend_ros.tools.harness_parts.recorder import Sample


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
    push = _by_stamp(samples.get("applied_disturbance", ()))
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
    cols.update({c: np.zeros(rows) for c in ("disturbance_force", "disturbance_torque")})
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
        if k in push:
            w = push[k].msg.wrench
            cols["disturbance_force"][r], cols["disturbance_torque"][r] = w.force.x, w.torque.z
        if k in force:
            cols["force"][r] = force[k].msg.wrench.force.x
            if k in meas and meas[k].source_ns:
                cols["latency_ms"][r] = (force[k].recv_ns - meas[k].source_ns) / 1e6
    for prefix, block in blocks.items():
        for i, name in enumerate(names):
            table[f"{prefix}_{name}"] = block[:, i]
    for i, c in enumerate(channels):
        table[f"meas_{c}"] = meas_cols[:, i]
    table.update({c: cols[c] for c in ("force", "applied_force", "disturbance_force",
                                       "disturbance_torque")})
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


def write_csv(path: str | os.PathLike, table: Mapping[str, np.ndarray]) -> Path:
    """
    Write the table: a header row of column names, one row per control step.

    Columns: ``t`` (s), ``stamp_ns`` (integer ROS stamp), ``wall_t`` (s since the first step's
    arrival at the recorder), ``true_<state>``, ``est_<state>``, ``var_<state>`` (covariance
    diagonal), ``meas_<channel>`` (measured channels), ``force`` (controller output for the
    step, N), ``applied_force`` (force the plant applied in the period ending at t_k, N),
    ``disturbance_force``, ``disturbance_torque`` (the push the plant applied, mean over the
    period ending at t_k: N on the cart, N·m as ``wrench.torque.z``; 0 without one),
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
