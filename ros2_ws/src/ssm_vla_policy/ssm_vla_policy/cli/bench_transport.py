"""`ssm-vla bench transport`: latency from a camera's stamp to a subscriber holding the Observation.

Three processes per run, as on a robot: a synthetic camera driver (2 cameras x rgb8 + 32FC1 at
480x640, 30 Hz, and 200 Hz joint states, all stamped with the wall clock when published), the real
camera_ingest executable (output 480x640: no resize; rate cap above the camera rate), and a
subscriber of the Observation that records its arrival time. The publisher starts its frame clock
once camera_ingest subscribes to every image topic (discovery is not part of the figures).
latency = arrival (wall clock) - the oldest camera stamp in the Observation. The run is done with the Fast DDS shared-memory profile
(config/fastdds_large_messages.xml) and again with Fast DDS's default transports. Each process is a
fresh one, because Fast DDS reads its profile file once per process.

Unless ROS_DOMAIN_ID is set, the runs claim a domain id of their own (ssm_vla_policy.domains, as the
tests and evaluations do) and keep discovery on this machine, so that another graph on the default
domain neither disturbs the figures nor receives the frames.

The two helper roles run as `python -m ssm_vla_policy.cli.bench_transport publisher|subscriber`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ssm_vla_policy.domains import claim_domain_id

CAMERA_HZ = 30.0
STATE_HZ = 200.0
HEIGHT, WIDTH = 480, 640
WARMUP_S = 2.0  # first allocations: not part of the figures
MATCH_TIMEOUT_S = 30.0  # the publisher's wait for camera_ingest's subscriptions before its first frame


# -- the helper roles (separate processes) ---------------------------------------------------------
def _publisher(duration_s: float, out: str) -> None:
    import numpy as np
    import rclpy
    from ssm_vla_ros.node_runtime import shut_down
    from ssm_vla_ros import qos
    from sensor_msgs.msg import CameraInfo, Image, JointState

    from ssm_vla.interface import CAMERA_NAMES, DRIVER, DRIVER_JOINT_NAMES, camera_topic
    from ssm_vla_ros.node_runtime import to_time, until_shutdown
    from ssm_vla_policy.transport import keep_large_buffers_in_heap

    keep_large_buffers_in_heap()
    rclpy.init()
    node = rclpy.create_node("bench_transport_cameras")
    rng = np.random.default_rng(0)
    state_pub = node.create_publisher(JointState, DRIVER.joint_states, qos.DRIVER_FEEDBACK)
    state = JointState(name=list(DRIVER_JOINT_NAMES), position=[0.0] * 6 + [0.02])
    cameras = []
    for name in CAMERA_NAMES:  # the message bodies are built once; only the stamps change
        rgb = Image(height=HEIGHT, width=WIDTH, encoding="rgb8", step=3 * WIDTH,
                    data=rng.integers(0, 255, (HEIGHT, WIDTH, 3), dtype=np.uint8).tobytes())
        depth = Image(height=HEIGHT, width=WIDTH, encoding="32FC1", step=4 * WIDTH,
                      data=rng.uniform(0.3, 2.0, (HEIGHT, WIDTH)).astype("<f4").tobytes())
        info = CameraInfo(height=HEIGHT, width=WIDTH, k=[600.0, 0, 319.5, 0, 600.0, 239.5, 0, 0, 1],
                          p=[600.0, 0, 319.5, 0, 0, 600.0, 239.5, 0, 0, 0, 1, 0])
        for msg in (rgb, depth, info):
            msg.header.frame_id = f"{name}_camera_optical_frame"
        pubs = [node.create_publisher(type(m), camera_topic(name, s), qos.SENSOR_DATA)
                for m, s in ((info, "rgb_info"), (rgb, "rgb"), (depth, "depth"))]
        cameras.append(list(zip(pubs, (info, rgb, depth), strict=True)))

    def publish_state() -> None:
        state.header.stamp = to_time(time.time())
        state_pub.publish(state)

    sent: list[float] = []  # the first camera's stamp of every frame set

    def publish_frames() -> None:
        # rclpy fires a late timer again at once to catch up; a camera never sends two frames a few
        # ms apart (camera_ingest's rate cap would skip the second and it would count as lost).
        if sent and time.time() - sent[-1] < 0.5 / CAMERA_HZ:
            return
        sent.append(time.time())
        for camera in cameras:  # each camera stamps its own capture, just before sending it
            stamp = to_time(time.time())
            for pub, msg in camera:
                msg.header.stamp = stamp
                pub.publish(msg)

    # Frames sent before discovery has matched camera_ingest are lost by definition (best effort):
    # on a loaded machine discovery took 2.5-2.9 s, longer than the warm-up, and such frames were
    # counted as lost Observations. So the clock starts once every image topic has its subscriber.
    images = [pub for camera in cameras for pub, msg in camera if isinstance(msg, Image)]
    give_up = time.monotonic() + MATCH_TIMEOUT_S
    with until_shutdown():
        while any(pub.get_subscription_count() == 0 for pub in images) and time.monotonic() < give_up:
            rclpy.spin_once(node, timeout_sec=0.05)
    node.create_timer(1.0 / STATE_HZ, publish_state)
    node.create_timer(1.0 / CAMERA_HZ, publish_frames)
    deadline = time.monotonic() + duration_s
    with until_shutdown():
        while time.monotonic() < deadline and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
    Path(out).write_text(json.dumps(sent), encoding="utf-8")
    node.destroy_node()
    shut_down()


def _subscriber(duration_s: float, out: str) -> None:
    import rclpy
    from ssm_vla_ros.node_runtime import shut_down

    from ssm_vla_msgs.msg import Observation
    from ssm_vla_ros import qos
    from ssm_vla_ros.node_runtime import to_seconds, until_shutdown
    from ssm_vla_policy.transport import keep_large_buffers_in_heap

    keep_large_buffers_in_heap()  # as a consumer of 4 MB Observations should (the policy node)
    rclpy.init()
    node = rclpy.create_node("bench_transport_subscriber")
    records = []

    def on_observation(msg: Observation) -> None:
        arrived = time.time()
        camera = min(to_seconds(c.rgb.header.stamp) for c in msg.cameras)
        sizes = [(c.rgb.height, c.rgb.width, c.depth.height, c.depth.width) for c in msg.cameras]
        records.append({"arrived": arrived, "camera_stamp": camera, "skew_s": msg.sync_skew_s, "sizes": sizes})

    node.create_subscription(Observation, "observation", on_observation, qos.OBSERVATIONS)
    deadline = time.monotonic() + duration_s
    with until_shutdown():  # SIGINT: the run is over
        while time.monotonic() < deadline and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
    Path(out).write_text(json.dumps(records), encoding="utf-8")
    node.destroy_node()
    shut_down()


# -- the benchmark -----------------------------------------------------------------------------
class _Processes:
    """Starts processes and ends every one of them, whatever happens."""

    def __init__(self, log_dir: str, env: dict[str, str]):
        self._log_dir, self._env = log_dir, env
        self._procs: list[tuple[subprocess.Popen, object]] = []

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(os.path.join(self._log_dir, f"{name}.log"), "w")  # noqa: SIM115 (closed in end_all)
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=self._env)
        self._procs.append((proc, log))
        return proc

    def end_all(self) -> None:
        for sig, wait_s in ((signal.SIGINT, 10.0), (signal.SIGKILL, 5.0)):
            for proc, _ in self._procs:
                if proc.poll() is None:
                    proc.send_signal(sig)
            for proc, _ in self._procs:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(wait_s)
        for _, log in self._procs:
            log.close()


def _run(shm: bool, duration_s: float, log_dir: str) -> dict:
    from ssm_vla_policy.ament import ensure_ament_prefix_path

    env = dict(os.environ)
    ensure_ament_prefix_path(env)
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(claim_domain_id())  # held until this process ends
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return _run_in(env, shm, duration_s, log_dir)


def _run_in(env: dict[str, str], shm: bool, duration_s: float, log_dir: str) -> dict:
    from ssm_vla_policy.ament import find_executable
    from ssm_vla.cli.output import CliError
    from ssm_vla_policy.transport import PROFILE_VARIABLES, large_message_profile

    for name in PROFILE_VARIABLES:
        env.pop(name, None)
    if shm:
        env[PROFILE_VARIABLES[0]] = str(large_message_profile())
    tag = "shm" if shm else "default"
    total_s = WARMUP_S + duration_s
    result_file = os.path.join(log_dir, f"observations_{tag}.json")
    sent_file = os.path.join(log_dir, f"frames_sent_{tag}.json")
    me = [sys.executable, "-m", "ssm_vla_policy.cli.bench_transport"]
    procs = _Processes(log_dir, env)
    try:
        ingest = procs.start(f"camera_ingest_{tag}", [
            str(find_executable("ssm_vla_policy", "camera_ingest")), "--ros-args",
            "-p", f"output_width:={WIDTH}", "-p", f"output_height:={HEIGHT}", "-p", "rate_hz:=60.0",
            "-p", "slop_s:=0.02"])
        # The subscriber runs until it is told to stop (SIGINT) after the last frame; --duration bounds it.
        subscriber = procs.start(f"subscriber_{tag}", [*me, "subscriber", "--duration",
                                                       str(total_s + MATCH_TIMEOUT_S + 30.0), "--out", result_file])
        time.sleep(1.5)  # ingest and subscriber up (and discovered) before the first frame
        publisher = procs.start(f"publisher_{tag}", [*me, "publisher", "--duration", str(total_s),
                                                     "--out", sent_file])
        if publisher.wait(total_s + MATCH_TIMEOUT_S + 30.0) != 0:
            raise CliError(f"the synthetic camera publisher failed; see {log_dir}/publisher_{tag}.log")
        time.sleep(1.0)  # the last Observations on their way
        subscriber.send_signal(signal.SIGINT)
        if subscriber.wait(30.0) != 0 or not os.path.exists(result_file):
            raise CliError(f"the Observation subscriber failed; see {log_dir}/subscriber_{tag}.log")
        if ingest.poll() is not None:
            raise CliError(f"camera_ingest exited early ({ingest.returncode}); see {log_dir}/camera_ingest_{tag}.log")
    finally:
        procs.end_all()
    records = json.loads(Path(result_file).read_text(encoding="utf-8"))
    sent_all = json.loads(Path(sent_file).read_text(encoding="utf-8"))
    if not sent_all:
        raise CliError(f"the synthetic camera publisher sent no frames; see {log_dir}/publisher_{tag}.log")
    # The window: camera stamps from the end of the warm-up (after the first frame) to the end of publishing.
    t0, t1 = sent_all[0] + WARMUP_S, sent_all[0] + total_s
    window = [r for r in records if t0 <= r["camera_stamp"] < t1]
    # Expected: the frame sets the publisher managed to send in the window (a loaded machine sends
    # fewer than 30 Hz); both figures are reported.
    sent = [t for t in sent_all if t0 <= t < t1]
    out = {"observations_received": len(window), "observations_expected": len(sent),
           "frame_sets_nominal": int((t1 - t0) * CAMERA_HZ)}
    if window:
        import numpy as np

        latency = np.array([r["arrived"] - r["camera_stamp"] for r in window]) * 1000.0
        out.update(latency_p50_ms=round(float(np.percentile(latency, 50)), 2),
                   latency_p99_ms=round(float(np.percentile(latency, 99)), 2),
                   latency_max_ms=round(float(latency.max()), 2),
                   sync_skew_p50_ms=round(float(np.median([r["skew_s"] for r in window])) * 1000.0, 3),
                   observation_size=f"{window[0]['sizes'][0][0]}x{window[0]['sizes'][0][1]}")
    else:
        out.update(latency_p50_ms=None, latency_p99_ms=None, latency_max_ms=None)  # nothing arrived
    return out


def bench_transport(duration_s: float, with_default_transports: bool = True) -> dict:
    """The figures: keys for the shared-memory run, `..._no_shm` for Fast DDS's default transports."""
    log_dir = tempfile.mkdtemp(prefix="ssm-vla-bench-transport-")
    data: dict = {"logs": log_dir,
                  "setup": f"2 cameras x rgb8 + 32FC1 {HEIGHT}x{WIDTH} at {CAMERA_HZ:g} Hz, joint states "
                           f"{STATE_HZ:g} Hz; camera_ingest without resize; {duration_s:g} s after "
                           f"{WARMUP_S:g} s warm-up"}
    print(f"bench transport: {HEIGHT}x{WIDTH} RGB-D x 2 at 30 Hz, Fast DDS shared-memory profile ...", file=sys.stderr)
    data.update(_run(True, duration_s, log_dir))
    if with_default_transports:
        print("bench transport: the same with Fast DDS's default transports ...", file=sys.stderr)
        data.update({f"{k}_no_shm": v for k, v in _run(False, duration_s, log_dir).items()
                     if k != "observation_size"})
    return data


def run(args: argparse.Namespace) -> dict:
    """`ssm-vla bench transport`."""
    return bench_transport(args.duration, with_default_transports=not args.shm_only)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ssm_vla_policy.cli.bench_transport")
    parser.add_argument("role", choices=("publisher", "subscriber"))
    parser.add_argument("--duration", type=float, required=True)
    parser.add_argument("--out", default="")
    args = parser.parse_args(argv)
    if args.role == "publisher":
        _publisher(args.duration, args.out)
    else:
        _subscriber(args.duration, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
