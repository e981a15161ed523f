"""The Piper driver's state and status conventions, as the simulated driver produces them: joint_states_single
fields, the injected state faults, arm_status. The command side (joint_ctrl_single), which the executor writes
and a driver parses, is ssm_vla_ros.driver_commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from piper_sim_bridge.world import RobotState
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla.robot.description import RobotDescription
from ssm_vla_ros.driver_commands import JointTarget


def joint_state_fields(state: RobotState, max_opening: float) -> tuple[list[str], list[float], list[float], list[float]]:
    """names, position, velocity, effort as the driver's joint_states_single carries them (7, 6, 7 entries:
    the 7th effort is the gripper's).

    `max_opening`: the gripper's stroke. The opening is reported within [0, max_opening], as the gripper's encoder
    reads it: Bullet's finger limits are constraints that contact can push through (an object pressed between the
    fingers spread them to 0.0905 m of a 0.07 m stroke in an evaluation), and the executor rightly refuses a
    reading that far out as not of this arm, after which a lock-step run stalled."""
    opening = min(max(float(state.gripper_opening), 0.0), max_opening)
    return (
        list(DRIVER_JOINT_NAMES),
        [*map(float, state.arm_positions), opening],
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
