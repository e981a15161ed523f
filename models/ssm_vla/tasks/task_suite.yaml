# The Piper tabletop task suite (CALVIN-like), as data. Units: metres, radians unless named _deg.
# Frames: base_link (x forward, y left, z up); the table top is z = 0.
#
# Scene variants A, B, C are for training; D is held out for testing (unseen colours, texture,
# furniture layout, lighting and camera pose).

objects:
  pink_ball:  {shape: sphere, radius: 0.03, mass: 0.05, rgba: [1.0, 0.42, 0.72, 1.0], friction: 1.0}
  red_block:  {shape: box, size: [0.05, 0.03, 0.03], mass: 0.06, rgba: [0.85, 0.12, 0.10, 1.0], friction: 1.0}
  blue_block: {shape: box, size: [0.04, 0.04, 0.04], mass: 0.06, rgba: [0.10, 0.25, 0.85, 1.0], friction: 1.0}

furniture:
  box: {type: open_box, inner_size: [0.14, 0.14], height: 0.06, wall: 0.008, rgba: [0.55, 0.38, 0.22, 1.0]}
  drawer:
    type: drawer
    size: [0.16, 0.18, 0.08]        # cabinet outer depth (x), width (y), height
    tray_inner: [0.13, 0.14, 0.045] # tray inner depth, width, wall height
    travel: 0.11                     # how far the drawer slides out (towards the robot, -x)
    handle_height: 0.045             # handle bar centre above the table
    rgba: [0.92, 0.90, 0.84, 1.0]
    tray_rgba: [0.70, 0.68, 0.62, 1.0]
    handle_rgba: [0.20, 0.20, 0.22, 1.0]

# Where objects may start: x, y (and yaw) ranges in base_link, the same in every variant.
start_regions:
  pink_ball:  {x: [0.15, 0.21], y: [-0.06, 0.06]}
  red_block:  {x: [0.23, 0.28], y: [-0.03, 0.03], yaw: [-0.5, 0.5]}
  blue_block: {x: [0.31, 0.36], y: [-0.06, 0.06], yaw: [-0.5, 0.5]}
min_separation: 0.075

variants:
  A:
    split: train
    table: {rgba: [0.62, 0.50, 0.38, 1.0], texture: wood, texture_seed: 1}
    box_xy: [0.27, -0.22]
    drawer_xy: [0.43, 0.21]
    lighting: {direction: [0.4, -0.6, 1.0], color: [1.0, 1.0, 1.0], ambient: 0.60, diffuse: 0.50}
    scene_camera_offset: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
  B:
    split: train
    table: {rgba: [0.35, 0.45, 0.55, 1.0], texture: checker, texture_seed: 2}
    box_xy: [0.26, 0.22]
    drawer_xy: [0.43, -0.21]
    lighting: {direction: [-0.5, 0.3, 1.0], color: [1.0, 0.95, 0.85], ambient: 0.55, diffuse: 0.55}
    scene_camera_offset: {xyz: [0.01, 0.01, -0.01], rpy: [0.0, 0.02, 0.0]}
  C:
    split: train
    table: {rgba: [0.40, 0.55, 0.36, 1.0], texture: noise, texture_seed: 3}
    box_xy: [0.29, -0.23]
    drawer_xy: [0.44, 0.20]
    lighting: {direction: [0.2, 0.8, 1.0], color: [0.9, 0.95, 1.0], ambient: 0.65, diffuse: 0.45}
    scene_camera_offset: {xyz: [-0.01, 0.0, 0.01], rpy: [0.01, -0.02, 0.02]}
  D:
    split: test
    table: {rgba: [0.70, 0.70, 0.66, 1.0], texture: stripes, texture_seed: 4}
    box_xy: [0.25, 0.23]
    drawer_xy: [0.44, -0.20]
    lighting: {direction: [0.6, 0.6, 0.8], color: [1.0, 0.9, 0.8], ambient: 0.50, diffuse: 0.60}
    scene_camera_offset: {xyz: [0.015, -0.01, 0.0], rpy: [-0.01, 0.015, -0.02]}

# Symbolic facts the chain sampler tracks, with the value every episode starts from unless a
# task's `requires` asks otherwise (the drawer starts open or closed at random).
facts:
  drawer: [closed, open]
  pink_ball: [table, box]
  red_block: [table, drawer, on_blue]
  red_block_side: [left, centre, right]
  blue_block: [table, under_red]
initial_facts: {pink_ball: table, red_block: table, red_block_side: centre, blue_block: table}

# Each task: instruction templates (paraphrases), the skill its scripted solution uses, a success
# predicate on sim state, and the symbolic facts it needs and changes (for task chains).
tasks:
  put_ball_in_box:
    instructions: [put the pink ball into the box, place the pink ball in the box, drop the pink ball into the box,
                   move the pink ball into the brown box]
    skill: {type: pick_place, object: pink_ball, target: box}
    success: {type: inside, object: pink_ball, container: box}
    requires: {pink_ball: table}
    effects: {pink_ball: box}
  push_red_block_left:
    instructions: [push the red block to the left, slide the red block left, push the red block leftwards]
    skill: {type: push, object: red_block, direction: [0.0, 1.0], distance: 0.06}
    success: {type: displaced, object: red_block, direction: [0.0, 1.0], min_distance: 0.04}
    requires: {red_block: table, red_block_side: [centre, right]}
    effects: {red_block_side: {right: centre, centre: left}}
  push_red_block_right:
    instructions: [push the red block to the right, slide the red block right, push the red block rightwards]
    skill: {type: push, object: red_block, direction: [0.0, -1.0], distance: 0.06}
    success: {type: displaced, object: red_block, direction: [0.0, -1.0], min_distance: 0.04}
    requires: {red_block: table, red_block_side: [centre, left]}
    effects: {red_block_side: {left: centre, centre: right}}
  lift_blue_block:
    instructions: [lift the blue block, pick up the blue block, raise the blue block off the table]
    skill: {type: lift, object: blue_block, height: 0.06}
    success: {type: lifted, object: blue_block, min_height: 0.04}
    requires: {blue_block: table}
    effects: {}
  stack_blocks:
    instructions: [stack the red block on the blue block, put the red block on top of the blue block,
                   place the red block onto the blue block]
    skill: {type: stack, object: red_block, base: blue_block}
    success: {type: on_top, object: red_block, base: blue_block}
    requires: {red_block: table, blue_block: table}
    effects: {red_block: on_blue, blue_block: under_red}
  open_drawer:
    instructions: [open the drawer, pull the drawer open, pull out the drawer]
    skill: {type: drawer, target: open}
    success: {type: drawer_open, min_opening: 0.08}
    requires: {drawer: closed}
    effects: {drawer: open}
  close_drawer:
    instructions: [close the drawer, push the drawer shut, slide the drawer closed]
    skill: {type: drawer, target: closed}
    success: {type: drawer_closed, max_opening: 0.015}
    requires: {drawer: open}
    effects: {drawer: closed}
  put_block_in_drawer:
    instructions: [put the red block into the drawer, place the red block in the drawer,
                   store the red block in the open drawer]
    skill: {type: pick_place, object: red_block, target: drawer}
    success: {type: inside, object: red_block, container: drawer}
    requires: {drawer: open, red_block: table}
    effects: {red_block: drawer}
  rotate_red_block_left:
    instructions: [rotate the red block to the left, turn the red block counterclockwise, twist the red block left]
    skill: {type: rotate, object: red_block, angle: 1.05}
    success: {type: rotated, object: red_block, min_deg: 30, max_deg: 90}
    requires: {red_block: table}
    effects: {}
  rotate_red_block_right:
    instructions: [rotate the red block to the right, turn the red block clockwise, twist the red block right]
    skill: {type: rotate, object: red_block, angle: -1.05}
    success: {type: rotated, object: red_block, min_deg: -90, max_deg: -30}
    requires: {red_block: table}
    effects: {}
