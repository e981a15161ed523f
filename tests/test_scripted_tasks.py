"""Every task is solvable: its scripted expert succeeds, and its success is not there for free."""

from __future__ import annotations

import pytest

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.scripted import ScriptedRunner
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.tasks.planning import plan_episode
from ssm_vla.tasks.suite import load_suite
from ssm_vla_ros.driver_commands import JointTarget

SUITE = load_suite()
# One training variant and the held-out one, each with its own seed.
CASES = [pytest.param(task, variant, seed, id=f"{task}-{variant}{seed}")
         for variant, seed in (("A", 0), ("D", 1)) for task in SUITE.tasks]


@pytest.fixture(scope="module")
def runner():
    runner = ScriptedRunner(SUITE)
    yield runner
    runner.world.close()


def fresh_start(runner: ScriptedRunner, task: str, variant: str, seed: int) -> EpisodeRun:
    run = EpisodeRun(runner.world, SUITE, plan_episode(SUITE, [task], seed, variant))
    run.start()
    return run


@pytest.mark.parametrize("task, variant, seed", CASES)
def test_a_task_is_not_done_when_its_episode_starts(runner, task, variant, seed):
    assert not fresh_start(runner, task, variant, seed).holds(task)


@pytest.mark.parametrize("task, variant, seed", CASES[: len(SUITE.tasks)])
def test_a_task_is_not_done_by_holding_still_at_home(runner, task, variant, seed):
    run = fresh_start(runner, task, variant, seed)
    runner.world.command(JointTarget(HOME_ARM_POSITIONS, runner.world.target.gripper))
    runner.world.step(400)  # 2 s
    assert not run.holds(task)


@pytest.mark.parametrize("task, variant, seed", CASES)
def test_the_scripted_solution_of_a_task_succeeds(runner, task, variant, seed):
    result = runner.run(plan_episode(SUITE, [task], seed, variant))
    assert result.failure == ""
    assert result.success and result.done == [True]


def test_a_five_task_chain_in_the_test_variant_completes_its_subtasks_in_order(runner):
    spec = plan_episode(SUITE, [], seed=0, variant="D")
    result = runner.run(spec)
    assert len(result.done) == len(spec.tasks) == 5
    assert result.done[0], result.failure
    completed = result.done.count(True)
    assert result.done == [True] * completed + [False] * (5 - completed)  # a prefix: never out of order
