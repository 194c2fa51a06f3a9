"""A recording as arrays on the sample grid: measurements, commanded forces, known pushes.

Messages of the contract (docs/interface.md), decoded by any reader (``mcap_ros2``,
``rosbags``): ``measurement`` (JointState, stamp t_k), ``force`` (WrenchStamped ``force.x``,
stamped with the t_k it was computed from; it includes any excitation), optionally
``applied_disturbance`` (the mean push over the period ending at its stamp) and ``true_state``.
Sample k sits at t_0 + k·T; a missing measurement is NaN (predicted over, not fitted), a
missing force holds the previous one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from invpend_ros.interface import TORQUE_Z_SIGN
from invpend_ros.params.settings import channel_index


@dataclass(frozen=True)
class Recording:
    """Arrays of one recording on the grid t_k = t0 + k·T.

    Parameters
    ----------
    period : float
        Control period T in s.
    channels : tuple of str
        Measured channel names, in the columns of ``y``.
    y : numpy.ndarray
        Measurements, shape ``(K, m)``; NaN where none was recorded.
    u : numpy.ndarray
        Commanded force u_k in N, shape ``(K,)``.
    push : numpy.ndarray
        Known push over [t_k, t_k+1): force on the cart (N) and torque about pole 1's pivot
        (N·m, positive like θ1), shape ``(K, 2)``.
    has_push : bool
        Whether the recording holds ``applied_disturbance`` messages.
    true_state : numpy.ndarray or None
        True state per sample, shape ``(K, n_x)``, when recorded (simulation only).
    """

    period: float
    channels: tuple[str, ...]
    y: np.ndarray
    u: np.ndarray
    push: np.ndarray
    has_push: bool = False
    true_state: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Return the number of samples K."""
        return len(self.u)

    def head(self, seconds: float) -> "Recording":
        """Return the first ``seconds`` of the recording.

        Parameters
        ----------
        seconds : float
            Duration to keep, s.

        Returns
        -------
        Recording
            The first ``round(seconds / T)`` samples.
        """
        k = max(2, int(round(seconds / self.period)))
        ts = None if self.true_state is None else self.true_state[:k]
        return Recording(self.period, self.channels, self.y[:k], self.u[:k], self.push[:k],
                         self.has_push, ts)


def stamp_of(msg: Any) -> int:
    """Return the header stamp of a decoded message in integer ns.

    Parameters
    ----------
    msg : Any
        A decoded message with ``header.stamp.sec`` and ``.nanosec``.

    Returns
    -------
    int
        The stamp in ns.
    """
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def measurement_values(msg: Any, channels: Sequence[str], n_links: int) -> np.ndarray:
    """Read the measured channels from a measurement JointState (contract layout).

    Parameters
    ----------
    msg : Any
        Decoded ``sensor_msgs/JointState``: ``name``, ``position``, ``velocity``.
    channels : Sequence[str]
        Channel names (``cart_position``, ``pole1_angle``, …).
    n_links : int
        Number of links N.

    Returns
    -------
    numpy.ndarray
        One value per channel; NaN for a channel the message does not hold.
    """
    names = list(msg.name)
    pos, vel = list(msg.position), list(msg.velocity)
    joints = ["cart"] + [f"pole{i + 1}" for i in range(n_links)]
    out = np.full(len(channels), np.nan)
    for k, c in enumerate(channels):
        idx = channel_index(c, n_links)
        joint, seq = joints[idx % (n_links + 1)], (vel if idx > n_links else pos)
        if joint in names and names.index(joint) < len(seq):
            out[k] = float(seq[names.index(joint)])
    return out


def from_messages(measurements: Iterable[Any], forces: Iterable[Any],
                  channels: Sequence[str], n_links: int, period: float,
                  pushes: Iterable[Any] = (), true_states: Iterable[Any] = ()) -> Recording:
    """Put decoded messages on the sample grid of the measurements' stamps.

    Parameters
    ----------
    measurements, forces : Iterable[Any]
        Decoded ``measurement`` JointStates and ``force`` WrenchStampeds.
    channels : Sequence[str]
        Measured channels of the belief (``measured``).
    n_links : int
        Number of links N.
    period : float
        Control period T in s (``control_rate``).
    pushes, true_states : Iterable[Any], optional
        Decoded ``applied_disturbance`` WrenchStampeds and ``true_state`` JointStates.

    Returns
    -------
    Recording
        Samples from the first measurement to the last one that has a force.

    Raises
    ------
    ValueError
        When the measurements or forces are empty or do not overlap.
    """
    T_ns = period * 1e9
    meas = sorted(((stamp_of(m), m) for m in measurements), key=lambda e: e[0])
    frc = sorted(((stamp_of(m), float(m.wrench.force.x)) for m in forces), key=lambda e: e[0])
    if not meas or not frc:
        raise ValueError("the recording holds no " + ("measurement" if not meas else "force"))
    t0 = meas[0][0]

    def index(ns: int) -> int:
        return int(round((ns - t0) / T_ns))
    K = min(index(meas[-1][0]), index(frc[-1][0])) + 1
    if K < 10:
        raise ValueError("measurement and force overlap in fewer than 10 samples")
    y = np.full((K, len(channels)), np.nan)
    for ns, m in meas:
        if 0 <= index(ns) < K:
            y[index(ns)] = measurement_values(m, channels, n_links)
    u = np.full(K, np.nan)
    for ns, f in frc:
        if 0 <= index(ns) < K and np.isfinite(f):
            u[index(ns)] = f
    u = _hold(u)
    push = np.zeros((K, 2))
    has_push = False
    for m in pushes:
        has_push = True
        k = index(stamp_of(m)) - 1   # the mean over the period ending at the stamp
        if 0 <= k < K:
            push[k] = (float(m.wrench.force.x), TORQUE_Z_SIGN * float(m.wrench.torque.z))
    truth = None
    states = sorted(((stamp_of(m), m) for m in true_states), key=lambda e: e[0])
    if states:
        truth = np.full((K, 2 * (n_links + 1)), np.nan)
        for ns, m in states:
            if 0 <= index(ns) < K:
                truth[index(ns)] = np.concatenate([m.position, m.velocity])[:truth.shape[1]]
    return Recording(period, tuple(channels), y, u, push, has_push, truth)


def _hold(u: np.ndarray) -> np.ndarray:
    """Fill NaN forces with the previous force (0 before the first)."""
    out = u.copy()
    last = 0.0
    for k in range(len(out)):
        if np.isfinite(out[k]):
            last = out[k]
        else:
            out[k] = last
    return out
