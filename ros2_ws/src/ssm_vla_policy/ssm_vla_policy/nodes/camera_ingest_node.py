"""camera_ingest: the camera set and the joint state, synchronised into one Observation.

All logic lives in ssm_vla_policy.observation (ROS-free, tested without a graph); this node wires it.
In: cameras/<camera>/{color,depth}/image_raw and color/camera_info of each camera (sensor-data QoS;
or local devices through OpenCV), joint_states_single, the instruction topic and the set_instruction
service. Out: observation (ssm_vla_msgs/Observation, one per matched frame set, at most rate_hz),
observation/<camera>/... (the images as they went into it, for viewers) and /diagnostics.
See docs/OBSERVATIONS.md for the synchronisation rule.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header, String

from ssm_vla.interface import (
    ARM_JOINT_NAMES,
    DRIVER,
    STACK,
    JointStateError,
    camera_topic,
    joint_positions,
    observation_topic,
)
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla_msgs.msg import CameraFrame, Observation
from ssm_vla_msgs.srv import SetInstruction
from ssm_vla_ros import qos
from ssm_vla_ros.node_runtime import (
    ERROR,
    OK,
    WARN,
    DiagnosticsPublisher,
    NodeConfigError,
    declare_parameters,
    diagnostic_status,
    run_node,
    to_seconds,
    to_time,
)
from ssm_vla_policy.nodes.health import stream_status
from ssm_vla_policy.observation.assemble import ZERO_K, ZERO_P, CameraProcessor, pose_of
from ssm_vla_policy.observation.frozen import RepeatedFrames
from ssm_vla.images import encode_32fc1, encode_rgb8
from ssm_vla_policy.parameters import CameraIngestParameters
from ssm_vla_policy.observation.sync import ApproximateTimeSync, MatchedSet
from ssm_vla_policy.stream_monitor import StreamMonitor
from ssm_vla_policy.transport import keep_large_buffers_in_heap

DESCRIPTION = "Camera ingestion: camera images + joint state in, synchronised observations out."
CHECK_PERIOD_S = 0.05  # also match on a timer: a set may wait for its joint state, and staleness needs a clock
REFUSAL_SHOWN_S = 2.0  # a refusal keeps the observations status at WARN this long


def _image(encoded, header: Header) -> Image:
    image = Image(header=header, height=encoded.height, width=encoded.width, encoding=encoded.encoding,
                  is_bigendian=encoded.is_bigendian, step=encoded.step)
    image.data = encoded.data  # assigned, not passed to the constructor: 8x faster for a 1 MB image
    return image


class CameraIngestNode(Node):
    def __init__(self) -> None:
        super().__init__("camera_ingest")
        self._config = config = declare_parameters(self, CameraIngestParameters, "camera_ingest parameters")
        self._instruction = config.instruction
        self._sync = ApproximateTimeSync(config.cameras, config.slop_s, config.max_age_s, config.rate_hz,
                                         depth=config.has_depth, frame_buffer=config.frame_buffer,
                                         state_slop_s=config.state_slop_s if config.state_slop_s >= 0 else None)
        self._lock = threading.Lock()  # OpenCV capture threads feed the synchroniser too
        self._repeats = RepeatedFrames(config.frozen_after_frames, config.cameras)
        self._kinematics = PiperKinematics()
        self._processors = {c: CameraProcessor(c, config.output_size, camera_topic(c, "rgb"), camera_topic(c, "depth"))
                            for c in config.cameras}
        self._infos: dict[str, CameraInfo] = {}
        self._monitors: dict[str, dict[str, StreamMonitor]] = {c: {} for c in config.cameras}  # arrival rates
        self._published = StreamMonitor()
        self._last_skew: float | None = None
        self._last_observation: Observation | None = None
        self._error: tuple[float, str] | None = None  # (monotonic time, message) of the newest refusal/error
        self._logged_problems: tuple[str, ...] = ()

        self._obs_pub = self.create_publisher(Observation, STACK.observation, qos.OBSERVATIONS)
        self._viewer_pubs = {
            c: tuple(self.create_publisher(t, observation_topic(c, s), qos.SENSOR_DATA)
                     for t, s in ((Image, "rgb"), (Image, "depth"), (CameraInfo, "rgb_info")))
            for c in config.cameras} if config.publish_viewer_images else {}
        # The joint state first: of messages ready together, rclpy's executor takes the older
        # subscription's first, so a frame set usually finds its tick's state already there.
        self._state_monitor = StreamMonitor(window=200)
        self.create_subscription(JointState, DRIVER.joint_states, self._on_state, qos.DRIVER_FEEDBACK_BUFFERED)
        self._captures = []
        if config.source == "topics":
            for camera in config.cameras:
                self._subscribe(camera)
        else:
            self._open_devices()
        self.create_subscription(String, STACK.instruction, lambda m: self._set_instruction(m.data), qos.STATUS)
        self.create_service(SetInstruction, STACK.set_instruction_service, self._on_set_instruction)
        # On the steady clock: in lock-step simulation sim time stands still until we publish.
        self.create_timer(CHECK_PERIOD_S, self._check, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics = DiagnosticsPublisher(self, self._collect_diagnostics)
        size = "camera size" if config.output_size is None else f"{config.output_width}x{config.output_height}"
        self.get_logger().info(
            f"camera_ingest up: {', '.join(config.cameras)} from {config.source}, {size}, at most {config.rate_hz:g} Hz, "
            f"slop {config.slop_s:g} s, max age {config.max_age_s:g} s")

    # -- inputs ------------------------------------------------------------------------------------
    def _subscribe(self, camera: str) -> None:
        for stream, add in (("rgb", self._sync.add_rgb), ("depth", self._sync.add_depth)):
            topic = camera_topic(camera, stream)
            monitor = self._monitors[camera][stream] = StreamMonitor()
            self.create_subscription(
                Image, topic, lambda msg, c=camera, a=add, m=monitor: self._on_image(c, a, m, msg),
                qos.SENSOR_DATA)
        self.create_subscription(CameraInfo, camera_topic(camera, "rgb_info"),
                                 lambda msg, c=camera: self._infos.__setitem__(c, msg), qos.SENSOR_DATA)

    def _open_devices(self) -> None:
        from ssm_vla_policy.observation.capture import CaptureThread

        for camera, device in zip(self._config.cameras, self._config.opencv_devices, strict=True):
            monitor = self._monitors[camera]["rgb"] = StreamMonitor()
            try:
                capture = CaptureThread(camera, device, self._now,
                                        lambda rgb, t, c=camera, m=monitor: self._on_array(c, m, rgb, t),
                                        lambda why: self.get_logger().error(why))
            except ValueError as exc:
                for started in self._captures:
                    started.stop()
                raise NodeConfigError(str(exc)) from None
            self._captures.append(capture.start())

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_image(self, camera: str, add, monitor: StreamMonitor, msg: Image) -> None:
        monitor.tick(time.monotonic())
        if add == self._sync.add_rgb and self._frozen(camera, msg.data):
            return
        with self._lock:
            add(camera, to_seconds(msg.header.stamp), msg)  # decoded only if used: most frames may be skipped
        self._check()

    def _on_array(self, camera: str, monitor: StreamMonitor, rgb: np.ndarray, stamp: float) -> None:
        monitor.tick(time.monotonic())
        if self._frozen(camera, rgb.tobytes()):
            return
        with self._lock:
            self._sync.add_rgb(camera, stamp, rgb)
        self._check()

    def _frozen(self, camera: str, data) -> bool:
        """Whether this colour frame is one more of a frozen camera's (then it is not to be used; said once in a while)."""
        if not self._repeats.frozen(camera, data):
            return False
        self._note_error(f"{camera}: {self._repeats.repeats[camera]} identical colour frames in a row: the camera is "
                         "frozen; its frames are dropped until one differs")
        return True

    def _on_state(self, msg: JointState) -> None:
        self._state_monitor.tick(time.monotonic())
        try:
            positions = joint_positions(msg)  # joint1..joint6, gripper
        except JointStateError as exc:
            self.get_logger().error(f"{DRIVER.joint_states}: {exc}: ignored", throttle_duration_sec=5.0)
            return
        arm, opening = positions[: len(ARM_JOINT_NAMES)], float(positions[-1])
        with self._lock:
            self._sync.add_state(to_seconds(msg.header.stamp), (msg, arm, opening))
            pending = self._sync.waiting_for_state
        if pending:  # a camera set came before its state (topics are not ordered among each other)
            self._check()

    def _set_instruction(self, text: str) -> str:
        self._instruction = text
        message = f"instruction set: {text!r}" if text else "instruction cleared"
        self.get_logger().info(message)
        return message

    def _on_set_instruction(self, request, response):
        response.success, response.message = True, self._set_instruction(request.instruction)
        return response

    # -- output ------------------------------------------------------------------------------------
    def _check(self) -> None:
        with self._lock:
            before = self._sync.refusals
            matched = self._sync.match(self._now())
            refused = self._sync.refusals != before
            resent = matched is None and self._sync.take_resent()
        if refused:
            self._note_error(self._sync.last_refusal)
        if matched is not None:
            self._publish(matched)
        elif resent and self._last_observation is not None:
            # The driver re-sent the frames of the newest Observation (the lock-step bridge does while
            # it waits for an answer a node may have missed): the same Observation, same stamp, again.
            self._obs_pub.publish(self._last_observation)

    def _note_error(self, message: str) -> None:
        self._error = (time.monotonic(), message)
        self.get_logger().warn(message, throttle_duration_sec=2.0)

    def _publish(self, matched: MatchedSet) -> None:
        state_msg, arm, opening = matched.state
        obs = Observation(instruction=self._instruction, sync_skew_s=float(matched.skew_s), joint_state=state_msg)
        obs.header.stamp, obs.header.frame_id = to_time(matched.reference), "base_link"
        viewers = []
        for camera, match in matched.cameras.items():
            info_in = self._infos.get(camera)
            k, p = (info_in.k, info_in.p) if info_in is not None else (ZERO_K, ZERO_P)
            try:
                out = self._processors[camera].process(match.rgb, match.depth, k, p)
            except ValueError as exc:  # a bad encoding or size: no observation, and say why
                self._note_error(str(exc))
                return
            if isinstance(match.rgb, Image):
                rgb_header = match.rgb.header
                depth_header = Header(stamp=match.depth.header.stamp, frame_id=rgb_header.frame_id)
            else:  # OpenCV: stamped on arrival; the optical frame follows the robot description's naming
                rgb_header = Header(stamp=to_time(match.stamp), frame_id=f"{camera}_camera_optical_frame")
                depth_header = rgb_header
            info = CameraInfo(header=rgb_header, width=out.width, height=out.height, k=out.k, p=out.p)
            if info_in is not None:
                info.distortion_model, info.d, info.r = info_in.distortion_model, info_in.d, info_in.r
            else:
                info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
            # A message that already holds what the Observation carries goes in as it is: no copy.
            rgb = out.rgb_message if out.rgb_message is not None else _image(encode_rgb8(out.rgb), rgb_header)
            if out.depth_message is not None:
                depth = out.depth_message
                depth.header = depth_header  # ours to change (taken for this node): the colour frame's frame_id
            else:
                depth = _image(encode_32fc1(out.depth), depth_header)
            frame = CameraFrame(name=camera, rgb=rgb, depth=depth, info=info)
            obs.cameras.append(frame)
            if camera in self._viewer_pubs:
                viewers.append((self._viewer_pubs[camera], frame))
        position, orientation = pose_of(self._kinematics.forward(arm, opening=opening))
        obs.ee_pose = PoseStamped(header=obs.header)
        obs.ee_pose.pose.position.x, obs.ee_pose.pose.position.y, obs.ee_pose.pose.position.z = position
        o = obs.ee_pose.pose.orientation
        o.x, o.y, o.z, o.w = orientation
        self._obs_pub.publish(obs)
        self._last_observation = obs
        self._published.tick(time.monotonic())
        self._last_skew = matched.skew_s
        for (rgb_pub, depth_pub, info_pub), frame in viewers:  # after the Observation: it is what waits
            for pub, msg in ((rgb_pub, frame.rgb), (depth_pub, frame.depth), (info_pub, frame.info)):
                if pub.get_subscription_count():
                    pub.publish(msg)

    # -- health ------------------------------------------------------------------------------------
    def _collect_diagnostics(self):
        now, wall = self._now(), time.monotonic()
        with self._lock:
            problems = self._sync.problems(now)
            counters = {c: self._sync.counters(c) for c in self._config.cameras}
            newest = {c: self._sync.newest_stamp(c) for c in self._config.cameras}
        if tuple(problems) != self._logged_problems:
            if problems:
                self.get_logger().error("observations stopped: " + "; ".join(problems))
            elif self._logged_problems:
                self.get_logger().info("all streams back: observations resume")
            self._logged_problems = tuple(problems)
        published = self._published.health(wall)
        values = {"published": published.received, "rate_hz": f"{published.rate_hz:.1f}",
                  "last_skew_s": "none" if self._last_skew is None else f"{self._last_skew:.4f}",
                  "slop_s": self._config.slop_s, "instruction": self._instruction}
        recent = self._error if self._error and wall - self._error[0] < REFUSAL_SHOWN_S else None
        if problems:
            status = diagnostic_status(ERROR, "camera_ingest: observations", "stopped: " + "; ".join(problems), values)
        elif recent:
            status = diagnostic_status(WARN, "camera_ingest: observations", recent[1], values)
        else:
            status = diagnostic_status(OK, "camera_ingest: observations", "publishing", values)
        statuses = [status]
        for camera in self._config.cameras:
            c = counters[camera]
            mine = [p for p in problems if p.startswith(f"{camera}:")]
            values = {"rgb_received": c.rgb_received, "depth_received": c.depth_received, "used": c.used,
                      "skipped_for_rate": c.skipped, "dropped": c.dropped,
                      "age_s": "none" if newest[camera] is None else f"{now - newest[camera]:.3f}",
                      "camera_info": "yes" if camera in self._infos else "none (K is zero)"}
            for stream, monitor in self._monitors[camera].items():
                values[f"{stream}_rate_hz"] = f"{monitor.health(wall).rate_hz:.1f}"
            statuses.append(diagnostic_status(ERROR if mine else OK, f"camera_ingest: camera {camera}",
                                              "; ".join(mine) if mine else "receiving", values))
        statuses.append(stream_status(f"camera_ingest: {DRIVER.joint_states}", self._state_monitor.health(wall),
                                      self._config.max_age_s))
        return statuses

    def destroy_node(self) -> None:
        for capture in self._captures:
            capture.stop()
        super().destroy_node()


def main(argv=None) -> int:
    keep_large_buffers_in_heap()  # every message here is large: no page faults per message
    return run_node(CameraIngestNode, DESCRIPTION, argv)
