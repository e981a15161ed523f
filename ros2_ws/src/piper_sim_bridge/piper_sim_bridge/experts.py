"""Scripted solutions: privileged-state experts that solve each task through the driver's interface.

An expert reads object poses from the simulator, plans tool-frame waypoints (top-down grasps,
pushes, drawer pulls), turns them into joint targets with the project's Pinocchio IK, and emits one
driver command (JointTarget: six joint positions, gripper opening) per 200 Hz tick, the same
stream the executor will later send to the real driver.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from piper_sim_bridge.episodes import EpisodeRun, yaw_of
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics, pose_matrix, top_down_rotation
from ssm_vla_ros.driver_commands import JointTarget

OPEN = 0.07
CARRY_Z = 0.10  # tool height for carrying: a held ball clears the box's 6 cm walls
SPEED = 0.15  # m/s along straight tool paths
MIN_TCP_Z = 0.022  # the fingertips reach 2 cm below the TCP: keep them off the table


class ExpertFailure(RuntimeError):
    """The expert cannot go on (an unreachable waypoint); the episode counts as failed."""


@dataclass
class _Cursor:
    q: np.ndarray  # last commanded arm joints
    opening: float


class Expert:
    """Generates the driver commands that solve the current subtask of an episode."""

    def __init__(self, run: EpisodeRun, kinematics: PiperKinematics | None = None):
        self.run = run
        self.kin = kinematics or PiperKinematics()
        self.dt = 1.0 / run.world.physics.control_hz

    # -- primitives -----------------------------------------------------------------------------
    def _pose_now(self, cursor: _Cursor) -> np.ndarray:
        return self.kin.forward(cursor.q)

    def move(self, cursor: _Cursor, target: np.ndarray, opening: float | None = None,
             speed: float = SPEED) -> Iterator[JointTarget]:
        """Straight tool path (position lerp, rotation slerp) to `target`, smooth in time."""
        start = self._pose_now(cursor)
        distance = np.linalg.norm(target[:3, 3] - start[:3, 3])
        turn = np.linalg.norm(pin.log3(start[:3, :3].T @ target[:3, :3]))
        duration = max(distance / speed, turn / 1.5, 0.3)
        steps = max(1, round(duration / self.dt))
        opening = cursor.opening if opening is None else opening
        start_opening = cursor.opening
        rotation_step = pin.log3(start[:3, :3].T @ target[:3, :3])
        for i in range(1, steps + 1):
            s = i / steps
            s = s * s * (3 - 2 * s)  # smoothstep: zero velocity at both ends
            pose = pose_matrix(start[:3, 3] + s * (target[:3, 3] - start[:3, 3]),
                               start[:3, :3] @ pin.exp3(s * rotation_step))
            result = self.kin.inverse(pose, cursor.q, rest=HOME_ARM_POSITIONS)
            if not result.success or np.max(np.abs(result.q - cursor.q)) > 0.2:
                raise ExpertFailure(f"no IK solution near the path at {np.round(pose[:3, 3], 3).tolist()}")
            cursor.q = result.q
            cursor.opening = start_opening + s * (opening - start_opening)
            yield JointTarget(cursor.q.copy(), cursor.opening)

    def joint_move(self, cursor: _Cursor, q_target, duration: float = 1.2) -> Iterator[JointTarget]:
        start = cursor.q.copy()
        steps = round(duration / self.dt)
        for i in range(1, steps + 1):
            s = i / steps
            s = s * s * (3 - 2 * s)
            cursor.q = start + s * (np.asarray(q_target) - start)
            yield JointTarget(cursor.q.copy(), cursor.opening)

    def grip(self, cursor: _Cursor, opening: float, duration: float = 0.6) -> Iterator[JointTarget]:
        start = cursor.opening
        steps = round(duration / self.dt)
        for i in range(1, steps + 1):
            cursor.opening = start + (opening - start) * min(1.0, 2.0 * i / steps)
            yield JointTarget(cursor.q.copy(), cursor.opening)

    # -- helpers --------------------------------------------------------------------------------
    def _object(self, name: str) -> np.ndarray:
        return self.run.world.body_pose(self.run.scene.objects[name])

    def _grasp_yaw(self, name: str, preferred_turn: float = 0.0) -> float:
        """Tool yaw that closes the fingers across the object's narrow side, within joint6's reach."""
        pose = self._object(name)
        spec = self.run.suite.objects[name]
        neutral = math.atan2(pose[1, 3], pose[0, 3]) + math.pi / 2  # joint6 near 0 here
        if spec.shape == "sphere":
            return neutral
        narrow_axis = yaw_of(pose) + (math.pi / 2 if spec.size[1] <= spec.size[0] else 0.0)
        # A parallel gripper grasps the same way after half a turn: pick the turn closest to neutral,
        # biased against a rotation that will follow, so joint6 keeps room for it.
        goal = neutral - preferred_turn / 2
        return narrow_axis + math.pi * round((goal - narrow_axis) / math.pi)

    def _grasp_z(self, name: str) -> float:
        return max(self._object(name)[2, 3], MIN_TCP_Z)

    def _pick(self, cursor: _Cursor, name: str, preferred_turn: float = 0.0) -> Iterator[JointTarget]:
        pose = self._object(name)
        yaw = self._grasp_yaw(name, preferred_turn)
        x, y = pose[0, 3], pose[1, 3]
        rotation = top_down_rotation(yaw)
        yield from self.move(cursor, pose_matrix([x, y, CARRY_Z], rotation), OPEN)
        yield from self.move(cursor, pose_matrix([x, y, self._grasp_z(name)], rotation), OPEN, speed=0.1)
        yield from self.grip(cursor, 0.0)

    def _release_and_leave(self, cursor: _Cursor) -> Iterator[JointTarget]:
        yield from self.grip(cursor, OPEN, duration=0.5)
        here = self._pose_now(cursor)
        yield from self.move(cursor, pose_matrix([here[0, 3], here[1, 3], CARRY_Z], here[:3, :3]))
        yield from self.joint_move(cursor, HOME_ARM_POSITIONS)

    # -- skills ---------------------------------------------------------------------------------
    def commands(self) -> Iterator[JointTarget]:
        """Commands for the current subtask, ending back at the home posture."""
        state = self.run.world.robot_state()
        cursor = _Cursor(state.arm_positions.copy(), self.run.world.target.gripper)
        skill = dict(self.run.suite.task(self.run.task).skill)
        kind = skill.pop("type")
        yield from getattr(self, f"_skill_{kind}")(cursor, **skill)

    def _skill_pick_place(self, cursor: _Cursor, object: str, target: str) -> Iterator[JointTarget]:
        yield from self._pick(cursor, object)
        here = self._pose_now(cursor)
        yield from self.move(cursor, pose_matrix([here[0, 3], here[1, 3], CARRY_Z], here[:3, :3]), speed=0.1)
        if target == "box":
            goal = self.run.world.body_pose(self.run.scene.box)[:3, 3]
            release_z = CARRY_Z - 0.01
        else:  # drawer: the part of the tray already pulled out of the cabinet
            tray = self.run.scene.drawer_tray_pose(self.run.world)
            goal = (tray @ np.array([self.run.scene.drawer_opening(self.run.world) / 2 + 0.01, 0, 0, 1]))[:3]
            drawer = self.run.suite.furniture["drawer"]
            release_z = drawer.tray_inner[2] + 0.012 + self.run.suite.objects[object].half_height + 0.012
        yield from self.move(cursor, pose_matrix([goal[0], goal[1], CARRY_Z], here[:3, :3]))
        yield from self.move(cursor, pose_matrix([goal[0], goal[1], release_z], here[:3, :3]), speed=0.08)
        yield from self._release_and_leave(cursor)

    def _skill_push(self, cursor: _Cursor, object: str, direction, distance: float) -> Iterator[JointTarget]:
        pose = self._object(object)
        direction = np.asarray(direction, float) / np.linalg.norm(direction)
        spec = self.run.suite.objects[object]
        reach = 0.5 * max(spec.size[:2]) + 0.03  # start clear of the block whatever its yaw
        start = pose[:2, 3] - reach * direction
        end = pose[:2, 3] + (distance - reach + 0.035) * direction
        # Closed fingers push with their broad side: fingers separate across the push direction.
        yaw = math.atan2(direction[1], direction[0]) + math.pi / 2
        neutral = math.atan2(start[1], start[0]) + math.pi / 2
        yaw += math.pi * round((neutral - yaw) / math.pi)
        rotation = top_down_rotation(yaw)
        z = max(spec.half_height, MIN_TCP_Z) + 0.005
        yield from self.grip(cursor, 0.0, duration=0.3)
        yield from self.move(cursor, pose_matrix([*start, CARRY_Z], rotation))
        yield from self.move(cursor, pose_matrix([*start, z], rotation), speed=0.1)
        yield from self.move(cursor, pose_matrix([*end, z], rotation), speed=0.06)
        yield from self.move(cursor, pose_matrix([*end, CARRY_Z], rotation))
        yield from self.joint_move(cursor, HOME_ARM_POSITIONS)

    def _skill_lift(self, cursor: _Cursor, object: str, height: float) -> Iterator[JointTarget]:
        yield from self._pick(cursor, object)
        here = self._pose_now(cursor)
        up = pose_matrix([here[0, 3], here[1, 3], here[2, 3] + height], here[:3, :3])
        yield from self.move(cursor, up, speed=0.08)
        yield from self.grip(cursor, 0.0, duration=0.5)  # hold it up for a moment
        yield from self.move(cursor, here, speed=0.08)
        yield from self._release_and_leave(cursor)

    def _skill_stack(self, cursor: _Cursor, object: str, base: str) -> Iterator[JointTarget]:
        yield from self._pick(cursor, object)
        here = self._pose_now(cursor)
        yield from self.move(cursor, pose_matrix([here[0, 3], here[1, 3], CARRY_Z], here[:3, :3]), speed=0.1)
        base_pose = self._object(base)
        spec_base, spec_top = self.run.suite.objects[base], self.run.suite.objects[object]
        z = base_pose[2, 3] + spec_base.half_height + spec_top.half_height + 0.008
        goal = base_pose[:2, 3]
        yield from self.move(cursor, pose_matrix([*goal, CARRY_Z], here[:3, :3]))
        yield from self.move(cursor, pose_matrix([*goal, max(z, MIN_TCP_Z)], here[:3, :3]), speed=0.06)
        yield from self._release_and_leave(cursor)

    def _skill_drawer(self, cursor: _Cursor, target: str) -> Iterator[JointTarget]:
        spec = self.run.suite.furniture["drawer"]
        handle = self.run.scene.drawer_handle_position(self.run.world, spec.handle_height)
        # Fingers straddle the handle bar (which runs along y): they separate along x.
        neutral = math.atan2(handle[1], handle[0]) + math.pi / 2
        yaw = math.pi * round(neutral / math.pi)
        rotation = top_down_rotation(yaw)
        opening_now = self.run.scene.drawer_opening(self.run.world)
        shift = -(spec.travel * 0.92 - opening_now) if target == "open" else opening_now + 0.01
        grasp_z = max(handle[2], MIN_TCP_Z)
        around = 0.03  # the bar is 12 mm thick: fingers open just enough to straddle it
        yield from self.move(cursor, pose_matrix([handle[0], handle[1], CARRY_Z], rotation), around)
        yield from self.move(cursor, pose_matrix([handle[0], handle[1], grasp_z], rotation), around, speed=0.08)
        yield from self.grip(cursor, 0.0)
        yield from self.move(cursor, pose_matrix([handle[0] + shift, handle[1], grasp_z], rotation), speed=0.06)
        yield from self.grip(cursor, around, duration=0.4)
        yield from self.move(cursor, pose_matrix([handle[0] + shift, handle[1], CARRY_Z], rotation))
        yield from self.joint_move(cursor, HOME_ARM_POSITIONS)

    def _skill_rotate(self, cursor: _Cursor, object: str, angle: float) -> Iterator[JointTarget]:
        yield from self._pick(cursor, object, preferred_turn=angle)
        here = self._pose_now(cursor)
        lifted = pose_matrix([here[0, 3], here[1, 3], here[2, 3] + 0.02], here[:3, :3])
        yield from self.move(cursor, lifted, speed=0.06)
        turned = pose_matrix(lifted[:3, 3], top_down_rotation(yaw_of(here) + angle))
        yield from self.move(cursor, turned)
        yield from self.move(cursor, pose_matrix(here[:3, 3] + [0, 0, 0.003], turned[:3, :3]), speed=0.06)
        yield from self._release_and_leave(cursor)
