"""Decoding camera-driver images into RGB and metric depth, and encoding them for the Observation."""

from dataclasses import replace

import numpy as np
import pytest
from ssm_vla.images import EncodedImage as Img  # the fields of a sensor_msgs/Image
from ssm_vla.images import (
    decode_color,
    decode_depth,
    encode_32fc1,
    encode_rgb8,
    image_problem,
    unchanged_depth,
    unchanged_rgb8,
)


def image_of(array: np.ndarray, encoding: str, pad: int = 0, bigendian: bool = False) -> Img:
    """An image holding `array` with `pad` bytes at the end of every row."""
    h, w = array.shape[:2]
    row_bytes = array[0].nbytes
    raw = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder(">" if bigendian else "<"))
    rows = raw.view(np.uint8).reshape(h, row_bytes)
    padded = np.concatenate([rows, np.full((h, pad), 0xAB, np.uint8)], axis=1)
    return Img(encoding, h, w, row_bytes + pad, padded.tobytes(), int(bigendian))


RGB = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)


def test_rgb8_decodes_to_the_same_pixels():
    np.testing.assert_array_equal(decode_color(image_of(RGB, "rgb8")), RGB)


def test_bgr8_is_reordered_to_rgb():
    np.testing.assert_array_equal(decode_color(image_of(RGB[..., ::-1], "bgr8")), RGB)


@pytest.mark.parametrize("encoding,order", [("rgba8", [0, 1, 2]), ("bgra8", [2, 1, 0])])
def test_four_channel_images_drop_alpha(encoding, order):
    four = np.concatenate([RGB[..., order], np.full((4, 5, 1), 255, np.uint8)], axis=2)
    np.testing.assert_array_equal(decode_color(image_of(four, encoding)), RGB)


def test_mono8_becomes_grey_rgb():
    grey = RGB[..., 0]
    decoded = decode_color(image_of(grey[..., None], "mono8"))
    assert decoded.shape == (4, 5, 3)
    np.testing.assert_array_equal(decoded[..., 2], grey)


def test_row_padding_in_step_is_skipped():
    np.testing.assert_array_equal(decode_color(image_of(RGB, "rgb8", pad=7)), RGB)


def test_16uc1_millimetres_become_metres_and_zero_stays_invalid():
    mm = np.array([[0, 1000], [1234, 65535]], dtype=np.uint16)
    depth = decode_depth(image_of(mm, "16UC1", pad=2))
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth, [[0.0, 1.0], [1.234, 65.535]], rtol=1e-6)


def test_big_endian_16uc1_is_read_in_its_byte_order():
    mm = np.array([[500, 2000]], dtype=np.uint16)
    np.testing.assert_allclose(decode_depth(image_of(mm, "16UC1", bigendian=True)), [[0.5, 2.0]], rtol=1e-6)


def test_32fc1_invalid_values_become_zero():
    metres = np.array([[1.5, np.nan], [np.inf, -0.2]], dtype=np.float32)
    np.testing.assert_array_equal(decode_depth(image_of(metres, "32FC1", pad=4)), [[1.5, 0.0], [0.0, 0.0]])


def test_an_unknown_colour_encoding_names_the_topic_and_encoding():
    with pytest.raises(ValueError, match=r"cameras/scene/color/image_raw: colour encoding 'yuv422'"):
        decode_color(Img("yuv422", 2, 2, 4, bytes(8)), "cameras/scene/color/image_raw")


def test_depth_given_as_colour_is_refused():
    with pytest.raises(ValueError, match="depth encoding 'rgb8'"):
        decode_depth(image_of(RGB, "rgb8"), "cameras/wrist/depth/image_raw")


def test_data_shorter_than_step_times_height_is_refused():
    img = image_of(RGB, "rgb8")
    with pytest.raises(ValueError, match="needs 60 bytes, data has 59"):
        decode_color(replace(img, data=img.data[:-1]))


def test_step_shorter_than_a_row_is_refused():
    with pytest.raises(ValueError, match="step 10 is shorter than one rgb8 row"):
        decode_color(Img("rgb8", 2, 5, 10, bytes(20)))


def test_an_empty_image_is_refused():
    with pytest.raises(ValueError, match="0x5 pixels"):
        decode_color(Img("rgb8", 0, 5, 15, b""))


def test_a_decodable_image_has_no_problem():
    assert image_problem(image_of(RGB, "rgb8", pad=7)) is None


def test_the_problem_is_what_the_decoder_refuses_with_after_the_topic():
    img = Img("rgb8", 2, 5, 10, bytes(20))
    with pytest.raises(ValueError) as refused:
        decode_color(img, "cameras/scene/color/image_raw")
    assert str(refused.value) == f"cameras/scene/color/image_raw: {image_problem(img)}"


def test_an_encoding_outside_the_accepted_ones_names_what_was_expected():
    assert image_problem(image_of(RGB, "bgr8"), ("rgb8",)) == "colour encoding 'bgr8', expected 'rgb8'"
    assert image_problem(image_of(RGB, "rgb8"), ("32FC1",)) == "depth encoding 'rgb8', expected '32FC1' (metres)"


def test_encodings_round_trip_through_the_decoder():
    rgb = encode_rgb8(RGB)
    assert (rgb.encoding, rgb.height, rgb.width, rgb.step) == ("rgb8", 4, 5, 15)
    np.testing.assert_array_equal(decode_color(rgb), RGB)
    metres = np.linspace(0.1, 2.0, 6, dtype=np.float32).reshape(2, 3)
    depth = encode_32fc1(metres)
    assert (depth.encoding, depth.step, depth.is_bigendian) == ("32FC1", 12, 0)
    np.testing.assert_array_equal(decode_depth(depth), metres)


def test_no_depth_encodes_as_an_empty_32fc1_image():
    empty = encode_32fc1(np.zeros((0, 0), np.float32))
    assert (empty.encoding, empty.height, empty.width, empty.step, empty.data) == ("32FC1", 0, 0, 0, b"")


def test_rgb8_encoder_refuses_other_arrays():
    with pytest.raises(ValueError, match="H x W x 3 uint8"):
        encode_rgb8(RGB.astype(np.float32))


def test_unpadded_rgb8_is_already_what_the_observation_carries():
    assert unchanged_rgb8(image_of(RGB, "rgb8"))
    assert not unchanged_rgb8(image_of(RGB, "rgb8", pad=3))
    assert not unchanged_rgb8(image_of(RGB[..., ::-1], "bgr8"))


def test_valid_32fc1_depth_is_viewed_without_a_copy_and_encodes_to_the_same_bytes():
    metres = np.linspace(0.0, 2.0, 6, dtype=np.float32).reshape(2, 3)  # 0 (invalid) is kept as it is
    msg = image_of(metres, "32FC1")
    view = unchanged_depth(msg)
    np.testing.assert_array_equal(view, metres)
    assert not view.flags.owndata and encode_32fc1(view).data == msg.data


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -0.5, -0.0])
def test_32fc1_depth_that_needs_a_conversion_is_not_passed_on(bad):
    metres = np.ones((2, 3), np.float32)
    metres[1, 2] = bad
    msg = image_of(metres, "32FC1")
    assert unchanged_depth(msg) is None
    assert decode_depth(msg)[1, 2] == 0.0 and not np.signbit(decode_depth(msg)[1, 2])


@pytest.mark.parametrize("make", [lambda m: image_of(m, "32FC1", pad=4), lambda m: image_of(m, "32FC1", bigendian=True),
                                  lambda m: image_of((m * 1000).astype(np.uint16), "16UC1")])
def test_padded_big_endian_or_millimetre_depth_is_not_passed_on(make):
    assert unchanged_depth(make(np.ones((2, 3), np.float32))) is None
