"""Finding packages and executables the way `ros2 run` does, in a ROS install or in the pip venv."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def ensure_ament_prefix_path(environ: dict[str, str] | None = None) -> str:
    """Make sure AMENT_PREFIX_PATH is set; return it.

    A sourced ROS install sets it. In the pip environment nothing is sourced, and the venv itself is
    the ROS prefix (colcon installs the workspace into it), so the venv is the default.
    """
    env = os.environ if environ is None else environ
    if not env.get("AMENT_PREFIX_PATH"):
        env["AMENT_PREFIX_PATH"] = sys.prefix
    return env["AMENT_PREFIX_PATH"]


def _package_prefix(package: str) -> Path:
    ensure_ament_prefix_path()
    try:
        return Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise LookupError(
            f"ROS package {package!r} is not on AMENT_PREFIX_PATH ({os.environ['AMENT_PREFIX_PATH']}): "
            "run `make setup`, or source the workspace's install/setup.bash"
        ) from None


def find_executable(package: str, executable: str) -> Path:
    """Path of `<prefix>/lib/<package>/<executable>`, as `ros2 run package executable` resolves it."""
    path = _package_prefix(package) / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise LookupError(f"{package} has no executable {executable!r} at {path}: rebuild with `make setup`")
    return path


def find_config(package: str, name: str) -> Path:
    """Path of `<prefix>/share/<package>/config/<name>`, a file the package installs."""
    path = _package_prefix(package) / "share" / package / "config" / name
    if not path.is_file():
        raise LookupError(f"{package} installs no config file {name!r} (looked for {path}): rebuild with `make setup`")
    return path
