"""What the Piper firmware says of itself (the driver's `arm_status`), and what the executor does about it.

The driver publishes piper_msgs/PiperStatusMsg from CAN frame 0x2A1: the control mode, an arm status
code, the motion state, an error code and two sets of per-joint flags. `assess` turns one status into
a verdict by severity:

- ESTOP (latched, released only by `release_estop`): the firmware itself stopped, hit something, lost a
  joint's bus or overheats; nothing commanded afterwards can be trusted to run as planned.
- HOLD (lifts when the status clears): the arm cannot follow our commands right now (no IK solution,
  singularity, a target past a limit, a brake still on, a teach mode or another controller in charge).
- OK, possibly with joints the firmware flags at an angle limit: those joints may only hold or move
  back towards the middle of their range (the executor's joint-limit rule does the checking), the same
  rule that lets the arm leave the power-on rest pose.

Codes follow AgileX's PiperStatusMsg documentation; an unknown arm status code is treated as an
error (the fail-safe reading), an unknown control mode as another controller.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from ssm_vla.interface import ARM_JOINT_NAMES


class Severity(enum.IntEnum):
    OK = 0
    HOLD = 1
    ESTOP = 2


# arm_status codes: (what it means, severity)
ARM_STATUS_CODES: dict[int, tuple[str, Severity]] = {
    0x00: ("normal", Severity.OK),
    0x01: ("emergency stop", Severity.ESTOP),
    0x02: ("no IK solution", Severity.HOLD),
    0x03: ("singularity", Severity.HOLD),
    0x04: ("target angle exceeds a limit", Severity.HOLD),
    0x05: ("joint communication error", Severity.ESTOP),
    0x06: ("joint brake not released", Severity.HOLD),
    0x07: ("collision detected", Severity.ESTOP),
    0x08: ("overspeed during drag teaching", Severity.HOLD),
    0x09: ("joint status abnormal", Severity.ESTOP),
    0x0A: ("other error", Severity.ESTOP),
    0x0B: ("teach: recording", Severity.HOLD),
    0x0C: ("teach: replaying", Severity.HOLD),
    0x0D: ("teach: paused", Severity.HOLD),
    0x0E: ("main controller over temperature", Severity.ESTOP),
    0x0F: ("discharge resistor over temperature", Severity.ESTOP),
}

# ctrl_mode: who commands the arm. Standby (before the first command) and CAN command mode are ours.
CTRL_MODES: dict[int, str] = {
    0x00: "standby",
    0x01: "CAN command",
    0x02: "teach",
    0x03: "Ethernet",
    0x04: "Wi-Fi",
    0x05: "remote control",
    0x06: "linked teach",
    0x07: "offline trajectory",
}
OUR_CTRL_MODES = (0x00, 0x01)


@dataclass(frozen=True)
class ArmStatus:
    """One PiperStatusMsg, without ROS (the executor node converts the message)."""

    ctrl_mode: int = 0x01
    arm_status: int = 0x00
    mode_feedback: int = 0x01
    teach_status: int = 0
    motion_status: int = 0
    trajectory_num: int = 0
    err_code: int = 0
    angle_limit: tuple[bool, ...] = (False,) * 6  # joint_1_angle_limit .. joint_6_angle_limit
    communication_error: tuple[bool, ...] = (False,) * 6  # communication_status_joint_1 .. _6


@dataclass(frozen=True)
class Verdict:
    severity: Severity
    reason: str  # empty when OK and nothing is flagged
    limited_joints: tuple[int, ...] = field(default=())  # indices the firmware flags at an angle limit


def _joints(flags) -> list[int]:
    return [i for i, flag in enumerate(flags) if flag]


def _names(indices) -> str:
    return ", ".join(ARM_JOINT_NAMES[i] for i in indices)


def assess(status: ArmStatus) -> Verdict:
    """The verdict on one status: the most severe finding, with every finding named in the reason."""
    findings: list[tuple[Severity, str]] = []
    meaning, severity = ARM_STATUS_CODES.get(status.arm_status, (None, Severity.ESTOP))
    if meaning is None:
        findings.append((Severity.ESTOP, f"arm_status 0x{status.arm_status:02X} (unknown code)"))
    elif severity is not Severity.OK:
        findings.append((severity, f"arm_status 0x{status.arm_status:02X} ({meaning})"))
    lost = _joints(status.communication_error)
    if lost:
        findings.append((Severity.ESTOP, f"communication error on {_names(lost)}"))
    if status.ctrl_mode not in OUR_CTRL_MODES:
        mode = CTRL_MODES.get(status.ctrl_mode, "unknown")
        findings.append((Severity.HOLD, f"ctrl_mode 0x{status.ctrl_mode:02X} ({mode}): another controller has "
                                        "the arm"))
    limited = tuple(_joints(status.angle_limit))
    if status.err_code and not limited and not lost:
        # The SDK builds err_code from the two flag sets; a code with neither set is something we cannot read.
        findings.append((Severity.HOLD, f"err_code 0x{status.err_code:04X} with no joint flagged"))
    if not findings:
        reason = f"{_names(limited)} at an angle limit (firmware): may only move back in" if limited else ""
        return Verdict(Severity.OK, reason, limited)
    worst = max(s for s, _ in findings)
    reason = "; ".join(text for _, text in findings)
    if limited:
        reason += f"; {_names(limited)} at an angle limit"
    return Verdict(worst, reason, limited)
