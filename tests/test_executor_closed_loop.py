"""The executor closes the loop with the sim bridge: the tool follows streamed chunks; faults stop it."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from bridge_helpers import stamp_of, start_bridge
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics, top_down_rotation
from ssm_vla.tasks.planning import plan_episode
from ssm_vla.tasks.suite import load_suite
from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_policy.ament import find_executable
from ssm_vla_policy.execution.reference_motions import HORIZON, PERIOD_S, REPLAN_S, SQUARE_DURATION_S, SquareFollower
from ssm_vla_policy.execution.safety import latched_reason
from ssm_vla_policy.execution.trajectory import CONTROL_PERIOD_S
from ssm_vla_ros.chunk_messages import chunk_message
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros
EXECUTOR = find_executable("ssm_vla_policy", "executor")
KIN = PiperKinematics()


def arm_of(state: JointState) -> np.ndarray:
    index = {n: i for i, n in enumerate(state.name)}
    return np.array([state.position[index[n]] for n in DRIVER_JOINT_NAMES[:6]])


def tcp_of(state: JointState) -> np.ndarray:
    return KIN.forward(arm_of(state))[:3, 3]


def run_square(processes, node, bridge_parameters: dict, executor_parameters: dict) -> float:
    start_bridge(processes, "closed_loop_bridge", **bridge_parameters)
    args = [EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"]
    for key, value in executor_parameters.items():
        args += ["-p", f"{key}:={value}"]
    executor = processes.start(args)
    states: list[JointState] = []
    enabled = []
    node.create_subscription(JointState, "joint_states_single", states.append, 50)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: enabled.extend(
        s for s in m.status if s.name == "sim_bridge: commands" and s.message == "enabled"), 10)
    chunks = node.create_publisher(ActionChunk, "action_chunk", 10)
    assert spin_until(node, lambda: len(states) > 50, 60)
    assert spin_until(node, lambda: bool(enabled), 30), "the executor never enabled the arm"
    # The bridge and the executor both listen to chunks: a chunk sent before they matched is lost.
    assert spin_until(node, lambda: chunks.get_subscription_count() >= 2, 30)
    start = tcp_of(states[-1])
    follower = SquareFollower(stamp_of(states[-1]), start)
    while follower.elapsed(stamp_of(states[-1])) < SQUARE_DURATION_S + 0.5:
        latest = states[-1]
        now, here = stamp_of(latest), tcp_of(latest)
        rows = follower.rows_if_due(now, here)
        if rows is not None:
            chunks.publish(chunk_message(rows, "ee_delta@1", PERIOD_S, latest.header.stamp))
        follower.record(now, here)
        count = len(states)
        assert spin_until(node, lambda seen=count: len(states) > seen, 10), "joint states stopped"
    assert executor.poll() is None, "the executor died"
    travelled = np.linalg.norm(tcp_of(states[-1]) - start)
    assert travelled < 0.01  # back at the start corner
    return follower.rmse()


def test_the_tool_tracks_a_square_in_real_time(processes, ros_node):
    rmse = run_square(processes, ros_node, {"timing_mode": "realtime"}, {})
    print(f"tracking RMSE {rmse * 1000:.1f} mm")
    assert rmse < 0.015, f"tracking RMSE {rmse * 1000:.1f} mm"


def test_the_tool_tracks_a_square_in_lock_step(processes, ros_node):
    rmse = run_square(processes, ros_node, {"timing_mode": "lockstep", "lockstep_wait_for": "joint_command"}, {})
    print(f"tracking RMSE {rmse * 1000:.1f} mm")
    assert rmse < 0.015, f"tracking RMSE {rmse * 1000:.1f} mm"


def test_bad_chunks_are_rejected_with_a_diagnostic_and_the_arm_holds(processes, ros_node):
    start_bridge(processes, "bad_chunk_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    states, rejected = [], []
    ros_node.create_subscription(JointState, "joint_states_single", states.append, 50)
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: rejected.extend(
        int({kv.key: kv.value for kv in s.values}["rejected"]) for s in m.status if s.name == "executor: chunks"), 10)
    chunks = ros_node.create_publisher(ActionChunk, "action_chunk", 10)
    assert spin_until(ros_node, lambda: len(states) > 50 and chunks.get_subscription_count() >= 2, 60)
    before = tcp_of(states[-1])
    stamp = states[-1].header.stamp
    period = Duration(sec=0, nanosec=int(PERIOD_S * 1e9))
    bad = [
        ActionChunk(action_space="ee_velocity@1", horizon=1, action_dim=7, control_period=period, actions=[0.0] * 7),
        ActionChunk(action_space="ee_delta@1", horizon=2, action_dim=7, control_period=period, actions=[0.0] * 7),
        ActionChunk(action_space="ee_delta@1", horizon=1, action_dim=7, control_period=period,
                    actions=[0.01, float("nan"), 0, 0, 0, 0, 0.03]),
        ActionChunk(action_space="ee_delta@1", horizon=1, action_dim=7, control_period=period,
                    actions=[0, 0, -0.2, 0, 0, 0, 0.03]),  # into the table
    ]
    for msg in bad:
        msg.header.stamp = stamp
        chunks.publish(msg)
    assert spin_until(ros_node, lambda: bool(rejected) and rejected[-1] >= len(bad), 20), rejected
    spin_until(ros_node, lambda: False, 0.5)
    assert np.linalg.norm(tcp_of(states[-1]) - before) < 1e-3


def test_estop_latches_over_ros_until_released_and_go_home_then_works(processes, ros_node):
    start_bridge(processes, "estop_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    motion = []
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: motion.extend(
        s.message for s in m.status if s.name == "executor: motion"), 10)

    def call(name: str):
        client = ros_node.create_client(Trigger, name)
        assert spin_until(ros_node, client.service_is_ready, 30), name
        future = client.call_async(Trigger.Request())
        assert spin_until(ros_node, future.done, 10), name
        return future.result()

    assert call("estop").success
    assert spin_until(ros_node, lambda: bool(motion) and motion[-1].startswith("e-stop"), 20), motion[-3:]
    refused = call("go_home")
    assert not refused.success and "e-stop active" in refused.message
    released = call("release_estop")  # says what it released: a sim harness records what froze the arm
    assert released.success and latched_reason(released.message) == "e-stop service called"
    again = call("release_estop")
    assert again.success and latched_reason(again.message) is None and again.message == "no e-stop was latched"
    assert call("go_home").success
    assert spin_until(ros_node, lambda: motion[-1].startswith("going home") or motion[-1].startswith("idle"), 20)


def test_go_home_from_the_power_on_rest_pose_reaches_home(processes, ros_node):
    # A real Piper powers on with joint2 and joint3 on their limits; nothing may strand it there.
    # Lock-step: the sim waits for each command, so a busy machine cannot age the joint state and end the move.
    start_bridge(processes, "rest_pose_bridge", timing_mode="lockstep", lockstep_wait_for="joint_command",
                 start_pose="rest")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    states: list[JointState] = []
    ros_node.create_subscription(JointState, "joint_states_single", states.append, 50)
    assert spin_until(ros_node, lambda: len(states) > 20, 60)
    assert np.allclose(arm_of(states[-1]), 0.0, atol=0.01)  # it starts at rest
    client = ros_node.create_client(Trigger, "go_home")
    assert spin_until(ros_node, client.service_is_ready, 30)
    # Our subscription may match the bridge before the executor's does: ask again while it has no state yet.
    deadline = time.monotonic() + 30
    while True:
        future = client.call_async(Trigger.Request())
        assert spin_until(ros_node, future.done, 10)
        answer = future.result()
        if answer.success or answer.message != "no joint state yet" or time.monotonic() > deadline:
            break
        spin_until(ros_node, lambda: False, 0.2)
    assert answer.success, answer.message
    assert spin_until(ros_node, lambda: np.allclose(arm_of(states[-1]), HOME_ARM_POSITIONS, atol=0.02), 30), \
        f"the arm stayed at {np.round(arm_of(states[-1]), 3).tolist()}"


def test_auto_enable_enables_the_driver_once_and_never_again_on_its_own(processes, ros_node):
    # Against AgileX's driver every enable is an EnableArm and a gripper close: the gripper dips each time.
    enables = []
    # Latched: the executor enables as soon as the bridge listens, which may be before this node does.
    ros_node.create_subscription(Bool, "enable_flag", enables.append,
                                 QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    start_bridge(processes, "enable_once_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    assert spin_until(ros_node, lambda: bool(enables), 60), "the executor never enabled the driver"
    spin_until(ros_node, lambda: len(enables) > 1, 3.0)
    assert [m.data for m in enables] == [True]


def test_when_joint_states_stop_the_executor_stops_commanding(processes, ros_node):
    bridge = start_bridge(processes, "vanishing_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true"])  # wall time: the clock dies with the bridge
    commands = []
    ros_node.create_subscription(JointState, "joint_ctrl_single", lambda m: commands.append(m), 50)
    assert spin_until(ros_node, lambda: len(commands) > 50, 60)
    bridge.kill()
    bridge.wait(10)
    spin_until(ros_node, lambda: False, 0.5)
    count = len(commands)
    spin_until(ros_node, lambda: False, 1.0)
    assert len(commands) == count  # nothing is extrapolated without a state


def test_a_short_sequence_of_chunks_picks_up_the_pink_ball(processes, ros_node, tmp_path):
    ball = plan_episode(load_suite(), ["put_ball_in_box"], 0, "A").objects["pink_ball"]  # the bridge's first episode
    logs = {name: tmp_path / f"{name}.log" for name in ("bridge", "executor")}
    # Lock-step: a grasp is physics, and a busy machine that stalls the executor past its state watchdog would
    # hold the arm mid-descent (test_the_tool_tracks_a_square_in_real_time covers the wall clock).
    start_bridge(processes, "pick_bridge", log=logs["bridge"], timing_mode="lockstep",
                 lockstep_wait_for="joint_command")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"],
                    log=logs["executor"])
    states, enabled = [], []
    ros_node.create_subscription(JointState, "joint_states_single", states.append, 50)
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: enabled.extend(
        s for s in m.status if s.name == "sim_bridge: commands" and s.message == "enabled"), 10)
    chunks = ros_node.create_publisher(ActionChunk, "action_chunk", 10)
    assert spin_until(ros_node, lambda: len(states) > 50 and enabled and chunks.get_subscription_count() >= 2, 60)

    rotation = pin.log3(top_down_rotation(np.arctan2(ball.y, ball.x) + np.pi / 2))
    # (TCP x, y, z, gripper opening) key poses, each reached over `seconds`
    keys = [((ball.x, ball.y, 0.10), 0.07, 2.0), ((ball.x, ball.y, 0.03), 0.07, 1.5),
            ((ball.x, ball.y, 0.03), 0.0, 1.0), ((ball.x, ball.y, 0.10), 0.0, 1.5)]
    t0 = stamp_of(states[-1])
    here = tcp_of(states[-1])
    schedule, clock, opening = [], 0.0, 0.05
    for position, grip, seconds in keys:
        steps = round(seconds / PERIOD_S)
        for i in range(1, steps + 1):
            s = i / steps
            schedule.append((clock + i * PERIOD_S, here + s * (np.array(position) - here), opening + s * (grip - opening)))
        here, opening, clock = np.array(position), grip, clock + seconds
    errors, next_send = [], t0
    while stamp_of(states[-1]) - t0 < clock + 1.0:
        latest = states[-1]
        now = stamp_of(latest) - t0
        if now >= next_send - t0:
            upcoming = [row for row in schedule if row[0] > now][:HORIZON] or [schedule[-1]]
            rows = np.array([[*p, *rotation, g] for _, p, g in upcoming])
            chunks.publish(chunk_message(rows, "ee_absolute@1", PERIOD_S, latest.header.stamp))
            next_send = stamp_of(latest) + REPLAN_S
        expected = min(schedule, key=lambda row: abs(row[0] - now))[1]
        errors.append(np.linalg.norm(tcp_of(latest) - expected))
        count = len(states)
        assert spin_until(ros_node, lambda seen=count: len(states) > seen, 10)
    final = states[-1]
    told = "\n".join(f"--- {name}:\n{path.read_text()[-3000:]}" for name, path in logs.items())
    assert tcp_of(final)[2] == pytest.approx(0.10, abs=0.01), told
    assert final.position[6] > 0.05, told  # the fingers closed on the 6 cm ball, not on air
    assert np.median(errors) < 0.02


def test_when_the_policy_dies_mid_motion_the_arm_decelerates_within_its_limits_and_holds(processes, ros_node):
    start_bridge(processes, "orphan_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    commands: list[JointState] = []
    ros_node.create_subscription(JointState, "joint_ctrl_single", commands.append, 200)
    assert spin_until(ros_node, lambda: len(commands) > 50, 60)
    policy = processes.start([sys.executable, str(Path(__file__).with_name("chunk_streamer.py")), "0.8"])

    def joint1_speed(window) -> float:
        q = [c.position[0] for c in window]
        return (q[-1] - q[0]) / (stamp_of(window[-1]) - stamp_of(window[0]))

    assert spin_until(ros_node, lambda: len(commands) > 20 and joint1_speed(commands[-20:]) > 0.6, 30), \
        "the streamed motion never got going"
    spin_until(ros_node, lambda: False, 0.5)
    policy.kill()  # no goodbye: chunks just stop
    killed_at = len(commands)
    killed_stamp = stamp_of(commands[-1])
    # 2.5 s of the arm's (sim) time after the kill; a loaded machine may take longer in wall time to deliver them
    assert spin_until(ros_node, lambda: stamp_of(commands[-1]) - killed_stamp >= 2.5, 20), \
        f"commands stopped {stamp_of(commands[-1]) - killed_stamp:.2f} s after the policy died"
    after = commands[killed_at - 5:]
    # One command per 5 ms control cycle is what the driver executes; their sim-time stamps bunch and stretch on
    # a loaded machine (the clock arrives in bursts), which would turn smooth motion into spikes of "acceleration".
    q = np.array([c.position[0] for c in after])
    v = np.gradient(q, CONTROL_PERIOD_S)
    a = np.gradient(v, CONTROL_PERIOD_S)
    assert abs(v[-40:]).max() < 1e-3, "still moving 2.5 s after the policy died"
    assert abs(np.diff(q)).max() < 3.0 * 0.006  # no jump: at most one command's travel at the speed cap
    assert abs(a).max() < 5.0 * 1.1  # decelerates within the firmware's 5 rad/s^2 (plus numeric slack)


def _set_bridge_parameters(node, bridge: str, **values) -> None:
    client = node.create_client(SetParameters, f"/{bridge}/set_parameters")
    assert spin_until(node, client.service_is_ready, 30)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]))
    assert spin_until(node, future.done, 10) and all(r.successful for r in future.result().results)


def _executor_diagnostics(node) -> dict[str, list]:
    seen: dict[str, list] = {"executor: motion": [], "executor: firmware": []}
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: [
        seen[s.name].append(s) for s in m.status if s.name in seen], 10)
    return seen


def _trigger(node, name: str):
    client = node.create_client(Trigger, name)
    assert spin_until(node, client.service_is_ready, 30), name
    future = client.call_async(Trigger.Request())
    assert spin_until(node, future.done, 10), name
    return future.result()


def test_a_collision_the_firmware_reports_latches_the_estop_naming_it(processes, ros_node):
    start_bridge(processes, "collision_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    seen = _executor_diagnostics(ros_node)
    assert spin_until(ros_node, lambda: any(s.message == "normal" for s in seen["executor: firmware"]), 60), \
        [s.message for s in seen["executor: firmware"][-3:]]
    _set_bridge_parameters(ros_node, "collision_bridge", fault_arm_status=0x07)
    assert spin_until(ros_node, lambda: seen["executor: motion"] and "collision detected" in
                      seen["executor: motion"][-1].message and seen["executor: motion"][-1].message.startswith(
                          "e-stop"), 20), [s.message for s in seen["executor: motion"][-3:]]
    assert seen["executor: firmware"][-1].level == DiagnosticStatus.ERROR
    _set_bridge_parameters(ros_node, "collision_bridge", fault_arm_status=0)
    spin_until(ros_node, lambda: False, 1.0)
    assert seen["executor: motion"][-1].message.startswith("e-stop")  # latched: the firmware clearing is not enough
    assert _trigger(ros_node, "release_estop").success
    assert _trigger(ros_node, "go_home").success


def test_another_controller_taking_the_arm_holds_it_and_refuses_go_home_until_it_clears(processes, ros_node):
    start_bridge(processes, "teach_bridge", timing_mode="realtime")
    processes.start([EXECUTOR, "--ros-args", "-p", "auto_enable:=true", "-p", "use_sim_time:=true"])
    seen = _executor_diagnostics(ros_node)
    assert spin_until(ros_node, lambda: any(s.message == "normal" for s in seen["executor: firmware"]), 60)
    _set_bridge_parameters(ros_node, "teach_bridge", fault_ctrl_mode=0x02)
    assert spin_until(ros_node, lambda: seen["executor: firmware"][-1].level == DiagnosticStatus.WARN, 20)
    refused = _trigger(ros_node, "go_home")
    assert not refused.success and "another controller" in refused.message
    _set_bridge_parameters(ros_node, "teach_bridge", fault_ctrl_mode=-1)
    assert spin_until(ros_node, lambda: seen["executor: firmware"][-1].message == "normal", 20)
    assert _trigger(ros_node, "go_home").success
