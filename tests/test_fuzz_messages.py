"""Bad messages, swept: every field of ActionChunk, JointState, Observation and Image times every corruption
class, and seeded combinations, through the nodes' validation code; then a batch at the running nodes."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK, JointStateError, camera_topic
from ssm_vla.robot.description import HOME_ARM_POSITIONS, load_description
from ssm_vla_policy.execution.chunks import Chunk
from ssm_vla_policy.execution.executor_core import ExecutorCore
from ssm_vla_policy.execution.state_input import state_times
from ssm_vla_policy.faults import fuzz_messages as fm
from ssm_vla_policy.faults.fuzz_targets import targets, valid_chunk

TARGETS = {t.name: t for t in targets()}
HOME = np.array([*HOME_ARM_POSITIONS, 0.03])


@pytest.fixture(scope="module")
def verdicts():
    """The whole field x class grid of every target, and 10 random combinations each."""
    return {name: [fm.judge(t, case) for case in fm.cases_of(t, seed=0, combos=10)] for name, t in TARGETS.items()}


def defects(found):
    return [f"{v.case.label}: {v.outcome}: {v.text[:200]}" for v in found if v.outcome in fm.DEFECTS]


def test_the_sweep_corrupts_every_field_of_every_message_with_every_class_its_type_has():
    for target in TARGETS.values():
        valid = target.factory()
        swept = {(c.corruptions[0].field, c.kind) for c in fm.grid(valid, target.name)}
        for path, type_ in fm.leaf_fields(valid):
            kinds = {c.kind for c in fm.corruptions_for(path, type_, __import__("random").Random(0))}
            assert kinds, f"{target.name}: no corruption for {path} ({type_})"
            assert {(path, k) for k in kinds} <= swept


def test_combinations_are_seeded_and_mix_distinct_fields():
    target = TARGETS["executor.action_chunk"]
    grid = fm.grid(target.factory(), target.name)
    first, again = fm.combinations(grid, 20, seed=3), fm.combinations(grid, 20, seed=3)
    assert [c.label for c in first] == [c.label for c in again]
    assert [c.label for c in first] != [c.label for c in fm.combinations(grid, 20, seed=4)]
    assert all(len({x.field for x in c.corruptions}) == len(c.corruptions) >= 2 for c in first)


@pytest.mark.parametrize("name", list(TARGETS))
def test_no_corruption_crashes_stalls_or_gets_through_a_node_unnamed(verdicts, name):
    assert defects(verdicts[name]) == []


def test_every_action_chunk_corruption_that_is_not_harmless_is_refused_naming_the_field(verdicts):
    found = verdicts["executor.action_chunk"]
    refused = {v.case.corruptions[0].field.split(".")[0] for v in found if v.outcome == "refused"}
    assert {"actions", "horizon", "action_dim", "action_space", "control_period", "header"} <= refused
    nan = [v for v in found if v.case.label == "actions:nan"]
    assert nan and nan[0].outcome == "refused" and "NaN" in nan[0].text


def test_the_judge_tells_an_unnamed_refusal_and_a_crash_from_a_named_refusal():
    def nameless(msg):
        raise ValueError("no")

    def crashes(msg):
        raise KeyError("boom")

    def named(msg):
        raise ValueError(f"horizon {msg.horizon} is wrong")

    case = fm.Case("t", (fm.corruptions_for("horizon", "uint32", __import__("random").Random(0))[0],))
    outcomes = [fm.judge(fm.Target("t", "x", valid_chunk, run, (ValueError,)), case).outcome
                for run in (nameless, crashes, named)]
    assert outcomes == ["unnamed", "crashed", "refused"]


def test_a_value_the_message_class_cannot_hold_is_counted_unrepresentable_not_sent():
    case = fm.Case("t", (fm.Corruption("horizon", "negative", lambda m: fm.set_field(m, "horizon", -1)),))
    verdict = fm.judge(fm.Target("t", "x", valid_chunk, lambda m: None, (ValueError,)), case)
    assert verdict.outcome == "unrepresentable"


# --- what the sweep found, fixed ---------------------------------------------------------------------------

def warmed_core() -> ExecutorCore:
    core = ExecutorCore()
    core.on_driver_target(HOME)
    for i in range(20):
        t = 99.9 + i * 0.005
        core.on_joint_state(t, HOME, t)
        core.cycle(t)
    return core


def test_a_chunk_whose_rows_are_decades_apart_is_refused_not_a_crash_in_the_control_cycle():
    core = warmed_core()
    reason = core.on_chunk(100.0, Chunk(99.995, "ee_delta@1", 10, 7, float(2**31 - 1), np.zeros(70)))
    assert reason and "control period" in reason
    for i in range(5):  # was: ValueError "-101 is not a valid Result" from Ruckig, out of the state callback
        core.on_joint_state(100.0 + i * 0.005, HOME, 100.0 + i * 0.005)
        assert core.cycle(100.0 + i * 0.005).command is not None


def test_a_million_row_chunk_is_refused_at_once_naming_the_horizon():
    core = warmed_core()
    started = time.perf_counter()
    reason = core.on_chunk(100.0, Chunk(99.995, "ee_delta@1", 1_000_000, 7, 0.1, np.zeros(7_000_000)))
    assert reason and "horizon 1000000" in reason
    assert time.perf_counter() - started < 1.0  # was: IK of every row under the executor's lock, minutes


def test_a_joint_state_stamped_in_the_far_future_is_refused_naming_the_stamp():
    with pytest.raises(JointStateError, match=r"header.stamp .* ahead of this node's clock"):
        state_times(2**31 - 1, 0, 100.0, True)
    with pytest.raises(JointStateError, match=r"header.stamp .* not a time"):
        state_times(100, 2**32 - 1, 100.0, True)


def test_joint_state_times_are_what_the_executor_always_used_for_good_stamps():
    assert state_times(100, 500_000_000, 100.2, True) == (100.5, 100.5)  # slightly ahead: one machine's clocks
    assert state_times(100, 0, 100.0, False) == (100.0, 100.0)  # timer trigger: the node's clock is the time
    assert state_times(0, 0, 7.0, True) == (7.0, None)  # unstamped
    assert state_times(5000, 0, 0.0, True) == (5000.0, 5000.0)  # sim time before the first /clock: no comparison
    # lock-step: this node's /clock 3 s behind (the process was held up), the driver's stamps steady
    assert state_times(103, 0, 100.0, True, last_stamp_s=102.995) == (103.0, 103.0)
    with pytest.raises(JointStateError, match="ahead of this node's clock"):
        state_times(2**31 - 1, 0, 100.0, True, last_stamp_s=102.995)


def test_a_joint_state_far_outside_the_limits_is_ignored_with_the_reason_not_held_at_the_limit():
    core = warmed_core()
    bad = HOME.copy()
    bad[5] = 1e30
    reason = core.on_joint_state(100.0, bad, 100.0)
    assert reason and "joint6" in reason and "not a measurement" in reason
    command = core.cycle(100.0).command
    # was: the hold started from the measured arm clamped into its limits, commanding joint6 to 2.094 rad at once
    np.testing.assert_allclose(command[:6], HOME[:6], atol=1e-3)


def test_a_joint_a_little_past_its_limit_is_still_a_measurement():
    core = warmed_core()
    description = load_description()
    near = HOME.copy()
    near[1] = description.arm[1].lower - 0.05  # contact pushes a joint past a limit: the sim does
    assert core.on_joint_state(100.0, near, 100.0) is None


def test_a_chunk_message_is_read_field_by_field():
    from ssm_vla_ros.chunk_messages import chunk_from_message

    chunk = chunk_from_message(valid_chunk())
    assert (chunk.stamp_s, chunk.horizon, chunk.action_dim, chunk.period_s) == (100.0, 10, 7, pytest.approx(0.1))
    assert chunk.actions.shape == (70,) and not any(math.isnan(v) for v in chunk.actions)


# --- the running nodes ---------------------------------------------------------------------------------------

def restamped(target: fm.Target, stamp) -> fm.Target:
    """The target's valid message stamped `stamp` (a builtin_interfaces/Time) everywhere it has a header."""
    import dataclasses

    def factory():
        msg = target.factory()
        for path, type_ in fm.leaf_fields(msg):
            if type_ == "builtin_interfaces/Time" and path.endswith("header.stamp"):
                fm.set_field(msg, path, stamp)
        return msg

    return dataclasses.replace(target, factory=factory)


def batch(stamp, per_target: int, seed: int = 0):
    """(topic, message) pairs: a seeded pick of each target's grid and combinations, restamped to now; huge
    sizes (tens of MB each) are left to the direct sweep."""
    import random

    topics = {"executor.action_chunk": STACK.action_chunk, "executor.joint_state": DRIVER.joint_states,
              "policy.observation": STACK.observation, "camera_ingest.rgb": camera_topic("scene", "rgb"),
              "camera_ingest.depth": camera_topic("scene", "depth")}
    out = []
    for name, topic in topics.items():
        target = restamped(TARGETS[name], stamp)
        cases = [c for c in fm.cases_of(target, seed, combos=20) if "huge" not in c.label]
        random.Random(seed).shuffle(cases)
        for case in cases[:per_target]:
            try:
                out.append((topic, fm.corrupted(target.factory, case)))
            except fm.Unrepresentable:
                continue
    random.Random(seed).shuffle(out)
    return out


class GoodDrivers:
    """The arm at home, stamped now, at 200 Hz; both cameras (rgb8, 16UC1 depth) at 10 Hz with the same stamp."""

    def __init__(self, node) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image, JointState

        self.node, self.ticks = node, 0
        self.state_pub = node.create_publisher(JointState, DRIVER.joint_states, 50)
        self.pubs = {c: {s: node.create_publisher(CameraInfo if s == "rgb_info" else Image, camera_topic(c, s),
                                                  qos_profile_sensor_data) for s in ("rgb", "depth", "rgb_info")}
                     for c in ("scene", "wrist")}
        self._types = (CameraInfo, Image, JointState)
        self.timer = node.create_timer(0.005, self._tick)

    def _tick(self) -> None:
        CameraInfo, Image, JointState = self._types
        state = JointState(name=list(DRIVER_JOINT_NAMES), position=[float(v) for v in HOME])
        state.header.stamp = self.node.get_clock().now().to_msg()
        self.state_pub.publish(state)
        self.ticks += 1
        if self.ticks % 20:
            return
        h, w = 48, 64
        for i, camera in enumerate(("scene", "wrist")):
            shade = (self.ticks // 20 * 7 + i) % 200  # frames differ: a repeated one is a frozen camera
            rgb = Image(height=h, width=w, encoding="rgb8", step=3 * w, data=bytes([shade]) * (3 * w * h))
            depth = Image(height=h, width=w, encoding="16UC1", step=2 * w,
                          data=np.full((h, w), 900, "<u2").tobytes())
            info = CameraInfo(height=h, width=w, k=[50.0, 0, 31.5, 0, 50.0, 23.5, 0, 0, 1],
                              p=[50.0, 0, 31.5, 0, 0, 50.0, 23.5, 0, 0, 0, 1, 0])
            for msg in (rgb, depth, info):
                msg.header.stamp, msg.header.frame_id = state.header.stamp, f"{camera}_camera_optical_frame"
            for stream, msg in (("rgb_info", info), ("rgb", rgb), ("depth", depth)):
                self.pubs[camera][stream].publish(msg)


@pytest.mark.ros
def test_a_swept_batch_of_bad_messages_leaves_the_nodes_alive_answering_and_the_commands_in_limits(
        processes, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_helpers import spin_until
    from sensor_msgs.msg import Image, JointState
    from ssm_vla_msgs.msg import ActionChunk, Observation, PolicyStatus
    from ssm_vla_policy.ament import find_executable
    from ssm_vla_policy.cli.eval_command import policy_for_graph
    from trajectory_msgs.msg import JointTrajectory

    checkpoint, size = policy_for_graph("ssm-vla-tiny-abc")
    drivers = GoodDrivers(ros_node)
    commands, observations, statuses, plans, diagnostics = [], [], [], [], []
    ros_node.create_subscription(JointState, DRIVER.joint_command, commands.append, 100)
    ros_node.create_subscription(Observation, STACK.observation, observations.append, 10)
    ros_node.create_subscription(PolicyStatus, STACK.policy_status, statuses.append, 100)
    ros_node.create_subscription(JointTrajectory, STACK.planned_trajectory, plans.append, 10)
    ros_node.create_subscription(DiagnosticArray, STACK.diagnostics, diagnostics.append, 50)
    pubs = {t: ros_node.create_publisher(kind, t, 50) for t, kind in (
        (STACK.action_chunk, ActionChunk), (DRIVER.joint_states, JointState), (STACK.observation, Observation),
        (camera_topic("scene", "rgb"), Image), (camera_topic("scene", "depth"), Image))}
    nodes = {
        "executor": processes.start([find_executable("ssm_vla_policy", "executor")]),
        "camera_ingest": processes.start([find_executable("ssm_vla_policy", "camera_ingest"), "--ros-args", "-p",
                                          f"output_width:={size}", "-p", f"output_height:={size}"]),
        "policy_node": processes.start([find_executable("ssm_vla_policy", "policy_node"), "--ros-args",
                                        "-p", f"checkpoint:={checkpoint}", "-p", f"camera_size:={size}",
                                        "-p", "threads:=1", "-p", "instruction:=lift the blue block"]),
    }
    running = (PolicyStatus.STATE_RUNNING,)
    assert spin_until(ros_node, lambda: len(commands) > 20 and len(observations) > 2
                      and any(s.state in running for s in statuses)
                      and all(p.get_subscription_count() for p in pubs.values()), 60), \
        ({n: p.poll() for n, p in nodes.items()}, len(commands), len(observations), {s.state for s in statuses},
         {t: p.get_subscription_count() for t, p in pubs.items()}, statuses[-1].message if statuses else "")
    now = ros_node.get_clock().now().to_msg()
    sent = batch(now, per_target=60)
    assert len(sent) >= 250
    for i, (topic, msg) in enumerate(sent):
        pubs[topic].publish(msg)
        if i % 25 == 0:
            spin_until(ros_node, lambda: False, 0.02)  # let the good streams and the answers through
    spin_until(ros_node, lambda: False, 1.0)

    assert {n: p.poll() for n, p in nodes.items()} == dict.fromkeys(nodes)  # all alive
    assert drivers.ticks > 200
    seen = (len(commands), len(observations), len(statuses), len(diagnostics))
    good = valid_chunk()  # a good chunk: the executor still plans
    good.header.stamp = ros_node.get_clock().now().to_msg()
    plans_before = len(plans)
    pubs[STACK.action_chunk].publish(good)
    assert spin_until(ros_node, lambda: len(plans) > plans_before and len(commands) > seen[0] + 50
                      and len(observations) > seen[1] + 3 and len(statuses) > seen[2] + 3
                      and len(diagnostics) > seen[3], 10), "a node stopped answering after the batch"
    limits = load_description()
    bad = []
    for command in commands:
        q = np.asarray(command.position, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)) or not all(
                lim.lower - 1e-6 <= v <= lim.upper + 1e-6 for lim, v in zip(limits.arm, q[:6])) or \
                not -1e-6 <= q[6] <= limits.gripper_max_opening + 1e-6:
            bad.append(q.tolist())
    assert bad == [], f"{len(bad)} of {len(commands)} commands non-finite or out of limits, first {bad[0]}"
