"""The lock-step barrier: sim time waits for the streams it is told to wait for."""

import threading
import time

from piper_sim_bridge.lockstep import StampBarrier


def test_a_stream_reaches_a_time_once_a_message_stamped_at_or_after_it_arrived():
    barrier = StampBarrier()
    assert not barrier.reached("joint_command", 0.005)
    barrier.note("joint_command", 0.005)
    assert barrier.reached("joint_command", 0.005) and not barrier.reached("joint_command", 0.010)


def test_streams_are_independent():
    barrier = StampBarrier()
    barrier.note("action_chunk", 1.0)
    assert not barrier.reached("joint_command", 0.0)


def test_an_older_stamp_does_not_move_a_stream_back():
    barrier = StampBarrier()
    barrier.note("joint_command", 2.0)
    barrier.note("joint_command", 1.0)
    assert barrier.reached("joint_command", 2.0)


def test_wait_returns_when_the_answer_arrives():
    barrier = StampBarrier()
    threading.Timer(0.2, barrier.note, ("joint_command", 0.3)).start()
    started = time.monotonic()
    assert barrier.wait("joint_command", 0.3, timeout_s=5.0)
    assert time.monotonic() - started < 2.0


def test_wait_times_out_without_an_answer():
    assert not StampBarrier().wait("joint_command", 0.3, timeout_s=0.1)


def test_wait_gives_up_when_cancelled():
    barrier, stop = StampBarrier(), threading.Event()
    threading.Timer(0.1, lambda: (stop.set(), barrier.reset())).start()
    assert not barrier.wait("joint_command", 0.3, timeout_s=5.0, cancelled=stop.is_set)


def test_a_frame_passed_over_is_answered_by_the_policy_alone():
    barrier = StampBarrier()
    barrier.note("action_chunk", 0.5)  # PolicyStatus.observation_stamp; its chunk_stamp is older
    barrier.note("policy_chunk", 0.0)
    assert barrier.answered(0.5, receipt=True)


def test_a_frame_answered_with_a_chunk_waits_for_the_executors_receipt():
    barrier = StampBarrier()
    barrier.note("policy_chunk", 0.5)
    barrier.note("action_chunk", 0.5)
    assert barrier.answered(0.5, receipt=False)  # without receipts: the chunk's publication is the answer
    assert not barrier.answered(0.5, receipt=True)
    barrier.note("chunk_receipt", 0.5)
    assert barrier.answered(0.5, receipt=True)


def test_wait_answered_returns_when_the_receipt_arrives():
    barrier = StampBarrier()
    barrier.note("policy_chunk", 0.3)
    barrier.note("action_chunk", 0.3)
    threading.Timer(0.2, barrier.note, ("chunk_receipt", 0.3)).start()
    assert barrier.wait_answered(0.3, receipt=True, timeout_s=5.0)
