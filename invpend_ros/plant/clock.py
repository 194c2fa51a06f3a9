"""The plant's loop timing without ROS: sample stamps, force acceptance, watchdog, lockstep gate.

``realtime``: sample j is stamped t0 + j·T on the plant's clock (t0: sample 0) and the
simulation advances one period per control slot, so stamps and simulated time agree however
late a timer tick fires (:meth:`LoopClock.take_slots`).  Wall-clock stamps would let a tick
late by more than T/2 look like 0 or 2 periods to the estimator where the plant integrated
one (at 500 Hz one gap in eight, enough to diverge; docs/benchmarks.md).  A force
is applied (ZOH) until the newest one is older than ``watchdog_timeout`` at the start of a
period; then zero force (:meth:`LoopClock.hold`).

``lockstep``: sample k is stamped k·T; only the force stamped with the last sample counts
(:meth:`LoopClock.awaited`), and it steps the loop.

All times are integer nanoseconds except the watchdog's wall-time bookkeeping (seconds).
"""

from __future__ import annotations

from dataclasses import dataclass

#: Wall seconds the plant's peers must stay matched before sample 0 (the remaining matches
#: settle meanwhile).
SETTLE_S = 0.3


@dataclass(frozen=True)
class WatchdogEvent:
    """
    A watchdog transition.

    Parameters
    ----------
    kind : str
        ``"tripped"`` or ``"resumed"``.
    seconds : float
        ``tripped``: the age of the last force (s).
    """

    kind: str
    seconds: float

    @property
    def message(self) -> str:
        """One log line for the transition."""
        if self.kind == "tripped":
            return (f"watchdog: no force for {self.seconds:.3f} s; applying zero force until "
                    f"a fresh one arrives")
        return f"watchdog: force resumed after {self.seconds:.3f} s at zero"


class LoopClock:
    """
    Sample stamps, the last good force and the watchdog of one plant run.

    Parameters
    ----------
    period_ns : int
        Control period T in ns: sample j is stamped t0 + j·T (realtime) or j·T (lockstep).
    lockstep : bool
        Lockstep time mode (each awaited force steps the loop) rather than realtime.
    watchdog_timeout : float
        Age (s) of the newest force at the start of a period beyond which zero force is held.
    """

    def __init__(self, period_ns: int, lockstep: bool, watchdog_timeout: float) -> None:
        """Make a clock that has not started: no sample published, no force heard."""
        self.period_ns = period_ns
        self.lockstep = lockstep
        self.watchdog_timeout = watchdog_timeout
        self.started = False
        self.k = 0              # index of the last published sample
        self.t_ns = 0           # stamp of the last published sample
        self.skipped_periods = 0
        self.u_good = 0.0       # the last accepted force, held (ZOH)
        self.u_stamp = -1       # its stamp; -1 before the first one
        self._slot0 = (0, 0)    # (monotonic, plant clock) ns of slot 0
        self._slot = 0
        self._watchdog_since: float | None = None
        self._matched_since: float | None = None
        self._paused_at: int | None = None

    def settled(self, matched: bool, now: float) -> bool:
        """Whether the peers have been ``matched`` without a break for :data:`SETTLE_S`.

        Called periodically before the start; a call with ``matched`` False restarts the wait.

        Parameters
        ----------
        matched : bool
            Whether the peers are matched now.
        now : float
            Wall time in s.

        Returns
        -------
        bool
            ``now`` − (start of the unbroken match) ≥ :data:`SETTLE_S`.
        """
        if not matched:
            self._matched_since = None
            return False
        if self._matched_since is None:
            self._matched_since = now
        return now - self._matched_since >= SETTLE_S

    def start(self, monotonic_ns: int = 0, clock_ns: int = 0) -> None:
        """Sample 0 goes out now; realtime: slot 0 starts at these times (monotonic, clock).

        Parameters
        ----------
        monotonic_ns : int, optional
            Monotonic time (ns) of slot 0; the slots are counted from it.
        clock_ns : int, optional
            Plant-clock time (ns) of slot 0: t0, the stamp of sample 0.
        """
        self.started = True
        self._slot0 = (monotonic_ns, clock_ns)

    def reconfigure(self, watchdog_timeout: float) -> None:
        """Take a new ``watchdog_timeout`` (a live parameter change, at a step boundary).

        Parameters
        ----------
        watchdog_timeout : float
            Age (s) of the newest force beyond which zero force is held; it applies from the
            next :meth:`stale` and :meth:`hold`.
        """
        self.watchdog_timeout = watchdog_timeout

    def pause(self, monotonic_ns: int) -> None:
        """Stop the loop now (the plant deactivates); :meth:`resume` continues it.

        Parameters
        ----------
        monotonic_ns : int
            Monotonic time (ns) of the pause.
        """
        self._paused_at = monotonic_ns

    def resume(self, monotonic_ns: int) -> None:
        """Continue after :meth:`pause`: realtime slots and stamps skip the paused time.

        The next sample is the slot after the last one published, stamped later by the
        pause (the peers see a gap, as after any stall); the simulation did not advance.

        Parameters
        ----------
        monotonic_ns : int
            Monotonic time (ns) of the resumption; slot 0 moves by the time since the pause.
        """
        paused_at, self._paused_at = self._paused_at, None
        if paused_at is not None:
            shift = monotonic_ns - paused_at
            self._slot0 = (self._slot0[0] + shift, self._slot0[1] + shift)

    @property
    def loop_up(self) -> bool:
        """Whether a valid force has arrived (before that, realtime publishes x0 only)."""
        return self.u_stamp >= 0

    def advance(self) -> None:
        """Move on to the next sample: ``k`` becomes k + 1 (:meth:`next_sample` stamps it)."""
        self.k += 1

    def next_sample(self) -> int:
        """Stamp of the sample about to be published (index ``k``); it becomes ``t_ns``.

        Returns
        -------
        int
            Lockstep k·T; realtime t0 + j·T, j the current slot (ns).
        """
        if self.lockstep:
            self.t_ns = self.k * self.period_ns
        else:
            self.t_ns = self._slot0[1] + self._slot * self.period_ns
        return self.t_ns

    def take_slots(self, monotonic_ns: int) -> int:
        """Realtime: control slots elapsed since the last sample (0: none, skip this tick).

        A tick late by more than a period covers several slots; the periods beyond the first
        are counted as ``skipped_periods`` (the plant integrates every one of them).

        Parameters
        ----------
        monotonic_ns : int
            Monotonic time (ns) of this timer tick.

        Returns
        -------
        int
            Periods n to integrate now, ⌊(now − slot 0)/T⌋ − the last slot taken; 0 if none.
        """
        slot = (monotonic_ns - self._slot0[0]) // self.period_ns
        n = slot - self._slot
        if n <= 0:
            return 0
        self._slot = slot
        self.skipped_periods += n - 1
        return n

    def arrival_ns(self, monotonic_ns: int) -> int:
        """Realtime: the instant ``monotonic_ns`` on the stamps' timeline (slot 0 mapped).

        Parameters
        ----------
        monotonic_ns : int
            Monotonic time (ns).

        Returns
        -------
        int
            t0 + (``monotonic_ns`` − monotonic time of slot 0), in ns.
        """
        return self._slot0[1] + (monotonic_ns - self._slot0[0])

    def effect_ns(self, monotonic_ns: int, actuation: str, delay: float) -> int:
        """Realtime: when a force received at ``monotonic_ns`` takes effect, on the stamps' time.

        ``on_arrival``: at its arrival; ``next_tick``: at the start of the slot after the one
        it arrived in (the force received during period k acts from t_{k+1}); plus ``delay``
        s (``actuation_delay``).

        Parameters
        ----------
        monotonic_ns : int
            Monotonic time (ns) the force was received.
        actuation : str
            ``on_arrival`` or ``next_tick``.
        delay : float
            ``actuation_delay`` d in s, rounded to whole ns.

        Returns
        -------
        int
            Effect time (ns) on the stamps' timeline.
        """
        t = self.arrival_ns(monotonic_ns)
        if actuation == "next_tick":
            slot = (monotonic_ns - self._slot0[0]) // self.period_ns + 1
            t = self._slot0[1] + slot * self.period_ns
        return t + int(round(delay * 1e9))

    def awaited(self, ns: int) -> bool:
        """Lockstep: whether a force stamped ``ns`` is the one the current step waits for.

        Parameters
        ----------
        ns : int
            Stamp of the force (ns).

        Returns
        -------
        bool
            Lockstep, started, and ``ns`` is the last sample's stamp; always False in realtime.
        """
        return self.lockstep and self.started and ns == self.t_ns

    def stale(self, ns: int) -> bool:
        """Whether a valid force stamped ``ns`` comes too late to count (``stale_force``).

        Realtime: stamped before the last accepted force, after the last sample, or more than
        ``watchdog_timeout`` before the last sample (a backlog delivered after a stall).
        Lockstep: anything but the awaited stamp.

        Parameters
        ----------
        ns : int
            Stamp of the force (ns).

        Returns
        -------
        bool
            True if the force must be refused as stale.
        """
        if self.lockstep:
            return not self.awaited(ns)
        return (ns <= self.u_stamp or ns > self.t_ns
                or self.t_ns - ns > self.watchdog_timeout * 1e9)

    def accept(self, u: float, ns: int) -> None:
        """Hold ``u`` (stamped ``ns``) from now on.

        Parameters
        ----------
        u : float
            The force in N, as received (before gain and delay).
        ns : int
            Its stamp (ns).
        """
        self.u_good, self.u_stamp = u, ns

    def drop_force(self) -> None:
        """Hold zero force from now on (the plant was reset) until the next :meth:`accept`.

        The stamp of the last accepted force stays: the loop stays up, and :meth:`stale`,
        :meth:`fresh` and the watchdog still count from it.
        """
        self.u_good = 0.0

    def fresh(self) -> bool:
        """Whether the held force answers the last sample.

        Returns
        -------
        bool
            The held force's stamp equals the last sample's stamp ``t_ns``.
        """
        return self.u_stamp == self.t_ns

    def hold(self, periods: int, now: float) -> tuple[float, WatchdogEvent | None]:
        """Realtime: the force for the next ``periods`` periods, and a watchdog transition.

        Parameters
        ----------
        periods : int
            Periods about to be integrated with the force held (ZOH).
        now : float
            Wall time in s (for the duration reported when the force resumes).

        Returns
        -------
        u : float
            The held force, or 0 once the newest force is older than ``watchdog_timeout``
            at the start of the last of those periods (age = t_k + (periods − 1)·T − stamp).
        event : WatchdogEvent or None
            The transition, if this call tripped or released the watchdog.
        """
        age = (self.t_ns + (periods - 1) * self.period_ns - self.u_stamp) * 1e-9
        if age > self.watchdog_timeout:
            event = None
            if self._watchdog_since is None:
                self._watchdog_since = now
                event = WatchdogEvent("tripped", age)
            return 0.0, event
        if self._watchdog_since is not None:
            since, self._watchdog_since = self._watchdog_since, None
            return self.u_good, WatchdogEvent("resumed", now - since)
        return self.u_good, None

    @property
    def watchdog_active(self) -> bool:
        """Whether zero force is applied for want of a fresh one."""
        return self._watchdog_since is not None
