"""`ssm-vla bench sim`: the PyBullet bridge's lock-step real-time factor, camera and joint-state rates and
command latency; `bridge()` also starts the bridge for `bench executor`."""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import time

from ssm_vla.interface import STACK
from ssm_vla.cli.output import CliError, require_simulator

class _BridgeProbe:
    """Runs a sim_bridge process and watches it from a node of our own."""

    def __init__(self, parameters: dict, log_dir: str, consume: bool):
        import rclpy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image, JointState

        from ssm_vla_msgs.msg import SimStatus
        from ssm_vla_ros import qos
        from ssm_vla_policy.ament import find_executable

        args = [str(find_executable("piper_sim_bridge", "sim_bridge")), "--ros-args"]
        for key, value in parameters.items():
            args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
        self.log = open(os.path.join(log_dir, "sim_bridge.log"), "w")  # noqa: SIM115 (the child writes it)
        self.proc = subprocess.Popen(args, stdout=self.log, stderr=subprocess.STDOUT)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("ssm_vla_bench_sim", context=self.context)
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock = None  # (wall, sim) of the newest /clock
        self.reported_rtf: list[float] = []  # the bridge's own real-time factor, from its SimStatus
        self.states: list[tuple[float, JointState]] = []
        self.frames: list[float] = []
        self.on_state = lambda m: self.states.append((time.monotonic(), m))
        self.node.create_subscription(SimStatus, STACK.sim_status, self._on_sim_status, qos.STATUS)
        if consume:  # a consumer of the 200 Hz streams, as camera ingest and the executor will be
            self.node.create_subscription(Clock, "/clock", self._on_clock, qos.STATUS_BUFFERED)
            self.node.create_subscription(JointState, "joint_states_single", lambda m: self.on_state(m), qos.DRIVER_FEEDBACK_BUFFERED)
            self.node.create_subscription(Image, "cameras/scene/color/image_raw",
                                          lambda m: self.frames.append(time.monotonic()), qos.SENSOR_DATA)

    def _on_sim_status(self, msg) -> None:
        self.reported_rtf.append(msg.real_time_factor)
        self.clock = self.clock or (time.monotonic(), msg.sim_time_s)

    def _on_clock(self, msg) -> None:
        self.clock = (time.monotonic(), msg.clock.sec + msg.clock.nanosec * 1e-9)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_started(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.clock is None:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise CliError(f"sim_bridge did not start (exit code {self.proc.poll()}); see {self.log.name}")
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self.log.close()
        self.executor.shutdown()
        self.node.destroy_node()
        from ssm_vla_ros.node_runtime import shut_down

        shut_down(context=self.context)


@contextlib.contextmanager
def bridge(parameters: dict, log_dir: str, consume: bool = True):
    probe = _BridgeProbe(parameters, log_dir, consume)
    try:
        probe.wait_started()
        yield probe
    finally:
        probe.close()


def _real_time_factor(probe: _BridgeProbe, warmup_s: float, window_s: float) -> float:
    """Mean of the once-a-second real-time factor the bridge itself reports over the window."""
    probe.spin_for(warmup_s)
    seen = len(probe.reported_rtf)
    probe.spin_for(window_s)
    deadline = time.monotonic() + 5.0  # reports come once a second: a short window may hold none yet
    while len(probe.reported_rtf) == seen and time.monotonic() < deadline:
        probe.spin_for(0.1)
    window = probe.reported_rtf[seen:]
    if not window:
        raise CliError(f"sim_bridge reported no real-time factor on {STACK.sim_status}")
    return statistics.fmean(window)


def _answer_every_tick(probe: _BridgeProbe):
    """Be the executor lock-step waits for: answer each joint state with a hold command of its stamp."""
    from sensor_msgs.msg import JointState

    from ssm_vla_ros import qos

    publisher = probe.node.create_publisher(JointState, "joint_ctrl_single", qos.COMMANDS)

    def answer(state: JointState) -> None:
        probe.states.append((time.monotonic(), state))
        command = JointState(name=list(state.name), position=list(state.position))
        command.header.stamp = state.header.stamp
        publisher.publish(command)

    probe.on_state = answer


def _command_latency_ms(probe: _BridgeProbe, trials: int) -> list[float]:
    """Wall time from publishing a joint1 step to the step showing in joint_states_single."""
    from sensor_msgs.msg import JointState

    from ssm_vla_ros import qos

    publisher = probe.node.create_publisher(JointState, "joint_ctrl_single", qos.COMMANDS)
    probe.spin_for(1.0)
    latencies = []
    for trial in range(trials):
        before = list(probe.states[-1][1].position)
        target = list(before)
        target[0] = 0.1 if trial % 2 == 0 else -0.1
        seen = len(probe.states)
        command = JointState(name=list(probe.states[-1][1].name), position=target)
        sent = time.monotonic()
        publisher.publish(command)
        deadline = sent + 2.0
        while time.monotonic() < deadline:
            probe.executor.spin_once(timeout_sec=0.001)
            moved = [t for t, m in probe.states[seen:] if abs(m.position[0] - before[0]) > 1e-3]
            if moved:
                latencies.append((moved[0] - sent) * 1000.0)
                break
        probe.spin_for(1.0)  # let it settle at the target
    return latencies


def bench_sim(args: argparse.Namespace) -> dict:
    import tempfile

    require_simulator("bench sim")

    log_dir = tempfile.mkdtemp(prefix="ssm-vla-bench-sim-")
    out: dict = {"logs": log_dir}
    common = {"camera_rate_hz": 10.0, "episode_tasks": "put_ball_in_box"}
    for size in (128, 224):
        print(f"bench sim: lock-step, 2 RGB-D cameras at {size}x{size}, 10 Hz ...", file=sys.stderr)
        with bridge({**common, "timing_mode": "lockstep", "camera_width": size, "camera_height": size}, log_dir,
                     consume=False) as b:
            out[f"lockstep_rtf_{size}"] = round(_real_time_factor(b, 2.0, args.duration), 2)
    print("bench sim: lock-step, 128x128, with a subscriber to /clock, joint states and images ...", file=sys.stderr)
    with bridge({**common, "timing_mode": "lockstep", "camera_width": 128, "camera_height": 128}, log_dir) as b:
        out["lockstep_rtf_128_subscribed"] = round(_real_time_factor(b, 2.0, args.duration), 2)
    print("bench sim: lock-step waiting for a joint command every tick ...", file=sys.stderr)
    with bridge({**common, "timing_mode": "lockstep", "lockstep_wait_for": "joint_command", "start_enabled": True,
                  "camera_width": 128, "camera_height": 128}, log_dir) as b:
        _answer_every_tick(b)
        out["lockstep_rtf_128_commanded"] = round(_real_time_factor(b, 2.0, args.duration), 2)
    print("bench sim: real time, rates and command latency ...", file=sys.stderr)
    with bridge({**common, "timing_mode": "realtime", "start_enabled": True, "camera_width": 128,
                  "camera_height": 128}, log_dir) as b:
        b.spin_for(1.0)
        states0, frames0, wall0 = len(b.states), len(b.frames), time.monotonic()
        b.spin_for(args.duration)
        elapsed = time.monotonic() - wall0
        out["joint_state_hz"] = round((len(b.states) - states0) / elapsed, 1)
        out["camera_hz"] = round((len(b.frames) - frames0) / elapsed, 2)
        latencies = _command_latency_ms(b, args.trials)
    if latencies:
        out["command_latency_ms"] = round(statistics.median(latencies), 2)
        out["command_latency_max_ms"] = round(max(latencies), 2)
    out["command_latency_trials"] = f"{len(latencies)}/{args.trials}"
    return out
