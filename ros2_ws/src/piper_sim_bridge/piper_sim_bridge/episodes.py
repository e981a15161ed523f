"""Episodes in the sim: building the planned start (ssm_vla.tasks.planning: seeded, bit-for-bit repeatable) and
judging success as it runs.

A task's success predicate is checked every tick while its subtask is current; the first tick it
holds marks the subtask done and the next one starts (CALVIN's rule). Predicates read sim state
only, relative to the state at the moment their subtask started where they need a reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from piper_sim_bridge.scene import Scene, build_scene
from piper_sim_bridge.world import PiperWorld, p
from ssm_vla.robot.description import HOME_ARM_POSITIONS, POWER_ON_REST_ARM_POSITIONS
from ssm_vla.tasks.planning import EpisodeSpec
from ssm_vla.tasks.suite import TaskSuite

SETTLE_S = 0.25  # objects drop a fraction of a millimetre onto the table, then rest
START_GRIPPER_OPENING = 0.05
# Where an episode puts the arm and gripper (opening, m): the home posture the demonstrations start from,
# or the power-on rest pose a real Piper starts in (gripper closed, as the driver leaves it on enable).
START_POSES = {"home": (HOME_ARM_POSITIONS, START_GRIPPER_OPENING), "rest": (POWER_ON_REST_ARM_POSITIONS, 0.0)}


def yaw_of(pose: np.ndarray) -> float:
    return math.atan2(pose[1, 0], pose[0, 0])


def wrap_half_turn(angle: float) -> float:
    """Angle wrapped to [-pi/2, pi/2]: a block looks the same after half a turn."""
    return angle - math.pi * round(angle / math.pi)


@dataclass
class EpisodeRun:
    """A planned episode applied to a world, with its success bookkeeping.

    start() rebuilds the scene from scratch (about 20 ms): PyBullet keeps contact caches across pose
    resets, so reusing a scene would make an episode's start depend on the episodes before it.
    """

    world: PiperWorld
    suite: TaskSuite
    spec: EpisodeSpec
    scene: Scene | None = None
    done: list[bool] = field(default_factory=list)
    current: int = 0
    start_tick: int = 0
    start_pose: str = "home"  # a key of START_POSES
    _reference: dict[str, np.ndarray] = field(default_factory=dict)

    def start(self) -> None:
        self.scene = build_scene(self.world, self.suite, self.spec.variant)
        c = self.world.client
        for name, start in self.spec.objects.items():
            body = self.scene.objects[name]
            z = self.suite.objects[name].half_height + 0.0005
            p.resetBasePositionAndOrientation(body, [start.x, start.y, z], p.getQuaternionFromEuler([0, 0, start.yaw]),
                                              physicsClientId=c)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        travel = self.suite.furniture["drawer"].travel
        p.resetJointState(self.scene.drawer, self.scene.drawer_joint, -0.95 * travel if self.spec.drawer_open else 0.0,
                          0.0, physicsClientId=c)
        self.world.reset_robot(*START_POSES[self.start_pose])
        self.world.step(round(SETTLE_S * self.world.physics.control_hz))
        self.start_tick = self.world.tick
        self.done = [False] * len(self.spec.tasks)
        self.current = 0
        self._remember()

    @property
    def finished(self) -> bool:
        return self.current >= len(self.spec.tasks)

    @property
    def instruction(self) -> str:
        return "" if self.finished else self.spec.instructions[self.current]

    @property
    def task(self) -> str:
        return "" if self.finished else self.spec.tasks[self.current]

    def elapsed_s(self) -> float:
        return (self.world.tick - self.start_tick) / self.world.physics.control_hz

    def update(self) -> bool:
        """Check the current subtask; return True when it has just been completed."""
        if self.finished or not self.holds(self.spec.tasks[self.current]):
            return False
        self.done[self.current] = True
        self.current += 1
        self._remember()
        return True

    def _remember(self) -> None:
        self._reference = {n: self.world.body_pose(b) for n, b in self.scene.objects.items()}

    # -- predicates -----------------------------------------------------------------------------
    def holds(self, task: str) -> bool:
        rule = dict(self.suite.task(task).success)
        kind = rule.pop("type")
        return getattr(self, f"_is_{kind}")(**rule)

    def _pose(self, name: str) -> np.ndarray:
        return self.world.body_pose(self.scene.objects[name])

    def _held(self, name: str) -> bool:
        return self.world.touching(self.scene.objects[name], self.world.robot)

    def _on_table(self, name: str) -> bool:
        return self._pose(name)[2, 3] < self.suite.objects[name].half_height + 0.01

    def _is_inside(self, object: str, container: str) -> bool:
        if self._held(object):
            return False
        if container == "box":
            spec = self.suite.furniture["box"]
            local = np.linalg.inv(self.world.body_pose(self.scene.box)) @ self._pose(object)[:, 3]
            return bool(abs(local[0]) < spec.inner_size[0] / 2 and abs(local[1]) < spec.inner_size[1] / 2
                        and local[2] < spec.height)
        if container == "drawer":
            spec = self.suite.furniture["drawer"]
            local = np.linalg.inv(self.scene.drawer_tray_pose(self.world)) @ self._pose(object)[:, 3]
            depth, width, wall = spec.tray_inner
            return bool(0.0 < local[0] < depth + 0.016 and abs(local[1]) < width / 2 and local[2] < wall + 0.01)
        raise ValueError(f"unknown container {container!r}")

    def _is_displaced(self, object: str, direction, min_distance: float) -> bool:
        moved = self._pose(object)[:2, 3] - self._reference[object][:2, 3]
        return bool(self._on_table(object) and moved @ np.asarray(direction, float) >= min_distance)

    def _is_lifted(self, object: str, min_height: float) -> bool:
        return bool(self._pose(object)[2, 3] - self.suite.objects[object].half_height >= min_height)

    def _is_on_top(self, object: str, base: str) -> bool:
        top, bottom = self._pose(object), self._pose(base)
        rest = self.suite.objects[object].half_height + self.suite.objects[base].half_height
        return bool(not self._held(object) and self.world.touching(self.scene.objects[object], self.scene.objects[base])
                    and abs(top[2, 3] - bottom[2, 3] - rest) < 0.01)

    def _is_drawer_open(self, min_opening: float) -> bool:
        return self.scene.drawer_opening(self.world) >= min_opening

    def _is_drawer_closed(self, max_opening: float) -> bool:
        return self.scene.drawer_opening(self.world) <= max_opening

    def _is_rotated(self, object: str, min_deg: float, max_deg: float) -> bool:
        turned = math.degrees(wrap_half_turn(yaw_of(self._pose(object)) - yaw_of(self._reference[object])))
        return bool(self._on_table(object) and not self._held(object) and min_deg <= turned <= max_deg)
