"""The one rule that tells a new run of the plant from an out-of-order message (ROS-free).

A *run* is one life of the plant's time: from sample 0 of a plant process (lockstep:
t_0 = 0; realtime: t_0 = its clock at the start) until that process ends, or until its time
restarts.  The estimator, the controller and the viewers (monitor, dashboard, recorder) each
keep the newest stamp they accepted; a message stamped no later than that is either a late
message of the same run (``out_of_order``: refused and counted) or the first message of a new
run (``new_runs``: re-initialise and answer it).  :func:`new_run` decides, on three signs:

1. **Lockstep time restarted**: a lockstep run starts at t = 0 (t_k = k·T), so a stamp of
   exactly 0 after a later one is sample 0 of a new run (a restarted plant).
2. **Time went back further than any replay**: a stamp more than :func:`replay_horizon_ns`
   (twice the lockstep history depth: 200 periods, 2 s at 100 Hz) behind the newest one.
   Within a run, the only old messages a node can receive are the history a restarted
   writer's readers replay (lockstep TRANSIENT_LOCAL, ``depth`` samples, so fewer than
   ``depth`` periods back) or a message reordered on the wire (realtime, a period or two);
   twice that far back is another run.
3. **The plant's writer restarted** (streams the plant itself writes: ``measurement``,
   ``true_state``): the DDS publication sequence number of a writer starts at 1 and only
   grows, so one not above the last seen is a new writer, i.e. a restarted plant, whatever
   its stamps say (realtime: a restarted plant's stamps go *forward*, by the outage).
   The estimator's and controller's streams are relayed and replayed by restarted relays,
   so this sign does not apply to them.
"""

from __future__ import annotations

from invpend_ros.interface import LOCKSTEP, LOOP_QOS


def replay_horizon_ns(period_ns: int) -> int:
    """
    Return how far back a replayed or reordered message of the same run can be stamped.

    Parameters
    ----------
    period_ns : int
        Control period T in ns.

    Returns
    -------
    int
        Twice the lockstep loop topics' history depth (100) times T, in ns: a restarted
        writer's late readers get fewer than ``depth`` past samples; the factor is a margin.
    """
    return 2 * LOOP_QOS[LOCKSTEP].depth * period_ns


def writer_restarted(last_seq: int | None, seq: int | None) -> bool:
    """
    Tell whether a publication sequence number comes from a new writer.

    Parameters
    ----------
    last_seq : int or None
        The sequence number of the previous message of the stream (None: none yet, or the
        middleware does not report it).
    seq : int or None
        This message's sequence number (None: not reported).

    Returns
    -------
    bool
        Both known and ``seq`` ≤ ``last_seq``: a writer's numbers only grow.
    """
    return last_seq is not None and seq is not None and seq <= last_seq


def new_run(last_ns: int | None, ns: int, period_ns: int, lockstep: bool,
            restarted_writer: bool = False) -> bool:
    """
    Tell whether a message stamped ``ns`` starts a new run of the plant.

    Parameters
    ----------
    last_ns : int or None
        The newest stamp the node accepted in the current run (None: no run yet, so there is
        none to leave).
    ns : int
        This message's stamp (ns).
    period_ns : int
        Control period T in ns.
    lockstep : bool
        Lockstep time mode (a run starts at t = 0).
    restarted_writer : bool, optional
        The stream is the plant's own and :func:`writer_restarted` says its writer is new.

    Returns
    -------
    bool
        A new run by one of the three signs of the module docstring.  False for a message of
        the current run, whether in order or not.
    """
    if last_ns is None:
        return False
    if restarted_writer:
        return True
    if ns > last_ns:
        return False
    return (lockstep and ns == 0 < last_ns) or last_ns - ns > replay_horizon_ns(period_ns)
