"""The robot description, and the facts read from it.

`piper.urdf` beside this module is the one source of the Piper's geometry and joint limits; this
module parses it (standard library only, so any part of the stack can use it, simulator or not) and
adds the few driver facts a URDF cannot hold.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ssm_vla.interface import ARM_JOINT_NAMES

URDF_PATH = Path(__file__).with_name("piper.urdf")

TCP_FRAME = "tcp"
BASE_FRAME = "base_link"
CAMERA_OPTICAL_FRAMES = {"scene": "scene_camera_optical_frame", "wrist": "wrist_camera_optical_frame"}
# Gripper opening w is split over the two finger joints: joint7 = +w/2, joint8 = -w/2.
FINGER_JOINTS = ("joint7", "joint8")
FINGER_SIGNS = (1.0, -1.0)

# The firmware's caps (AgileX SDK), tighter than the URDF's per-joint velocity limits.
FIRMWARE_MAX_JOINT_SPEED = 3.0  # rad/s
FIRMWARE_MAX_JOINT_ACCELERATION = 5.0  # rad/s^2


@dataclass(frozen=True)
class JointLimits:
    name: str
    lower: float
    upper: float
    velocity: float
    effort: float

    def contains(self, value: float, margin: float = 0.0) -> bool:
        return self.lower + margin <= value <= self.upper - margin


@dataclass(frozen=True)
class RobotDescription:
    urdf: str
    arm: tuple[JointLimits, ...]  # joint1..joint6
    fingers: tuple[JointLimits, ...]  # joint7, joint8
    gripper_max_opening: float  # metres

    @property
    def arm_joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.arm)

    def arm_limits(self, name: str) -> JointLimits:
        for joint in self.arm:
            if joint.name == name:
                return joint
        raise KeyError(f"the Piper has no arm joint {name!r}; it has {', '.join(self.arm_joint_names)}")

    def max_speed(self, name: str) -> float:
        """Usable speed of an arm joint: the URDF limit, capped by the firmware."""
        return min(self.arm_limits(name).velocity, FIRMWARE_MAX_JOINT_SPEED)


def _joint_limits(joint: ET.Element) -> JointLimits:
    limit = joint.find("limit")
    if limit is None:
        raise ValueError(f"{URDF_PATH}: joint {joint.get('name')} has no <limit>")
    return JointLimits(
        name=joint.get("name"),
        lower=float(limit.get("lower")),
        upper=float(limit.get("upper")),
        velocity=float(limit.get("velocity")),
        effort=float(limit.get("effort")),
    )


@lru_cache(maxsize=1)
def load_description(path: Path = URDF_PATH) -> RobotDescription:
    text = path.read_text(encoding="utf-8")
    joints = {j.get("name"): j for j in ET.fromstring(text).iter("joint")}
    missing = [n for n in (*ARM_JOINT_NAMES, *FINGER_JOINTS) if n not in joints]
    if missing:
        raise ValueError(f"{path}: missing joint(s) {', '.join(missing)}")
    fingers = tuple(_joint_limits(joints[n]) for n in FINGER_JOINTS)
    # Each finger travels half the opening; the narrower finger bounds the gripper.
    max_opening = 2.0 * min(max(abs(f.lower), abs(f.upper)) for f in fingers)
    return RobotDescription(
        urdf=text,
        arm=tuple(_joint_limits(joints[n]) for n in ARM_JOINT_NAMES),
        fingers=fingers,
        gripper_max_opening=max_opening,
    )


def finger_positions(opening: float) -> tuple[float, float]:
    """Finger joint positions (joint7, joint8) for a gripper opening in metres."""
    return tuple(sign * opening / 2.0 for sign in FINGER_SIGNS)


def opening_from_fingers(joint7: float, joint8: float) -> float:
    return joint7 - joint8



# Rest posture: tool pointing straight down 0.25 m in front of the base, 0.12 m above the table.
HOME_ARM_POSITIONS = (0.0, 1.5, -1.035, 0.0, 1.106, 0.0)
# The pose a Piper powers on in, parked: every joint near 0 rad, which is ON joint2's (0..3.14) and
# joint3's (-2.967..0) limits (measured against AgileX's driver).
POWER_ON_REST_ARM_POSITIONS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
