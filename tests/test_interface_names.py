"""The names the stack agrees on."""

import pytest

from ssm_vla.interface import CAMERA_NAMES, DRIVER, DRIVER_JOINT_NAMES, camera_topic


def test_driver_interface_matches_the_real_piper_driver():
    assert DRIVER_JOINT_NAMES == ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "gripper")
    assert (DRIVER.joint_states, DRIVER.joint_command, DRIVER.end_pose, DRIVER.enable) == (
        "joint_states_single", "joint_ctrl_single", "end_pose", "enable_flag")
    assert (DRIVER.arm_status, DRIVER.joint_states_feedback, DRIVER.joint_ctrl) == (
        "arm_status", "joint_states_feedback", "joint_ctrl")


def test_camera_topics_follow_the_image_pipeline_layout():
    assert CAMERA_NAMES == ("scene", "wrist")
    assert camera_topic("wrist", "depth") == "cameras/wrist/depth/image_raw"
    assert camera_topic("scene", "rgb_info") == "cameras/scene/color/camera_info"


@pytest.mark.parametrize("camera,stream", [("top", "rgb"), ("scene", "ir")])
def test_unknown_cameras_and_streams_are_refused(camera, stream):
    with pytest.raises(ValueError, match="unknown camera"):
        camera_topic(camera, stream)
