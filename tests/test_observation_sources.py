"""camera_ingest's configuration, OpenCV capture, and one camera's frames turned into Observation parts."""

import threading

import cv2
import numpy as np
import pytest
from ssm_vla.config import ConfigError, from_mapping
from ssm_vla.images import EncodedImage as Img  # the fields of a sensor_msgs/Image
from ssm_vla_policy.observation.assemble import CameraProcessor, pose_of
from ssm_vla_policy.observation.capture import CaptureThread, bgr_to_rgb, open_capture
from ssm_vla_policy.observation.config import IngestConfig


def test_defaults_are_topics_with_depth_at_224():
    config = IngestConfig()
    assert config.source == "topics" and config.has_depth and config.output_size == (224, 224)


def test_zero_output_size_keeps_the_camera_size():
    assert IngestConfig(output_width=0, output_height=0).output_size is None


@pytest.mark.parametrize("fields,message", [
    ({"source": "usb"}, "source must be one of topics, opencv"),
    ({"cameras": ("scene", "top")}, r"unknown camera\(s\) \['top'\]"),
    ({"source": "opencv", "opencv_devices": ("0",)}, "one device per camera"),
    ({"output_width": 0}, "both be positive, or both 0"),
    ({"slop_s": 0.6}, "must be smaller than max_age_s"),
    ({"rate_hz": 0.0}, r"rate_hz must be in \[0.1, 1000\]"),
])
def test_bad_settings_name_the_setting(fields, message):
    with pytest.raises(ValueError, match=message):
        IngestConfig(**fields)


def test_parameters_of_the_wrong_type_are_named():
    with pytest.raises(ConfigError, match=r"camera_ingest parameters.rate_hz: expected float, got str"):
        from_mapping(IngestConfig, {"rate_hz": "fast"}, where="camera_ingest parameters")


def test_opencv_mode_has_no_depth():
    assert not IngestConfig(source="opencv").has_depth


def test_opencv_frames_become_rgb():
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 0] = 255  # blue in OpenCV's order
    assert bgr_to_rgb(bgr)[0, 0].tolist() == [0, 0, 255]
    assert bgr_to_rgb(np.full((2, 2), 7, np.uint8)).shape == (2, 2, 3)
    with pytest.raises(ValueError, match="8-bit"):
        bgr_to_rgb(np.zeros((2, 2, 3), np.uint16))


def test_a_device_that_does_not_open_is_named(tmp_path):
    with pytest.raises(ValueError, match="cannot open camera device"):
        open_capture(str(tmp_path / "no-such-camera.avi"))


def test_capture_thread_delivers_every_frame_of_a_video_in_rgb(tmp_path):
    path = str(tmp_path / "red.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    assert writer.isOpened()
    for _ in range(5):
        writer.write(np.full((48, 64, 3), (0, 0, 255), np.uint8))  # red, in BGR
    writer.release()
    frames, done = [], threading.Event()
    ticks = iter(range(100))
    capture = CaptureThread("scene", path, lambda: float(next(ticks)), lambda rgb, t: frames.append((rgb, t)),
                            lambda why: done.set()).start()
    assert done.wait(10), "the end of the file was not reported"
    capture.stop()
    assert len(frames) == 5 and [t for _, t in frames] == [0.0, 1.0, 2.0, 3.0, 4.0]
    rgb = frames[0][0]
    assert rgb.shape == (48, 64, 3) and rgb[24, 32, 0] > 200 and rgb[24, 32, 2] < 50
    assert "end of file" in capture.ended


def test_a_camera_frame_is_decoded_resized_and_its_intrinsics_follow():
    rgb = np.random.default_rng(1).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    mm = np.full((480, 640), 750, np.uint16)
    processor = CameraProcessor("wrist", (224, 224))
    k = [600.0, 0, 320.0, 0, 600.0, 240.0, 0, 0, 1]
    out = processor.process(Img("bgr8", 480, 640, 1920, rgb.tobytes()), Img("16UC1", 480, 640, 1280, mm.tobytes()),
                            k, k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0])
    assert out.rgb.shape == (224, 224, 3) and out.depth.shape == (224, 224) and (out.width, out.height) == (224, 224)
    np.testing.assert_allclose(out.depth, 0.75)
    assert out.k[0] == pytest.approx(600 * 224 / 480) and out.k[2] == pytest.approx((320 - 80 + 0.5) * 224 / 480 - 0.5)


def test_without_resize_rgb8_and_valid_32fc1_messages_go_into_the_observation_as_they_are():
    rgb = Img("rgb8", 2, 3, 9, bytes(range(18)))
    depth = Img("32FC1", 2, 3, 12, np.linspace(0.5, 1.5, 6, dtype="<f4").tobytes())
    out = CameraProcessor("scene", None).process(rgb, depth)
    assert out.rgb_message is rgb and out.depth_message is depth  # the same bytes, not even a copy
    np.testing.assert_array_equal(out.depth, np.linspace(0.5, 1.5, 6, dtype=np.float32).reshape(2, 3))


def test_depth_with_invalid_pixels_or_a_resize_is_converted_not_passed_on():
    rgb = Img("rgb8", 2, 2, 6, bytes(12))
    depth = Img("32FC1", 2, 2, 8, np.array([1.0, np.nan, 1.0, 1.0], dtype="<f4").tobytes())
    out = CameraProcessor("scene", None).process(rgb, depth)
    assert out.rgb_message is rgb and out.depth_message is None and out.depth[0, 1] == 0.0
    resized = CameraProcessor("scene", (1, 1)).process(rgb, Img("32FC1", 2, 2, 8, np.ones(4, "<f4").tobytes()))
    assert resized.rgb_message is None and resized.depth_message is None


def test_depth_not_registered_to_colour_is_refused():
    processor = CameraProcessor("scene", None, depth_topic="cameras/scene/depth/image_raw")
    with pytest.raises(ValueError, match="cameras/scene/depth/image_raw: depth is 4x2 but colour is 2x2"):
        processor.process(Img("rgb8", 2, 2, 6, bytes(12)), Img("32FC1", 2, 4, 16, bytes(32)))


def test_an_opencv_frame_has_an_empty_depth():
    out = CameraProcessor("scene", None).process(np.zeros((4, 6, 3), np.uint8))
    assert out.depth.shape == (0, 0) and out.rgb.shape == (4, 6, 3)


def test_pose_of_a_rotation_about_z():
    c, s = np.cos(0.5), np.sin(0.5)
    transform = np.array([[c, -s, 0, 0.1], [s, c, 0, 0.2], [0, 0, 1, 0.3], [0, 0, 0, 1]])
    position, quaternion = pose_of(transform)
    assert position == pytest.approx((0.1, 0.2, 0.3))
    assert quaternion == pytest.approx((0.0, 0.0, np.sin(0.25), np.cos(0.25)))
