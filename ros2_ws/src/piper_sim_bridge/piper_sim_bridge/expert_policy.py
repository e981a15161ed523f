"""The scripted expert as a policy: action chunks in a policy's action space, for demonstrations.

The experts (experts.py) produce a 200 Hz stream of joint targets from privileged sim state. A
learned policy instead answers each observation with a chunk of `horizon` actions, one per
`period`. ExpertPolicy turns the first into the second: for an observation at tick k it pulls the
expert's stream ahead to tick k + horizon * period and returns the targets at k + period,
k + 2 * period, ... as actions of the requested space (row i one period after row i-1, row 0 one
period after the observation: the executor's convention). The executor then drives the arm through
them with its IK and Ruckig, exactly as it will drive the learned policy's chunks, so a recorded
demonstration is what the policy is asked to reproduce.

Subtasks follow the scripted runner's rule: once an expert's stream is used up, the arm holds its
last target for SETTLE_AFTER_S; then the next subtask's expert starts if the episode moved on, and
the policy fails (reason given) if it did not. It lives where the sim state is, in the bridge
process, because the experts read object poses.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.experts import Expert, ExpertFailure
from piper_sim_bridge.scripted import SETTLE_AFTER_S
from ssm_vla.action_space import actions_from_poses, get_action_space
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla_ros.driver_commands import JointTarget

RUNNING, FINISHED, FAILED = "running", "finished", "failed"


@dataclass(frozen=True)
class ExpertChunk:
    stamp_tick: int  # the observation's tick
    actions: np.ndarray  # (horizon, action_dim)


class ExpertPolicy:
    """Answers observations of one episode with the expert's action chunks."""

    def __init__(self, run: EpisodeRun, action_space: str, horizon: int, period_ticks: int,
                 kinematics: PiperKinematics | None = None):
        if horizon < 1 or period_ticks < 1:
            raise ValueError(f"horizon and period must be positive, got {horizon} and {period_ticks} ticks")
        self.run = run
        self.space = get_action_space(action_space)
        self.horizon = horizon
        self.period_ticks = period_ticks
        self.kin = kinematics or PiperKinematics()
        self.state = RUNNING
        self.reason = ""
        self._settle_ticks = round(SETTLE_AFTER_S * run.world.physics.control_hz)
        self._targets: deque[tuple[int, JointTarget]] = deque()  # (tick, target), ascending ticks
        self._last: tuple[int, JointTarget] | None = None  # the newest target pulled from the stream
        self._stream: Iterator[JointTarget] | None = None
        self._stream_end_tick: int | None = None  # tick of the last target of a used-up stream
        self._subtask = -1

    @property
    def subtask(self) -> int:
        return self._subtask

    def chunk(self, tick: int, observed_arm_q: np.ndarray) -> ExpertChunk:
        """The chunk answering an observation taken at `tick` (ticks only move forward), whose
        joint state is `observed_arm_q` (ee_delta rows start from that TCP pose)."""
        self._advance_subtask(tick)
        wanted = [tick + (i + 1) * self.period_ticks for i in range(self.horizon)]
        self._pull_until(wanted[-1])
        while len(self._targets) > 1 and self._targets[1][0] <= tick:
            self._targets.popleft()
        targets = [self._target_at(t) for t in wanted]
        return ExpertChunk(tick, self._as_actions(targets, observed_arm_q))

    # -- the stream -------------------------------------------------------------------------------
    def _advance_subtask(self, tick: int) -> None:
        if self.state != RUNNING:
            return
        if self._stream is None and self._stream_end_tick is None:
            self._start_stream(tick)
            return
        if self._stream_end_tick is None or tick < self._stream_end_tick + self._settle_ticks:
            return
        if self.run.finished:
            self.state = FINISHED
        elif self.run.current == self._subtask:
            self._fail(f"subtask {self._subtask + 1} ({self.run.task}) was not done when its expert finished")
        else:
            self._start_stream(tick)

    def _start_stream(self, tick: int) -> None:
        self._subtask = self.run.current
        self._stream = Expert(self.run, self.kin).commands()
        self._stream_end_tick = None
        self._targets.clear()
        state = self.run.world.robot_state()
        self._last = (tick, JointTarget(state.arm_positions.copy(), float(self.run.world.target.gripper)))
        self._targets.append(self._last)

    def _pull_until(self, tick: int) -> None:
        while self._stream is not None and self._last[0] < tick:
            try:
                target = next(self._stream)
            except StopIteration:
                self._end_stream()
                return
            except ExpertFailure as exc:
                self._fail(str(exc))
                return
            self._last = (self._last[0] + 1, target)
            self._targets.append(self._last)

    def _end_stream(self) -> None:
        self._stream = None
        self._stream_end_tick = self._last[0]

    def _fail(self, reason: str) -> None:
        self.state, self.reason = FAILED, reason
        self._end_stream()

    def _target_at(self, tick: int) -> JointTarget:
        # After the stream ends (or fails) the newest target is held.
        for t, target in self._targets:
            if t >= tick:
                return target
        return self._last[1]

    # -- action spaces ----------------------------------------------------------------------------
    def _as_actions(self, targets: list[JointTarget], observed_arm_q: np.ndarray) -> np.ndarray:
        openings = np.array([t.gripper for t in targets])
        if self.space.kind == "joint_absolute":
            return np.column_stack([np.array([t.arm for t in targets]), openings])
        poses = np.array([self.kin.forward(t.arm) for t in targets])
        start = self.kin.forward(np.asarray(observed_arm_q, dtype=float))
        return actions_from_poses(self.space, poses, openings, start_pose=start)
