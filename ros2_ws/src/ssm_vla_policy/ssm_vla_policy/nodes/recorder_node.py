"""recorder: writes one rosbag2 bag (mcap storage, version 9) per episode, started and stopped by service.

All bag logic lives in ssm_vla.data.bags (ROS-free, tested without a graph); this node wires it:
raw subscriptions (rclpy hands over the serialized CDR bytes; nothing is deserialised) to the
stack's recorded topics, the start_recording / stop_recording services, the camera calibration for
the episode metadata, and /diagnostics. SIGINT and SIGTERM close the open bag completely.
"""

from __future__ import annotations

import importlib
import json
import re
import time
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo
from ssm_vla.data.bags import BagError, EpisodeBagWriter, load_typestore, make_qos
from ssm_vla.data.episode_metadata import (
    CameraCalibration,
    EpisodeMetadata,
    MetadataError,
)
from ssm_vla.interface import CAMERA_NAMES, STACK, camera_topic
from ssm_vla_msgs.msg import Observation
from ssm_vla_msgs.srv import StartRecording, StopRecording

from ssm_vla_policy.parameters import RecorderParameters
from ssm_vla_policy.recorded_topics import CAMERA_TOPICS, KNOWN_TYPES
from ssm_vla_ros.node_runtime import (
    ERROR,
    OK,
    DiagnosticsPublisher,
    NodeConfigError,
    declare_parameters,
    diagnostic_status,
    run_node,
)

DESCRIPTION = "Episode recorder: one rosbag2 bag (mcap) per episode, started and stopped by service."

OUTCOMES = {StopRecording.Request.OUTCOME_UNKNOWN: None, StopRecording.Request.OUTCOME_SUCCESS: True,
            StopRecording.Request.OUTCOME_FAILURE: False}


def message_class(msgtype: str):
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def offered_qos(infos) -> list:
    """rosbag2 offered-QoS profiles from rclpy publisher endpoint infos."""
    return [make_qos(reliability=i.qos_profile.reliability.name.lower(),
                     durability=i.qos_profile.durability.name.lower(),
                     history=i.qos_profile.history.name.lower(), depth=i.qos_profile.depth,
                     deadline_ns=i.qos_profile.deadline.nanoseconds, lifespan_ns=i.qos_profile.lifespan.nanoseconds,
                     liveliness=i.qos_profile.liveliness.name.lower(),
                     lease_duration_ns=i.qos_profile.liveliness_lease_duration.nanoseconds) for i in infos]


def calibration(info: CameraInfo) -> CameraCalibration:
    return CameraCalibration(width=info.width, height=info.height, k=[float(v) for v in info.k],
                             d=[float(v) for v in info.d], distortion_model=info.distortion_model,
                             frame_id=info.header.frame_id)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-")[:40] or "episode"


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        p = declare_parameters(self, RecorderParameters)
        self._output_dir, topics, record_cameras = Path(p.output_dir), p.topics, p.record_cameras
        self._compression, self._flush_period_s = p.compression, p.flush_period_s
        depth, camera_depth = p.queue_depth, p.camera_queue_depth
        if self._flush_period_s <= 0:
            raise NodeConfigError(f"flush_period_s must be positive, got {self._flush_period_s}")
        wanted = {}
        for entry in list(topics) + (list(CAMERA_TOPICS) if record_cameras else []):
            name, _, msgtype = entry.partition("=")
            msgtype = msgtype or KNOWN_TYPES.get(name)
            if not msgtype or msgtype.count("/") != 2:
                raise NodeConfigError(f"topics: {entry!r} is not in the stack's set; give its type as "
                                      f"'{name}=package/msg/Type'")
            wanted[name] = msgtype
        try:
            self._typestore = load_typestore([Path(get_package_share_directory("ssm_vla_msgs")) / "msg"])
            self._classes = {name: message_class(t) for name, t in wanted.items()}
        except (BagError, ImportError, AttributeError) as exc:
            raise NodeConfigError(f"cannot load message types: {exc}") from None
        self._types = wanted
        self._camera_topics = {n for n in wanted if n in CAMERA_TOPICS}
        self._depths = {n: camera_depth if n in self._camera_topics else depth for n in wanted}
        self._subscriptions_by_topic: dict[str, tuple] = {}
        for name in wanted:
            self._subscribe(name, self._default_reliability(name))
        self._infos: dict[str, CameraInfo] = {}
        for camera in CAMERA_NAMES:  # calibration for the metadata; tiny messages, always subscribed
            self.create_subscription(CameraInfo, camera_topic(camera, "rgb_info"),
                                     lambda msg, c=camera: self._infos.__setitem__(c, msg), self._qos(
                                         ReliabilityPolicy.BEST_EFFORT, 5))
        self._writer: EpisodeBagWriter | None = None
        self._cameras: dict[str, CameraCalibration] = {}
        self._calibrated_by_observation = False
        self._last_bag = ""
        self._last_error = ""
        self._failed: tuple[str, str] | None = None  # (bag, why) of the last episode if its writes failed
        self._failure_unanswered = False  # stop_recording has not yet answered with that failure
        self._rate = (time.monotonic(), 0, 0)  # (when, messages, bytes) at the last diagnostics
        self.create_service(StartRecording, STACK.start_recording_service, self._on_start)
        self.create_service(StopRecording, STACK.stop_recording_service, self._on_stop)
        self.create_timer(min(0.25, self._flush_period_s / 2), self._on_timer)
        self.create_timer(0.5, self._adapt_qos)
        self._diagnostics = DiagnosticsPublisher(self, self._collect_diagnostics)
        self.get_logger().info(f"recorder up: {len(wanted)} topics, bags in {self._output_dir}, idle until "
                               f"{STACK.start_recording_service} is called")

    # Subscriptions. Camera publishers use sensor-data (best-effort) QoS, which a reliable subscription
    # would not match; everything else is reliable. While idle, a topic whose publishers all offer
    # reliable delivery is re-subscribed reliably (no drops), and one with a best-effort publisher
    # best-effort (else it would not match at all) -- what rosbag2 does by adapting to the publishers.
    @staticmethod
    def _qos(reliability: ReliabilityPolicy, depth: int) -> QoSProfile:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                          durability=DurabilityPolicy.VOLATILE)

    def _default_reliability(self, name: str) -> ReliabilityPolicy:
        return ReliabilityPolicy.BEST_EFFORT if name in self._camera_topics else ReliabilityPolicy.RELIABLE

    def _subscribe(self, name: str, reliability: ReliabilityPolicy) -> None:
        old = self._subscriptions_by_topic.pop(name, None)
        if old is not None:
            self.destroy_subscription(old[0])
        qos = self._qos(reliability, self._depths[name])
        sub = self.create_subscription(self._classes[name], name, lambda data, n=name: self._on_message(n, data),
                                       qos, raw=True)
        self._subscriptions_by_topic[name] = (sub, reliability)

    def _adapt_qos(self) -> None:
        if self._writer is not None:
            return  # never during an episode: a new subscription would miss messages while it matches
        for name, (_, current) in list(self._subscriptions_by_topic.items()):
            publishers = self.get_publishers_info_by_topic(self.resolve_topic_name(name))
            if not publishers:
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
            wanted = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
            if wanted != current:
                self.get_logger().info(f"{name}: publishers offer {wanted.name.lower()}; subscribing so")
                self._subscribe(name, wanted)

    def _on_message(self, name: str, data: bytes) -> None:
        writer = self._writer
        if writer is None:
            return
        try:
            writer.write(self._resolved[name], self.get_clock().now().nanoseconds, data)
        except BagError as exc:
            self._write_failed(exc)
            return
        if name == STACK.observation and not self._calibrated_by_observation:
            # The observation's images are what the bag holds (resized or cropped by camera ingest), so
            # its calibration wins over the raw camera_info: one decode per episode.
            self._cameras = {frame.name: calibration(frame.info)
                             for frame in deserialize_message(data, Observation).cameras}
            writer.metadata.cameras = dict(self._cameras)
            self._calibrated_by_observation = True

    def _on_timer(self) -> None:
        if self._writer is not None:
            if not self._cameras and self._infos:
                self._cameras = {c: calibration(info) for c, info in self._infos.items()}
                self._writer.metadata.cameras = dict(self._cameras)
            try:
                self._writer.flush_if_due()
            except BagError as exc:
                self._write_failed(exc)

    def _write_failed(self, exc: BagError) -> None:
        """Disk full or an I/O error: the episode's bag ends here (readable up to its last flush). The node stays
        up, says so in its diagnostics until the next start, and stop_recording answers with the failure."""
        writer, self._writer = self._writer, None
        self._failed = (str(writer.path), str(exc))
        self._failure_unanswered = True
        self.get_logger().error(f"{exc}; no more messages are recorded until the next start_recording")

    # Services.
    def _bag_path(self, metadata: EpisodeMetadata) -> Path:
        self._output_dir.mkdir(parents=True, exist_ok=True)
        numbers = [int(m.group(1)) for p in self._output_dir.iterdir() if (m := re.match(r"episode_(\d+)_", p.name))]
        task = slug(metadata.tasks[0]) + (f"+{len(metadata.tasks) - 1}" if len(metadata.tasks) > 1 else "")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        return self._output_dir / f"episode_{max(numbers, default=-1) + 1:05d}_{stamp}_{task}_s{metadata.seed}"

    def _on_start(self, request, response):
        if self._writer is not None:
            response.success, response.message = False, f"already recording {self._writer.path}; stop it first"
            return response
        try:
            extra = json.loads(request.extra_json) if request.extra_json.strip() else {}
            if not isinstance(extra, dict):
                raise ValueError("extra_json must be a JSON object")  # noqa: TRY004 -- reported like the others
            metadata = EpisodeMetadata(
                tasks=list(request.tasks), instructions=list(request.instructions), source=request.source,
                seed=request.seed, variant=request.variant, action_space=request.action_space,
                control_period_s=request.control_period_s or None, started_ns=self.get_clock().now().nanoseconds,
                extra=extra)
            path = self._bag_path(metadata)
            writer = EpisodeBagWriter(path, metadata, self._typestore, compression=self._compression,
                                      flush_period_s=self._flush_period_s)
            self._resolved = {name: self.resolve_topic_name(name) for name in self._types}
            for name, msgtype in self._types.items():
                publishers = self.get_publishers_info_by_topic(self._resolved[name])
                # No publisher yet: record the profile we subscribe with, so `ros2 bag play` offers the same.
                qos = offered_qos(publishers) if publishers else [make_qos(
                    reliability=self._subscriptions_by_topic[name][1].name.lower(), depth=self._depths[name])]
                writer.add_topic(self._resolved[name], msgtype, qos)
        except (BagError, MetadataError, ValueError) as exc:
            self._last_error = str(exc)
            response.success, response.message = False, f"not recording: {exc}"
            return response
        self._cameras = {c: calibration(info) for c, info in self._infos.items()}
        writer.metadata.cameras = dict(self._cameras)
        self._calibrated_by_observation = False
        self._writer = writer
        self._last_error = ""
        self._failed = None
        self._failure_unanswered = False
        self.get_logger().info(f"recording {path}")
        response.success, response.message, response.bag_path = True, f"recording {path}", str(path)
        return response

    def _on_stop(self, request, response):
        if self._writer is None and self._failure_unanswered:
            response.success, response.bag_path = False, self._failed[0]
            response.message = f"the recording had failed: {self._failed[1]}"
            self._failure_unanswered = False
            return response
        if self._writer is None:
            response.success, response.message = False, "not recording"
            return response
        if request.outcome not in OUTCOMES:
            response.success, response.message = False, f"unknown outcome {request.outcome}; expected 0, 1 or 2"
            return response
        path = self._writer.path
        try:
            writer = self._finish(success=OUTCOMES[request.outcome], failure_reason=request.failure_reason)
        except BagError as exc:  # the summary did not fit on the disk: the bag reads as interrupted
            self._failed = (str(path), str(exc))
            self.get_logger().error(str(exc))
            response.success, response.bag_path, response.message = False, str(path), f"could not close the bag: {exc}"
            return response
        response.success, response.bag_path = True, str(writer.path)
        response.messages_written = sum(writer.counts.values())
        response.message = f"closed {writer.path}: {response.messages_written} messages"
        return response

    def _finish(self, **outcome) -> EpisodeBagWriter:
        writer, self._writer = self._writer, None
        writer.close(ended_ns=self.get_clock().now().nanoseconds, cameras=dict(self._cameras), **outcome)
        self._last_bag = str(writer.path)
        self.get_logger().info(f"closed {writer.path}: {dict(writer.counts)}")
        return writer

    def destroy_node(self) -> None:
        # The shutdown path of SIGINT and SIGTERM (run_node calls this): the bag must end complete.
        if self._writer is not None:
            extra = {**self._writer.metadata.extra, "ended_by": "recorder shutdown during the episode"}
            try:
                self._finish(extra=extra)
            except BagError as exc:
                self.get_logger().error(f"could not close the bag at shutdown: {exc}")
        super().destroy_node()

    def _collect_diagnostics(self):
        writer = self._writer
        if writer is None:
            message = f"idle: not recording (last bag: {self._last_bag or 'none'})"
            if self._failed is not None:  # until the next start: an unattended robot's owner must see it
                message, level = self._failed[1], ERROR  # names the bag and the cause
            elif self._last_error:
                message, level = f"start refused: {self._last_error}", ERROR
            else:
                level = OK
            return [diagnostic_status(level, "recorder: bag", message,
                                      {"output_dir": self._output_dir, "topics": len(self._types)})]
        now, messages, size = time.monotonic(), sum(writer.counts.values()), sum(writer.bytes.values())
        then, old_messages, old_size = self._rate
        self._rate = (now, messages, size)
        elapsed = max(now - then, 1e-6)
        values = {"bag": writer.path, "messages": messages, "bytes": size,
                  "write_rate_msgs_per_s": f"{(messages - old_messages) / elapsed:.1f}",
                  "write_rate_bytes_per_s": f"{(size - old_size) / elapsed:.0f}"}
        values.update({f"messages {t}": n for t, n in writer.counts.items()})
        values.update({f"bytes {t}": n for t, n in writer.bytes.items()})
        return [diagnostic_status(OK, "recorder: bag", f"recording {writer.path.name}", values)]


def main(argv=None) -> int:
    return run_node(RecorderNode, DESCRIPTION, argv)
