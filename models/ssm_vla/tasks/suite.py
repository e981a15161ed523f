"""The task suite as typed data, loaded from task_suite.yaml (next to this file), and the task-chain rules.

Tasks chain through symbolic facts (where the ball is, whether the drawer is open, ...): a task
may start when its `requires` hold, and its `effects` say what holds afterwards. That is what
makes the end state of one task a valid start for the next.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ssm_vla.config import ConfigError, from_mapping

SUITE_PATH = Path(__file__).with_name("task_suite.yaml")


@dataclass(frozen=True)
class ObjectSpec:
    shape: str  # "sphere" or "box"
    mass: float
    rgba: tuple[float, ...]
    friction: float = 1.0
    radius: float = 0.0  # sphere
    size: tuple[float, ...] = ()  # box: x, y, z

    @property
    def half_height(self) -> float:
        return self.radius if self.shape == "sphere" else self.size[2] / 2


@dataclass(frozen=True)
class FurnitureSpec:
    type: str  # "open_box" or "drawer"
    rgba: tuple[float, ...]
    inner_size: tuple[float, ...] = ()  # open_box
    height: float = 0.0
    wall: float = 0.0
    size: tuple[float, ...] = ()  # drawer cabinet
    tray_inner: tuple[float, ...] = ()
    travel: float = 0.0
    handle_height: float = 0.0
    tray_rgba: tuple[float, ...] = ()
    handle_rgba: tuple[float, ...] = ()


@dataclass(frozen=True)
class TableLook:
    rgba: tuple[float, ...]
    texture: str
    texture_seed: int


@dataclass(frozen=True)
class SceneVariant:
    split: str  # "train" or "test"
    table: TableLook
    box_xy: tuple[float, float]
    drawer_xy: tuple[float, float]
    lighting: dict[str, Any]
    scene_camera_offset: dict[str, tuple[float, ...]]
    name: str = ""


@dataclass(frozen=True)
class StartRegion:
    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class TaskSpec:
    instructions: tuple[str, ...]
    skill: dict[str, Any]
    success: dict[str, Any]
    requires: dict[str, Any] = field(default_factory=dict)
    effects: dict[str, Any] = field(default_factory=dict)
    name: str = ""


@dataclass(frozen=True)
class TaskSuite:
    objects: dict[str, ObjectSpec]
    furniture: dict[str, FurnitureSpec]
    start_regions: dict[str, StartRegion]
    min_separation: float
    variants: dict[str, SceneVariant]
    facts: dict[str, tuple[str, ...]]
    initial_facts: dict[str, str]
    tasks: dict[str, TaskSpec]

    def variant(self, name: str) -> SceneVariant:
        if name not in self.variants:
            raise KeyError(f"unknown scene variant {name!r}; the suite has {', '.join(self.variants)}")
        return self.variants[name]

    def task(self, name: str) -> TaskSpec:
        if name not in self.tasks:
            raise KeyError(f"unknown task {name!r}; the suite has {', '.join(self.tasks)}")
        return self.tasks[name]

    # -- chains ---------------------------------------------------------------------------------
    def can_start(self, task: str, facts: dict[str, str]) -> bool:
        for fact, allowed in self.task(task).requires.items():
            allowed = allowed if isinstance(allowed, (list, tuple)) else [allowed]
            if facts.get(fact) not in allowed:
                return False
        return True

    def after(self, task: str, facts: dict[str, str]) -> dict[str, str]:
        out = dict(facts)
        for fact, change in self.task(task).effects.items():
            out[fact] = change.get(facts[fact], facts[fact]) if isinstance(change, dict) else change
        return out

    def chain_problem(self, tasks: list[str], facts: dict[str, str]) -> str | None:
        """Why `tasks` cannot run in order from `facts`, or None if it can."""
        for i, task in enumerate(tasks):
            self.task(task)
            if not self.can_start(task, facts):
                unmet = {k: v for k, v in self.task(task).requires.items() if facts.get(k) not in
                         (v if isinstance(v, (list, tuple)) else [v])}
                return f"subtask {i} ({task}) needs {unmet}, but the state then is {facts}"
            facts = self.after(task, facts)
        return None

    def sample_chain(self, rng: np.random.Generator, length: int, facts: dict[str, str]) -> list[str]:
        """A random chain of `length` distinct tasks that is valid from `facts`."""
        for _ in range(1000):
            chain, state = [], dict(facts)
            for _ in range(length):
                options = [t for t in self.tasks if t not in chain and self.can_start(t, state)]
                if not options:
                    break
                task = options[rng.integers(len(options))]
                chain.append(task)
                state = self.after(task, state)
            if len(chain) == length:
                return chain
        raise ValueError(f"no valid chain of {length} distinct tasks starts from {facts}")


@lru_cache(maxsize=4)
def load_suite(path: Path = SUITE_PATH) -> TaskSuite:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the task suite: {exc}") from None
    suite = from_mapping(TaskSuite, data, where=str(path))
    variants = {n: _named(v, n) for n, v in suite.variants.items()}
    tasks = {n: _named(t, n) for n, t in suite.tasks.items()}
    for name, task in tasks.items():
        for fact in (*task.requires, *task.effects):
            if fact not in suite.facts:
                raise ConfigError(f"{path}: task {name} uses unknown fact {fact!r}")
    return TaskSuite(suite.objects, suite.furniture, suite.start_regions, suite.min_separation, variants,
                     suite.facts, suite.initial_facts, tasks)


def _named(spec, name):
    return type(spec)(**{**spec.__dict__, "name": name})
