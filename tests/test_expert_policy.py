"""The scripted expert as a policy: chunks in the policy's action spaces, subtasks, failure."""

from __future__ import annotations

import numpy as np
import pytest

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.expert_policy import FAILED, FINISHED, RUNNING, ExpertPolicy
from piper_sim_bridge.experts import Expert
from piper_sim_bridge.world import PiperWorld
from ssm_vla.action_space import get_action_space, tcp_poses
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla.tasks.planning import plan_episode
from ssm_vla.tasks.suite import load_suite
from ssm_vla_ros.driver_commands import JointTarget

HORIZON, PERIOD_TICKS = 10, 20


@pytest.fixture(scope="module")
def world():
    w = PiperWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def suite():
    return load_suite()


@pytest.fixture(scope="module")
def kinematics():
    return PiperKinematics()


def start(world, suite, task: str, seed: int = 0) -> EpisodeRun:
    run = EpisodeRun(world, suite, plan_episode(suite, [task], seed, "A"))
    run.start()
    return run


def joint_targets(chunk_actions, space_name, observed_q, kinematics) -> np.ndarray:
    """What the executor would aim at: joint targets for every row (IK for pose spaces)."""
    space = get_action_space(space_name)
    if space.kind == "joint_absolute":
        return np.asarray(chunk_actions)
    q, out = observed_q, []
    for pose, row in zip(tcp_poses(space, chunk_actions, kinematics.forward(observed_q)), chunk_actions):
        result = kinematics.inverse(pose, q, rest=HOME_ARM_POSITIONS)
        assert result.success
        q = result.q
        out.append(np.r_[q, row[6]])
    return np.array(out)


def follow(world, run, policy, kinematics, max_s: float = 30.0, command: bool = True) -> None:
    """Observe every PERIOD_TICKS, and move linearly through each chunk's rows (an executor stand-in)."""
    previous = targets = None
    chunk_tick = 0
    for _ in range(round(max_s * 200)):
        if (world.tick - run.start_tick) % PERIOD_TICKS == 0:
            q = world.robot_state().arm_positions.copy()
            chunk = policy.chunk(world.tick, q)
            previous = np.r_[world.target.arm, world.target.gripper]
            targets = joint_targets(chunk.actions, policy.space.name, q, kinematics)
            chunk_tick = world.tick
            if policy.state != RUNNING:
                return
        if command:
            points = np.vstack([previous, targets])
            s = (world.tick - chunk_tick) / PERIOD_TICKS
            i = int(s)
            target = points[i] * (1 - (s - i)) + points[min(i + 1, len(points) - 1)] * (s - i)
            world.command(JointTarget(target[:6], float(target[6])))
        world.step()
        run.update()


def test_joint_space_rows_are_the_expert_stream_one_period_apart(world, suite, kinematics):
    run = start(world, suite, "put_ball_in_box")
    stream = [t for _, t in zip(range(HORIZON * PERIOD_TICKS), Expert(run, kinematics).commands())]
    run = start(world, suite, "put_ball_in_box")
    policy = ExpertPolicy(run, "joint_absolute@1", HORIZON, PERIOD_TICKS, kinematics)
    chunk = policy.chunk(world.tick, world.robot_state().arm_positions)
    assert chunk.actions.shape == (HORIZON, 7)
    for i, row in enumerate(chunk.actions):
        expected = stream[(i + 1) * PERIOD_TICKS - 1]
        np.testing.assert_allclose(row[:6], expected.arm, atol=1e-12)
        assert row[6] == pytest.approx(expected.gripper)


def test_ee_delta_rows_lead_from_the_observed_pose_to_the_expert_targets(world, suite, kinematics):
    run = start(world, suite, "put_ball_in_box")
    policy = ExpertPolicy(run, "ee_delta@1", HORIZON, PERIOD_TICKS, kinematics)
    joint_policy = ExpertPolicy(start(world, suite, "put_ball_in_box"), "joint_absolute@1", HORIZON, PERIOD_TICKS,
                                kinematics)
    observed = world.robot_state().arm_positions
    deltas = policy.chunk(world.tick, observed).actions
    joints = joint_policy.chunk(world.tick, observed).actions
    poses = tcp_poses(get_action_space("ee_delta@1"), deltas, kinematics.forward(observed))
    for pose, row in zip(poses, joints):
        np.testing.assert_allclose(pose, kinematics.forward(row[:6]), atol=1e-9)


@pytest.mark.parametrize("space", ["ee_delta@1", "ee_absolute@1", "joint_absolute@1"])
def test_following_the_chunks_solves_the_task(world, suite, kinematics, space):
    run = start(world, suite, "put_ball_in_box", seed=3)
    policy = ExpertPolicy(run, space, HORIZON, PERIOD_TICKS, kinematics)
    follow(world, run, policy, kinematics)
    assert policy.state == FINISHED, policy.reason
    assert run.done == [True]


def test_a_chain_moves_on_to_the_next_subtask(world, suite, kinematics):
    run = EpisodeRun(world, suite, plan_episode(suite, ["open_drawer", "push_red_block_left"], 1, "A"))
    run.start()
    policy = ExpertPolicy(run, "ee_delta@1", HORIZON, PERIOD_TICKS, kinematics)
    follow(world, run, policy, kinematics, max_s=40)
    assert policy.state == FINISHED, policy.reason
    assert run.done == [True, True]


def test_an_arm_that_does_not_follow_fails_the_subtask_with_the_reason(world, suite, kinematics):
    run = start(world, suite, "lift_blue_block")
    policy = ExpertPolicy(run, "ee_delta@1", HORIZON, PERIOD_TICKS, kinematics)
    follow(world, run, policy, kinematics, command=False)
    assert policy.state == FAILED
    assert "lift_blue_block" in policy.reason and "not done" in policy.reason


def test_after_finishing_the_chunks_hold_the_last_target(world, suite, kinematics):
    run = start(world, suite, "open_drawer")
    policy = ExpertPolicy(run, "joint_absolute@1", HORIZON, PERIOD_TICKS, kinematics)
    follow(world, run, policy, kinematics)
    assert policy.state == FINISHED
    rows = policy.chunk(world.tick + PERIOD_TICKS, world.robot_state().arm_positions).actions
    np.testing.assert_allclose(rows, np.repeat(rows[:1], HORIZON, axis=0))


def test_bad_horizon_or_period_is_refused(world, suite):
    run = start(world, suite, "open_drawer")
    with pytest.raises(ValueError, match="positive"):
        ExpertPolicy(run, "ee_delta@1", 0, PERIOD_TICKS)
    with pytest.raises(KeyError, match="unknown action space"):
        ExpertPolicy(run, "ee_velocity@9", HORIZON, PERIOD_TICKS)
