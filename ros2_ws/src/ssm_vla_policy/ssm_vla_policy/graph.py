"""The node graph of the stack, described once.

Both ways of starting it read this description: `launch/ssm_vla.launch.py` for `ros2 launch` on a
real Jazzy install, and `ssm-vla launch` / `ssm-vla demo`, which run the same nodes as supervised
processes where there is no launch system (the pip environment). ROS-free on purpose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ssm_vla.interface import DRIVER, DRIVER_PERIOD_S

PROFILES = ("sim", "robot")
SHIPPED_CELL_PARAMS = "robot.yaml"  # in the package's config/ directory
ROBOT_CONTROL_PRIORITY = 50
LOCKSTEP_STATE_SLOP_S = 1e-6  # stamps round-trip through integer nanoseconds  # SCHED_FIFO of the executor's control thread on the robot (if the system allows)


@dataclass(frozen=True)
class NodeSpec:
    """One node: what to run, under which name, with which parameters and remappings."""

    package: str
    executable: str
    name: str
    parameters: dict[str, Any] = field(default_factory=dict)
    remappings: tuple[tuple[str, str], ...] = ()
    # When a required node exits, the whole graph is stopped: an executor without a policy, or a
    # policy without an executor, must not keep running unnoticed.
    required: bool = True


@dataclass(frozen=True)
class Graph:
    profile: str
    nodes: tuple[NodeSpec, ...]
    # The robot cell's params file (workspace box, speed, cameras), passed to every node before the graph's own
    # parameters; a bare name is a file in ssm_vla_policy's installed config/ directory. "": none.
    cell_params: str = ""

    def node(self, name: str) -> NodeSpec:
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise KeyError(f"graph {self.profile!r} has no node {name!r}")


@dataclass(frozen=True)
class GraphOptions:
    """What a user chooses when starting the stack."""

    profile: str = "sim"  # "sim": PyBullet bridge stands in for the arm; "robot": the real Piper driver
    checkpoint: str = ""  # SSM-VLA checkpoint directory for the policy; empty: no actions
    device: str = "cpu"  # torch device of the policy
    instruction: str = ""  # instruction the policy starts with
    scene_variant: str = "A"  # sim only: scene variant of the task suite
    timing_mode: str = "realtime"  # sim only: "realtime", or "lockstep" (as fast as the graph answers)
    record: bool = False  # also start the episode recorder
    # sim only: the bridge's scripted expert answers observations in place of the policy node
    # (demonstrations for `ssm-vla collect`), with chunks in this action space
    expert_policy: bool = False
    action_space: str = "ee_delta@1"
    bag_dir: str = "bags"  # where the recorder writes
    # mcap chunk compression of the bags: rendered and real camera images shrink 5-10x with zstd
    # at a few ms per MB (docs/RECORDING.md)
    bag_compression: str = "zstd"
    # AgileX's stock launch remaps the driver's command input to /joint_states; set this when the
    # driver was started that way so the executor's commands reach it.
    stock_driver_launch: bool = False
    # Side of the square frames camera_ingest publishes (px); 0 = camera_ingest's own default. A policy
    # checkpoint states the size it was trained on, so collection and evaluation pass it here.
    camera_size: int = 0
    # sim lock-step only: sim seconds one inference costs. The chunk of a frame is published (and awaited by
    # the bridge) this long after the frame, whatever the machine: 50 ms is the tiny policy's measured p99 on
    # a 2-core CPU (30 ms, docs/BENCHMARKS.md) with margin, rounded to the 5 ms tick; less than a camera period.
    policy_latency_s: float = 0.05
    replan_every: int = 0  # observations between inferences; 0: the checkpoint's default (half its chunk)
    publish_visual_cot: bool = False
    # sim evaluation: the policy takes each subtask's instruction from the bridge's episode status (no race with
    # the instruction topic, so a lock-step run repeats exactly)
    instruction_from_episode: bool = False
    # the flow head's starting noise: "zero" (11/20 against 3/20 sampled on variant B's tuning seeds) or "sampled"
    flow_noise: str = "zero"
    policy_threads: int = 0  # torch threads of the policy; 0: torch's default
    aggregation: str = ""  # how the executor combines overlapping chunks (replace, temporal_ensemble, first_k); "": its default
    tool_orientation: str = ""  # the executor's: free, or top_down (each row's tilt taken out); "": its default
    # the robot cell's params file (config/robot.yaml explains it); empty: the shipped robot.yaml for the robot
    # profile, none for the sim (whose cell is the code's defaults, which robot.yaml ships)
    cell_params: str = ""
    # the robot model on the graph (robot_description, /tf, /tf_static) for RViz and Foxglove: the robot_state
    # node. Evaluation, collection and fault runs leave it out: nothing in them reads it.
    robot_model: bool = True


def build_graph(options: GraphOptions | None = None) -> Graph:
    """The nodes to start for `options`, in start order (hardware side first, policy last)."""
    options = options or GraphOptions()
    if options.profile not in PROFILES:
        raise ValueError(f"unknown graph profile {options.profile!r}; expected one of {', '.join(PROFILES)}")

    if options.timing_mode not in ("realtime", "lockstep"):
        raise ValueError(f"unknown timing mode {options.timing_mode!r}; expected realtime or lockstep")

    nodes: list[NodeSpec] = []
    # In simulation the bridge publishes /clock and everything else runs on sim time.
    sim_time = {"use_sim_time": True} if options.profile == "sim" else {}
    if options.expert_policy and options.profile != "sim":
        raise ValueError("the scripted expert policy needs the sim profile: it reads the simulator's state")
    if options.profile == "sim":
        bridge = {"scene_variant": options.scene_variant, "timing_mode": options.timing_mode}
        if options.timing_mode == "lockstep":
            # Sim time waits for every executor command, and for the policy's answer to every frame
            # (when there is a policy that answers: no checkpoint means no actions), a chunk counting once the
            # executor confirms it has it; the policy node also acknowledges each episode and subtask start
            # before the bridge sends it a frame of it.
            answers = options.expert_policy or bool(options.checkpoint)
            streams = ["joint_command"] + (["action_chunk", "chunk_receipt"] if answers else [])
            if options.checkpoint and not options.expert_policy:
                streams.append("episode")
            bridge["lockstep_wait_for"] = ",".join(streams)
            if options.checkpoint and not options.expert_policy:
                bridge["lockstep_policy_latency_s"] = options.policy_latency_s
        if options.expert_policy:
            bridge.update(expert_policy=True, expert_action_space=options.action_space)
        nodes.append(NodeSpec("piper_sim_bridge", "sim_bridge", "piper_sim_bridge", bridge))
    if options.camera_size < 0:
        raise ValueError(f"camera_size must be >= 0 (0 = camera_ingest's default), got {options.camera_size}")
    lockstep = options.profile == "sim" and options.timing_mode == "lockstep"
    ingest = dict(sim_time)
    if lockstep:  # frames carry their tick's stamp: wait for that tick's state (no race between the two topics)
        ingest["state_slop_s"] = LOCKSTEP_STATE_SLOP_S
    if options.camera_size:
        ingest.update(output_width=options.camera_size, output_height=options.camera_size)
    nodes.append(NodeSpec("ssm_vla_policy", "camera_ingest", "camera_ingest", ingest))
    executor_remaps: tuple[tuple[str, str], ...] = ()
    if options.profile == "robot" and options.stock_driver_launch:
        executor_remaps = ((DRIVER.joint_command, "/joint_states"),)
    # The sim arm is enabled by the executor; a real one is enabled by its operator.
    executor_parameters = {**sim_time, "auto_enable": True} if options.profile == "sim" else {}
    # Lock-step needs a command per tick, stamped with it; otherwise the 200 Hz control thread keeps
    # the command stream steady whatever the driver's jitter (docs/EXECUTION.md, "Timing").
    executor_parameters["cycle_trigger"] = "joint_state" if lockstep else "timer"
    if lockstep and (options.expert_policy or options.checkpoint):
        # A chunk takes effect two ticks after the tick the bridge awaited it in. The bridge leaves that tick
        # only once the executor has confirmed the chunk (chunk_receipt), so it is queued before the next
        # state; the same command stream on every run, whatever the machine's load.
        latency = 0.0 if options.expert_policy else options.policy_latency_s
        executor_parameters["lockstep_chunk_delay_s"] = round(latency + 2 * DRIVER_PERIOD_S, 6)
    if options.aggregation:
        executor_parameters["aggregation"] = options.aggregation
    if options.tool_orientation:
        executor_parameters["tool_orientation"] = options.tool_orientation
    if options.profile == "robot":
        executor_parameters["realtime_priority"] = ROBOT_CONTROL_PRIORITY
    nodes.append(NodeSpec("ssm_vla_policy", "executor", "executor", executor_parameters, remappings=executor_remaps))
    if options.robot_model:
        # Not required: a viewer's frame tree going away must not stop the arm's graph.
        nodes.append(NodeSpec("ssm_vla_policy", "robot_state", "robot_state", dict(sim_time), required=False))
    if options.record:
        recorder = {"output_dir": options.bag_dir, "compression": options.bag_compression, **sim_time}
        nodes.append(NodeSpec("ssm_vla_policy", "recorder", "recorder", recorder))
    if not options.expert_policy:
        policy = {"checkpoint": options.checkpoint, "device": options.device, "instruction": options.instruction,
                  "replan_every": options.replan_every, "publish_visual_cot": options.publish_visual_cot,
                  "threads": options.policy_threads, "flow_noise": options.flow_noise, **sim_time}
        if options.instruction_from_episode:
            policy["instruction_from_episode"] = True
        if options.camera_size:
            policy["camera_size"] = options.camera_size  # what camera_ingest publishes, checked against the checkpoint
        if lockstep and options.checkpoint:
            policy["lockstep_latency_s"] = options.policy_latency_s
        nodes.append(NodeSpec("ssm_vla_policy", "policy_node", "policy", policy))
    cell = options.cell_params or (SHIPPED_CELL_PARAMS if options.profile == "robot" else "")
    return Graph(options.profile, tuple(nodes), cell)


def ros_arguments(spec: NodeSpec, params_file: str | None = None, cell_params: str | None = None) -> list[str]:
    """The `--ros-args ...` that give an executable the node's name, parameters and remappings. The cell's
    params file comes first: ROS applies params files in order, so the graph's own parameters win."""
    args = ["--ros-args", "-r", f"__node:={spec.name}"]
    if cell_params:
        args += ["--params-file", cell_params]
    if params_file is not None and spec.parameters:
        args += ["--params-file", params_file]
    for source, target in spec.remappings:
        args += ["-r", f"{source}:={target}"]
    return args


def parameters_document(graph: Graph) -> dict[str, Any]:
    """Parameters of every node in ROS 2 params-file form ({node: {ros__parameters: {...}}})."""
    return {spec.name: {"ros__parameters": dict(spec.parameters)} for spec in graph.nodes if spec.parameters}
