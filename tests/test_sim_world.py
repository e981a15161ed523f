"""The PyBullet Piper: held position commands, exact time, determinism, metric RGB-D cameras."""

from __future__ import annotations

import numpy as np
import pytest

from piper_sim_bridge.scene import build_scene
from piper_sim_bridge.world import CameraConfig, PiperWorld, p
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.tasks.suite import load_suite
from ssm_vla_ros.driver_commands import JointTarget

HOME = np.array(HOME_ARM_POSITIONS)
# Every joint moves, all within limits.
TARGET = HOME + np.array([0.3, -0.2, 0.2, 0.3, -0.3, 0.5])
TWO_SECONDS = 400  # ticks at 200 Hz
ARM_AWAY = (2.4, 0.3, -0.3, 0.0, 0.0, 0.0)  # turned back and left, out of the scene camera's workspace view


@pytest.fixture
def world():
    world = PiperWorld()
    yield world
    world.close()


@pytest.fixture(scope="module")
def scene_world():
    """A world with variant A's table, box and drawer built, objects parked under the table."""
    world = PiperWorld()
    scene = build_scene(world, load_suite(), "A")
    yield world, scene
    world.close()


@pytest.fixture
def at_home(scene_world):
    world, scene = scene_world
    world.reset_robot(HOME, 0.05)
    return world, scene


def joint_trace(world: PiperWorld) -> list[np.ndarray]:
    """A fixed command sequence; the full joint state after each leg."""
    trace = []
    for target, opening, ticks in ((TARGET, 0.06, 150), (HOME, 0.01, 90), (HOME + 0.1, 0.03, 60)):
        world.command(JointTarget(target, opening, speed_fraction=0.7))
        world.step(ticks)
        state = world.robot_state()
        trace += [state.arm_positions, state.arm_velocities, state.arm_efforts,
                  np.array([state.gripper_opening, state.gripper_velocity])]
    return trace


def park(world: PiperWorld, body: int) -> None:
    """Back under the table, out of every camera's view, where build_scene leaves objects."""
    p.resetBasePositionAndOrientation(body, [0, 0, -1], [0, 0, 0, 1], physicsClientId=world.client)
    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)


def project(image, point) -> tuple[np.ndarray, float]:
    """Pixel (u, v) and optical-axis depth of a base_link point, through the image's K and pose."""
    optical = (np.linalg.inv(image.pose) @ np.array([*point, 1.0]))[:3]
    uvw = image.K @ optical
    return uvw[:2] / uvw[2], float(optical[2])


def test_a_commanded_target_is_reached_within_two_seconds(world):
    world.command(JointTarget(TARGET, 0.04))
    world.step(TWO_SECONDS)
    assert np.abs(world.robot_state().arm_positions - TARGET).max() < 0.01


def test_a_command_is_held_until_replaced(world):
    world.command(JointTarget(TARGET, 0.04))
    world.step(TWO_SECONDS)
    before = world.robot_state().arm_positions
    world.step(TWO_SECONDS)
    after = world.robot_state().arm_positions
    assert np.abs(after - TARGET).max() < 0.01
    assert np.abs(after - before).max() < 1e-3


@pytest.mark.parametrize("opening", [0.0, 0.03, 0.07])
def test_the_reported_gripper_opening_is_the_commanded_one_in_free_space(world, opening):
    world.command(JointTarget(HOME, opening))
    world.step(TWO_SECONDS // 2)
    assert world.robot_state().gripper_opening == pytest.approx(opening, abs=5e-4)


def test_time_advances_by_ticks_over_the_control_rate(world):
    start_tick, start_time = world.tick, world.sim_time
    world.step(37)
    assert world.tick == start_tick + 37
    assert world.sim_time - start_time == pytest.approx(37 / world.physics.control_hz, abs=1e-12)


def test_one_tick_is_the_configured_number_of_physics_steps(world):
    dt = p.getPhysicsEngineParameters(physicsClientId=world.client)["fixedTimeStep"]
    assert dt * world.physics.substeps == pytest.approx(1.0 / world.physics.control_hz, abs=1e-12)


def test_a_dropped_ball_falls_as_far_as_gravity_takes_it_in_sim_time(scene_world):
    world, scene = scene_world
    ball = scene.objects["pink_ball"]
    p.resetBasePositionAndOrientation(ball, [0.0, 0.4, 0.5], [0, 0, 0, 1], physicsClientId=world.client)
    p.resetBaseVelocity(ball, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)
    start = world.sim_time
    world.step(40)  # 0.2 s: about 20 cm, well clear of the table and the arm
    fallen = 0.5 - world.body_pose(ball)[2, 3]
    park(world, ball)
    assert fallen == pytest.approx(0.5 * 9.81 * (world.sim_time - start) ** 2, rel=0.02)


def test_two_fresh_worlds_given_the_same_commands_move_bit_identically():
    worlds = [PiperWorld(), PiperWorld()]
    try:
        first, second = (joint_trace(w) for w in worlds)
    finally:
        for w in worlds:
            w.close()
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))


def test_a_reset_robot_replays_the_same_commands_bit_identically(world):
    world.reset_robot(HOME, 0.0)
    first = joint_trace(world)
    world.reset_robot(HOME, 0.0)
    second = joint_trace(world)
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))


@pytest.mark.parametrize("camera", ["scene", "wrist"])
def test_images_have_the_configured_shape_and_types(at_home, camera):
    world, _ = at_home
    config = world.cameras[camera]
    image = world.render(camera)
    assert image.rgb.shape == (config.height, config.width, 3) and image.rgb.dtype == np.uint8
    assert image.depth.shape == (config.height, config.width) and image.depth.dtype == np.float32
    assert image.K.shape == (3, 3) and image.pose.shape == (4, 4)
    assert image.frame_id == f"{camera}_camera_optical_frame"


def test_a_camera_of_another_size_renders_at_that_size():
    world = PiperWorld(cameras=(CameraConfig("scene", width=160, height=120),))
    try:
        image = world.render("scene")
    finally:
        world.close()
    assert image.rgb.shape == (120, 160, 3) and image.depth.shape == (120, 160)
    assert image.K[0, 2] == pytest.approx(80.0) and image.K[1, 2] == pytest.approx(59.0)


@pytest.mark.parametrize("camera", ["scene", "wrist"])
def test_depth_is_zero_or_between_the_near_and_far_planes(at_home, camera):
    world, _ = at_home
    config = world.cameras[camera]
    depth = world.render(camera).depth
    assert np.all(np.isfinite(depth))
    seen = depth[depth > 0]
    assert seen.size and seen.min() >= config.near * 0.999 and seen.max() <= config.far * 1.001


@pytest.mark.parametrize("point", [(0.25, 0.0, 0.0), (0.15, 0.1, 0.0), (0.35, -0.1, 0.0)])
def test_scene_depth_is_metric_where_a_table_point_projects(at_home, point):
    world, _ = at_home
    image = world.render("scene")
    (u, v), z = project(image, point)
    row, col = round(v), round(u)
    assert 0 <= row < image.depth.shape[0] and 0 <= col < image.depth.shape[1]
    assert image.depth[row, col] == pytest.approx(z, abs=0.01)


def test_the_scene_camera_sees_the_table_from_above_the_workspace(at_home):
    world, _ = at_home
    image = world.render("scene")
    (u, v), z = project(image, (0.28, 0.0, 0.02))  # the workspace centre it is aimed at
    assert abs(u - image.K[0, 2]) < 3 and abs(v - image.K[1, 2]) < 3 and 0.5 < z < 1.0


def test_the_wrist_camera_sees_the_table_from_home(at_home):
    world, _ = at_home
    depth = world.render("wrist").depth
    assert np.all(np.isfinite(depth)) and np.all(depth > 0)
    assert np.median(depth) < 1.0


def test_a_balls_silhouette_sits_where_the_intrinsics_project_it(scene_world):
    world, scene = scene_world
    world.reset_robot(ARM_AWAY, 0.0)  # nothing between the camera and the ball
    ball, radius = scene.objects["pink_ball"], 0.03
    park(world, ball)
    empty = world.render("scene")
    rows, cols = np.mgrid[0:empty.depth.shape[0], 0:empty.depth.shape[1]]
    rays = np.linalg.inv(empty.K) @ np.stack([cols.ravel(), rows.ravel(), np.ones(cols.size)])
    rays /= np.linalg.norm(rays, axis=0)
    offsets = []
    try:
        for centre in ([0.25, 0.0, 0.03], [0.15, 0.1, 0.03], [0.35, -0.12, 0.03], [0.2, 0.25, 0.15], [0.45, 0.0, 0.2]):
            p.resetBasePositionAndOrientation(ball, centre, [0, 0, 0, 1], physicsClientId=world.client)
            drawn = np.abs(world.render("scene").depth - empty.depth) > 1e-4
            c = (np.linalg.inv(empty.pose) @ np.array([*centre, 1.0]))[:3]
            along = rays.T @ c
            predicted = (along**2 - (c @ c - radius**2) > 0).reshape(drawn.shape)  # rays that hit the ball
            offsets.append([cols[drawn].mean() - cols[predicted].mean(), rows[drawn].mean() - rows[predicted].mean()])
    finally:
        park(world, ball)
    mean_offset = np.mean(offsets, axis=0)
    assert np.all(np.abs(mean_offset) < 0.25), f"silhouettes are off their projection by {mean_offset} px (u, v)"
