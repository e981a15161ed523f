"""Lock-step timing of the sim bridge: sim time moves only as the awaited streams answer."""

from __future__ import annotations

import time

import pytest
from sensor_msgs.msg import JointState
from ssm_vla_msgs.msg import PolicyStatus
from ssm_vla_msgs.srv import ResetEpisode

from ros_helpers import spin_until
from bridge_helpers import Watch, stamp_of, start_bridge

pytestmark = pytest.mark.ros
SCENE = "cameras/scene/color/image_raw"


def test_lock_step_time_advances_only_when_the_awaited_command_arrives(processes, ros_node):
    start_bridge(processes, "lockstep_bridge", timing_mode="lockstep", lockstep_wait_for="joint_command",
                 start_enabled=True)
    watch = Watch(ros_node)
    assert spin_until(ros_node, lambda: bool(watch.states), 40)  # re-sent while it waits: late joiners get it
    watch.spin(1.0)
    stuck = stamp_of(watch.states[-1])
    assert {stamp_of(s) for s in watch.states} == {stuck}  # nobody answered: time has not moved
    for step in range(1, 6):
        answer = JointState(name=list(watch.states[-1].name), position=list(watch.states[-1].position))
        answer.header.stamp = watch.states[-1].header.stamp
        watch.command_pub.publish(answer)
        assert spin_until(ros_node, lambda sent=answer: stamp_of(watch.states[-1]) > stamp_of(sent), 10)
        watch.spin(0.3)
        assert stamp_of(watch.states[-1]) == pytest.approx(stuck + step * 0.005, abs=1e-6)  # one tick per answer


def test_a_reset_while_lock_step_waits_moves_on_to_the_new_episode(processes, ros_node):
    # Waiting for the tick's command when the reset comes: the old tick's chunk must not be awaited,
    # since a policy answers only observations of the new episode.
    start_bridge(processes, "reset_bridge", timing_mode="lockstep", lockstep_wait_for="joint_command,action_chunk",
                 start_enabled=True)
    watch = Watch(ros_node)
    assert spin_until(ros_node, lambda: bool(watch.states), 40)
    stuck = stamp_of(watch.states[-1])
    assert spin_until(ros_node, watch.reset_client.service_is_ready, 20)
    future = watch.reset_client.call_async(ResetEpisode.Request(tasks=["open_drawer"], seed=1, variant="A"))
    assert spin_until(ros_node, future.done, 30) and future.result().success
    assert spin_until(ros_node, lambda: stamp_of(watch.states[-1]) > stuck, 10)


def test_a_joint_state_fault_cleared_while_lock_step_waits_sends_the_waiting_tick_s_state(processes, ros_node):
    # Its joint state dropped, a tick is never answered: the re-sends must carry the state once the fault is cleared,
    # or sim time stays stuck for good (an evaluation's next chain then never started).
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    start_bridge(processes, "fault_bridge", timing_mode="lockstep", lockstep_wait_for="joint_command",
                 start_enabled=True, fault_joint_states="drop")
    watch = Watch(ros_node)
    assert spin_until(ros_node, lambda: bool(watch.clocks), 40)
    watch.spin(0.5)
    assert watch.states == [] and len(set(watch.clocks)) == 1  # no state to answer: time stands still
    client = ros_node.create_client(SetParameters, "/fault_bridge/set_parameters")
    assert spin_until(ros_node, client.service_is_ready, 20)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter("fault_joint_states", value="").to_parameter_msg()]))
    assert spin_until(ros_node, future.done, 10) and future.result().results[0].successful
    assert spin_until(ros_node, lambda: bool(watch.states), 10)
    assert stamp_of(watch.states[-1]) == pytest.approx(watch.clocks[-1], abs=1e-9)  # the waiting tick's state
    answer = JointState(name=list(watch.states[-1].name), position=list(watch.states[-1].position))
    answer.header.stamp = watch.states[-1].header.stamp
    watch.command_pub.publish(answer)
    assert spin_until(ros_node, lambda: stamp_of(watch.states[-1]) > stamp_of(answer), 10)


def test_with_a_policy_latency_a_frame_is_awaited_that_long_after_it_and_a_status_answers_it(processes, ros_node):
    # The policy's inference costs 50 ms of sim time: sim time runs on to frame + 50 ms, then waits for the
    # frame's answer; a policy passing over a frame answers with PolicyStatus.observation_stamp.
    start_bridge(processes, "latency_bridge", timing_mode="lockstep", lockstep_wait_for="action_chunk",
                 lockstep_policy_latency_s=0.05, start_enabled=True)
    watch = Watch(ros_node)
    status = ros_node.create_publisher(PolicyStatus, "policy_status", 10)
    assert spin_until(ros_node, lambda: bool(watch.images[SCENE]), 40)
    for _ in range(3):
        frame = watch.images[SCENE][-1]
        assert spin_until(ros_node, lambda f=frame: watch.clocks and watch.clocks[-1] >= stamp_of(f) + 0.05 - 1e-6, 10)
        watch.spin(0.5)
        assert watch.clocks[-1] == pytest.approx(stamp_of(frame) + 0.05, abs=1e-6)  # waits there for the answer
        status.publish(PolicyStatus(observation_stamp=frame.header.stamp))
        assert spin_until(ros_node, lambda f=frame: stamp_of(watch.images[SCENE][-1]) > stamp_of(f), 10)
        assert stamp_of(watch.images[SCENE][-1]) == pytest.approx(stamp_of(frame) + 0.1, abs=1e-6)


def test_each_episode_waits_until_the_policy_has_taken_it_in(processes, ros_node):
    # A frame of a new episode must never reach a policy still in the old one: with `episode` awaited,
    # sim time stands still after the status that starts an episode until PolicyStatus names it.
    start_bridge(processes, "episode_bridge", timing_mode="lockstep", lockstep_wait_for="episode", start_enabled=True)
    watch = Watch(ros_node)
    status = ros_node.create_publisher(PolicyStatus, "policy_status", 10)
    assert spin_until(ros_node, lambda: len(watch.episodes) >= 2, 40)  # sent again while it waits
    watch.spin(0.5)
    first = watch.episodes[-1]
    assert {stamp_of(e) for e in watch.episodes} == {stamp_of(first)} and first.elapsed_s == 0.0
    status.publish(PolicyStatus(episode_id=first.episode_id, subtask=0))
    assert spin_until(ros_node, lambda: watch.clocks and watch.clocks[-1] > stamp_of(first) + 0.5, 20)
    assert watch.reset(["open_drawer"], 1, "A").success
    watch.spin(0.5)
    second = watch.episodes[-1]
    assert second.episode_id == first.episode_id + 1
    assert watch.clocks[-1] <= stamp_of(second) + 1e-6  # not a tick of the new episode yet
    status.publish(PolicyStatus(episode_id=second.episode_id, subtask=0))
    assert spin_until(ros_node, lambda: watch.clocks[-1] > stamp_of(second) + 0.5, 20)


def test_a_frame_answered_with_a_chunk_waits_until_the_executor_confirms_it(processes, ros_node):
    # The chunk reaches the bridge and the executor on different paths; sim time must not run on before the
    # executor has it, or it would take effect a tick later on a busy machine.
    from std_msgs.msg import Header

    start_bridge(processes, "receipt_bridge", timing_mode="lockstep", lockstep_wait_for="action_chunk,chunk_receipt",
                 start_enabled=True)
    watch = Watch(ros_node)
    status = ros_node.create_publisher(PolicyStatus, "policy_status", 10)
    receipts = ros_node.create_publisher(Header, "chunk_receipts", 10)
    assert spin_until(ros_node, lambda: bool(watch.images[SCENE]), 40)
    frame = watch.images[SCENE][-1]
    status.publish(PolicyStatus(observation_stamp=frame.header.stamp, chunk_stamp=frame.header.stamp))
    watch.spin(0.5)
    assert watch.clocks[-1] == pytest.approx(stamp_of(frame), abs=1e-6)  # answered, but not yet received
    receipts.publish(Header(stamp=frame.header.stamp))
    assert spin_until(ros_node, lambda: watch.clocks[-1] > stamp_of(frame) + 0.01, 10)


def test_free_running_lock_step_moves_sim_time_on_by_itself(processes, ros_node):
    start_bridge(processes, "free_bridge", timing_mode="lockstep")
    watch = Watch(ros_node)
    assert spin_until(ros_node, lambda: len(watch.clocks) > 10, 40)
    first = watch.clocks[-1]
    started = time.monotonic()
    watch.spin(1.0)
    assert watch.clocks[-1] - first > 0.5 * (time.monotonic() - started)


@pytest.mark.parametrize("parameter, value, reason", [
    ("timing_mode", "fast", "parameter timing_mode must be one of 'realtime', 'lockstep'"),
    ("lockstep_wait_for", "policy", "lockstep_wait_for: unknown stream(s) ['policy']"),
    ("camera_rate_hz", "7.0", "camera_rate_hz must divide 200 Hz"),
    ("lockstep_policy_latency_s", "0.1", "lockstep_policy_latency_s must be in [0, 0.1) s"),
    ("episode_tasks", "fly_away", "first episode: unknown task 'fly_away'"),
])
def test_a_bridge_with_bad_parameters_exits_with_a_one_line_reason(processes, parameter, value, reason):
    proc = start_bridge(processes, "misconfigured_bridge", **{parameter: value})
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert f"sim_bridge: error: {reason}" in err
    assert "Traceback" not in err
