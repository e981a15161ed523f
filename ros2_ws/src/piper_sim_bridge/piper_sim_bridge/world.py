"""The PyBullet Piper on a tabletop: physics, position control, RGB-D cameras. ROS-free.

The robot comes from the project's one description (ssm_vla/robot/piper.urdf). Time advances in
control ticks (200 Hz, like the real driver's loop), each a fixed number of physics sub-steps, so a
run is a pure function of its inputs: the same commands give the same motion, however fast the
machine is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ssm_vla.interface import ARM_JOINT_NAMES
from ssm_vla.robot.description import (
    CAMERA_OPTICAL_FRAMES,
    FINGER_JOINTS,
    HOME_ARM_POSITIONS,
    TCP_FRAME,
    URDF_PATH,
    finger_positions,
    load_description,
    opening_from_fingers,
)
from ssm_vla.stdio import stdout_to_stderr
from ssm_vla_ros.driver_commands import JointTarget

with stdout_to_stderr():  # pybullet prints its build time on stdout when imported
    import pybullet as p


class RenderError(RuntimeError):
    """A camera image could not be produced (reported, never replaced by a stale or blank frame)."""


@dataclass(frozen=True)
class CameraConfig:
    name: str
    width: int = 128
    height: int = 128
    vertical_fov_deg: float = 45.0
    near: float = 0.05
    far: float = 3.0

    def intrinsics(self) -> np.ndarray:
        """3x3 pinhole matrix K in the ROS/OpenCV convention (pixel centres at integer coordinates).

        The principal point is where PyBullet's TinyRenderer actually puts the optical axis,
        measured from rendered silhouettes (tests/test_sim_world.py): (W/2, H/2 - 1), i.e. half a
        pixel right of and above the geometric centre ((W-1)/2, (H-1)/2).
        """
        fy = self.height / (2.0 * np.tan(np.radians(self.vertical_fov_deg) / 2.0))
        return np.array([[fy, 0.0, self.width / 2.0], [0.0, fy, self.height / 2.0 - 1.0], [0.0, 0.0, 1.0]])


DEFAULT_CAMERAS = (
    CameraConfig("scene", vertical_fov_deg=45.0, near=0.05, far=3.0),
    CameraConfig("wrist", vertical_fov_deg=60.0, near=0.01, far=2.0),
)


@dataclass(frozen=True)
class Lighting:
    direction: tuple[float, float, float] = (0.4, -0.6, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.5
    specular: float = 0.1
    shadows: bool = False


@dataclass
class CameraImage:
    camera: str
    frame_id: str
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis; 0 = no return
    K: np.ndarray  # 3x3
    pose: np.ndarray  # 4x4 optical frame in base_link


@dataclass
class RobotState:
    arm_positions: np.ndarray  # rad (6)
    arm_velocities: np.ndarray  # rad/s (6)
    arm_efforts: np.ndarray  # N*m (6)
    gripper_opening: float  # m
    gripper_velocity: float  # m/s
    gripper_effort: float = 0.0  # N, what the finger motors push with (the driver's 7th effort)


@dataclass
class PhysicsConfig:
    control_hz: float = 200.0
    substeps: int = 1  # physics runs at control_hz * substeps (200 Hz solves every task: check-tasks)
    arm_force: float = 60.0  # N*m position-control torque limit
    finger_friction: float = 1.5  # Bullet multiplies both surfaces' coefficients
    # Unpowered joints still drag through their gearboxes: enough that a limp arm sags under gravity
    # (joint2 carries ~2 N*m at home) without spinning about joint1, which gravity does not load.
    limp_joint_friction: float = 0.5  # N*m
    limp_finger_friction: float = 0.5  # N
    gravity: float = -9.81


class PiperWorld:
    """One PyBullet client holding the Piper, the table and whatever a scene adds."""

    def __init__(self, cameras=DEFAULT_CAMERAS, physics: PhysicsConfig | None = None):
        self.physics = physics or PhysicsConfig()
        self.cameras = {c.name: c for c in cameras}
        self.description = load_description()
        self.client = p.connect(p.DIRECT)
        self.lighting = Lighting()
        self.camera_offsets: dict[str, np.ndarray] = {}
        self.tick = 0  # never reset: sim time stays monotonic across scene rebuilds
        self.limp = False  # motors off (a disabled arm); kept across resets, as the real arm's power is
        self._build_empty()

    # -- construction --------------------------------------------------------------------------
    def _build_empty(self) -> None:
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, self.physics.gravity, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / (self.physics.control_hz * self.physics.substeps),
            numSolverIterations=50,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        self.robot = p.loadURDF(
            str(URDF_PATH), [0, 0, 0], useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
        self._joint_index = {}
        self._link_index = {}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            self._joint_index[info[1].decode()] = i
            self._link_index[info[12].decode()] = i
        self._arm = [self._joint_index[n] for n in ARM_JOINT_NAMES]
        self._fingers = [self._joint_index[n] for n in FINGER_JOINTS]
        for finger in self._fingers:
            p.changeDynamics(self.robot, finger, lateralFriction=self.physics.finger_friction,
                             spinningFriction=0.002, physicsClientId=c)
        self.reset_robot(HOME_ARM_POSITIONS, 0.0)

    def reset_simulation(self) -> None:
        """Remove everything but the robot (a scene is loaded again on top)."""
        self._build_empty()

    def reset_robot(self, arm_positions, gripper_opening: float) -> None:
        c = self.client
        for index, value in zip(self._arm, arm_positions, strict=True):
            p.resetJointState(self.robot, index, value, 0.0, physicsClientId=c)
        for index, value in zip(self._fingers, finger_positions(gripper_opening), strict=True):
            p.resetJointState(self.robot, index, value, 0.0, physicsClientId=c)
        self.target = JointTarget(np.array(arm_positions, dtype=float), float(gripper_opening))

    # -- control -------------------------------------------------------------------------------
    def command(self, target: JointTarget) -> None:
        """Set new targets (already validated against limits by the caller); held until replaced."""
        self.target = JointTarget(np.array(target.arm, dtype=float), float(target.gripper),
                                  float(target.speed_fraction), float(target.gripper_force))

    def _apply_target(self) -> None:
        c, t = self.client, self.target
        if self.limp:  # motors off (the real arm after DisableArm): every joint free, gravity wins
            for indices, friction in ((self._arm, self.physics.limp_joint_friction),
                                      (self._fingers, self.physics.limp_finger_friction)):
                for index in indices:
                    p.setJointMotorControl2(self.robot, index, p.VELOCITY_CONTROL, targetVelocity=0.0,
                                            force=friction, physicsClientId=c)
            return
        for name, index, value in zip(ARM_JOINT_NAMES, self._arm, t.arm, strict=True):
            p.setJointMotorControl2(
                self.robot, index, p.POSITION_CONTROL, targetPosition=float(value),
                force=self.physics.arm_force, maxVelocity=self.description.max_speed(name) * t.speed_fraction,
                positionGain=0.3, velocityGain=1.0, physicsClientId=c,
            )
        for index, value in zip(self._fingers, finger_positions(t.gripper), strict=True):
            p.setJointMotorControl2(self.robot, index, p.POSITION_CONTROL, targetPosition=value,
                                    force=t.gripper_force, maxVelocity=0.1, physicsClientId=c)

    def skip_ticks(self, ticks: int) -> None:
        """Move the clock on without simulating (between episodes, before a scene is rebuilt)."""
        if ticks < 0:
            raise ValueError(f"the sim clock only moves forward, asked to skip {ticks} ticks")
        self.tick += ticks

    def step(self, ticks: int = 1) -> None:
        for _ in range(ticks):
            self._apply_target()
            for _ in range(self.physics.substeps):
                p.stepSimulation(physicsClientId=self.client)
            self.tick += 1

    @property
    def sim_time(self) -> float:
        return self.tick / self.physics.control_hz

    # -- state ---------------------------------------------------------------------------------
    def robot_state(self) -> RobotState:
        c = self.client
        arm = p.getJointStates(self.robot, self._arm, physicsClientId=c)
        fingers = p.getJointStates(self.robot, self._fingers, physicsClientId=c)
        return RobotState(
            arm_positions=np.array([s[0] for s in arm]),
            arm_velocities=np.array([s[1] for s in arm]),
            arm_efforts=np.array([s[3] for s in arm]),
            gripper_opening=opening_from_fingers(fingers[0][0], fingers[1][0]),
            gripper_velocity=opening_from_fingers(fingers[0][1], fingers[1][1]),
            gripper_effort=float(abs(fingers[0][3]) + abs(fingers[1][3])) / 2.0,
        )

    def link_pose(self, link: str) -> np.ndarray:
        state = p.getLinkState(self.robot, self._link_index[link], computeForwardKinematics=True,
                               physicsClientId=self.client)
        return pose_from_pybullet(state[4], state[5])

    def tcp_pose(self) -> np.ndarray:
        return self.link_pose(TCP_FRAME)

    def body_pose(self, body: int) -> np.ndarray:
        position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return pose_from_pybullet(position, orientation)

    def touching(self, body_a: int, body_b: int) -> bool:
        return bool(p.getContactPoints(body_a, body_b, physicsClientId=self.client))

    # -- cameras -------------------------------------------------------------------------------
    def camera_pose(self, camera: str) -> np.ndarray:
        pose = self.link_pose(CAMERA_OPTICAL_FRAMES[camera])
        offset = self.camera_offsets.get(camera)
        return pose @ offset if offset is not None else pose

    def render(self, camera: str) -> CameraImage:
        config = self.cameras[camera]
        pose = self.camera_pose(camera)
        eye, forward, down = pose[:3, 3], pose[:3, 2], pose[:3, 1]
        view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), (-down).tolist())
        projection = p.computeProjectionMatrixFOV(config.vertical_fov_deg, config.width / config.height,
                                                  config.near, config.far)
        light = self.lighting
        try:
            width, height, rgba, zbuffer, _ = p.getCameraImage(
                config.width, config.height, view, projection,
                lightDirection=list(light.direction), lightColor=list(light.color),
                lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse,
                lightSpecularCoeff=light.specular, shadow=int(light.shadows),
                renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client,
            )
        except p.error as exc:
            raise RenderError(f"camera {camera!r}: PyBullet could not render: {exc}") from exc
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
        zbuffer = np.asarray(zbuffer, dtype=np.float32).reshape(height, width)
        if rgba.shape[:2] != (config.height, config.width):
            raise RenderError(f"camera {camera!r}: got a {width}x{height} image, expected {config.width}x{config.height}")
        near, far = config.near, config.far
        depth = (far * near / (far - (far - near) * zbuffer)).astype(np.float32)
        depth[zbuffer >= 1.0 - 1e-7] = 0.0  # nothing within range: no return
        return CameraImage(camera, CAMERA_OPTICAL_FRAMES[camera], np.ascontiguousarray(rgba[..., :3]), depth,
                           config.intrinsics(), pose)

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None


def pose_from_pybullet(position, quaternion_xyzw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(quaternion_xyzw)).reshape(3, 3)
    T[:3, 3] = position
    return T
