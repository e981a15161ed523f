"""The Piper's frame tree from the one robot description, as robot_state_publisher would publish it.

Every URDF joint gives one transform, its parent link to its child link: the fixed ones (tool frame, camera
mounts, optical frames) once, the moving ones for each joint state. Pinocchio does the kinematics: the
transforms are relative placements of its link frames, so they agree with the IK and FK the executor uses.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ssm_vla.interface import ARM_JOINT_NAMES
from ssm_vla.robot.description import FINGER_JOINTS, RobotDescription, finger_positions, load_description


@dataclass(frozen=True)
class FrameTransform:
    """Where `child` is in `parent`: a translation (m) and a unit quaternion (x, y, z, w), as tf2 holds them."""

    parent: str
    child: str
    translation: np.ndarray  # (3,)
    rotation_xyzw: np.ndarray  # (4,)


@dataclass(frozen=True)
class _UrdfJoint:
    name: str
    kind: str  # revolute | prismatic | fixed | ...
    parent: str
    child: str


class RobotTransforms:
    """The transforms of the description's joints for a measured arm (6 joint angles, gripper opening)."""

    def __init__(self, description: RobotDescription | None = None):
        self.description = description or load_description()
        self._model = pin.buildModelFromXML(self.description.urdf)
        self._data = self._model.createData()
        self._joints = tuple(
            _UrdfJoint(j.get("name"), j.get("type"), j.find("parent").get("link"), j.find("child").get("link"))
            for j in ET.fromstring(self.description.urdf).iter("joint"))
        links = {link for j in self._joints for link in (j.parent, j.child)}
        self._frame_ids = {link: self._model.getFrameId(link) for link in links}
        missing = [link for link, fid in self._frame_ids.items() if fid >= self._model.nframes]
        if missing:
            raise ValueError(f"robot description: Pinocchio has no frame for link(s) {', '.join(sorted(missing))}")
        self._moving = tuple(j for j in self._joints if j.kind != "fixed")
        unknown = [j.name for j in self._moving if j.name not in (*ARM_JOINT_NAMES, *FINGER_JOINTS)]
        if unknown:
            raise ValueError(f"robot description: moving joint(s) {', '.join(unknown)} are not arm or finger "
                             "joints; their positions are not measured")
        self._q_index = {j.name: self._model.joints[self._model.getJointId(j.name)].idx_q for j in self._moving}
        self._static = self._relative(np.zeros(self._model.nq), [j for j in self._joints if j.kind == "fixed"])

    @property
    def links(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(link for j in self._joints for link in (j.parent, j.child)))

    def static_transforms(self) -> list[FrameTransform]:
        """The fixed joints' transforms: they never change, so /tf_static carries them once."""
        return list(self._static)

    def joint_transforms(self, arm_positions, gripper_opening: float) -> list[FrameTransform]:
        """The moving joints' transforms for these arm angles (rad, joint1..6) and gripper opening (m)."""
        arm = np.asarray(arm_positions, dtype=float)
        if arm.shape != (len(ARM_JOINT_NAMES),):
            raise ValueError(f"arm positions must be {len(ARM_JOINT_NAMES)} angles, got shape {arm.shape}")
        if not (np.all(np.isfinite(arm)) and np.isfinite(gripper_opening)):
            raise ValueError(f"joint positions must be finite, got {arm.tolist()} and gripper {gripper_opening}")
        values = dict(zip(ARM_JOINT_NAMES, arm)) | dict(zip(FINGER_JOINTS, finger_positions(float(gripper_opening))))
        q = np.zeros(self._model.nq)
        for name, index in self._q_index.items():
            q[index] = values[name]
        return self._relative(q, self._moving)

    def _relative(self, q: np.ndarray, joints) -> list[FrameTransform]:
        pin.framesForwardKinematics(self._model, self._data, q)
        out = []
        for joint in joints:
            placement = self._data.oMf[self._frame_ids[joint.parent]].actInv(self._data.oMf[self._frame_ids[joint.child]])
            out.append(FrameTransform(joint.parent, joint.child, np.array(placement.translation),
                                      np.array(pin.Quaternion(placement.rotation).coeffs())))
        return out
