"""Chunks kept inside the executor's workspace box (ROS-free).

A policy that learned to grasp 2 mm above the workspace floor puts some chunks a few millimetres below it, and
the executor, rightly strict, refuses the whole chunk and holds: the arm stalls in front of the object. The
policy node therefore moves each TCP position of a tool-pose chunk into the box (a millimetre inside it) before
publishing; the executor still checks everything and refuses what is still wrong.
"""

from __future__ import annotations

import numpy as np
from ssm_vla.action_space import get_action_space
from ssm_vla.robot.kinematics import PiperKinematics

from ssm_vla_policy.execution.safety import WorkspaceBox

MARGIN_M = 0.001  # inside the box, so IK's residual cannot put a clipped target back on the wrong side


def keep_in_workspace(actions: np.ndarray, space_name: str, arm_q: np.ndarray, kinematics: PiperKinematics,
                      box: WorkspaceBox) -> tuple[np.ndarray, int]:
    """(actions with every TCP position inside `box`, how many rows were moved). Joint-space chunks pass as they
    are. `arm_q`: the arm's joints at the observation the chunk answers (ee_delta rows are relative to it)."""
    space = get_action_space(space_name)
    if space.kind not in ("ee_delta", "ee_absolute"):
        return actions, 0
    low = np.array([box.x[0], box.y[0], box.z_min]) + MARGIN_M
    high = np.array([box.x[1], box.y[1], box.z_max]) - MARGIN_M
    out = np.array(actions, dtype=float)
    if space.kind == "ee_absolute":
        clipped = np.clip(out[:, :3], low, high)
        moved = int(np.any(clipped != out[:, :3], axis=1).sum())
        out[:, :3] = clipped
        return out, moved
    start = kinematics.forward(np.asarray(arm_q, dtype=float))[:3, 3]
    path = start + np.cumsum(out[:, :3], axis=0)  # ee_delta: each row moves the TCP from where the last left it
    clipped = np.clip(path, low, high)
    moved = int(np.any(clipped != path, axis=1).sum())
    if moved:
        out[:, :3] = np.diff(np.vstack([start, clipped]), axis=0)
    return out, moved
