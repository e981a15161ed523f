"""The sim bridge's ROS parameters, declared once (`ssm_vla.config.param`): the node declares from this
dataclass and docs/PARAMETERS.md is generated from it. The `fault_*` parameters are the run-time ones, applied by
the node's set-parameters callback (tests inject driver faults with them)."""

from __future__ import annotations

from dataclasses import dataclass

from ssm_vla.config import param
from ssm_vla.interface import DRIVER

from piper_sim_bridge.driver_interface import JOINT_STATE_FAULTS
from piper_sim_bridge.episodes import START_POSES
from piper_sim_bridge.world import DEFAULT_CAMERAS

TIMING_MODES = ("realtime", "lockstep")


@dataclass(frozen=True)
class SimBridgeParameters:
    scene_variant: str = param("A", "Scene variant to start in: A, B, C (train) or D (test).")
    timing_mode: str = param("realtime", "'realtime' or 'lockstep' (as fast as the graph answers).",
                             choices=TIMING_MODES)
    lockstep_wait_for: str = param(
        "", "Comma-separated streams lock-step waits for: joint_command (every tick), action_chunk (every camera "
        "frame), chunk_receipt (with action_chunk: a frame answered with a chunk waits until the executor has it), "
        "episode (the policy's acknowledgement of each episode and subtask start). Empty: free-running.")
    lockstep_warn_after_s: float = param(5.0, "Warn when a lock-step wait exceeds this (wall s).",
                                         bounds=(0.1, 3600.0))
    lockstep_policy_latency_s: float = param(
        0.0, "Sim time a policy answer takes in lock-step: a frame's action chunk is awaited before sim time passes "
        "frame time + this (0: before leaving the frame's tick). Less than one camera period.")
    cameras: tuple[str, ...] = param(tuple(c.name for c in DEFAULT_CAMERAS), "Cameras to render and publish.")
    camera_width: int = param(128, "Camera image width in pixels.", bounds=(8, 2048))
    camera_height: int = param(128, "Camera image height in pixels.", bounds=(8, 2048))
    camera_rate_hz: float = param(10.0, "Camera frame rate in sim time (divides 200 Hz).")
    episode_tasks: str = param("put_ball_in_box", "Comma-separated task chain of the first episode (empty: a random "
                                                  "5-task chain).")
    episode_seed: int = param(0, "Seed of the first episode.", bounds=(0, 2**31 - 1))
    start_enabled: bool = param(False, "Start with the arm enabled (the real one starts disabled).")
    start_pose: str = param("home", "Arm pose every episode starts in: 'home' (as the demonstrations) or 'rest' (the "
                                    "power-on rest pose, all joints at 0 rad, on joint2's and joint3's limits).",
                            choices=tuple(START_POSES))
    fault_arm_status: int = param(0, "Tests: arm_status code to report (0 normal, 1 e-stop, 7 collision, ...: "
                                     "firmware_status.py).", bounds=(0, 255), run_time=True)
    fault_err_code: int = param(0, "Tests: err_code to report.", bounds=(0, 65535), run_time=True)
    fault_ctrl_mode: int = param(-1, "Tests: ctrl_mode to report (-1: the sim's own; 2 teach, 3 Ethernet, ...).",
                                 bounds=(-1, 255), run_time=True)
    fault_angle_limit_joints: str = param("", "Tests: joints (1..6, comma-separated) to flag at an angle limit.",
                                          run_time=True)
    fault_communication_joints: str = param("", "Tests: joints (1..6, comma-separated) to flag with a communication "
                                                "error.", run_time=True)
    fault_joint_states: str = param(
        "", f"Tests: a failing driver or cable on {DRIVER.joint_states}: "
        f"{', '.join(repr(k) for k in JOINT_STATE_FAULTS)} (nothing, none published, NaN position, joint left out).",
        choices=JOINT_STATE_FAULTS, run_time=True)
    fault_joint_states_joint: str = param("joint3", "Tests: the joint of a 'nan' or 'missing_joint' "
                                                    "fault_joint_states.", run_time=True)
    expert_policy: bool = param(False, "Answer every Observation with the scripted expert's ActionChunk (for "
                                       "demonstrations).")
    expert_action_space: str = param("ee_delta@1", "expert_policy: action space of the expert's chunks.")
    expert_horizon: int = param(10, "expert_policy: actions per expert chunk.", bounds=(1, 1000))
    expert_period_s: float = param(0.1, "expert_policy: time between the rows of an expert chunk (s).")


NODE_PARAMETERS: dict[str, type] = {"piper_sim_bridge": SimBridgeParameters}
