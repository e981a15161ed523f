"""policy_node with a small SSM-VLA checkpoint trained in the test: chunks, refusals, pause, and a kill mid-run."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from bridge_helpers import start_bridge
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from ros_helpers import spin_until
from sensor_msgs.msg import Image, JointState
from ssm_vla.interface import DRIVER_JOINT_NAMES, STACK
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla_msgs.msg import ActionChunk, CameraFrame, LatentPlan, Observation, PolicyStatus
from ssm_vla_policy.ament import find_executable
from ssm_vla_ros.node_runtime import to_time
from std_msgs.msg import String
from std_srvs.srv import SetBool
from vla_helpers import small_lam, small_vla, synthetic_dataset

pytestmark = pytest.mark.ros
POLICY = find_executable("ssm_vla_policy", "policy_node")
INGEST = find_executable("ssm_vla_policy", "camera_ingest")
EXECUTOR = find_executable("ssm_vla_policy", "executor")
SIZE = 64  # the synthetic bags' camera size: what the test checkpoint was trained on


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy_node")
    data = synthetic_dataset(root)
    lam = small_lam(data, root / "lam")
    return small_vla(data, root / "vla", lam, steps=2).run_dir


def observation(stamp_s: float, size: int = SIZE, arm=HOME_ARM_POSITIONS, instruction: str = "") -> Observation:
    msg = Observation(instruction=instruction)
    msg.header.stamp, msg.header.frame_id = to_time(stamp_s), "base_link"
    rng = np.random.default_rng(int(stamp_s * 10))
    for name in ("scene", "wrist"):
        rgb = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
        frame = CameraFrame(name=name, rgb=Image(height=size, width=size, encoding="rgb8", step=3 * size,
                                                 data=rgb.tobytes()))
        frame.rgb.header.stamp = msg.header.stamp
        msg.cameras.append(frame)
    msg.joint_state = JointState(name=list(DRIVER_JOINT_NAMES), position=[*map(float, arm), 0.04])
    msg.joint_state.header.stamp = msg.header.stamp
    return msg


class PolicyProbe:
    """What the node publishes, and a way to feed it observations."""

    def __init__(self, node):
        self.node = node
        self.chunks: list[ActionChunk] = []
        self.plans: list[LatentPlan] = []
        self.statuses: list[PolicyStatus] = []
        self.cot: list[Image] = []
        self.diagnostics: list[DiagnosticArray] = []
        node.create_subscription(ActionChunk, STACK.action_chunk, self.chunks.append, 50)
        node.create_subscription(LatentPlan, STACK.latent_plan, self.plans.append, 50)
        node.create_subscription(PolicyStatus, STACK.policy_status, self.statuses.append, 100)
        node.create_subscription(Image, STACK.visual_cot_rgb, self.cot.append, 10)
        node.create_subscription(DiagnosticArray, STACK.diagnostics, self.diagnostics.append, 50)
        self.observations = node.create_publisher(Observation, STACK.observation, 10)
        self.stamp = 100.0

    def wait_ready(self, timeout_s: float = 60.0) -> bool:
        ready = (PolicyStatus.STATE_READY, PolicyStatus.STATE_RUNNING)
        return spin_until(self.node, lambda: any(s.state in ready for s in self.statuses)
                          and self.observations.get_subscription_count() > 0, timeout_s)

    def send(self, **kwargs) -> Observation:
        """One observation, a control period after the last, and wait until the node is done with it."""
        self.stamp += 0.1
        msg = observation(self.stamp, **kwargs)
        self.observations.publish(msg)
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert spin_until(self.node, lambda: any((s.observation_stamp.sec, s.observation_stamp.nanosec) == stamp
                                                 for s in self.statuses), 20), "the node never answered"
        spin_until(self.node, lambda: False, 0.1)  # what was published with the answer arrives
        return msg

    def diagnostic(self, name: str):
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == name:
                    return status
        return None


def start_policy(processes, checkpoint, *params: str):
    args = [POLICY, "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", f"camera_size:={SIZE}",
            "-p", "threads:=1", "-p", "instruction:=lift the blue block", *[a for p in params for a in ("-p", p)]]
    return processes.start(args)


@pytest.fixture
def probe(ros_node):
    return PolicyProbe(ros_node)


def test_a_valid_observation_gives_a_chunk_stamped_with_it_and_a_latent_plan(processes, probe, checkpoint):
    start_policy(processes, checkpoint, "replan_every:=1", "publish_visual_cot:=true")
    assert probe.wait_ready()
    sent = probe.send()
    assert len(probe.chunks) == 1
    chunk = probe.chunks[0]
    assert chunk.header.stamp == sent.header.stamp  # ee_delta@1 is relative to this observation's state
    assert (chunk.action_space, chunk.horizon, chunk.action_dim) == ("ee_delta@1", 10, 7)
    actions = np.asarray(chunk.actions).reshape(10, 7)
    assert np.all(np.isfinite(actions))
    assert {t.stage for t in chunk.timing} >= {"wait", "encode", "trunk", "head"}
    assert all(t.duration_s >= 0 for t in chunk.timing)
    plan = probe.plans[0]
    assert plan.header.stamp == sent.header.stamp and plan.codebook_size == 32
    assert len(plan.tokens) == plan.num_keyframes * plan.tokens_per_keyframe > 0
    assert all(0 <= t < 32 for t in plan.tokens) and all(0 < p <= 1 for p in plan.token_probability)
    assert probe.cot and probe.cot[-1].encoding == "rgb8" and probe.cot[-1].header.stamp == sent.header.stamp
    assert probe.statuses[-1].state == PolicyStatus.STATE_RUNNING and probe.statuses[-1].chunks_published == 1


def test_replanning_every_third_observation_passes_over_the_others(processes, probe, checkpoint):
    start_policy(processes, checkpoint, "replan_every:=3")
    assert probe.wait_ready()
    sent = [probe.send() for _ in range(7)]
    assert [c.header.stamp for c in probe.chunks] == [sent[i].header.stamp for i in (0, 3, 6)]


def test_an_observation_sent_again_while_its_chunk_is_computed_is_not_answered_before_the_chunk(
        processes, probe, checkpoint):
    # A lock-step sim re-sends a frame while it waits; answering the copy let it step on before the chunk existed.
    start_policy(processes, checkpoint, "replan_every:=1", "publish_visual_cot:=true")
    assert probe.wait_ready()
    msg = observation(200.0)
    for _ in range(5):
        probe.observations.publish(msg)
        time.sleep(0.002)
    stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert spin_until(probe.node, lambda: any(c.header.stamp == msg.header.stamp for c in probe.chunks), 20)
    spin_until(probe.node, lambda: False, 0.3)
    answered = [s for s in probe.statuses if (s.observation_stamp.sec, s.observation_stamp.nanosec) == stamp]
    assert answered and all((s.chunk_stamp.sec, s.chunk_stamp.nanosec) == stamp for s in answered)
    assert len(probe.chunks) == 1  # the copies computed nothing


def test_a_checkpoint_trained_on_other_frames_is_refused_at_startup_naming_the_field(processes, checkpoint):
    proc = processes.start([POLICY, "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", "camera_size:=128"])
    assert proc.wait(60) == 2
    err = proc.stderr.read()
    assert "camera_size" in err and "64" in err and "128" in err, err


def test_a_missing_checkpoint_is_refused_at_startup_naming_it(processes, tmp_path):
    proc = processes.start([POLICY, "--ros-args", "-p", f"checkpoint:={tmp_path / 'nothing'}"])
    assert proc.wait(60) == 2
    assert str(tmp_path / "nothing") in proc.stderr.read()


def test_a_bad_value_of_a_parameter_is_one_line_and_exit_2(processes, checkpoint):
    proc = processes.start([POLICY, "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", "device:=tpu"])
    assert proc.wait(60) == 2
    assert "device must be cpu, cuda or cuda:N" in proc.stderr.read()


@pytest.mark.parametrize("bad", [{"size": 32}, {"arm": [float("nan")] * 6}], ids=["wrong_size", "nan_joint"])
def test_a_bad_observation_gives_no_chunk_an_error_status_and_the_node_goes_on(processes, probe, checkpoint, bad):
    start_policy(processes, checkpoint, "replan_every:=1")
    assert probe.wait_ready()
    probe.send(**bad)
    assert probe.chunks == []
    status = probe.statuses[-1]
    assert status.state == PolicyStatus.STATE_ERROR
    assert ("32x32" in status.message) if "size" in bad else ("NaN" in status.message), status.message
    assert spin_until(probe.node, lambda: (d := probe.diagnostic("policy: inference")) is not None
                      and {kv.key: kv.value for kv in d.values}.get("errors") == "1", 5)
    probe.send()  # a good one again: the node kept running
    assert len(probe.chunks) == 1 and probe.statuses[-1].state == PolicyStatus.STATE_RUNNING


def test_pause_stops_chunks_and_resume_brings_them_back(processes, probe, checkpoint):
    start_policy(processes, checkpoint, "replan_every:=1")
    assert probe.wait_ready()
    pause = probe.node.create_client(SetBool, STACK.pause_policy_service)
    assert pause.wait_for_service(timeout_sec=10)

    def call(data: bool):
        future = pause.call_async(SetBool.Request(data=data))
        assert spin_until(probe.node, future.done, 10) and future.result().success

    call(True)
    probe.send()
    probe.send()
    assert probe.chunks == [] and probe.statuses[-1].state == PolicyStatus.STATE_PAUSED
    call(False)
    probe.send()
    assert len(probe.chunks) == 1


class Lifecycle:
    """The policy node's lifecycle services, as a lifecycle manager (or `ros2 lifecycle set`) calls them."""

    def __init__(self, node):
        self.node = node
        self.change = node.create_client(ChangeState, "/policy/change_state")
        self.get = node.create_client(GetState, "/policy/get_state")
        # As long as wait_ready: the node imports torch before it joins the graph, which a loaded machine slows
        assert self.change.wait_for_service(timeout_sec=60) and self.get.wait_for_service(timeout_sec=60), \
            "the policy node's lifecycle services did not appear"

    def _call(self, client, request):
        future = client.call_async(request)
        assert spin_until(self.node, future.done, 60), "no answer from the lifecycle service"
        return future.result()

    def set(self, transition: int) -> bool:
        return self._call(self.change, ChangeState.Request(transition=Transition(id=transition))).success

    def state(self) -> int:
        return self._call(self.get, GetState.Request()).current_state.id


def test_without_autostart_the_node_waits_unconfigured_and_configure_then_activate_start_the_chunks(
        processes, probe, checkpoint):
    start_policy(processes, checkpoint, "replan_every:=1", "autostart:=false")
    lifecycle = Lifecycle(probe.node)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert spin_until(probe.node, lambda: probe.statuses and probe.statuses[-1].state == PolicyStatus.STATE_IDLE, 10)
    assert lifecycle.set(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
    probe.send()  # configured, not active: answered without a chunk
    assert probe.chunks == [] and probe.statuses[-1].state == PolicyStatus.STATE_PAUSED
    assert lifecycle.set(Transition.TRANSITION_ACTIVATE)
    sent = probe.send()
    assert [c.header.stamp for c in probe.chunks] == [sent.header.stamp]


def test_deactivate_stops_the_chunks_and_cleanup_unloads_the_checkpoint(processes, probe, checkpoint):
    start_policy(processes, checkpoint, "replan_every:=1")
    assert probe.wait_ready()
    lifecycle = Lifecycle(probe.node)
    assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE  # autostart
    probe.send()
    assert len(probe.chunks) == 1
    assert lifecycle.set(Transition.TRANSITION_DEACTIVATE)
    probe.send()
    probe.send()
    assert len(probe.chunks) == 1 and probe.statuses[-1].state == PolicyStatus.STATE_PAUSED
    assert lifecycle.set(Transition.TRANSITION_CLEANUP)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert spin_until(probe.node, lambda: probe.statuses[-1].state == PolicyStatus.STATE_IDLE, 10)
    assert lifecycle.set(Transition.TRANSITION_CONFIGURE) and lifecycle.set(Transition.TRANSITION_ACTIVATE)
    probe.send()  # loaded again from the same checkpoint
    assert len(probe.chunks) == 2


def test_a_failed_configure_leaves_the_node_unconfigured_running_and_saying_why(processes, probe, tmp_path):
    missing = tmp_path / "nothing"
    proc = processes.start([POLICY, "--ros-args", "-p", f"checkpoint:={missing}", "-p", "autostart:=false"])
    lifecycle = Lifecycle(probe.node)
    assert not lifecycle.set(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED and proc.poll() is None
    assert spin_until(probe.node, lambda: probe.statuses and probe.statuses[-1].state == PolicyStatus.STATE_ERROR, 10)
    assert str(missing) in probe.statuses[-1].message


def test_a_new_instruction_clears_the_history(processes, probe, checkpoint):
    start_policy(processes, checkpoint, "replan_every:=4")
    assert probe.wait_ready()
    probe.send()
    probe.send()
    say = probe.node.create_publisher(String, STACK.instruction, 10)
    assert spin_until(probe.node, lambda: say.get_subscription_count() > 0, 10)
    say.publish(String(data="open the drawer"))
    assert spin_until(probe.node, lambda: probe.statuses[-1].instruction == "open the drawer", 10)
    third = probe.send()  # not the 4th since the last inference: the first since the reset, so answered at once
    assert [c.header.stamp for c in probe.chunks][-1] == third.header.stamp


def test_killing_the_policy_mid_run_leaves_the_executor_holding(processes, ros_node, checkpoint):
    start_bridge(processes, "policy_kill_bridge", timing_mode="realtime", camera_width=SIZE, camera_height=SIZE)
    processes.start([INGEST, "--ros-args", "-p", "use_sim_time:=true", "-p", f"output_width:={SIZE}",
                     "-p", f"output_height:={SIZE}"])
    processes.start([EXECUTOR, "--ros-args", "-p", "use_sim_time:=true", "-p", "auto_enable:=true",
                     "-p", "cycle_trigger:=timer"])
    policy = start_policy(processes, checkpoint, "use_sim_time:=true", "replan_every:=2")
    motion: list[str] = []
    chunks: list[ActionChunk] = []
    ros_node.create_subscription(ActionChunk, STACK.action_chunk, chunks.append, 50)
    ros_node.create_subscription(DiagnosticArray, STACK.diagnostics, lambda m: motion.extend(
        s.message for s in m.status if s.name == "executor: motion"), 20)
    assert spin_until(ros_node, lambda: len(chunks) >= 3 and motion and motion[-1].startswith("tracking"), 90), \
        (len(chunks), motion[-3:])
    policy.send_signal(signal.SIGKILL)
    policy.wait(10)
    killed_at = len(motion)
    # holding (the chunk watchdog), or idle when a loaded machine made the states late meanwhile: not tracking
    assert spin_until(ros_node, lambda: any(m.startswith(("holding", "idle")) for m in motion[killed_at:]), 10), \
        motion[-3:]
    time.sleep(1.5)
    spin_until(ros_node, lambda: False, 1.5)
    # The rest of the last chunk may still be followed (a loaded machine reports it late); once held, it stays held.
    after = motion[killed_at:]
    first_stop = next(i for i, m in enumerate(after) if m.startswith(("holding", "idle")))
    assert all(not m.startswith("tracking") for m in after[first_stop:]), after
