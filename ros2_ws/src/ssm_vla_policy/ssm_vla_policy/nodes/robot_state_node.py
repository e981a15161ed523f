"""robot_state: the Piper's model on the graph, as robot_state_publisher would publish it.

The pip environment has no robot_state_publisher, and a robot owner wants RViz or Foxglove to show the arm, the
tool frame and the cameras. From the one URDF (ssm_vla.robot): robot_description (the URDF text, latched),
/tf_static (tool frame, camera mounts and optical frames, once) and /tf (each moving joint, from the driver's
joint states, at most `publish_rate_hz`). The kinematics are ssm_vla.robot.transforms (ROS-free, tested alone).
"""

from __future__ import annotations

from geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK, JointStateError, joint_positions
from ssm_vla.robot.transforms import FrameTransform, RobotTransforms
from ssm_vla_ros import qos
from ssm_vla_ros.node_runtime import (
    OK,
    WARN,
    DiagnosticsPublisher,
    declare_parameters,
    diagnostic_status,
    run_node,
    to_seconds,
)
from ssm_vla_policy.parameters import RobotStateParameters
from ssm_vla_policy.stream_monitor import StreamMonitor

DESCRIPTION = "Piper robot model: robot_description, /tf_static and /tf from the one URDF and the joint states."

STALE_AFTER_S = 0.5


def transform_message(transform: FrameTransform, stamp, prefix: str = "") -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = prefix + transform.parent
    msg.child_frame_id = prefix + transform.child
    x, y, z = (float(v) for v in transform.translation)
    qx, qy, qz, qw = (float(v) for v in transform.rotation_xyzw)
    msg.transform = Transform(translation=Vector3(x=x, y=y, z=z), rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))
    return msg


class RobotStateNode(Node):
    def __init__(self) -> None:
        super().__init__("robot_state")
        p = declare_parameters(self, RobotStateParameters)
        self._period_s, self._prefix = 1.0 / p.publish_rate_hz, p.frame_prefix
        self._transforms = RobotTransforms()
        self._last_stamp_s: float | None = None
        self._refused = 0
        self._last_refusal = ""
        self._states = StreamMonitor()

        description = self.create_publisher(String, STACK.robot_description, qos.LATCHED)
        description.publish(String(data=self._transforms.description.urdf))
        self._static = self.create_publisher(TFMessage, STACK.tf_static, qos.TF_STATIC)
        now = self.get_clock().now().to_msg()
        self._static.publish(TFMessage(transforms=[transform_message(t, now, self._prefix)
                                                   for t in self._transforms.static_transforms()]))
        self._tf = self.create_publisher(TFMessage, STACK.tf, qos.TF)
        self.create_subscription(JointState, DRIVER.joint_states, self._on_joint_state, qos.DRIVER_FEEDBACK)
        self._diagnostics = DiagnosticsPublisher(self, self._diagnostic_statuses)

    def _on_joint_state(self, msg: JointState) -> None:
        now_s = self.get_clock().now().nanoseconds * 1e-9
        self._states.tick(now_s)
        stamp_s = to_seconds(msg.header.stamp)
        if self._last_stamp_s is not None and 0.0 <= stamp_s - self._last_stamp_s < self._period_s - 1e-9:
            return  # throttled; a stamp that went back (a sim reset) is published at once
        try:
            positions = joint_positions(msg, DRIVER_JOINT_NAMES)
        except JointStateError as exc:
            self._refuse(str(exc))
            return
        try:
            transforms = self._transforms.joint_transforms(positions[:6], positions[6])
        except ValueError as exc:
            self._refuse(f"joint state: {exc}")
            return
        stamp = msg.header.stamp if stamp_s > 0.0 else self.get_clock().now().to_msg()
        self._tf.publish(TFMessage(transforms=[transform_message(t, stamp, self._prefix) for t in transforms]))
        self._last_stamp_s = stamp_s

    def _refuse(self, reason: str) -> None:
        self._refused += 1
        self._last_refusal = reason
        self.get_logger().warning(f"{reason}: no /tf for it", throttle_duration_sec=2.0)

    def _diagnostic_statuses(self):
        health = self._states.health(self.get_clock().now().nanoseconds * 1e-9)
        values = {"joint_states_received": health.received, "refused": self._refused}
        problems = [f"no fresh {DRIVER.joint_states}: /tf not updated"] if health.is_stale(STALE_AFTER_S) else []
        if self._refused:
            problems.append(f"{self._refused} joint state(s) refused, the last: {self._last_refusal}")
        return [diagnostic_status(WARN if problems else OK, "robot_state: tf", "; ".join(problems) or "publishing",
                                  values)]

def main(argv=None) -> int:
    return run_node(RobotStateNode, DESCRIPTION, argv)
