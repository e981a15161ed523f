"""Builds a scene variant of the task suite in a PiperWorld: table, objects, furniture, looks.

Furniture with several parts (the open box, the drawer cabinet) is written as URDF text from the
suite's dimensions, so PyBullet handles its joints and limits; textures are generated, not shipped.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ssm_vla.tasks.suite import FurnitureSpec, ObjectSpec, SceneVariant, TaskSuite
from piper_sim_bridge.world import Lighting, PiperWorld, p, pose_from_pybullet

TABLE_SIZE = (0.9, 1.0, 0.04)
TABLE_CENTRE_XY = (0.3, 0.0)
# The drawer's handle bar stands this far in front of the tray's front wall: room for a finger.
HANDLE_STANDOFF = 0.04
_asset_dir: Path | None = None


def _assets() -> Path:
    global _asset_dir
    if _asset_dir is None:
        _asset_dir = Path(tempfile.mkdtemp(prefix="piper-sim-assets-"))
        atexit.register(shutil.rmtree, _asset_dir, True)
    return _asset_dir


@dataclass
class Scene:
    """Handles of everything a variant put in the world."""

    variant: SceneVariant
    table: int
    objects: dict[str, int]
    box: int
    drawer: int
    drawer_joint: int = 0

    def drawer_opening(self, world: PiperWorld) -> float:
        """How far the drawer is pulled out, metres (0 = closed)."""
        return -p.getJointState(self.drawer, self.drawer_joint, physicsClientId=world.client)[0]

    def drawer_handle_position(self, world: PiperWorld, handle_height: float) -> np.ndarray:
        return (self.drawer_tray_pose(world) @ np.array([-HANDLE_STANDOFF, 0.0, handle_height, 1.0]))[:3]

    def drawer_tray_pose(self, world: PiperWorld) -> np.ndarray:
        state = p.getLinkState(self.drawer, self.drawer_joint, computeForwardKinematics=True,
                               physicsClientId=world.client)
        return pose_from_pybullet(state[4], state[5])


def _texture(kind: str, seed: int, rgba) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.array(rgba[:3]) * 255.0
    size = 128
    y, x = np.mgrid[0:size, 0:size]
    if kind == "wood":
        pattern = 0.85 + 0.15 * np.sin(x / 3.0 + 2.0 * np.sin(y / 17.0))
    elif kind == "checker":
        pattern = np.where(((x // 16) + (y // 16)) % 2 == 0, 1.0, 0.8)
    elif kind == "stripes":
        pattern = np.where((y // 8) % 2 == 0, 1.0, 0.82)
    elif kind == "noise":
        pattern = 0.85 + 0.15 * cv2.GaussianBlur(rng.random((size, size)), (0, 0), 2.0)
    else:
        raise ValueError(f"unknown table texture {kind!r}")
    image = np.clip(pattern[..., None] * base[None, None, :], 0, 255).astype(np.uint8)
    return image[..., ::-1]  # BGR for OpenCV


def _box_link(name: str, parts, mass: float) -> str:
    """A URDF link made of boxes: parts = [(centre xyz, size xyz, rgba), ...]."""
    shapes = []
    for i, (centre, size, rgba) in enumerate(parts):
        c, s = " ".join(f"{v:.5f}" for v in centre), " ".join(f"{v:.5f}" for v in size)
        colour = " ".join(f"{v:.3f}" for v in rgba)
        shapes.append(f'<visual><origin xyz="{c}"/><geometry><box size="{s}"/></geometry>'
                      f'<material name="{name}_{i}"><color rgba="{colour}"/></material></visual>'
                      f'<collision><origin xyz="{c}"/><geometry><box size="{s}"/></geometry></collision>')
    inertia = mass * 1e-3
    return (f'<link name="{name}"><inertial><mass value="{mass}"/><inertia ixx="{inertia}" ixy="0" ixz="0" '
            f'iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial>{"".join(shapes)}</link>')


def _open_box_urdf(spec: FurnitureSpec) -> str:
    ix, iy = spec.inner_size
    h, t = spec.height, spec.wall
    parts = [((0, 0, t / 2), (ix + 2 * t, iy + 2 * t, t)),
             ((ix / 2 + t / 2, 0, h / 2), (t, iy + 2 * t, h)), ((-ix / 2 - t / 2, 0, h / 2), (t, iy + 2 * t, h)),
             ((0, iy / 2 + t / 2, h / 2), (ix, t, h)), ((0, -iy / 2 - t / 2, h / 2), (ix, t, h))]
    return f'<robot name="open_box">{_box_link("box", [(c, s, spec.rgba) for c, s in parts], 0.5)}</robot>'


def _drawer_urdf(spec: FurnitureSpec) -> str:
    """Cabinet with its opening towards -x (the robot); the tray slides out along -x."""
    dx, dy, dz = spec.size
    t = 0.008
    shell = [((0, 0, t / 2), (dx, dy, t)), ((0, 0, dz - t / 2), (dx, dy, t)),
             ((0, dy / 2 - t / 2, dz / 2), (dx, t, dz)), ((0, -dy / 2 + t / 2, dz / 2), (dx, t, dz)),
             ((dx / 2 - t / 2, 0, dz / 2), (t, dy, dz))]
    tx, ty, tz = spec.tray_inner
    floor = t + 0.002
    # Tray in its joint frame: the joint origin sits at the cabinet's front face centre line.
    tray = [((tx / 2 + t, 0, floor + t / 2), (tx + 2 * t, ty + 2 * t, t)),
            ((t / 2, 0, floor + tz / 2), (t, ty + 2 * t, tz)), ((tx + 1.5 * t, 0, floor + tz / 2), (t, ty + 2 * t, tz)),
            ((tx / 2 + t, ty / 2 + t / 2, floor + tz / 2), (tx, t, tz)),
            ((tx / 2 + t, -ty / 2 - t / 2, floor + tz / 2), (tx, t, tz))]
    handle_z = spec.handle_height
    a = HANDLE_STANDOFF
    handle = [((-a, 0, handle_z), (0.012, 0.07, 0.012)),
              ((-a / 2, 0.03, handle_z), (a, 0.01, 0.01)), ((-a / 2, -0.03, handle_z), (a, 0.01, 0.01))]
    tray_parts = [(c, s, spec.tray_rgba) for c, s in tray] + [(c, s, spec.handle_rgba) for c, s in handle]
    return (
        '<robot name="drawer">'
        + _box_link("cabinet", [(c, s, spec.rgba) for c, s in shell], 2.0)
        + _box_link("tray", tray_parts, 0.2)
        + f'<joint name="slide" type="prismatic"><parent link="cabinet"/><child link="tray"/>'
        f'<origin xyz="{-dx / 2 + 0.002} 0 0"/><axis xyz="1 0 0"/>'
        f'<limit lower="{-spec.travel}" upper="0" effort="50" velocity="1"/>'
        f'<dynamics damping="3.0" friction="0.3"/></joint>'
        "</robot>"
    )


def _load_urdf_text(world: PiperWorld, name: str, text: str, position, fixed: bool) -> int:
    path = _assets() / f"{name}.urdf"
    path.write_text(text, encoding="utf-8")
    return p.loadURDF(str(path), position, useFixedBase=fixed, physicsClientId=world.client)


def _make_object(world: PiperWorld, spec: ObjectSpec) -> int:
    c = world.client
    if spec.shape == "sphere":
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=spec.radius, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=spec.radius, rgbaColor=spec.rgba, physicsClientId=c)
    else:
        half = [s / 2 for s in spec.size]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=spec.rgba, physicsClientId=c)
    body = p.createMultiBody(spec.mass, col, vis, [0, 0, -1], physicsClientId=c)
    p.changeDynamics(body, -1, lateralFriction=spec.friction, spinningFriction=0.001, rollingFriction=0.0005,
                     physicsClientId=c)
    return body


def build_scene(world: PiperWorld, suite: TaskSuite, variant_name: str) -> Scene:
    """Reset the world and build variant `variant_name` of the suite (objects parked off-table)."""
    variant = suite.variant(variant_name)
    world.reset_simulation()
    c = world.client
    table = _make_table(world, variant_name, variant)
    box = _load_urdf_text(world, "open_box", _open_box_urdf(suite.furniture["box"]), [*variant.box_xy, 0.0], True)
    drawer = _load_urdf_text(world, "drawer", _drawer_urdf(suite.furniture["drawer"]), [*variant.drawer_xy, 0.0], True)
    p.setJointMotorControl2(drawer, 0, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
    objects = {name: _make_object(world, spec) for name, spec in suite.objects.items()}
    world.lighting = Lighting(**variant.lighting)
    offset = variant.scene_camera_offset
    world.camera_offsets = {"scene": _offset_matrix(offset["xyz"], offset["rpy"])}
    return Scene(variant, table, objects, box, drawer)


def _make_table(world: PiperWorld, variant_name: str, variant: SceneVariant) -> int:
    """The table: a box to collide with, seen as a textured quad on its top.

    PyBullet maps a box's texture once per face, so the pattern is carried by a mesh whose UVs tile
    it; and TinyRenderer pays per covered pixel, so the box's sides and bottom are not drawn.
    """
    c = world.client
    hx, hy, hz = TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2, TABLE_SIZE[2] / 2
    tiles = 6
    mesh = _assets() / "table_top.obj"
    mesh.write_text(f"v {-hx} {-hy} 0\nv {hx} {-hy} 0\nv {hx} {hy} 0\nv {-hx} {hy} 0\n"
                    f"vt 0 0\nvt {tiles} 0\nvt {tiles} {tiles}\nvt 0 {tiles}\nvn 0 0 1\n"
                    "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n", encoding="utf-8")
    texture = _assets() / f"table_{variant_name}.png"
    cv2.imwrite(str(texture), _texture(variant.table.texture, variant.table.texture_seed, variant.table.rgba))
    collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=c)
    visual = p.createVisualShape(p.GEOM_MESH, fileName=str(mesh), rgbaColor=[1, 1, 1, 1],
                                 visualFramePosition=[0, 0, hz], physicsClientId=c)
    table = p.createMultiBody(0, collision, visual, [*TABLE_CENTRE_XY, -hz], physicsClientId=c)
    p.changeVisualShape(table, -1, textureUniqueId=p.loadTexture(str(texture), physicsClientId=c), physicsClientId=c)
    return table


def _offset_matrix(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3)
    T[:3, 3] = xyz
    return T
