"""Poses a hair past a joint limit, for the IK near-miss tests: the arm at HOME with joint5 on its upper limit, and what
turning joint5 further would ask for."""

from __future__ import annotations

import numpy as np

from ssm_vla.action_space import actions_from_poses, get_action_space
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics


def on_joint5_limit(kinematics: PiperKinematics) -> np.ndarray:
    """HOME's six arm joints with joint5 on its upper limit."""
    q = np.array(HOME_ARM_POSITIONS, dtype=float)
    q[4] = kinematics.upper[4]
    return q


def pose_past_joint5_limit(kinematics: PiperKinematics, past_rad: float) -> np.ndarray:
    """The TCP pose (4x4) joint5 `past_rad` beyond its upper limit would give, from on_joint5_limit."""
    beyond = on_joint5_limit(kinematics)
    beyond[4] += past_rad
    return kinematics.forward(beyond)


def delta_row_past_joint5_limit(kinematics: PiperKinematics, past_rad: float, opening: float = 0.03) -> np.ndarray:
    """One ee_delta@1 row (1 x 7) from on_joint5_limit's TCP to pose_past_joint5_limit."""
    return actions_from_poses(get_action_space("ee_delta@1"), pose_past_joint5_limit(kinematics, past_rad)[None],
                              np.array([opening]), kinematics.forward(on_joint5_limit(kinematics)))
