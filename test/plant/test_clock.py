"""LoopClock: sample stamps, force acceptance, watchdog and lockstep gate, without ROS."""

import pytest

from invpend_ros.plant.clock import LoopClock

T = 10_000_000   # 100 Hz in ns


def _realtime(watchdog=0.2, t0_mono=5_000, t0_clock=1_000_000_000_000):
    c = LoopClock(T, lockstep=False, watchdog_timeout=watchdog)
    c.start(t0_mono, t0_clock)
    return c


def test_lockstep_stamps_are_k_periods_from_zero():
    c = LoopClock(T, lockstep=True, watchdog_timeout=0.2)
    assert not c.started and not c.awaited(0)   # nothing awaited before the start
    c.start()
    assert c.next_sample() == 0 and c.awaited(0)
    c.k = 7
    assert c.next_sample() == 7 * T == c.t_ns


def test_lockstep_counts_only_the_awaited_stamp():
    c = LoopClock(T, lockstep=True, watchdog_timeout=0.2)
    c.start()
    c.k = 3
    c.next_sample()
    assert c.stale(2 * T) and c.stale(4 * T) and not c.stale(3 * T)


def test_realtime_stamps_follow_slots_not_tick_times():
    c = _realtime()
    t0 = 1_000_000_000_000
    assert c.next_sample() == t0                       # sample 0 at slot 0
    assert c.take_slots(5_000 + T // 2) == 0           # half a period: no new slot
    assert c.take_slots(5_000 + T + 3) == 1            # a tick a little late: one slot
    assert c.next_sample() == t0 + T
    assert c.take_slots(5_000 + 4 * T + 1) == 3        # late by two periods: three slots
    assert c.skipped_periods == 2
    assert c.next_sample() == t0 + 4 * T


def test_realtime_force_acceptance():
    c = _realtime(watchdog=0.05)
    t0 = c.next_sample()
    assert c.stale(t0 + T)                             # newer than the last sample
    assert not c.stale(t0)
    c.accept(1.5, t0)
    assert c.loop_up and c.fresh() and c.u_good == 1.5
    assert c.stale(t0)                                 # not newer than the last accepted
    c.take_slots(5_000 + 10 * T)
    c.next_sample()
    assert not c.fresh()
    assert c.stale(t0 - 1) and not c.stale(t0 + 5 * T)  # 5 periods = 0.05 s: still in time
    assert c.stale(t0 + 4 * T)                          # 0.06 s before the last sample


def test_watchdog_trips_and_resumes_once():
    c = _realtime(watchdog=0.025)
    t0 = c.next_sample()
    c.accept(2.0, t0)
    c.take_slots(5_000 + T)
    c.next_sample()
    assert c.hold(1, now=0.0) == (2.0, None)           # age 0.01 s
    assert c.hold(2, now=0.0) == (2.0, None)           # age at the last period: 0.02 s
    u, event = c.hold(3, now=1.0)                      # 0.03 s > 0.025 s
    assert u == 0.0 and event.kind == "tripped" and event.seconds == pytest.approx(0.03)
    assert c.watchdog_active
    assert c.hold(3, now=1.5) == (0.0, None)           # still tripped: no second event
    c.accept(3.0, c.t_ns)
    u, event = c.hold(1, now=2.25)
    assert u == 3.0 and event.kind == "resumed" and event.seconds == pytest.approx(1.25)
    assert not c.watchdog_active


def test_watchdog_event_messages():
    from invpend_ros.plant.clock import WatchdogEvent
    assert WatchdogEvent("tripped", 0.25).message.startswith("watchdog: no force for 0.250 s")
    assert WatchdogEvent("resumed", 1.5).message == "watchdog: force resumed after 1.500 s at zero"


def test_start_waits_for_matches_that_hold_for_the_settle_time():
    from invpend_ros.plant.clock import SETTLE_S
    c = LoopClock(T, lockstep=True, watchdog_timeout=0.2)
    assert not c.settled(True, 10.0)                   # matched now: the settle time starts
    assert not c.settled(True, 10.0 + SETTLE_S / 2)
    assert not c.settled(False, 10.0 + SETTLE_S)       # a match lost: start over
    assert not c.settled(True, 11.0)
    assert c.settled(True, 11.0 + SETTLE_S)


def test_realtime_effect_times_on_arrival_and_next_tick():
    """A force received 3.3 ms into slot 2: on_arrival then, next_tick at slot 3; + delay."""
    c = _realtime()
    arrival = 5_000 + 2 * T + 3_300_000
    t2 = 1_000_000_000_000 + 2 * T
    assert c.arrival_ns(arrival) == t2 + 3_300_000
    assert c.effect_ns(arrival, "on_arrival", 0.0) == t2 + 3_300_000
    assert c.effect_ns(arrival, "next_tick", 0.0) == t2 + T
    assert c.effect_ns(arrival, "on_arrival", 0.0125) == t2 + 3_300_000 + 12_500_000
    assert c.effect_ns(5_000 + 3 * T, "next_tick", 0.0) == t2 + 2 * T   # at a slot's start


def test_advance_moves_to_the_next_sample():
    """advance: k + 1, stamped k·T (lockstep) or by the slot (realtime) at next_sample."""
    c = LoopClock(T, lockstep=True, watchdog_timeout=0.2)
    c.start()
    assert c.next_sample() == 0
    c.advance()
    c.advance()
    assert c.k == 2 and c.t_ns == 0            # the stamp waits for next_sample
    assert c.next_sample() == 2 * T
    r = _realtime()
    r.advance()
    assert r.k == 1 and r.next_sample() == 1_000_000_000_000   # still slot 0


def test_drop_force_holds_zero_and_keeps_the_stamp():
    """After a plant reset: zero is held, the loop stays up and stale/fresh use the stamp."""
    c = _realtime()
    t0 = c.next_sample()
    c.accept(2.0, t0)
    c.drop_force()
    assert c.u_good == 0.0 and c.u_stamp == t0 and c.loop_up and c.fresh()
    assert c.hold(1, now=0.0) == (0.0, None)
    assert c.stale(t0)                          # not newer than the last accepted
    c.take_slots(5_000 + T)
    c.next_sample()
    c.accept(1.0, c.t_ns)
    assert c.hold(1, now=0.0) == (1.0, None)


def test_reconfigure_changes_the_watchdog_timeout():
    """A new watchdog_timeout applies to the next stale() and hold()."""
    c = _realtime(watchdog=0.2)
    t0 = c.next_sample()
    c.accept(2.0, t0)
    c.take_slots(5_000 + 3 * T)
    c.next_sample()
    assert c.hold(1, now=0.0) == (2.0, None)   # age 0.03 s < 0.2 s
    assert not c.stale(t0 + T)                  # 0.02 s before the last sample
    c.reconfigure(0.015)
    assert c.watchdog_timeout == 0.015
    u, event = c.hold(1, now=1.0)
    assert u == 0.0 and event.kind == "tripped"
    assert c.stale(t0 + T)                      # 0.02 s > 0.015 s: a backlog now
