"""Running the installed `ssm-vla` as a user would."""

from __future__ import annotations

import json
import subprocess

from conftest import VENV_BIN


def ssm_vla(*args: str, timeout: float = 120, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([str(VENV_BIN / "ssm-vla"), *args], capture_output=True, text=True, timeout=timeout, **kwargs)


def single_json_object(stdout: str) -> dict:
    """The one JSON object stdout must consist of (fails if there is anything else)."""
    value = json.loads(stdout)
    assert isinstance(value, dict), f"stdout is JSON but not an object: {stdout[:200]!r}"
    return value


# The body of a `python -c` run of `ssm-vla` with packages hidden; the names come first, in a line of their own.
_HIDING = """
import sys
class Hidden:
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top.startswith(PREFIXES) or top.endswith(SUFFIXES):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Hidden())
from ssm_vla.cli.main import main
code = main(sys.argv[1:])
leaked = sorted({m.split(".")[0] for m in sys.modules} & set(MUST_NOT_LOAD))
assert not leaked, leaked
sys.exit(code)
"""


def ssm_vla_hiding(prefixes: tuple[str, ...], *args: str, cwd, suffixes: tuple[str, ...] = (),
                   must_not_load: tuple[str, ...] = (), timeout: float = 300) -> subprocess.CompletedProcess:
    """`ssm-vla ARGS` with every package whose top-level name starts with one of `prefixes` (or ends with one of
    `suffixes`) failing to import, as where it was never installed; it fails if one of `must_not_load` was loaded."""
    names = f"PREFIXES, SUFFIXES, MUST_NOT_LOAD = {tuple(prefixes)!r}, {tuple(suffixes)!r}, {tuple(must_not_load)!r}"
    return subprocess.run([str(VENV_BIN / "python"), "-c", names + _HIDING, *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


# Every import of a ROS package fails, as where only `pip install models/` was done. The names are the workspace's
# packages and the ROS Python packages they reach (rclpy, message packages, launch, the ament index).
ROS = ("rclpy", "rosidl", "rpyutils", "launch", "ament_index_python", "ssm_vla_policy", "ssm_vla_ros",
       "piper_sim_bridge")


def without_ros(*args: str, cwd) -> subprocess.CompletedProcess:
    """`ssm-vla ARGS` as where only `pip install models/` was done: no ROS package imports."""
    return ssm_vla_hiding(ROS, *args, cwd=cwd, suffixes=("_msgs", "_interfaces"),
                          must_not_load=("rclpy", "ssm_vla_policy", "ssm_vla_ros", "ssm_vla_msgs"))
