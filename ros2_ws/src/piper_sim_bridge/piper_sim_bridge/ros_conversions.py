"""Sim data to ROS messages (images, camera info, poses, episode status)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import Pose
from sensor_msgs.msg import CameraInfo, Image

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.world import CameraImage
from ssm_vla_msgs.msg import EpisodeStatus
from ssm_vla_ros.node_runtime import to_time


def image_messages(image: CameraImage, time_s: float) -> tuple[Image, Image, CameraInfo]:
    """rgb8 colour, 32FC1 metric depth and the shared camera info of one camera frame."""
    h, w = image.depth.shape
    rgb = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w)
    rgb.data = image.rgb.tobytes()
    depth = Image(height=h, width=w, encoding="32FC1", is_bigendian=0, step=4 * w)
    depth.data = image.depth.astype("<f4").tobytes()
    info = CameraInfo(height=h, width=w, distortion_model="plumb_bob")
    info.d = [0.0] * 5
    info.k = [float(v) for v in image.K.ravel()]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.p = [float(v) for v in np.hstack([image.K, np.zeros((3, 1))]).ravel()]
    for msg in (rgb, depth, info):
        msg.header.stamp = to_time(time_s)
        msg.header.frame_id = image.frame_id
    return rgb, depth, info


def pose_message(T: np.ndarray) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in T[:3, 3])
    q = pin.Quaternion(T[:3, :3])
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = q.x, q.y, q.z, q.w
    return pose


def episode_status(run: EpisodeRun, episode_id: int, time_s: float) -> EpisodeStatus:
    msg = EpisodeStatus(
        episode_id=episode_id,
        seed=run.spec.seed,
        variant=run.spec.variant,
        tasks=list(run.spec.tasks),
        subtask_done=list(run.done),
        current_subtask=run.current,
        instruction=run.instruction,
        success=run.finished,
        elapsed_s=run.elapsed_s(),
    )
    msg.header.stamp = to_time(time_s)
    msg.header.frame_id = "base_link"
    return msg
