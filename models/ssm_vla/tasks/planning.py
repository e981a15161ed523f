"""An episode's start, planned from the task suite and a seed: the task chain, its instructions, the object
placements and the drawer. ROS-free and simulator-free: the evaluation plans chains with it, and the simulator
builds the scene from the plan. The same (tasks, seed, variant) always gives the same plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ssm_vla.tasks.suite import TaskSuite


@dataclass(frozen=True)
class ObjectStart:
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class PlannedEpisode:
    """What an operator asks the sim to reset to: collect's episodes and eval's chains. The sim plans the rest of
    the start (EpisodeSpec: placements, drawer) from these with plan_episode, the same way every time."""

    tasks: tuple[str, ...]
    seed: int
    variant: str
    instructions: tuple[str, ...]  # what the policy is told, one per subtask


@dataclass(frozen=True)
class EpisodeSpec:
    tasks: tuple[str, ...]
    seed: int
    variant: str
    instructions: tuple[str, ...]
    drawer_open: bool
    objects: dict[str, ObjectStart]


def plan_episode(suite: TaskSuite, tasks: list[str] | tuple[str, ...], seed: int, variant: str,
                 chain_length: int = 5, instructions: list[str] | tuple[str, ...] = ()) -> EpisodeSpec:
    """The start of an episode: task chain, instructions, object placements, drawer state.

    With no tasks, a random valid chain of `chain_length` tasks is drawn. The result depends only
    on (tasks, seed, variant). `instructions`, one per task, replace the suite's paraphrases (the
    draw from the seed still happens, so the scene is the same either way).
    """
    suite.variant(variant)
    rng = np.random.default_rng([int(seed), ord(variant[0])])
    drawer_states = [("closed", "open")[i] for i in rng.permutation(2)]
    tasks = list(tasks)
    if tasks:
        problems = []
        for drawer in drawer_states:
            facts = dict(suite.initial_facts, drawer=drawer)
            problem = suite.chain_problem(tasks, facts)
            if problem is None:
                break
            problems.append(problem)
        else:
            raise ValueError(f"task chain {tasks} cannot run: {problems[0]}")
    else:
        drawer = drawer_states[0]
        tasks = suite.sample_chain(rng, chain_length, dict(suite.initial_facts, drawer=drawer))
    drawn = tuple(str(rng.choice(suite.task(t).instructions)) for t in tasks)
    if instructions:
        if len(instructions) != len(tasks):
            raise ValueError(f"{len(instructions)} instructions for {len(tasks)} tasks {list(tasks)}: give one per task")
        if not all(str(text).strip() for text in instructions):
            raise ValueError(f"empty instruction in {list(instructions)}")
        drawn = tuple(str(text).strip() for text in instructions)
    return EpisodeSpec(tuple(tasks), int(seed), variant, drawn, drawer == "open", _place_objects(suite, rng))


def _place_objects(suite: TaskSuite, rng: np.random.Generator) -> dict[str, ObjectStart]:
    placed: dict[str, ObjectStart] = {}
    for name, region in suite.start_regions.items():
        for _ in range(1000):
            candidate = ObjectStart(float(rng.uniform(*region.x)), float(rng.uniform(*region.y)),
                                    float(rng.uniform(*region.yaw)))
            if all(math.hypot(candidate.x - o.x, candidate.y - o.y) >= suite.min_separation for o in placed.values()):
                placed[name] = candidate
                break
        else:
            raise ValueError(f"cannot place {name} {suite.min_separation} m from the other objects")
    return placed
