"""Forward and inverse kinematics of the Piper with Pinocchio, from the one robot description.

IK is damped least squares on the tool frame's SE(3) error, warm-started from the current joints,
clamped to the joint limits at every iteration, with the null space pulled toward a rest posture.
A target it cannot reach within tolerance is reported as a failure, with the residual error, never
returned as if it were a solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ssm_vla.robot.description import (
    FINGER_JOINTS,
    HOME_ARM_POSITIONS,
    TCP_FRAME,
    RobotDescription,
    finger_positions,
    load_description,
)


RESTARTS = 16  # spread-out postures tried, in a fixed order, when a warm-started solve stalls
# A solve whose best pose has not improved for this many iterations has stalled (against a joint limit, at a
# local minimum): it stops there instead of spending all its iterations. Measured on a pose 0.01 rad past joint5's
# limit: the best was reached within 5 iterations and never bettered in the 195 after.
STALL_ITERATIONS = 20


@dataclass(frozen=True)
class IKResult:
    success: bool
    q: np.ndarray  # arm joints (6); on failure the best iterate: for diagnostics, or a caller taking a near miss
    position_error: float  # metres
    rotation_error: float  # radians
    iterations: int


def pose_matrix(position, rotation: np.ndarray | None = None) -> np.ndarray:
    """4x4 homogeneous transform from a position and a 3x3 rotation (identity if omitted)."""
    T = np.eye(4)
    T[:3, 3] = position
    if rotation is not None:
        T[:3, :3] = rotation
    return T


def top_down_rotation(yaw: float = 0.0) -> np.ndarray:
    """Tool z pointing down (-z of base_link), fingers closing along the base x axis rotated by yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    x = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


def nearest_top_down(rotation: np.ndarray) -> np.ndarray:
    """The top-down tool rotation closest to `rotation` (chordal distance): the same heading, the tilt taken out.

    trace(top_down_rotation(yaw).T @ R) = cos(yaw) (R00 - R11) + sin(yaw) (R10 + R01) - R22, greatest at the yaw
    below; a tool turned a half turn over (both terms 0) has no nearest heading, and keeps yaw 0."""
    R = np.asarray(rotation, dtype=float)
    return top_down_rotation(float(np.arctan2(R[1, 0] + R[0, 1], R[0, 0] - R[1, 1])))


class PiperKinematics:
    def __init__(self, description: RobotDescription | None = None):
        self.description = description or load_description()
        self.model = pin.buildModelFromXML(self.description.urdf)
        self.data = self.model.createData()
        self._arm_q_index = np.array(
            [self.model.joints[self.model.getJointId(n)].idx_q for n in self.description.arm_joint_names]
        )
        self._arm_v_index = np.array(
            [self.model.joints[self.model.getJointId(n)].idx_v for n in self.description.arm_joint_names]
        )
        self._finger_q_index = [self.model.joints[self.model.getJointId(n)].idx_q for n in FINGER_JOINTS]
        self.lower = np.array([j.lower for j in self.description.arm])
        self.upper = np.array([j.upper for j in self.description.arm])
        self._frames: dict[str, int] = {}

    def frame_id(self, name: str) -> int:
        if name not in self._frames:
            if not self.model.existFrame(name):
                raise KeyError(f"the robot description has no frame {name!r}")
            self._frames[name] = self.model.getFrameId(name)
        return self._frames[name]

    def full_configuration(self, arm_q, opening: float = 0.0) -> np.ndarray:
        q = pin.neutral(self.model)
        q[self._arm_q_index] = arm_q
        q[self._finger_q_index] = finger_positions(opening)
        return q

    def forward(self, arm_q, frame: str = TCP_FRAME, opening: float = 0.0) -> np.ndarray:
        """4x4 pose of `frame` in base_link."""
        q = self.full_configuration(np.asarray(arm_q, dtype=float), opening)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id(frame)].homogeneous.copy()

    def inverse(self, target: np.ndarray, q_init, frame: str = TCP_FRAME, rest=None,
                good_enough: tuple[float, float] | None = None, **options) -> IKResult:
        """Arm joints that put `frame` at `target` (4x4 in base_link).

        Warm-started from q_init. A local solve can stall in a local minimum (often against a
        joint limit); then it is restarted from the rest posture and from a fixed set of spread-out
        postures, in order, so the answer is deterministic. A restart's answer can be far from
        q_init: a caller tracking a path should check for the jump.

        `good_enough` (position m, rotation rad): a caller that will take a near miss of that size skips the
        restarts when the warm-started solve ends within it (still reported as not a success): a target a hair
        past a joint limit then costs one stalled solve, not seventeen.
        """
        result = self._solve(target, q_init, frame, rest, **options)
        if good_enough is not None and (result.position_error <= good_enough[0]
                                        and result.rotation_error <= good_enough[1]):
            return result
        for start in self._restarts(rest):
            if result.success:
                break
            retry = self._solve(target, start, frame, rest, **options)
            if retry.success or retry.position_error < result.position_error:
                result = retry
        return result

    def _restarts(self, rest) -> list[np.ndarray]:
        if not hasattr(self, "_restart_postures"):
            rng = np.random.default_rng(20261214)
            spread = [rng.uniform(self.lower, self.upper) for _ in range(RESTARTS)]
            self._restart_postures = [np.asarray(HOME_ARM_POSITIONS, dtype=float), *spread]
        if rest is None:
            return self._restart_postures
        return [np.asarray(rest, dtype=float), *self._restart_postures[1:]]

    def _solve(
        self,
        target: np.ndarray,
        q_init,
        frame: str = TCP_FRAME,
        rest=None,
        max_iterations: int = 200,
        position_tolerance: float = 5e-4,
        rotation_tolerance: float = 5e-3,
        damping: float = 1e-4,
        null_space_gain: float = 0.05,
    ) -> IKResult:
        fid = self.frame_id(frame)
        goal = pin.SE3(np.asarray(target, dtype=float))
        q_arm = np.clip(np.asarray(q_init, dtype=float), self.lower, self.upper)
        rest = q_arm.copy() if rest is None else np.asarray(rest, dtype=float)
        best = (np.inf, q_arm.copy(), np.inf, np.inf)
        improved = 0  # the iteration that last bettered the best pose
        for iteration in range(1, max_iterations + 1):
            q = self.full_configuration(q_arm)
            pin.framesForwardKinematics(self.model, self.data, q)
            current = self.data.oMf[fid]
            error = pin.log6(current.actInv(goal)).vector  # in the frame's local coordinates
            pos_err, rot_err = np.linalg.norm(error[:3]), np.linalg.norm(error[3:])
            cost = pos_err + 0.1 * rot_err
            if cost < best[0] - 1e-12:
                best, improved = (cost, q_arm.copy(), pos_err, rot_err), iteration
            if pos_err < position_tolerance and rot_err < rotation_tolerance:
                return IKResult(True, q_arm, pos_err, rot_err, iteration)
            if iteration - improved >= STALL_ITERATIONS:
                break
            J = pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL)[:, self._arm_v_index]
            J = pin.Jlog6(current.actInv(goal)) @ J
            JJt = J @ J.T + damping * np.eye(6)
            J_pinv = J.T @ np.linalg.solve(JJt, np.eye(6))
            step = J_pinv @ error + (np.eye(6) - J_pinv @ J) @ (null_space_gain * (rest - q_arm))
            q_arm = np.clip(q_arm + step, self.lower, self.upper)
        _, q_best, pos_err, rot_err = best
        ok = pos_err < position_tolerance and rot_err < rotation_tolerance
        return IKResult(ok, q_best, pos_err, rot_err, iteration)
