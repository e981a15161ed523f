"""The Piper driver's joint command (joint_ctrl_single, sensor_msgs/JointState): how the executor writes one and how
a driver reads it. Plain functions over the message's fields, no ROS graph.

The arm joints are matched by name (rad); the gripper opening (m), the arm speed percent (1-100) and the gripper
force (clipped to 0.5-3) are read from index 6 of position, velocity and effort whatever the name there, as the
real driver does. Fewer than 7 positions close the gripper; no velocity at index 6 means 100 %.

The real driver reads a missing joint as 0 rad; a command that moves a joint nobody asked to move is the most
dangerous thing a driver can do, so `parse_joint_command` refuses any command that does not name all six arm
joints, and any with NaN/Inf, unknown or repeated names, mismatched lengths, or targets outside the description's
limits. A refused command is not applied at all: the arm keeps holding its last valid target.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ssm_vla.interface import ARM_JOINT_NAMES, DRIVER_JOINT_NAMES
from ssm_vla.robot.description import RobotDescription

FULL_SPEED_PERCENT = 100.0  # the driver's MOVE J speed for a streamed command: targets come densely, so full speed


def joint_command_fields(command: Sequence[float], speed_percent: float = FULL_SPEED_PERCENT,
                         ) -> tuple[list[str], list[float], list[float]]:
    """names, position, velocity of the joint_ctrl_single message for `command` (joint1..6 rad, gripper opening
    m): the canonical layout, the speed percent at velocity[6], no effort (the driver keeps the last force)."""
    if len(command) != len(DRIVER_JOINT_NAMES):
        raise ValueError(f"a joint command holds {len(DRIVER_JOINT_NAMES)} values ({', '.join(DRIVER_JOINT_NAMES)}), "
                         f"got {len(command)}")
    return list(DRIVER_JOINT_NAMES), [float(v) for v in command], [0.0] * len(ARM_JOINT_NAMES) + [float(speed_percent)]


@dataclass
class JointTarget:
    """What the driver was last told: arm joint targets, gripper opening, speed and gripper force."""

    arm: np.ndarray
    gripper: float
    speed_fraction: float = 1.0
    gripper_force: float = 10.0  # N per finger


GRIPPER_EFFORT_RANGE = (0.5, 3.0)  # the real driver clips effort[6] to this
NEWTONS_PER_EFFORT_UNIT = 10.0 / 3.0  # sim finger force at the top of that range: 10 N


class CommandRejected(ValueError):
    """A joint command that must not be applied, with the reason for the log."""


def parse_joint_command(
    names: Sequence[str],
    positions: Sequence[float],
    velocities: Sequence[float],
    efforts: Sequence[float],
    description: RobotDescription,
    previous: JointTarget,
) -> JointTarget:
    """Validate a joint_ctrl_single message; return the full target it asks for."""
    names = list(names)
    if len(positions) != len(names):
        raise CommandRejected(f"{len(names)} names but {len(positions)} positions")
    for label, values in (("velocity", velocities), ("effort", efforts)):
        if len(values) not in (0, len(names)):
            raise CommandRejected(f"{len(names)} names but {len(values)} {label} entries")
    unknown = [n for n in names if n not in DRIVER_JOINT_NAMES]
    if unknown:
        raise CommandRejected(f"unknown joint name(s) {unknown}; the driver knows {list(DRIVER_JOINT_NAMES)}")
    if len(set(names)) != len(names):
        raise CommandRejected(f"repeated joint names in {names}")
    missing = [n for n in ARM_JOINT_NAMES if n not in names]
    if missing:
        raise CommandRejected(f"missing arm joint(s) {missing}: refusing rather than reading them as 0 rad")
    for label, values in (("position", positions), ("velocity", velocities), ("effort", efforts)):
        bad = [names[i] for i, v in enumerate(values) if not math.isfinite(v)]
        if bad:
            raise CommandRejected(f"non-finite {label} for {bad}")

    index = {n: i for i, n in enumerate(names)}
    arm = np.array([positions[index[n]] for n in ARM_JOINT_NAMES], dtype=float)
    for name, value in zip(ARM_JOINT_NAMES, arm, strict=True):
        limits = description.arm_limits(name)
        if not limits.contains(value):
            raise CommandRejected(f"{name} target {value:.4f} rad outside [{limits.lower}, {limits.upper}]")

    # As the driver does: the gripper, the speed and the gripper force come from index 6 whatever name stands
    # there; fewer than 7 positions send the gripper to 0 (closed), no velocity entry there means 100 %.
    # The force has no documented default: the last one stays.
    gripper = float(positions[6]) if len(positions) > 6 else 0.0
    if not 0.0 <= gripper <= description.gripper_max_opening:
        raise CommandRejected(f"gripper opening {gripper:.4f} m (position[6]) outside "
                              f"[0, {description.gripper_max_opening}]")
    speed = 1.0
    if len(velocities) > 6:
        percent = float(velocities[6])
        if not 1.0 <= percent <= 100.0:  # the driver passes 0 on to the firmware: refused here, the safe side
            raise CommandRejected(f"speed percent {percent} (velocity[6]) outside [1, 100]")
        speed = percent / 100.0
    force = previous.gripper_force
    if len(efforts) > 6:
        force = float(np.clip(efforts[6], *GRIPPER_EFFORT_RANGE)) * NEWTONS_PER_EFFORT_UNIT
    return JointTarget(arm, gripper, speed, force)


def command_layout_problem(names: Sequence[str]) -> str | None:
    """Why a command's layout is not the canonical joint1..joint6, gripper one (None when it is).

    The driver still takes such a command, reading the gripper from index 6; a stack that sends it has its
    names and its indices out of step, which deserves a warning even when the arm moves as meant."""
    names = list(names)
    if names[:len(DRIVER_JOINT_NAMES)] == list(DRIVER_JOINT_NAMES):
        return None
    at_six = repr(names[6]) if len(names) > 6 else "nothing (gripper closes)"
    return (f"names {names} are not {list(DRIVER_JOINT_NAMES)}: the gripper, speed and force are read from "
            f"index 6, which holds {at_six}")
