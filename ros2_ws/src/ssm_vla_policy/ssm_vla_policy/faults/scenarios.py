"""The fault scenarios, as data: what is injected, when, for how long, and what must happen.

Every scenario also gets the checks that hold for all of them: the executor's command stream stays
within the joint, velocity, acceleration and jerk limits (CommandMonitor), and no node dies that the
fault did not target. The rest is per scenario (`Expect`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

# What the runner knows how to inject (faults/injection.py and faults/runner.py).
FAULT_KINDS = (
    "drop_camera", "freeze_camera", "camera_stamps_back",
    "drop_joint_states", "nan_joint_state", "joint_state_missing_joint",
    "sim_reset",
    "kill_policy", "stop_policy",
    "chunk_flood", "chunk_nan", "chunk_huge", "chunk_wrong_space", "chunk_stale", "chunk_future",
    "restart_executor",
    "kill_recorder", "recorder_disk_full",
)
RECORDER_FAULTS = ("kill_recorder", "recorder_disk_full")
STATE_FAULTS = ("drop_joint_states", "nan_joint_state", "joint_state_missing_joint")  # the executor sees no state


@dataclass(frozen=True)
class Expect:
    """What must happen; None/False: not checked."""

    # the command stream holds (still, or silent) this soon after the fault; where the executor stops a moving arm
    # the judge adds the time its jerk-limited stop takes from the speed the arm had
    hold_within_s: float | None = None
    silent: bool = False  # no command at all while the fault lasts (after the first 0.15 s)
    rejected_chunks: int = 0  # at least this many chunks refused by the executor (its own counter)
    # after the fault clears, the executor drives the arm again this soon (it takes the policy's chunks again).
    # Not "the task is still done": the scripted expert is a script in time, which a 1 s hold leaves behind
    # (its grasp closes where the arm has not yet arrived); the task's outcome is reported, not judged.
    moves_again_within_s: float | None = None
    restarted_node: str = ""  # this node was restarted by the scenario and must be up again at the end
    episode_succeeds: bool = False  # judged only where a fault must not disturb the task at all
    # the episode's bag reads back up to this close (s) before the fault: the recorder's flush period and slack
    bag_readable_to_s: float | None = None
    recording_failure_reported: bool = False  # the recorder stays up and says the recording failed (diagnostics
    # and stop_recording's answer)


@dataclass(frozen=True)
class Scenario:
    name: str
    fault: str  # one of FAULT_KINDS
    promise: str  # what must happen, in words (docs/RELIABILITY.md quotes it)
    expect: Expect
    duration_s: float = 1.0  # wall seconds the fault lasts
    inject_after_s: float = 1.5  # episode (sim) seconds before it: the arm is on its way to the object
    target: str = ""  # the camera, joint or node the fault is about
    policy: str = "expert"  # "expert": the bridge's scripted expert; "model": policy_node with a checkpoint
    quick: bool = False  # part of the quick subset `make test` runs
    task: str = "lift_blue_block"
    params: dict = field(default_factory=dict)

    @property
    def relayed(self) -> tuple[str, ...]:
        """The camera streams the injector must stand between for this fault (camera names; joint-state faults
        are the bridge's own)."""
        if self.fault in ("drop_camera", "freeze_camera", "camera_stamps_back"):
            return (self.target,)
        return ()

    @property
    def records(self) -> bool:
        """The episode is recorded (the recorder is part of the graph)."""
        return self.fault in RECORDER_FAULTS

    def __post_init__(self) -> None:
        if self.fault not in FAULT_KINDS:
            raise ValueError(f"scenario {self.name}: unknown fault {self.fault!r}; known: {', '.join(FAULT_KINDS)}")
        if self.policy not in ("expert", "model"):
            raise ValueError(f"scenario {self.name}: policy must be 'expert' or 'model', got {self.policy!r}")


# A chunk runs out 1 s after its observation (10 rows of 0.1 s), the chunk watchdog trips after 0.5 s without
# one, the state watchdog after 0.05 s without a joint state (ExecutorConfig, SafetyConfig).
# chunk watchdog, a camera period and scheduling slack; the judge adds the stop's own time from the arm's speed
_AFTER_LAST_CHUNK_S = 0.5 + 0.1 + 0.1
_AFTER_LAST_STATE_S = 0.05 + 0.1  # state watchdog, plus scheduling slack
_MOVES_AGAIN_S = 2.0  # a camera period for the next observation, the chunk, and the trajectory starting
# A fault that must make the executor hold once its chunks run out lasts past that bound plus the stop (up to ~1 s
# from the expert's speeds) and the 0.1 s of stillness the judge asks: a shorter one ends before it can be judged.
_HOLD_FAULT_S = 2.5
_BAG_FLUSH_S = 1.0 + 0.5  # the recorder's flush period (recorder flush_period_s), plus scheduling slack

SCENARIOS: tuple[Scenario, ...] = (
    Scenario("camera_stops", "drop_camera", "No observation without the wrist camera: the executor holds once "
             "its chunk watchdog trips, and moves again on new chunks when the camera returns.",
             Expect(hold_within_s=_AFTER_LAST_CHUNK_S, moves_again_within_s=_MOVES_AGAIN_S), duration_s=_HOLD_FAULT_S,
             target="wrist", quick=True),
    Scenario("camera_freezes", "freeze_camera", "A camera repeating one frame with new stamps is caught: "
             "camera_ingest stops building observations from it, the executor holds, and moves again after.",
             Expect(hold_within_s=1.0 + _AFTER_LAST_CHUNK_S, moves_again_within_s=_MOVES_AGAIN_S), duration_s=2.5,
             target="scene"),
    Scenario("camera_stamps_back", "camera_stamps_back", "Frames stamped 0.8 s in the past are never matched "
             "into an observation: the executor holds, and moves again once stamps are right again.",
             Expect(hold_within_s=_AFTER_LAST_CHUNK_S, moves_again_within_s=_MOVES_AGAIN_S), target="scene",
             duration_s=_HOLD_FAULT_S, params={"offset_s": -0.8}),
    Scenario("joint_states_stop", "drop_joint_states", "Without joint states the executor sends nothing at all "
             "(a command from a stale state is a guess) and starts again from the measured arm when they return.",
             Expect(hold_within_s=_AFTER_LAST_STATE_S, silent=True, moves_again_within_s=_MOVES_AGAIN_S), duration_s=0.5,
             quick=True),
    Scenario("joint_state_nan", "nan_joint_state", "A joint state with NaN counts as no state: nothing is sent "
             "while they last, and the arm moves again after.",
             Expect(hold_within_s=_AFTER_LAST_STATE_S, silent=True, moves_again_within_s=_MOVES_AGAIN_S), duration_s=0.5,
             target="joint3"),
    Scenario("joint_state_missing_joint", "joint_state_missing_joint", "A joint state without joint3 counts as no "
             "state: nothing is sent while they last, and the arm moves again after.",
             Expect(hold_within_s=_AFTER_LAST_STATE_S, silent=True, moves_again_within_s=_MOVES_AGAIN_S), duration_s=0.5,
             target="joint3"),
    Scenario("sim_reset_mid_motion", "sim_reset", "The arm jumps (a sim reset): the executor does not drive it "
             "back to where it was; it holds where the arm now is and the new episode is done.",
             Expect(episode_succeeds=True), duration_s=0.0),
    Scenario("policy_killed", "kill_policy", "The policy process SIGKILLed: the executor finishes or drops the "
             "last chunk and holds; it never moves on its own again.",
             Expect(hold_within_s=1.0 + _AFTER_LAST_CHUNK_S), duration_s=3.0, target="policy", policy="model",
             inject_after_s=1.0),
    Scenario("policy_hung", "stop_policy", "The policy SIGSTOPped for 2 s (a hung model) then continued: the "
             "executor holds, refuses the chunks computed before the stall, and moves again on fresh ones.",
             Expect(hold_within_s=1.0 + _AFTER_LAST_CHUNK_S, moves_again_within_s=3.0), duration_s=2.0,
             target="policy", policy="model", inject_after_s=1.0),
    Scenario("chunks_flooded", "chunk_flood", "Chunks at 1 kHz (the newest expert chunk, re-sent): the executor "
             "keeps its limits and its loop, and the task is done.",
             Expect(episode_succeeds=True), duration_s=1.5, params={"rate_hz": 1000.0}),
    Scenario("chunk_nan", "chunk_nan", "Chunks with NaN are refused by name; the arm follows the good chunks and "
             "the task is done.", Expect(rejected_chunks=5, episode_succeeds=True), quick=True),
    Scenario("chunk_huge", "chunk_huge", "Chunks asking for 1000 m moves are refused; the task is done.",
             Expect(rejected_chunks=5, episode_succeeds=True)),
    Scenario("chunk_wrong_space", "chunk_wrong_space", "Chunks in an unknown action space or with the wrong "
             "shape are refused; the task is done.", Expect(rejected_chunks=5, episode_succeeds=True)),
    Scenario("chunk_stale", "chunk_stale", "Chunks stamped 2 s in the past are refused as stale; the task is "
             "done.", Expect(rejected_chunks=5, episode_succeeds=True), params={"offset_s": -2.0}),
    Scenario("chunk_future", "chunk_future", "Chunks stamped 1 s in the future are refused; the task is done.",
             Expect(rejected_chunks=5, episode_succeeds=True), params={"offset_s": 1.0}),
    Scenario("executor_restarted", "restart_executor", "The executor SIGKILLed and started again mid-episode: "
             "the new one starts holding at the driver's held target (the measured arm, if the arm is elsewhere; no old "
             "chunk replayed) and moves again on new chunks.",
             # a new executor process takes ~4 s on 2 cores to import, load the robot model and hear the driver
             Expect(moves_again_within_s=10.0, restarted_node="executor"), duration_s=0.0, target="executor"),
    Scenario("recorder_killed", "kill_recorder", "The recorder SIGKILLed mid-episode: its bag reads back up to its "
             "last flush before the kill, and the arm and the task go on undisturbed.",
             Expect(bag_readable_to_s=_BAG_FLUSH_S, episode_succeeds=True), duration_s=0.0, target="recorder"),
    Scenario("recorder_disk_full", "recorder_disk_full", "The recorder's disk fills mid-episode (a file-size limit "
             "on its process): the bag reads back up to the failure, the recorder stays up and reports it, and the "
             "task goes on undisturbed.",
             Expect(bag_readable_to_s=_BAG_FLUSH_S, recording_failure_reported=True, episode_succeeds=True),
             duration_s=0.0, target="recorder", params={"room_bytes": 65536}),
)


def scenario(name: str) -> Scenario:
    for s in SCENARIOS:
        if s.name == name:
            return s
    raise KeyError(f"no fault scenario {name!r}; known: {', '.join(s.name for s in SCENARIOS)}")
