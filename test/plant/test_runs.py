"""The new-run rule: a restarted plant told from an out-of-order message, without ROS."""

from invpend_ros.plant.runs import new_run, replay_horizon_ns, writer_restarted

T = 10_000_000   # 100 Hz in ns
LAST = 1880 * T  # 18.8 s into a run


def test_the_first_message_starts_no_new_run():
    assert not new_run(None, 0, T, lockstep=True)
    assert not new_run(None, LAST, T, lockstep=False, restarted_writer=True)


def test_newer_stamps_of_the_same_writer_are_the_same_run():
    assert not new_run(LAST, LAST + T, T, lockstep=True)
    assert not new_run(LAST, LAST + 10_000 * T, T, lockstep=False)   # a gap, not a run


def test_lockstep_sample_zero_after_a_later_stamp_is_a_new_run():
    assert new_run(LAST, 0, T, lockstep=True)
    assert new_run(3 * T, 0, T, lockstep=True)     # early in the run too: t = 0 is sample 0
    assert not new_run(0, 0, T, lockstep=True)     # a duplicate of sample 0 is not
    assert not new_run(3 * T, 0, T, lockstep=False)  # realtime stamps are the clock's


def test_a_replay_within_the_history_depth_is_out_of_order_not_a_new_run():
    """A restarted relay's late readers get fewer than ``depth`` (100) past samples."""
    assert replay_horizon_ns(T) == 200 * T
    for back in (0, 1, 2, 99, 100, 200):
        assert not new_run(LAST, LAST - back * T, T, lockstep=True)
        assert not new_run(LAST, LAST - back * T, T, lockstep=False)
    assert new_run(LAST, LAST - 201 * T, T, lockstep=True)
    assert new_run(LAST, LAST - 201 * T, T, lockstep=False)


def test_a_restarted_writer_of_the_plant_is_a_new_run_whatever_its_stamps():
    """Realtime: a restarted plant's stamps go forward by the outage."""
    assert writer_restarted(1880, 1) and writer_restarted(5, 5)
    assert not writer_restarted(1880, 1881)
    assert not writer_restarted(None, 1) and not writer_restarted(1880, None)
    assert new_run(LAST, LAST + 300 * T, T, lockstep=False, restarted_writer=True)
    assert new_run(LAST, LAST - T, T, lockstep=False, restarted_writer=True)
