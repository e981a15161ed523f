"""The action spaces a policy may emit, named and versioned: one source of truth for their meaning.

Every ActionChunk names its space ("ee_delta@1", ...). Units are SI (REP 103), rotations are
rotation vectors (axis * angle, rad), and the gripper column is always the absolute opening in
metres, as the Piper driver takes it.

- ee_delta@1 (CALVIN-style relative actions): per step, the change of the tool-centre-point pose
  *in base_link*: dx dy dz (m), then drx dry drz, the rotation vector of R_next @ R_prev^T, i.e. a
  rotation applied in the base frame (not the tool frame). Step i is relative to the pose step i-1
  asked for; step 0 is relative to the TCP pose at the observation the chunk was computed from.
- ee_absolute@1: TCP pose in base_link: x y z (m), rx ry rz (rotation vector of the orientation).
- joint_absolute@1: joint1..joint6 (rad), as the driver takes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

GRIPPER_LABEL = "gripper_opening"


@dataclass(frozen=True)
class ActionSpace:
    name: str
    labels: tuple[str, ...]
    units: tuple[str, ...]
    frame: str  # frame the pose columns are expressed in ("" for joint space)
    kind: str  # "ee_delta", "ee_absolute" or "joint_absolute"

    @property
    def dim(self) -> int:
        return len(self.labels)


_POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m")
ACTION_SPACES: dict[str, ActionSpace] = {
    space.name: space
    for space in (
        ActionSpace("ee_delta@1", ("dx", "dy", "dz", "drx", "dry", "drz", GRIPPER_LABEL), _POSE_UNITS, "base_link",
                    "ee_delta"),
        ActionSpace("ee_absolute@1", ("x", "y", "z", "rx", "ry", "rz", GRIPPER_LABEL), _POSE_UNITS, "base_link",
                    "ee_absolute"),
        ActionSpace("joint_absolute@1", ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6", GRIPPER_LABEL),
                    ("rad",) * 6 + ("m",), "", "joint_absolute"),
    )
}
DEFAULT_ACTION_SPACE = "ee_delta@1"


def get_action_space(name: str) -> ActionSpace:
    if name not in ACTION_SPACES:
        raise KeyError(f"unknown action space {name!r}; known: {', '.join(ACTION_SPACES)}")
    return ACTION_SPACES[name]


def column_groups(space: ActionSpace) -> dict[str, list[int]]:
    """Columns by what they move: translation / rotation / gripper for pose spaces, arm / gripper for joints."""
    gripper = [space.dim - 1]
    if space.kind == "joint_absolute":
        return {"arm": list(range(space.dim - 1)), "gripper": gripper}
    return {"translation": [0, 1, 2], "rotation": [3, 4, 5], "gripper": gripper}


def delta_columns(space: ActionSpace) -> list[int]:
    """Columns that are per-step changes (ee_delta's pose); the others, the gripper included, are absolute."""
    return [0, 1, 2, 3, 4, 5] if space.kind == "ee_delta" else []


def validate_actions(space: ActionSpace, actions: np.ndarray) -> np.ndarray:
    """actions as an (H, dim) float array, or ValueError saying what is wrong with it."""
    actions = np.asarray(actions, dtype=float)
    if actions.ndim != 2 or actions.shape[1] != space.dim or actions.shape[0] < 1:
        raise ValueError(f"{space.name} actions must be (horizon >= 1, {space.dim}), got {actions.shape}")
    if not np.all(np.isfinite(actions)):
        rows = sorted({int(r) for r in np.argwhere(~np.isfinite(actions))[:, 0]})
        raise ValueError(f"{space.name} actions have NaN/Inf in row(s) {rows}")
    return actions


def tcp_poses(space: ActionSpace, actions: np.ndarray, start_pose: np.ndarray) -> np.ndarray:
    """The (H, 4, 4) TCP poses a pose-space chunk asks for (start_pose: TCP at the observation)."""
    actions = validate_actions(space, actions)
    poses = np.empty((len(actions), 4, 4))
    if space.kind == "ee_absolute":
        for i, row in enumerate(actions):
            poses[i] = np.eye(4)
            poses[i][:3, :3] = pin.exp3(row[3:6])
            poses[i][:3, 3] = row[:3]
        return poses
    if space.kind == "ee_delta":
        current = np.asarray(start_pose, dtype=float).copy()
        for i, row in enumerate(actions):
            nxt = np.eye(4)
            nxt[:3, :3] = pin.exp3(row[3:6]) @ current[:3, :3]
            nxt[:3, 3] = current[:3, 3] + row[:3]
            poses[i] = current = nxt
        return poses
    raise ValueError(f"{space.name} is not a tool-pose action space")


def actions_from_poses(space: ActionSpace, poses: np.ndarray, openings: np.ndarray,
                       start_pose: np.ndarray | None = None) -> np.ndarray:
    """The inverse of tcp_poses: the actions that would ask for `poses` (for datasets from bags)."""
    poses = np.asarray(poses, dtype=float)
    out = np.empty((len(poses), space.dim))
    out[:, 6] = openings
    if space.kind == "ee_absolute":
        for i, T in enumerate(poses):
            out[i, :3], out[i, 3:6] = T[:3, 3], pin.log3(T[:3, :3])
        return out
    if space.kind == "ee_delta":
        if start_pose is None:
            raise ValueError("ee_delta actions need the pose the first step is relative to")
        previous = np.asarray(start_pose, dtype=float)
        for i, T in enumerate(poses):
            out[i, :3] = T[:3, 3] - previous[:3, 3]
            out[i, 3:6] = pin.log3(T[:3, :3] @ previous[:3, :3].T)
            previous = T
        return out
    raise ValueError(f"{space.name} is not a tool-pose action space")
