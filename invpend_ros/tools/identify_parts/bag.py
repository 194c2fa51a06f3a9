"""Read a recording — the harness's run.mcap or a rosbag2 directory of MCAP files — into arrays.

Topics are matched by their last name component (``/ns/measurement`` is ``measurement``), so
a namespaced run or a bag recorded with ``ros2 bag record`` works; decoding by
``mcap-ros2-support`` from the message definitions stored in the file (rosbag2 and the
``rosbags`` writer store them too).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from invpend_ros import interface as ifc
from invpend_ros.identification.recording import from_messages, Recording
from invpend_ros.tools.harness_parts.mcap_io import read_mcap

WANTED = (ifc.MEASUREMENT, ifc.FORCE, ifc.APPLIED_DISTURBANCE, ifc.TRUE_STATE)


class RecordingError(Exception):
    """The recording cannot be used: one line naming the file and the reason."""


def mcap_files(path: str | Path) -> list[Path]:
    """Return the MCAP files of ``path`` (a file, or a rosbag2 directory).

    Parameters
    ----------
    path : str or Path
        ``run.mcap`` or a bag directory.

    Returns
    -------
    list of Path
        The files, sorted.
    """
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if not files:
            raise RecordingError(f"{p}: a directory without .mcap files")
        return files
    if not p.is_file():
        raise RecordingError(f"{p}: no such file or directory")
    return [p]


def messages(path: str | Path) -> dict[str, list[Any]]:
    """Return the decoded messages of the contract's topics, by topic (last component).

    Parameters
    ----------
    path : str or Path
        The recording.

    Returns
    -------
    dict
        Topic name → decoded messages, for the topics of :data:`WANTED` present.
    """
    out: dict[str, list[Any]] = {}
    seen: set[str] = set()
    for f in mcap_files(path):
        try:
            for topic, _log, _pub, msg in read_mcap(f):
                seen.add(topic)
                name = topic.rstrip("/").rsplit("/", 1)[-1]
                if name in WANTED:
                    out.setdefault(name, []).append(msg)
        except Exception as exc:      # a broken or foreign file: say which, not a traceback
            raise RecordingError(f"{f}: not a readable MCAP recording ({exc})") from None
    for need in (ifc.MEASUREMENT, ifc.FORCE):
        if need not in out:
            raise RecordingError(f"{path}: no '{need}' topic (topics: "
                                 f"{', '.join(sorted(seen)) or 'none'})")
    return out


def load(path: str | Path, channels: tuple[str, ...], n_links: int,
         period: float) -> Recording:
    """Read the recording onto the sample grid.

    Parameters
    ----------
    path : str or Path
        The recording.
    channels : tuple of str
        The belief's measured channels.
    n_links : int
        Number of links N.
    period : float
        Control period T in s.

    Returns
    -------
    Recording
        The arrays (:func:`~invpend_ros.identification.recording.from_messages`).
    """
    m = messages(path)
    try:
        return from_messages(m[ifc.MEASUREMENT], m[ifc.FORCE], channels, n_links, period,
                             m.get(ifc.APPLIED_DISTURBANCE, ()), m.get(ifc.TRUE_STATE, ()))
    except ValueError as exc:
        raise RecordingError(f"{path}: {exc}") from None
