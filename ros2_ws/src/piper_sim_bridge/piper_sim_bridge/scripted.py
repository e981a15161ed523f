"""Runs the scripted solutions on the sim: the proof that every task is solvable in every variant."""

from __future__ import annotations

from dataclasses import dataclass, field

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.experts import Expert, ExpertFailure
from piper_sim_bridge.world import PiperWorld
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla.tasks.planning import EpisodeSpec
from ssm_vla.tasks.suite import TaskSuite
from ssm_vla_ros.driver_commands import CommandRejected, JointTarget, parse_joint_command

SETTLE_AFTER_S = 0.5  # let released objects come to rest before the last check


@dataclass
class ScriptedResult:
    spec: EpisodeSpec
    done: list[bool]
    failure: str = ""
    sim_seconds: float = 0.0
    frames: dict[str, dict] = field(default_factory=dict)  # "start"/"end" -> camera -> CameraImage

    @property
    def success(self) -> bool:
        return all(self.done)


class ScriptedRunner:
    """Holds one world and runs episodes in it with the experts."""

    def __init__(self, suite: TaskSuite, world: PiperWorld | None = None):
        self.suite = suite
        self.world = world or PiperWorld()
        self.kinematics = PiperKinematics()

    def _through_driver(self, target: JointTarget) -> JointTarget:
        """The expert's target as a joint_ctrl_single message would carry it, checked by the same
        rules the bridge applies to the real topic (an out-of-limit expert fails loudly)."""
        names = list(DRIVER_JOINT_NAMES)
        positions = [*map(float, target.arm), float(target.gripper)]
        return parse_joint_command(names, positions, [], [], self.world.description, self.world.target)

    def run(self, spec: EpisodeSpec, capture: bool = False) -> ScriptedResult:
        run = EpisodeRun(self.world, self.suite, spec)
        run.start()
        result = ScriptedResult(spec, run.done)
        if capture:
            result.frames["start"] = {name: self.world.render(name) for name in self.world.cameras}
        try:
            while not run.finished:
                subtask = run.current
                for command in Expert(run, self.kinematics).commands():
                    self.world.command(self._through_driver(command))
                    self.world.step()
                    run.update()
                for _ in range(round(SETTLE_AFTER_S * self.world.physics.control_hz)):
                    self.world.step()
                    run.update()
                if run.current == subtask:  # the expert finished its subtask without success
                    break
        except (ExpertFailure, CommandRejected) as exc:
            result.failure = str(exc)
        result.done = list(run.done)
        result.sim_seconds = run.elapsed_s()
        if capture:
            result.frames["end"] = {name: self.world.render(name) for name in self.world.cameras}
        return result
