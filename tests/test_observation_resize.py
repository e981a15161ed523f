"""Center-crop and resize to the policy's input, with intrinsics that still project correctly."""

import numpy as np
import pytest

from ssm_vla_policy.observation.resize import (
    adjust_intrinsics,
    plan_crop_resize,
    resize_color,
    resize_depth,
)


def test_a_wide_image_is_cropped_at_both_sides_to_a_square():
    plan = plan_crop_resize(640, 480, 224, 224)
    assert (plan.x0, plan.y0, plan.crop_width, plan.crop_height) == (80, 0, 480, 480)
    assert plan.scale_x == pytest.approx(224 / 480) == plan.scale_y


def test_a_tall_image_is_cropped_at_top_and_bottom():
    plan = plan_crop_resize(480, 640, 480, 480)
    assert (plan.x0, plan.y0, plan.crop_width, plan.crop_height) == (0, 80, 480, 480)


def test_the_same_size_is_left_untouched():
    plan = plan_crop_resize(640, 480, 640, 480)
    image = np.zeros((480, 640, 3), np.uint8)
    assert plan.identity and resize_color(image, plan) is image


def test_non_positive_sizes_are_refused():
    with pytest.raises(ValueError, match="positive sizes"):
        plan_crop_resize(640, 480, 0, 224)


def test_colour_is_resized_to_the_output_shape():
    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    out = resize_color(rgb, plan_crop_resize(640, 480, 224, 224))
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8


def test_colour_keeps_the_centre_content():
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[:, 80:560] = 200  # exactly the centred square crop
    out = resize_color(rgb, plan_crop_resize(640, 480, 224, 224))
    assert (out == 200).all()


def test_depth_resize_never_blends_values():
    depth = np.zeros((4, 8), np.float32)
    depth[:, 4:] = 2.0  # an edge between an invalid (0) and a 2 m region
    out = resize_depth(depth, plan_crop_resize(8, 4, 2, 1))
    assert set(np.unique(out)) <= {0.0, 2.0}


def test_images_of_another_size_than_the_plan_are_refused():
    with pytest.raises(ValueError, match="plan is for 640x480"):
        resize_depth(np.zeros((10, 10), np.float32), plan_crop_resize(640, 480, 224, 224))


def project(k: np.ndarray, point: np.ndarray) -> np.ndarray:
    uvw = k.reshape(3, 3) @ point
    return uvw[:2] / uvw[2]


def test_intrinsics_project_a_point_onto_the_same_image_content():
    k = np.array([600.0, 0, 330.0, 0, 610.0, 245.0, 0, 0, 1])
    p = np.array([600.0, 0, 330.0, 0, 0, 610.0, 245.0, 0, 0, 0, 1, 0])
    plan = plan_crop_resize(640, 480, 224, 224)
    k2, p2 = adjust_intrinsics(k, p, plan)
    point = np.array([0.1, -0.05, 1.0])
    u, v = project(k, point)
    # Where cv2.resize puts source pixel (u, v) in the output, with pixel centres at integers.
    expected = [(u - plan.x0 + 0.5) * plan.scale_x - 0.5, (v - plan.y0 + 0.5) * plan.scale_y - 0.5]
    np.testing.assert_allclose(project(np.array(k2), point), expected)
    np.testing.assert_allclose(np.array(p2).reshape(3, 4)[:, :3].ravel(), k2)


def test_intrinsics_follow_a_bright_pixel_through_the_resize():
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[236:244, 396:404] = 255  # an 8x8 block centred at (399.5, 239.5)
    plan = plan_crop_resize(640, 480, 240, 240)  # crop 480x480 at x0 80, scale 0.5
    k2, _ = adjust_intrinsics([1.0, 0, 399.5, 0, 1.0, 239.5, 0, 0, 1], [0.0] * 12, plan)
    out = resize_color(rgb, plan)
    ys, xs = np.nonzero(out[..., 0] > 127)
    assert (xs.mean(), ys.mean()) == pytest.approx((k2[2], k2[5]), abs=0.01)


def test_an_uncalibrated_camera_stays_uncalibrated():
    k2, p2 = adjust_intrinsics([0.0] * 9, [0.0] * 12, plan_crop_resize(640, 480, 224, 224))
    assert not any(k2) and not any(p2)
