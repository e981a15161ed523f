"""`ssm-vla bench executor`: IK, cycle compute and watchdog in-process, then the command stream and tracking
against the sim bridge in real time."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time

from ssm_vla_policy.cli.bench_sim import bridge
from ssm_vla.cli.output import CliError

def _percentiles_ms(seconds: list[float]) -> tuple[float, float, float]:
    import numpy as np

    ms = np.asarray(seconds) * 1000.0
    return round(float(np.percentile(ms, 50)), 3), round(float(np.percentile(ms, 99)), 3), round(float(ms.max()), 3)


def bench_executor_in_process(out: dict) -> None:
    import numpy as np

    from ssm_vla.robot.description import HOME_ARM_POSITIONS
    from ssm_vla.robot.kinematics import PiperKinematics
    from ssm_vla_policy.execution.chunks import Chunk
    from ssm_vla_policy.execution.executor_core import ExecutorConfig, ExecutorCore, State
    from ssm_vla_policy.execution.reference_motions import (
        HORIZON, PERIOD_S, REPLAN_S, SQUARE_DURATION_S, SquareFollower, delta_chunk_rows)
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
    core.on_driver_target(arm)  # the driver holds the arm where it is: no start-up wait
    start, next_send, last_chunk, cycles, plans = kinematics.forward(arm[:6])[:3, 3], 0.0, 0.0, [], []
    follower = SquareFollower(0.0, start)  # scores the commands alone: an arm that does exactly what it is told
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
        follower.record(now, kinematics.forward(arm[:6])[:3, 3])
        now += dt
    out["command_tracking_rmse_mm"] = round(follower.rmse() * 1000.0, 3)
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


# How far the executor's control thread sits above the SCHED_FIFO priority its processes run at (measured on dev-2c:
# period p99 6.8-6.9 ms against 7.1-7.5 ms at equal priority).
CONTROL_THREAD_ABOVE = 10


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


def bench_executor_in_sim(args: argparse.Namespace, out: dict) -> None:
    import tempfile

    import numpy as np

    from sensor_msgs.msg import JointState

    from ssm_vla.interface import DRIVER_JOINT_NAMES
    from ssm_vla.robot.kinematics import PiperKinematics
    from ssm_vla_msgs.msg import ActionChunk
    from ssm_vla_ros import qos
    from ssm_vla_policy.ament import find_executable
    from ssm_vla_ros.chunk_messages import chunk_message
    from ssm_vla_policy.execution.reference_motions import PERIOD_S, SQUARE_DURATION_S, SquareFollower
    from ssm_vla_ros.node_runtime import to_seconds

    log_dir = tempfile.mkdtemp(prefix="ssm-vla-bench-executor-")
    kinematics = PiperKinematics()
    executor_log = open(f"{log_dir}/executor.log", "w")  # noqa: SIM115 (the child writes it; closed at the end)
    prefix, refused = _realtime_prefix(args.priority)
    if refused:
        out["realtime_note"] = refused
    listener_out = f"{log_dir}/arrivals.json"
    listener_log = open(f"{log_dir}/driver_side.log", "w")  # noqa: SIM115 (as executor_log)
    listener = subprocess.Popen([*prefix, sys.executable, "-m", "ssm_vla_policy.cli.command_listener", listener_out],
                                stdout=listener_log, stderr=subprocess.STDOUT)
    # The control thread above the process's other real-time threads (DDS receive, the callbacks that plan chunks),
    # as ros2_control puts its update loop: at equal SCHED_FIFO priority it waits for a core behind them.
    loop_priority = min(args.priority + CONTROL_THREAD_ABOVE, 99) if args.priority else 0
    executor = subprocess.Popen([*prefix, str(find_executable("ssm_vla_policy", "executor")), "--ros-args", "-p",
                                 "auto_enable:=true", "-p", "use_sim_time:=true",
                                 "-p", f"cycle_trigger:={args.trigger}", "-p", f"realtime_priority:={loop_priority}"],
                                stdout=executor_log, stderr=subprocess.STDOUT)
    out["cycle_trigger"], out["realtime_priority"], out["control_thread_priority"] = (
        args.trigger, args.priority, loop_priority)
    try:
        with bridge({"timing_mode": "realtime", "episode_tasks": "put_ball_in_box"}, log_dir) as b:
            commands = []
            b.node.create_subscription(JointState, "joint_ctrl_single", lambda m: commands.append(m), qos.DRIVER_FEEDBACK_BUFFERED)
            chunks = b.node.create_publisher(ActionChunk, "action_chunk", qos.COMMANDS)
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


def bench_executor(args: argparse.Namespace) -> dict:
    data: dict = {}
    print("bench executor: IK, cycle compute and watchdog (in-process) ...", file=sys.stderr)
    bench_executor_in_process(data)
    print("bench executor: command stream and tracking in the sim (real time) ...", file=sys.stderr)
    bench_executor_in_sim(args, data)
    return data
