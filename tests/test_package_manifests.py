"""Each ROS package's package.xml lists every ROS package its Python code imports, so rosdep and colcon install
and order what a real Jazzy robot needs."""

from __future__ import annotations

import ast
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

WORKSPACE = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
PYTHON_PACKAGES = ("ssm_vla_ros", "ssm_vla_policy", "piper_sim_bridge")
DEPEND_TAGS = ("depend", "exec_depend", "build_depend")
OPTIONAL: dict[str, set[str]] = {}  # imported, yet rightly not a dependency


def ros_packages() -> set[str]:
    """Every package in the ament index of the prefixes this environment uses (what `ros2 pkg list` shows)."""
    found = set()
    for prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep):
        index = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages"
        if index.is_dir():
            found |= {p.name for p in index.iterdir()}
    return found


def imported_top_level(package_dir: Path) -> set[str]:
    names = set()
    for source in package_dir.rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"), str(source))):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_every_imported_ros_package_is_a_dependency_in_package_xml(package):
    manifest = ET.parse(WORKSPACE / package / "package.xml").getroot()
    listed = {e.text.strip() for tag in DEPEND_TAGS for e in manifest.iter(tag)}
    imported = imported_top_level(WORKSPACE / package / package) | imported_top_level(WORKSPACE / package / "launch")
    missing = sorted((imported & ros_packages()) - listed - {package} - OPTIONAL.get(package, set()))
    assert missing == [], f"{package}/package.xml does not list {missing}"


# Who may import whom: the shared runtime sits below both, and the simulator's node never reaches into the robot
# stack (which must install and run without it).
LAYERS = {"ssm_vla_ros": {"ssm_vla_policy", "piper_sim_bridge"}, "piper_sim_bridge": {"ssm_vla_policy"}}


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_a_package_imports_nothing_from_the_packages_above_it(package):
    above = imported_top_level(WORKSPACE / package / package) & LAYERS[package]
    assert above == set(), f"{package} imports {sorted(above)}, which sit above it"


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_a_package_does_not_list_the_packages_above_it_as_dependencies(package):
    manifest = ET.parse(WORKSPACE / package / "package.xml").getroot()
    listed = {e.text.strip() for tag in DEPEND_TAGS for e in manifest.iter(tag)}
    assert listed & LAYERS[package] == set()


def test_the_ros_free_library_imports_no_ros_package():
    library = Path(__file__).resolve().parents[1] / "models" / "ssm_vla"
    assert imported_top_level(library) & ros_packages() == set()
