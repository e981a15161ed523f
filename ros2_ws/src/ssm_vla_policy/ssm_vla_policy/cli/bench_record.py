"""`ssm-vla bench record`: frames published vs recorded at 2 cameras x RGB-D x 30 Hz.

A synthetic camera publisher (a process of its own, as a camera driver is) sends rgb8 + 32FC1 images
for both cameras; the real recorder executable records them between start_recording and
stop_recording; the bag is then read back and counted per topic. Figures per image size: drops
(published minus recorded, all topics), the recorder's CPU share (from /proc), bytes written per
second.

The publisher uses reliable QoS, not the cameras' sensor-data (best-effort) QoS: with best effort a
lost UDP fragment or an overwritten queue slot drops a frame silently on the wire, and the count
would measure the transport rather than the recorder. The recorder adapts its subscription to
reliable publishers (see nodes/recorder_node.py). All processes load the Fast DDS large-message
profile, so 480x640 frames go through shared memory instead of fragmented UDP.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ssm_vla.interface import CAMERA_NAMES, camera_topic

from ssm_vla_policy.process_stats import process_sample

RATE_HZ = 30.0
SIZES = {"224": (224, 224), "480": (640, 480)}  # key: (width, height)
IMAGE_TOPICS = [camera_topic(c, s) for c in CAMERA_NAMES for s in ("rgb", "depth")]


# ------------------------------------------------------------------------------ the publisher process

def _publish(width: int, height: int, rate_hz: float, duration_s: float) -> int:
    """Publisher process: READY once the recorder subscribes reliably, publishes after GO, prints counts."""
    import numpy as np
    import rclpy
    from ssm_vla_ros.node_runtime import shut_down
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node("bench_record_cameras")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    messages = {}
    for topic in IMAGE_TOPICS:
        depth = "depth" in topic
        bpp = 4 if depth else 3
        # Not constant bytes: compression (zstd) would make a constant frame look free.
        data = np.random.default_rng(len(messages)).integers(0, 256, width * height * bpp, dtype=np.uint8).tobytes()
        msg = Image(width=width, height=height, encoding="32FC1" if depth else "rgb8", step=width * bpp, data=data)
        msg.header.frame_id = topic.split("/")[1] + "_camera_optical_frame"
        messages[topic] = (node.create_publisher(Image, topic, qos), msg)

    def reliable_subscriber(topic: str) -> bool:
        infos = node.get_subscriptions_info_by_topic("/" + topic)
        return any(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)

    deadline = time.monotonic() + 30
    while not all(reliable_subscriber(t) for t in IMAGE_TOPICS):
        if time.monotonic() > deadline:
            print(json.dumps({"error": "the recorder never subscribed reliably to every image topic"}), flush=True)
            return 1
        rclpy.spin_once(node, timeout_sec=0.1)
    print("READY", flush=True)
    sys.stdin.readline()  # GO
    counts = dict.fromkeys(IMAGE_TOPICS, 0)
    period, start = 1.0 / rate_hz, time.monotonic()
    frame = 0
    while (now := time.monotonic()) - start < duration_s:
        stamp = node.get_clock().now().to_msg()
        for topic, (publisher, msg) in messages.items():
            msg.header.stamp = stamp
            publisher.publish(msg)
            counts[topic] += 1
        frame += 1
        time.sleep(max(0.0, start + frame * period - time.monotonic()))
    elapsed = now - start
    end = time.monotonic() + 1.0  # stay up for reliable retransmissions
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"published": counts, "elapsed_s": elapsed}), flush=True)
    node.destroy_node()
    shut_down()
    return 0


# ----------------------------------------------------------------------------------------- the bench

def _cpu_seconds_of(pid: int) -> float:
    sample = process_sample(pid)
    if sample is None:
        from ssm_vla.cli.output import CliError

        raise CliError(f"bench record: the recorder (pid {pid}) is gone; see its log")
    return sample[1]


class _Services:
    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from ssm_vla_msgs.srv import StartRecording, StopRecording

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("ssm_vla_bench_record", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.start = self.node.create_client(StartRecording, "start_recording")
        self.stop = self.node.create_client(StopRecording, "stop_recording")
        self.types = (StartRecording, StopRecording)

    def call(self, client, request, timeout_s: float = 30.0):
        from ssm_vla.cli.output import CliError

        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise CliError("the recorder's services never appeared")
            self.executor.spin_once(timeout_sec=0.1)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                raise CliError(f"the recorder did not answer {client.srv_name} within {timeout_s:.0f} s")
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def close(self) -> None:
        from ssm_vla_ros.node_runtime import shut_down

        self.executor.shutdown()
        self.node.destroy_node()
        shut_down(context=self.context)


def _episode(services: _Services, recorder: subprocess.Popen, size: tuple[int, int], duration_s: float,
             log_dir: str, label: str) -> dict:
    from ssm_vla.data import open_episode
    from ssm_vla.cli.output import CliError

    start_type, stop_type = services.types
    log = open(Path(log_dir) / f"publisher_{label}.log", "w")  # noqa: SIM115 (the child writes it)
    publisher = subprocess.Popen([sys.executable, "-m", "ssm_vla_policy.cli.bench_record", "publish",
                                  str(size[0]), str(size[1]), str(RATE_HZ), str(duration_s)],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        ready = publisher.stdout.readline().strip()
        if ready != "READY":
            raise CliError(f"bench record: the camera publisher did not start ({ready or publisher.wait(10)}); "
                           f"see {log.name}")
        started = services.call(services.start, start_type.Request(
            tasks=["bench_record"], instructions=[], source="ssm-vla bench record", variant=label))
        if not started.success:
            raise CliError(f"bench record: start_recording refused: {started.message}")
        cpu0, wall0 = _cpu_seconds_of(recorder.pid), time.monotonic()
        publisher.stdin.write("GO\n")
        publisher.stdin.flush()
        result = json.loads(publisher.stdout.readline())
        if "error" in result:
            raise CliError(f"bench record: {result['error']}")
        publisher.wait(10)
        services.executor.spin_once(timeout_sec=0.5)
        # The stop waits behind the images queued before it and then closes the bag: on a loaded machine, a while.
        stopped = services.call(services.stop, stop_type.Request(), timeout_s=120.0)
        cpu1, wall1 = _cpu_seconds_of(recorder.pid), time.monotonic()
    finally:
        if publisher.poll() is None:
            publisher.kill()
            publisher.wait(5)
        log.close()
    episode = open_episode(stopped.bag_path)
    recorded = {topic.lstrip("/"): info.count for topic, info in episode.topics.items()}
    per_topic = {t: {"published": n, "recorded": recorded.get(t, 0)} for t, n in result["published"].items()}
    bag_bytes = sum(f.stat().st_size for f in Path(stopped.bag_path).iterdir())
    return {
        "drops": sum(v["published"] - v["recorded"] for v in per_topic.values()),
        "per_topic": per_topic,
        "recorder_cpu_percent": round(100.0 * (cpu1 - cpu0) / (wall1 - wall0), 1),
        "bytes_per_s": round(bag_bytes / result["elapsed_s"]),
        "bag_bytes": bag_bytes,
        "bag": stopped.bag_path,
    }


def run(args: argparse.Namespace) -> dict:
    from ssm_vla_policy.ament import find_executable
    from ssm_vla.cli.output import CliError
    from ssm_vla_policy.transport import use_large_message_profile

    profile = use_large_message_profile()  # before any participant exists, here or in the children
    log_dir = tempfile.mkdtemp(prefix="ssm-vla-bench-record-")
    out: dict = {"rate_hz": RATE_HZ, "cameras": list(CAMERA_NAMES), "duration_s": args.duration,
                 "fastdds_profile": profile, "logs": log_dir}
    runs = [("224", "none"), ("480", "none"), ("480", "zstd")]
    recorder, services = None, None
    try:
        for compression in dict.fromkeys(c for _, c in runs):
            recorder_log = open(Path(log_dir) / f"recorder_{compression}.log", "w")  # noqa: SIM115 (the child's)
            recorder = subprocess.Popen(
                [str(find_executable("ssm_vla_policy", "recorder")), "--ros-args",
                 "-p", f"output_dir:={log_dir}/bags_{compression}", "-p", f"compression:={compression}",
                 "-p", f"topics:={json.dumps(IMAGE_TOPICS)}"],
                stdout=recorder_log, stderr=subprocess.STDOUT)
            services = services or _Services()
            for key, run_compression in runs:
                if run_compression != compression:
                    continue
                width, height = SIZES[key]
                print(f"bench record: 2 x RGB-D {width}x{height} at {RATE_HZ:g} Hz, compression {compression}, "
                      f"{args.duration:g} s ...", file=sys.stderr)
                figures = _episode(services, recorder, (width, height), args.duration, log_dir, f"{key}_{compression}")
                suffix = key if compression == "none" else f"{key}_{compression}"
                out[f"drops_{suffix}"] = figures["drops"]
                out[f"per_topic_{suffix}"] = figures["per_topic"]
                out[f"recorder_cpu_percent_{suffix}"] = figures["recorder_cpu_percent"]
                out[f"bytes_per_s_{suffix}"] = figures["bytes_per_s"]
            recorder.terminate()
            if recorder.wait(15) != 0:
                raise CliError(f"bench record: the recorder exited with {recorder.returncode}; see {recorder_log.name}")
            recorder_log.close()
            recorder = None
    finally:
        if recorder is not None and recorder.poll() is None:
            recorder.kill()
            recorder.wait(5)
        if services is not None:
            services.close()
    # The headline figures are the hardest case: 480x640, uncompressed (the recorder's default).
    out["recorder_cpu_percent"] = out["recorder_cpu_percent_480"]
    out["bytes_per_s"] = out["bytes_per_s_480"]
    return out


if __name__ == "__main__" and len(sys.argv) == 6 and sys.argv[1] == "publish":
    sys.exit(_publish(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])))
