"""The QoS of each kind of stream on the graph, named once, so a node says what a stream is rather than a
bare queue depth. Where a stream is also consumed by AgileX's driver or by rclpy itself, the profile is one
that matches theirs (a reliable subscription never matches a best-effort publisher)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

# Camera images and camera info: best effort, the last 5. A dropped frame is better than a late one, and the
# camera drivers (RealSense, usb_cam) publish this way.
SENSOR_DATA = qos_profile_sensor_data

# The driver's 200 Hz joint states and arm status, for a node that acts on the newest one: reliable (AgileX's
# driver publishes reliable, and a lock-step sim waits for an answer to every tick), the last 10 (50 ms).
DRIVER_FEEDBACK = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

# The same, for a node that pairs states with camera frames (camera_ingest): 50 states, 250 ms, so the state
# of a frame's stamp is still there when a late frame arrives.
DRIVER_FEEDBACK_BUFFERED = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)

# What moves the arm (joint commands, action chunks) and what says a command was taken (chunk receipts):
# reliable, so nothing vanishes silently on the way to the driver.
COMMANDS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

# Commands and joint states for a monitor that must see every one (the fault runner's limit checks differentiate
# the command stream: one lost command looks like a step twice as long): the last 2000, 10 s at 200 Hz.
AUDIT = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)

# One message that must reach a late joiner: the enable (sent once; the driver's volatile subscription is
# compatible) and the like.
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Observations as camera_ingest publishes them, and as the policy takes them: only the newest (an old
# observation is worth nothing once a new one exists; inference never queues behind itself).
OBSERVATIONS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
NEWEST_OBSERVATION = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)

# Status and events: episode and policy status, latent plans, planned trajectories, instructions,
# diagnostics, VisualCoT frames for a viewer, /clock. Reliable, the last 10.
STATUS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

# The same streams for a tool that must see every message in order (the evaluator, which scores episodes
# from episode_status): the last 50.
STATUS_BUFFERED = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)

# The frame tree, as tf2's own broadcasters publish it: static transforms latched for a late listener, the
# moving joints' transforms reliable with a deep queue (tf2 listeners buffer them by stamp).
TF_STATIC = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TF = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
