"""`ssm-vla bench <target>`: performance figures as JSON. Timings live here, not in tests."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import time

from ssm_vla_policy.cli.output import CliError, CommandResult

TARGETS = {
    "sim": "the PyBullet bridge: lock-step real-time factor, camera and joint-state rates, command latency",
    "executor": "the trajectory executor: command-stream period, cycle compute time, IK success, watchdog hold, "
                "tracking error in the sim",
    "record": "the episode recorder: frames published vs recorded at 2 x RGB-D x 30 Hz (224x224, 480x640), "
              "recorder CPU, bytes per second",
    "transport": "observation latency, camera stamp to an Observation subscriber, 2 x RGB-D 480x640 at 30 Hz, "
                 "with and without the Fast DDS shared-memory profile",
    "policy": "batch-1 SSM-VLA inference per stage (encode per image, trunk, head, total; p50/p99), eager and "
              "compiled, for the tiny preset and its ACT baseline (or --ckpt; --paper adds the paper preset)",
}


def _machine() -> dict:
    return {"cpus": os.cpu_count(), "machine": platform.machine(), "python": platform.python_version()}


class _BridgeProbe:
    """Runs a sim_bridge process and watches it from a node of our own."""

    def __init__(self, parameters: dict, log_dir: str, consume: bool):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image, JointState

        from ssm_vla_policy.ament import find_executable

        args = [str(find_executable("piper_sim_bridge", "sim_bridge")), "--ros-args"]
        for key, value in parameters.items():
            args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
        self.log = open(os.path.join(log_dir, "sim_bridge.log"), "w")
        self.proc = subprocess.Popen(args, stdout=self.log, stderr=subprocess.STDOUT)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("ssm_vla_bench_sim", context=self.context)
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock = None  # (wall, sim) of the newest /clock
        self.reported_rtf: list[float] = []  # the bridge's own real-time factor, from /diagnostics
        self.states: list[tuple[float, JointState]] = []
        self.frames: list[float] = []
        self.on_state = lambda m: self.states.append((time.monotonic(), m))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        if consume:  # a consumer of the 200 Hz streams, as camera ingest and the executor will be
            self.node.create_subscription(Clock, "/clock", self._on_clock, 50)
            self.node.create_subscription(JointState, "joint_states_single", lambda m: self.on_state(m), 50)
            self.node.create_subscription(Image, "cameras/scene/color/image_raw",
                                          lambda m: self.frames.append(time.monotonic()), qos_profile_sensor_data)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name == "sim_bridge: simulation":
                values = {kv.key: kv.value for kv in status.values}
                self.reported_rtf.append(float(values["real_time_factor"]))
                self.clock = self.clock or (time.monotonic(), float(values["sim_time_s"]))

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
        import rclpy

        rclpy.try_shutdown(context=self.context)


@contextlib.contextmanager
def _bridge(parameters: dict, log_dir: str, consume: bool = True):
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
        raise CliError("sim_bridge reported no real-time factor on /diagnostics")
    return statistics.fmean(window)


def _answer_every_tick(probe: _BridgeProbe):
    """Be the executor lock-step waits for: answer each joint state with a hold command of its stamp."""
    from sensor_msgs.msg import JointState

    publisher = probe.node.create_publisher(JointState, "joint_ctrl_single", 50)

    def answer(state: JointState) -> None:
        probe.states.append((time.monotonic(), state))
        command = JointState(name=list(state.name), position=list(state.position))
        command.header.stamp = state.header.stamp
        publisher.publish(command)

    probe.on_state = answer


def _command_latency_ms(probe: _BridgeProbe, trials: int) -> list[float]:
    """Wall time from publishing a joint1 step to the step showing in joint_states_single."""
    from sensor_msgs.msg import JointState

    publisher = probe.node.create_publisher(JointState, "joint_ctrl_single", 10)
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


def _bench_sim(args: argparse.Namespace) -> dict:
    import tempfile

    log_dir = tempfile.mkdtemp(prefix="ssm-vla-bench-sim-")
    out: dict = {"machine": _machine(), "logs": log_dir}
    common = {"camera_rate_hz": 10.0, "episode_tasks": "put_ball_in_box"}
    for size in (128, 224):
        print(f"bench sim: lock-step, 2 RGB-D cameras at {size}x{size}, 10 Hz ...", file=sys.stderr)
        with _bridge({**common, "timing_mode": "lockstep", "camera_width": size, "camera_height": size}, log_dir,
                     consume=False) as b:
            out[f"lockstep_rtf_{size}"] = round(_real_time_factor(b, 2.0, args.duration), 2)
    print("bench sim: lock-step, 128x128, with a subscriber to /clock, joint states and images ...", file=sys.stderr)
    with _bridge({**common, "timing_mode": "lockstep", "camera_width": 128, "camera_height": 128}, log_dir) as b:
        out["lockstep_rtf_128_subscribed"] = round(_real_time_factor(b, 2.0, args.duration), 2)
    print("bench sim: lock-step waiting for a joint command every tick ...", file=sys.stderr)
    with _bridge({**common, "timing_mode": "lockstep", "lockstep_wait_for": "joint_command", "start_enabled": True,
                  "camera_width": 128, "camera_height": 128}, log_dir) as b:
        _answer_every_tick(b)
        out["lockstep_rtf_128_commanded"] = round(_real_time_factor(b, 2.0, args.duration), 2)
    print("bench sim: real time, rates and command latency ...", file=sys.stderr)
    with _bridge({**common, "timing_mode": "realtime", "start_enabled": True, "camera_width": 128,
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


def _percentiles_ms(seconds: list[float]) -> tuple[float, float, float]:
    import numpy as np

    ms = np.asarray(seconds) * 1000.0
    return round(float(np.percentile(ms, 50)), 3), round(float(np.percentile(ms, 99)), 3), round(float(ms.max()), 3)


def _bench_executor_in_process(out: dict) -> None:
    import numpy as np

    from ssm_vla.robot.description import HOME_ARM_POSITIONS
    from ssm_vla.robot.kinematics import PiperKinematics
    from ssm_vla_policy.execution.chunks import Chunk
    from ssm_vla_policy.execution.executor_core import ExecutorConfig, ExecutorCore, State
    from ssm_vla_policy.execution.reference_motions import (
        HORIZON, PERIOD_S, REPLAN_S, SQUARE_DURATION_S, delta_chunk_rows)
    from ssm_vla_policy.execution.safety import SafetyConfig, check_workspace

    kinematics = PiperKinematics()
    rng = np.random.default_rng(0)
    box = SafetyConfig().workspace
    targets = []
    while len(targets) < 500:  # reachable by construction: the FK of in-limit joints inside the workspace
        q = rng.uniform(kinematics.lower, kinematics.upper)
        pose = kinematics.forward(q)
        if check_workspace(pose[:3, 3], box) is None:
            targets.append(pose)
    solved, ik_times = 0, []
    for pose in targets:
        started = time.perf_counter()
        solved += kinematics.inverse(pose, HOME_ARM_POSITIONS).success
        ik_times.append(time.perf_counter() - started)
    out["ik_success_rate"] = round(solved / len(targets), 4)
    out["ik_p50_ms"], out["ik_p99_ms"], _ = _percentiles_ms(ik_times)

    core = ExecutorCore(ExecutorConfig(), kinematics=kinematics)
    arm, now, dt = np.array([*HOME_ARM_POSITIONS, 0.03]), 0.0, 0.005
    start, next_send, last_chunk, cycles, plans = kinematics.forward(arm[:6])[:3, 3], 0.0, 0.0, [], []
    while now < SQUARE_DURATION_S:
        core.on_joint_state(now, arm)
        if now >= next_send:
            rows = delta_chunk_rows(kinematics.forward(arm[:6])[:3, 3], now, start)
            started = time.perf_counter()
            core.on_chunk(now, Chunk(now, "ee_delta@1", HORIZON, 7, PERIOD_S, rows.ravel()))
            plans.append(time.perf_counter() - started)
            last_chunk, next_send = now, now + REPLAN_S
        started = time.perf_counter()
        result = core.cycle(now)
        cycles.append(time.perf_counter() - started)
        arm = result.command if result.command is not None else arm
        now += dt
    out["cycle_compute_p50_ms"], out["cycle_compute_p99_ms"], out["cycle_compute_max_ms"] = _percentiles_ms(cycles)
    out["chunk_plan_p50_ms"], out["chunk_plan_p99_ms"], _ = _percentiles_ms(plans)

    # Watchdog: no chunk since `last_chunk`; the hold must start in the first cycle past the timeout.
    timeout = core.config.safety.chunk_timeout_s
    while core.state != State.HOLDING:
        core.on_joint_state(now, arm)
        arm = core.cycle(now).command
        now += dt
    out["watchdog_hold_ms"] = round((now - dt - (last_chunk + timeout)) * 1000.0, 3)
    out["watchdog_note"] = "sim time, in-process: hold decided this long after the chunk timeout expired"


def _realtime_prefix(priority: int) -> tuple[list[str], str]:
    """`chrt -f P` when the system lets us run real-time processes; else no prefix, and why."""
    if not priority:
        return [], ""
    import shutil

    chrt = shutil.which("chrt")
    if chrt is None:
        return [], "chrt not found: processes run at normal priority"
    probe = subprocess.run([chrt, "-f", str(priority), "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        return [], f"SCHED_FIFO {priority} refused ({probe.stderr.strip()}): processes run at normal priority"
    return [chrt, "-f", str(priority)], ""


def _bench_executor_in_sim(args: argparse.Namespace, out: dict) -> None:
    import tempfile

    import numpy as np

    from sensor_msgs.msg import JointState

    from ssm_vla.interface import DRIVER_JOINT_NAMES
    from ssm_vla.robot.kinematics import PiperKinematics
    from ssm_vla_msgs.msg import ActionChunk
    from ssm_vla_policy.ament import find_executable
    from ssm_vla_policy.chunk_messages import chunk_message
    from ssm_vla_policy.execution.reference_motions import PERIOD_S, SQUARE_DURATION_S, SquareFollower
    from ssm_vla_policy.node_runtime import to_seconds

    log_dir = tempfile.mkdtemp(prefix="ssm-vla-bench-executor-")
    kinematics = PiperKinematics()
    executor_log = open(f"{log_dir}/executor.log", "w")
    prefix, refused = _realtime_prefix(args.priority)
    if refused:
        out["realtime_note"] = refused
    listener_out = f"{log_dir}/arrivals.json"
    listener_log = open(f"{log_dir}/driver_side.log", "w")
    listener = subprocess.Popen([*prefix, sys.executable, "-m", "ssm_vla_policy.cli.command_listener", listener_out],
                                stdout=listener_log, stderr=subprocess.STDOUT)
    executor = subprocess.Popen([*prefix, str(find_executable("ssm_vla_policy", "executor")), "--ros-args", "-p",
                                 "auto_enable:=true", "-p", "use_sim_time:=true",
                                 "-p", f"cycle_trigger:={args.trigger}", "-p", f"realtime_priority:={args.priority}"],
                                stdout=executor_log, stderr=subprocess.STDOUT)
    out["cycle_trigger"], out["realtime_priority"] = args.trigger, args.priority
    try:
        with _bridge({"timing_mode": "realtime", "episode_tasks": "put_ball_in_box"}, log_dir) as b:
            commands = []
            b.node.create_subscription(JointState, "joint_ctrl_single", lambda m: commands.append(m), 50)
            chunks = b.node.create_publisher(ActionChunk, "action_chunk", 10)
            deadline = time.monotonic() + 60
            while (len(commands) < 50 or chunks.get_subscription_count() < 2) and time.monotonic() < deadline:
                b.spin_for(0.1)
            if len(commands) < 50:
                raise CliError(f"the executor sent no commands; see {executor_log.name}")
            measuring_from = time.monotonic()
            b.spin_for(1.0)

            def tcp(state):
                index = {n: i for i, n in enumerate(state.name)}
                return kinematics.forward([state.position[index[n]] for n in DRIVER_JOINT_NAMES[:6]])[:3, 3]

            def stamp(state):
                return to_seconds(state.header.stamp)

            follower = SquareFollower(stamp(b.states[-1][1]), tcp(b.states[-1][1]))
            while follower.elapsed(stamp(b.states[-1][1])) < SQUARE_DURATION_S:
                latest = b.states[-1][1]
                now, here = stamp(latest), tcp(latest)
                rows = follower.rows_if_due(now, here)
                if rows is not None:
                    chunks.publish(chunk_message(rows, "ee_delta@1", PERIOD_S, latest.header.stamp))
                follower.record(now, here)
                b.executor.spin_once(timeout_sec=0.002)
            measuring_to = time.monotonic()
            listener.send_signal(signal.SIGINT)
            listener.wait(10)
            with open(listener_out, encoding="utf-8") as f:
                arrivals = [t for t in json.load(f) if measuring_from <= t <= measuring_to]
            if len(arrivals) < 100:
                raise CliError(f"the driver-side listener received {len(arrivals)} commands; see {listener_log.name}")
            periods = np.diff(arrivals)
            out["period_p50_ms"], out["period_p99_ms"], out["period_max_ms"] = _percentiles_ms(list(periods))
            out["tracking_rmse_mm"] = round(follower.rmse() * 1000.0, 2)
            out["tracking_reference"] = "6 cm square, 1.5 s per side, ee_delta chunks of 10 x 0.1 s sent at 4 Hz"
    finally:
        for process in (executor, listener):
            if process.poll() is None:
                process.terminate()
                process.wait(10)
        executor_log.close()
        listener_log.close()
    out["logs"] = log_dir


def _bench_policy(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.vla.bench import bench_policy
    from ssm_vla.vla.config import VlaError

    presets = ["tiny", "baseline_act"] + (["paper"] if args.paper else [])
    modes = (False,) if args.no_compile else (False, True)
    try:
        data = bench_policy(presets, args.ckpt, iterations=args.iterations, threads=args.threads, compile_modes=modes,
                            device=args.device)
    except VlaError as exc:
        raise CliError(str(exc), exit_code=2) from None
    data["machine"] = _machine()
    lines = [f"threads {data['threads']}, device {data['device']}"]
    for name, fig in data["policies"].items():
        lines.append(f"  {name:<28} total p50 {fig['total_ms']['p50']:7.2f} ms (p99 {fig['total_ms']['p99']:.2f}); "
                     f"encode {fig['encode_ms_per_image']['p50']:.2f} ms/image, trunk {fig['trunk_ms']['p50']:.2f}, "
                     f"head {fig['head_ms']['p50']:.2f}")
    return CommandResult(data, "\n".join(lines))


def _handler(args: argparse.Namespace) -> CommandResult:
    if args.target == "executor":
        data = {"machine": _machine()}
        print("bench executor: IK, cycle compute and watchdog (in-process) ...", file=sys.stderr)
        _bench_executor_in_process(data)
        print("bench executor: command stream and tracking in the sim (real time) ...", file=sys.stderr)
        _bench_executor_in_sim(args, data)
        return CommandResult(data, "\n".join(f"{k:<28} {v}" for k, v in data.items()))
    if args.target == "transport":
        from ssm_vla_policy.cli.bench_transport import bench_transport

        data = bench_transport(args.duration, with_default_transports=not args.shm_only)
        return CommandResult(data, "\n".join(f"{k:<28} {v}" for k, v in data.items()))
    if args.target == "record":
        from ssm_vla_policy.cli import bench_record

        data = bench_record.run(args)
        return CommandResult(data, "\n".join(f"{k:<28} {v}" for k, v in data.items()))
    if args.target == "policy":
        return _bench_policy(args)
    if args.target != "sim":
        raise CliError(f"'bench {args.target}' is not available in this release: {TARGETS[args.target]}", exit_code=2)
    data = _bench_sim(args)
    text = "\n".join(f"{k:<28} {v}" for k, v in data.items())
    return CommandResult(data, text)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser("bench", parents=[common], help="print performance figures as JSON",
                                   description="Measure and print performance figures. Targets: " +
                                   "; ".join(f"{k}: {v}" for k, v in TARGETS.items()))
    parser.add_argument("target", choices=list(TARGETS), help="what to measure")
    parser.add_argument("--duration", type=float, default=5.0, help="measurement window per figure, s (default 5)")
    parser.add_argument("--trials", type=int, default=10, help="command-latency trials (default 10)")
    parser.add_argument("--shm-only", action="store_true", help="transport: skip the run with default transports")
    parser.add_argument("--trigger", choices=("timer", "joint_state"), default="timer",
                        help="executor: what runs its control cycle (default: its 200 Hz control thread)")
    parser.add_argument("--priority", type=int, default=50,
                        help="executor: SCHED_FIFO priority of its control thread, 0 = normal (default 50)")
    parser.add_argument("--ckpt", help="policy: a trained VLA run instead of the presets (random weights)")
    parser.add_argument("--paper", action="store_true", help="policy: also the paper preset (CPU cost only)")
    parser.add_argument("--iterations", type=int, default=50, help="policy: timed decisions per policy (default 50)")
    parser.add_argument("--threads", type=int, default=0, help="policy: torch threads (default: torch's)")
    parser.add_argument("--device", default="cpu", help="policy: torch device (default cpu)")
    parser.add_argument("--no-compile", action="store_true", help="policy: eager only (torch.compile takes ~20 s)")
    parser.set_defaults(handler=_handler)
