"""The Piper driver's command and state conventions, as plain functions the bridge node wraps.

`joint_ctrl_single` (sensor_msgs/JointState): the arm joints are matched by name (rad); the gripper
opening (m), the arm speed percent (1-100) and the gripper force (clipped to 0.5-3) are read from
index 6 of position, velocity and effort whatever the name there, as the real driver does. Fewer
than 7 positions close the gripper; no velocity at index 6 means 100 %.

The real driver reads a missing joint as 0 rad; a command that moves a joint nobody asked to move is
the most dangerous thing a driver can do, so this one refuses any command that does not name all
six arm joints, and any with NaN/Inf, unknown or repeated names, mismatched lengths, or targets
outside the description's limits. A refused command is not applied at all: the arm keeps holding
its last valid target.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piper_sim_bridge.world import JointTarget, RobotState
from ssm_vla.interface import ARM_JOINT_NAMES, DRIVER_JOINT_NAMES
from ssm_vla.robot.description import RobotDescription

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


def joint_state_fields(state: RobotState) -> tuple[list[str], list[float], list[float], list[float]]:
    """names, position, velocity, effort as the driver's joint_states_single carries them (7, 6, 7 entries:
    the 7th effort is the gripper's)."""
    return (
        list(DRIVER_JOINT_NAMES),
        [*map(float, state.arm_positions), float(state.gripper_opening)],
        [float(v) for v in state.arm_velocities],
        [*map(float, state.arm_efforts), float(state.gripper_effort)],
    )


# A failing driver or cable, as tests inject it (the sim_bridge's fault_joint_states parameters), where the
# states are made: a relay in another process would add its own latency to every state and trip the
# executor's 50 ms state watchdog by itself on a busy machine.
JOINT_STATE_FAULTS = ("", "drop", "nan", "missing_joint")


@dataclass(frozen=True)
class JointStateFault:
    """What happens to joint_states_single: "" nothing; "drop" none are published; "nan" `joint`'s position is
    NaN; "missing_joint" `joint` is left out (name and every field)."""

    kind: str = ""
    joint: str = "joint3"

    def __post_init__(self) -> None:
        if self.kind not in JOINT_STATE_FAULTS:
            raise ValueError(f"joint state fault must be one of {', '.join(repr(k) for k in JOINT_STATE_FAULTS)}, "
                             f"got {self.kind!r}")
        if self.kind in ("nan", "missing_joint") and self.joint not in DRIVER_JOINT_NAMES:
            raise ValueError(f"joint state fault joint must be one of {', '.join(DRIVER_JOINT_NAMES)}, "
                             f"got {self.joint!r}")


def faulted_joint_state(fault: JointStateFault, names: list[str], position: list[float], velocity: list[float],
                        effort: list[float]) -> tuple[list[str], list[float], list[float], list[float]] | None:
    """The joint state fields (as joint_state_fields gives them) under `fault`; None: publish nothing."""
    if fault.kind == "drop":
        return None
    if fault.kind == "":
        return names, position, velocity, effort
    i = names.index(fault.joint)
    if fault.kind == "nan":
        return names, [math.nan if k == i else v for k, v in enumerate(position)], velocity, effort
    def without(values: list) -> list:
        return [v for k, v in enumerate(values) if k != i]
    return without(names), without(position), without(velocity), without(effort)


# -- arm_status (piper_msgs/PiperStatusMsg) ------------------------------------------------------------------

CTRL_MODE_STANDBY, CTRL_MODE_CAN = 0x00, 0x01
MOVE_J = 0x01
REACHED_RAD = 0.0175  # motion_status "reached": every arm joint within 1 degree of its target
ANGLE_LIMIT_FLAG_RAD = 0.01  # the sim flags a joint pushed this far past a hard limit (the executor's tolerance)


@dataclass(frozen=True)
class FirmwareFault:
    """Errors a test injects into the sim's arm_status (the sim_bridge's fault_* parameters)."""

    arm_status: int = 0x00
    err_code: int = 0
    ctrl_mode: int | None = None  # None: what the sim is really in
    angle_limit_joints: tuple[int, ...] = ()  # 1-based, as the message's field names
    communication_joints: tuple[int, ...] = ()


def arm_status_fields(state: RobotState, target: JointTarget, description: RobotDescription, enabled: bool,
                      commanded: bool, fault: FirmwareFault) -> dict:
    """The PiperStatusMsg fields the driver would publish for this state, with the fault laid over them.

    ctrl_mode is CAN command mode once an enabled arm has taken a command (the driver's MotionCtrl_2 before
    every JointCtrl switches it), standby before; a joint pushed past a hard limit is flagged."""
    past = [not limits.contains(value, -ANGLE_LIMIT_FLAG_RAD)
            for limits, value in zip(description.arm, state.arm_positions, strict=True)]
    reached = bool(np.all(np.abs(np.asarray(state.arm_positions) - np.asarray(target.arm)) <= REACHED_RAD))
    ctrl_mode = CTRL_MODE_CAN if enabled and commanded else CTRL_MODE_STANDBY
    fields = {
        "ctrl_mode": ctrl_mode if fault.ctrl_mode is None else fault.ctrl_mode,
        "arm_status": fault.arm_status,
        "mode_feedback": MOVE_J if commanded else 0,
        "teach_status": 0,
        "motion_status": 0 if reached else 1,
        "trajectory_num": 0,
        "err_code": fault.err_code,
    }
    for i in range(1, 7):
        fields[f"joint_{i}_angle_limit"] = past[i - 1] or i in fault.angle_limit_joints
        fields[f"communication_status_joint_{i}"] = i in fault.communication_joints
    return fields
