"""`ssm-vla doctor`: is this machine ready to run the stack? Each check names its fix."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass

from ssm_vla.cli.output import CommandResult, stdout_to_stderr

SETUP_FIX = "run `make setup` in the repository (or `pip install -r requirements.txt -c constraints.txt` in your venv)"


@dataclass
class Check:
    name: str
    ok: bool
    detail: str
    fix: str = ""


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def check_python() -> Check:
    version = ".".join(map(str, sys.version_info[:3]))
    ok = (3, 10) <= sys.version_info[:2] <= (3, 12)
    return Check("python", ok, f"{version} at {sys.executable}", "" if ok else
                 "use Python 3.10-3.12 (the ROS 2 Jazzy wheels exist for those): `make setup PYTHON=python3.11`")


def check_ros() -> Check:
    try:
        import rclpy.utilities
    except Exception as exc:  # noqa: BLE001 - any failure to import is the finding
        return Check("ros", False, f"rclpy does not import: {exc}",
                     f"{SETUP_FIX}; on a ROS install, `source /opt/ros/jazzy/setup.bash`")
    distro = os.environ.get("ROS_DISTRO") or ("jazzy" if _version("ros-jazzy-rclpy") != "unknown" else "unknown")
    rmw = rclpy.utilities.get_rmw_implementation_identifier()
    detail = f"distro {distro}, rmw {rmw}, rclpy {_version('ros-jazzy-rclpy')}"
    if distro != "jazzy":
        return Check("ros", False, detail, "this stack targets ROS 2 Jazzy: install ros-jazzy-* wheels or source Jazzy")
    return Check("ros", True, detail)


def check_interfaces() -> Check:
    try:
        from rclpy.type_support import check_for_type_support

        msgs = importlib.import_module("ssm_vla_msgs.msg")
        srvs = importlib.import_module("ssm_vla_msgs.srv")
        for type_ in (msgs.Observation, msgs.ActionChunk, msgs.LatentPlan, msgs.PolicyStatus, srvs.ResetEpisode):
            check_for_type_support(type_)
    except Exception as exc:  # noqa: BLE001
        return Check("ssm_vla_msgs", False, f"interface package does not import: {type(exc).__name__}: {exc}",
                     "run `make setup` (colcon-builds ros2_ws/ into .venv); on a ROS install, "
                     "`colcon build` the workspace and `source install/setup.bash`")
    return Check("ssm_vla_msgs", True, f"imports from {os.path.dirname(msgs.__file__)}")


def check_executables() -> Check:
    from ssm_vla_policy.ament import find_executable
    from ssm_vla_policy.graph import GraphOptions, build_graph

    wanted = {(n.package, n.executable) for profile in ("sim", "robot")
              for n in build_graph(GraphOptions(profile=profile, record=True)).nodes}
    missing = []
    for package, executable in sorted(wanted):
        try:
            find_executable(package, executable)
        except LookupError as exc:
            missing.append(str(exc))
    if missing:
        return Check("executables", False, missing[0], "run `make setup` to rebuild and install the workspace")
    return Check("executables", True, f"{len(wanted)} node executables under AMENT_PREFIX_PATH")


def check_torch() -> Check:
    try:
        import torch
    except Exception as exc:  # noqa: BLE001
        return Check("torch", False, f"does not import: {exc}", SETUP_FIX)
    if torch.cuda.is_available():
        device = f"cuda ({torch.cuda.get_device_name(0)}, {torch.cuda.device_count()} device(s))"
    else:
        device = f"cpu ({torch.get_num_threads()} threads)"
    return Check("torch", True, f"{torch.__version__}, device {device}")


def _module_check(name: str, module: str, dist: str, what: str) -> Callable[[], Check]:
    def check() -> Check:
        try:
            with stdout_to_stderr():  # pybullet prints its build time on fd 1 when imported
                importlib.import_module(module)
        except Exception as exc:  # noqa: BLE001
            return Check(name, False, f"does not import: {exc}", f"{SETUP_FIX} ({what})")
        return Check(name, True, _version(dist))

    return check


CHECKS: tuple[Callable[[], Check], ...] = (
    check_python,
    check_ros,
    check_interfaces,
    check_executables,
    check_torch,
    _module_check("pybullet", "pybullet", "pybullet", "the simulator"),
    _module_check("pinocchio", "pinocchio", "pin", "kinematics and IK"),
    _module_check("ruckig", "ruckig", "ruckig", "jerk-limited trajectories"),
    _module_check("rosbags", "rosbags.rosbag2", "rosbags", "bag recording and reading"),
    _module_check("opencv", "cv2", "opencv-python-headless", "image handling"),
    _module_check("ssm_vla", "ssm_vla", "ssm-vla-models", "the ROS-free model library in models/"),
)


def run_checks() -> list[Check]:
    return [check() for check in CHECKS]


def _handler(args: argparse.Namespace) -> CommandResult:
    checks = run_checks()
    failed = [c for c in checks if not c.ok]
    lines = []
    for c in checks:
        lines.append(f"{'ok  ' if c.ok else 'FAIL'} {c.name:<13} {c.detail}")
        if not c.ok:
            lines.append(f"     {'':<13} fix: {c.fix}")
    if failed:
        lines.append(f"{len(failed)} check(s) failed: {', '.join(c.name for c in failed)}")
    else:
        lines.append("all checks passed")
    data = {"ok": not failed, "checks": [asdict(c) for c in checks]}
    if failed:
        data["error"] = f"{failed[0].name}: {failed[0].detail}; fix: {failed[0].fix}"
    return CommandResult(data, "\n".join(lines), exit_code=1 if failed else 0)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "doctor", parents=[common], help="check Python, ROS, torch, simulator and robotics libraries",
        description="Report what this machine has for the stack, with a fix for anything missing.",
    )
    parser.set_defaults(handler=_handler)
