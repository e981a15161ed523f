"""The task suite as data, task chains, seeded episode plans, and bit-for-bit episode starts."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.world import PiperWorld
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.tasks.planning import plan_episode
from ssm_vla.tasks.suite import load_suite

SPEC_ARGS = (["put_ball_in_box"], 0, "A")


@pytest.fixture(scope="module")
def suite():
    return load_suite()


def start_state(world: PiperWorld, scene) -> list[np.ndarray]:
    """Everything an episode start sets: object poses, drawer, full robot state."""
    state = world.robot_state()
    return [*(world.body_pose(body) for body in scene.objects.values()), np.array([scene.drawer_opening(world)]),
            state.arm_positions, state.arm_velocities, np.array([state.gripper_opening, state.gripper_velocity])]


def started(world: PiperWorld, suite, spec) -> list[np.ndarray]:
    run = EpisodeRun(world, suite, spec)
    run.start()
    return start_state(world, run.scene)


def identical(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_the_suite_has_at_least_nine_tasks_including_put_ball_in_box(suite):
    assert len(suite.tasks) >= 9 and "put_ball_in_box" in suite.tasks


def test_every_task_has_at_least_two_distinct_instruction_paraphrases(suite):
    for name, task in suite.tasks.items():
        assert len(set(task.instructions)) >= 2, name


def test_every_task_knows_its_own_name(suite):
    assert all(task.name == name for name, task in suite.tasks.items())


def test_variants_a_b_c_are_for_training_and_d_is_held_out(suite):
    assert {name: v.split for name, v in suite.variants.items()} == {"A": "train", "B": "train", "C": "train",
                                                                      "D": "test"}


@pytest.mark.parametrize("first, second", list(itertools.combinations("ABCD", 2)))
def test_any_two_variants_differ_in_table_furniture_lighting_and_camera(suite, first, second):
    a, b = suite.variant(first), suite.variant(second)
    assert a.table.rgba != b.table.rgba and a.table.texture != b.table.texture
    assert a.box_xy != b.box_xy and a.drawer_xy != b.drawer_xy
    assert a.lighting != b.lighting
    assert a.scene_camera_offset != b.scene_camera_offset


def test_the_test_variant_uses_a_table_look_no_training_variant_has(suite):
    test = suite.variant("D").table
    train = [suite.variant(n).table for n in "ABC"]
    assert all(test.rgba != t.rgba and test.texture != t.texture for t in train)


def test_an_unknown_variant_is_refused_with_the_choices(suite):
    with pytest.raises(KeyError, match="A, B, C, D"):
        suite.variant("E")
    with pytest.raises(KeyError, match="A, B, C, D"):
        plan_episode(suite, [], 0, "E")


def test_an_unknown_task_is_refused_with_the_choices(suite):
    with pytest.raises(KeyError, match="put_ball_in_box, push_red_block_left"):
        suite.task("juggle")
    with pytest.raises(KeyError, match="put_ball_in_box, push_red_block_left"):
        plan_episode(suite, ["juggle"], 0, "A")


def test_plan_episode_is_a_function_of_its_arguments(suite):
    assert plan_episode(suite, *SPEC_ARGS) == plan_episode(suite, *SPEC_ARGS)
    assert plan_episode(suite, [], 3, "D") == plan_episode(suite, [], 3, "D")


def test_other_seeds_place_the_objects_elsewhere(suite):
    placements = [plan_episode(suite, ["put_ball_in_box"], seed, "A").objects for seed in range(5)]
    assert all(a != b for a, b in itertools.combinations(placements, 2))


def test_the_variant_also_seeds_the_plan(suite):
    assert plan_episode(suite, [], 0, "A").objects != plan_episode(suite, [], 0, "B").objects


def test_planned_objects_start_in_their_regions_and_apart(suite):
    for seed in range(10):
        objects = plan_episode(suite, [], seed, "C").objects
        assert set(objects) == set(suite.objects)
        for name, start in objects.items():
            region = suite.start_regions[name]
            assert region.x[0] <= start.x <= region.x[1] and region.y[0] <= start.y <= region.y[1]
            assert region.yaw[0] <= start.yaw <= region.yaw[1]
        for a, b in itertools.combinations(objects.values(), 2):
            assert math.hypot(a.x - b.x, a.y - b.y) >= suite.min_separation


def test_each_planned_instruction_is_a_paraphrase_of_its_task(suite):
    spec = plan_episode(suite, [], 4, "B")
    assert len(spec.instructions) == len(spec.tasks) == 5
    for task, instruction in zip(spec.tasks, spec.instructions, strict=True):
        assert instruction in suite.task(task).instructions


def test_instructions_given_with_the_episode_replace_the_paraphrases_and_change_nothing_else(suite):
    drawn = plan_episode(suite, ["open_drawer", "lift_blue_block"], 3, "A")
    said = plan_episode(suite, ["open_drawer", "lift_blue_block"], 3, "A", instructions=["pull it", "up with blue"])
    assert said.instructions == ("pull it", "up with blue")
    assert (said.objects, said.drawer_open) == (drawn.objects, drawn.drawer_open)


@pytest.mark.parametrize("instructions, words", [(["only one"], "one per task"), (["a", " "], "empty instruction")])
def test_instructions_that_do_not_fit_the_tasks_are_refused(suite, instructions, words):
    with pytest.raises(ValueError, match=words):
        plan_episode(suite, ["open_drawer", "lift_blue_block"], 3, "A", instructions=instructions)


def test_a_chain_that_needs_the_drawer_open_plans_it_open(suite):
    assert plan_episode(suite, ["close_drawer"], 0, "A").drawer_open
    assert not plan_episode(suite, ["open_drawer"], 0, "A").drawer_open


def test_a_chain_that_cannot_run_is_refused_naming_the_unmet_requirement(suite):
    with pytest.raises(ValueError, match=r"close_drawer.*needs \{'drawer': 'open'\}"):
        plan_episode(suite, ["close_drawer", "close_drawer"], 0, "A")


def test_chain_problem_names_the_subtask_that_cannot_start(suite):
    facts = dict(suite.initial_facts, drawer="open")
    assert suite.chain_problem(["close_drawer"], facts) is None
    problem = suite.chain_problem(["close_drawer", "close_drawer"], facts)
    assert problem.startswith("subtask 1 (close_drawer) needs {'drawer': 'open'}")


def test_effects_carry_from_one_task_to_the_next(suite):
    facts = dict(suite.initial_facts, drawer="closed")
    after = suite.after("put_ball_in_box", suite.after("open_drawer", facts))
    assert after == dict(facts, drawer="open", pink_ball="box")
    assert not suite.can_start("put_ball_in_box", after)


@pytest.mark.parametrize("drawer", ["closed", "open"])
def test_sampled_chains_are_five_distinct_tasks_that_can_run(suite, drawer):
    facts = dict(suite.initial_facts, drawer=drawer)
    for seed in range(10):
        chain = suite.sample_chain(np.random.default_rng(seed), 5, facts)
        assert len(chain) == len(set(chain)) == 5
        assert suite.chain_problem(chain, facts) is None


def test_a_chain_longer_than_the_rules_allow_is_refused(suite):
    with pytest.raises(ValueError, match="no valid chain of 10 distinct tasks"):
        suite.sample_chain(np.random.default_rng(0), 10, dict(suite.initial_facts, drawer="closed"))


def test_fresh_worlds_start_the_same_episode_bit_for_bit(suite):
    spec = plan_episode(suite, *SPEC_ARGS)
    states = []
    for _ in range(2):
        world = PiperWorld()
        try:
            states.append(started(world, suite, spec))
        finally:
            world.close()
    assert identical(*states)


def test_an_episode_start_puts_the_arm_at_home_with_the_objects_at_rest(suite):
    spec = plan_episode(suite, *SPEC_ARGS)
    world = PiperWorld()
    try:
        run = EpisodeRun(world, suite, spec)
        run.start()
        scene = run.scene
        assert np.abs(world.robot_state().arm_positions - HOME_ARM_POSITIONS).max() < 0.01
        for name, start in spec.objects.items():
            pose = world.body_pose(scene.objects[name])
            assert pose[:2, 3] == pytest.approx([start.x, start.y], abs=2e-3)
            assert pose[2, 3] == pytest.approx(suite.objects[name].half_height, abs=2e-3)
    finally:
        world.close()


def test_restarting_the_same_episode_in_the_same_world_is_bit_for_bit(suite):
    spec = plan_episode(suite, *SPEC_ARGS)
    world = PiperWorld()
    try:
        first = started(world, suite, spec)
        second = started(world, suite, spec)
    finally:
        world.close()
    differences = [float(np.abs(a - b).max()) for a, b in zip(first, second, strict=True)]
    assert identical(first, second), f"max |difference| per item: {differences}"
