"""Every ROS parameter of this package's nodes, declared once: one frozen dataclass per node, each field a
parameter (default, description, range, read-only) through `ssm_vla.config.param`. A field that sets a config
mirrors that config's field, so its default and range stay where the config enforces them. The nodes declare
from these (`node_runtime.declare_parameters`), and docs/PARAMETERS.md is generated from them
(`ssm-vla graph --params`). ROS-free, so tools and tests read them without a graph."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib.metadata import entry_points

from ssm_vla.config import mirror, param

from ssm_vla_policy.execution.executor_core import SLOWEST_COMMAND_PERIOD_S, ExecutorConfig
from ssm_vla_policy.execution.safety import SafetyConfig, WorkspaceBox
from ssm_vla_policy.execution.trajectory import CONTROL_PERIOD_S
from ssm_vla_policy.recorded_topics import STACK_TOPICS
from ssm_vla_policy.observation.config import IngestConfig

CYCLE_TRIGGERS = ("joint_state", "timer")
FLOW_NOISE = ("zero", "sampled")
COMPRESSIONS = ("none", "zstd")
_INGEST = IngestConfig()


@dataclass(frozen=True)
class WorkspaceParameters:
    """The workspace box, for the two nodes that keep to it (the executor refuses and stops, the policy keeps its
    chunks inside): the same parameters, so one params-file section (`/**`) sets both."""

    workspace_x: tuple[float, float] = mirror(WorkspaceBox, "x")
    workspace_y: tuple[float, float] = mirror(WorkspaceBox, "y")
    workspace_z_min: float = mirror(WorkspaceBox, "z_min")
    workspace_z_max: float = mirror(WorkspaceBox, "z_max")

    def workspace(self) -> WorkspaceBox:
        return WorkspaceBox(x=tuple(self.workspace_x), y=tuple(self.workspace_y), z_min=self.workspace_z_min,
                            z_max=self.workspace_z_max)


_SAFETY_FIELDS = tuple(f.name for f in dataclasses.fields(SafetyConfig) if f.name != "workspace")


@dataclass(frozen=True)
class ExecutorParameters(WorkspaceParameters):
    joint_margin_rad: float = mirror(SafetyConfig, "joint_margin_rad")
    limit_tolerance_rad: float = mirror(SafetyConfig, "limit_tolerance_rad")
    velocity_scale: float = mirror(SafetyConfig, "velocity_scale")
    max_step_rad: float = mirror(SafetyConfig, "max_step_rad")
    max_tracking_error_rad: float = mirror(SafetyConfig, "max_tracking_error_rad")
    workspace_tolerance_m: float = mirror(SafetyConfig, "workspace_tolerance_m")
    chunk_timeout_s: float = mirror(SafetyConfig, "chunk_timeout_s")
    state_timeout_s: float = mirror(SafetyConfig, "state_timeout_s")
    dry_run: bool = mirror(SafetyConfig, "dry_run")
    command_rate_hz: float = param(
        1.0 / CONTROL_PERIOD_S, "Joint commands per second (timer trigger): the driver's 200 Hz, or what a slower "
        "driver takes (AgileX's at INFO log level passes ~110 Hz).", bounds=(1.0 / SLOWEST_COMMAND_PERIOD_S, 1000.0))
    aggregation: str = mirror(ExecutorConfig, "aggregation")
    first_k: int = mirror(ExecutorConfig, "first_k")
    ensemble_decay: float = mirror(ExecutorConfig, "ensemble_decay")
    max_chunk_age_s: float = mirror(ExecutorConfig, "max_chunk_age_s")
    ik_reach_position_m: float = mirror(ExecutorConfig, "ik_reach_position_m")
    ik_reach_rotation_rad: float = mirror(ExecutorConfig, "ik_reach_rotation_rad")
    tool_orientation: str = mirror(ExecutorConfig, "tool_orientation")
    driver_target_wait_s: float = mirror(ExecutorConfig, "driver_target_wait_s")
    cycle_trigger: str = param(
        "joint_state", "What runs a control cycle: 'joint_state' (each driver state, 200 Hz; needed for lock-step "
        "sim) or 'timer' (a 200 Hz control thread on absolute deadlines).", choices=CYCLE_TRIGGERS)
    realtime_priority: int = param(
        0, "timer trigger: SCHED_FIFO priority of the control thread (1..99; 0: normal). Needs CAP_SYS_NICE or an "
        "rtprio limit; refused, the thread runs at normal priority.", bounds=(0, 99))
    lockstep_chunk_delay_s: float = param(
        -1.0, "Lock-step sim only (cycle_trigger joint_state): a chunk takes effect at the first cycle at least this "
        "long after its stamp (the policy's sim latency + one tick), whichever callback ran first; < 0: at once.")
    auto_enable: bool = param(False, "Enable the driver once, when its joint states arrive and it listens on "
                                     "enable_flag (sim; on a real arm, enable it by hand).")

    def __post_init__(self) -> None:
        if self.cycle_trigger == "joint_state" and abs(self.command_rate_hz * CONTROL_PERIOD_S - 1.0) > 1e-9:
            raise ValueError(f"command_rate_hz {self.command_rate_hz:g} needs cycle_trigger timer: with joint_state "
                             f"every driver state ({1.0 / CONTROL_PERIOD_S:g} Hz) runs a cycle")
        if self.lockstep_chunk_delay_s >= 0 and self.cycle_trigger != "joint_state":
            raise ValueError("lockstep_chunk_delay_s needs cycle_trigger joint_state (cycles on sim ticks)")

    def executor_config(self) -> ExecutorConfig:
        """The executor's typed config (raises ConfigError or ValueError naming a value it refuses)."""
        safety = SafetyConfig(workspace=self.workspace(), **{name: getattr(self, name) for name in _SAFETY_FIELDS})
        return ExecutorConfig(command_period_s=1.0 / self.command_rate_hz, aggregation=self.aggregation,
                              first_k=self.first_k, ensemble_decay=self.ensemble_decay,
                              max_chunk_age_s=self.max_chunk_age_s, ik_reach_position_m=self.ik_reach_position_m,
                              ik_reach_rotation_rad=self.ik_reach_rotation_rad,
                              tool_orientation=self.tool_orientation,
                              driver_target_wait_s=self.driver_target_wait_s, velocity_scale=safety.velocity_scale,
                              safety=safety)


@dataclass(frozen=True)
class CameraIngestParameters(IngestConfig):
    instruction: str = param("", "Instruction in force at start (the instruction topic and set_instruction service "
                                 "change it).")


@dataclass(frozen=True)
class PolicyParameters(WorkspaceParameters):
    checkpoint: str = param("", "SSM-VLA run or checkpoint directory, or the name of a bundled policy "
                                "(models/pretrained); empty: no model, no actions.")
    device: str = param("cpu", "Torch device for inference: cpu, cuda or cuda:N.")
    replan_every: int = param(0, "Observations (control steps) between inferences; 0: half the checkpoint's chunk "
                                 "horizon.", bounds=(0, 1000))
    publish_visual_cot: bool = param(False, "Also publish VisualCoT's predicted next frame (rgb8 and 32FC1).")
    threads: int = param(0, "Torch CPU threads for inference; 0: torch's default.", bounds=(0, 1024))
    compile: bool = param(False, "Run the flow head under torch.compile (slow first call).")
    camera_size: int = param(_INGEST.output_width, "Side of the square frames camera_ingest publishes (px); the "
                                                   "checkpoint must have been trained on it. 0: not checked.",
                             bounds=(0, 4096))
    observation_period_s: float = param(
        1.0 / _INGEST.rate_hz, "Seconds between Observations (camera_ingest's rate); the checkpoint's history and "
        "chunk rows must be this far apart. 0: not checked.", bounds=(0.0, 10.0))
    flow_noise: str = param(
        "zero", "Start of the flow head's Euler integration: 'zero' (deterministic; chosen on variant B, "
        "docs/EVALUATION.md) or 'sampled' (Gaussian, seeded by the sim episode and time).", choices=FLOW_NOISE)
    lockstep_latency_s: float = param(
        0.0, "Lock-step sim only: sim seconds an inference takes; a chunk is published once the clock reaches its "
        "observation's stamp plus this. 0: as soon as it is ready.", bounds=(0.0, 10.0))
    instruction: str = param("", "Instruction to start with; the service and topic replace it. Empty: the "
                                 "observations' own instruction.")
    instruction_from_episode: bool = param(
        False, "Sim evaluation: take each subtask's instruction from episode_status as the bridge switches subtasks "
        "(the same sim tick on every run); the instruction topic and service are then ignored.")
    status_period_s: float = param(1.0, "Seconds between periodic PolicyStatus messages.", bounds=(0.01, 3600.0))
    autostart: bool = param(
        True, "Configure (load and warm up the checkpoint) and activate at start-up. False: start unconfigured and "
        "wait for lifecycle transitions (configure, activate, deactivate, cleanup on ~/change_state).")
    max_observation_age_s: float = param(0.5, "Observations older than this (s) count as stale in diagnostics.",
                                         bounds=(0.001, 60.0))


@dataclass(frozen=True)
class RecorderParameters:
    output_dir: str = param("bags", "Directory the episode bags are written to.")
    topics: tuple[str, ...] = param(tuple(STACK_TOPICS), "Topics to record: a name from the stack's set, or "
                                                     "'name=package/msg/Type' for any other.")
    record_cameras: bool = param(False, "Also record each camera's raw colour, depth and camera_info topics "
                                        "(large).")
    compression: str = param("none", "mcap chunk compression: 'none' or 'zstd' (smaller bags, more CPU).",
                             choices=COMPRESSIONS)
    flush_period_s: float = param(1.0, "Seconds between flushes to disk: at most this much is lost on a SIGKILL.",
                                  bounds=(0.01, 3600.0))
    queue_depth: int = param(1000, "Subscription queue depth of the non-camera topics.", bounds=(1, 1_000_000))
    camera_queue_depth: int = param(30, "Subscription queue depth of the camera topics.", bounds=(1, 10_000))


@dataclass(frozen=True)
class RobotStateParameters:
    publish_rate_hz: float = param(50.0, "Most /tf messages per second (the driver's joint states come at 200 Hz).",
                                   bounds=(1.0, 1000.0))
    frame_prefix: str = param("", "Prefix of every frame name, as robot_state_publisher's.")


# Node name (as the graph names it) -> its parameters.
NODE_PARAMETERS: dict[str, type] = {
    "camera_ingest": CameraIngestParameters,
    "executor": ExecutorParameters,
    "robot_state": RobotStateParameters,
    "recorder": RecorderParameters,
    "policy": PolicyParameters,
}

ENTRY_POINT_GROUP = "ssm_vla.node_parameters"  # each package registers its NODE_PARAMETERS here (setup.py)


def installed_node_parameters() -> dict[str, type]:
    """{node name: parameters dataclass} of every installed package that registers its nodes' parameters, so the
    simulator's appear where it is installed without this package importing it."""
    found: dict[str, type] = {}
    for point in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda p: p.name):
        found.update(point.load())
    return found
