"""The robot cell's params file: one file a user edits (workspace box, speed, cameras), loaded before the
graph's own parameters by `ssm-vla launch` and the launch file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import VENV_BIN
from rcl_interfaces.srv import GetParameters
from ros_helpers import spin_until, wait_for_node
from ssm_vla.interface import CAMERA_NAMES
from ssm_vla_policy.execution.safety import SafetyConfig, WorkspaceBox
from ssm_vla_policy.graph import GraphOptions, build_graph, ros_arguments
from ssm_vla_policy.launcher import CellParamsError, cell_params_file
from ssm_vla_policy.observation.config import IngestConfig

SHIPPED = Path(__file__).resolve().parents[1] / "ros2_ws/src/ssm_vla_policy/config/robot.yaml"


def _shipped() -> dict:
    return yaml.safe_load(SHIPPED.read_text(encoding="utf-8"))


def test_the_shipped_cell_file_states_the_code_defaults():
    cell = _shipped()
    box, safety, ingest = WorkspaceBox(), SafetyConfig(), IngestConfig()
    shared = cell["/**"]["ros__parameters"]
    assert (tuple(shared["workspace_x"]), tuple(shared["workspace_y"])) == (box.x, box.y)
    assert (shared["workspace_z_min"], shared["workspace_z_max"]) == (box.z_min, box.z_max)
    executor = cell["executor"]["ros__parameters"]
    assert (executor["velocity_scale"], executor["joint_margin_rad"]) == (safety.velocity_scale,
                                                                          safety.joint_margin_rad)
    camera_ingest = cell["camera_ingest"]["ros__parameters"]
    assert tuple(camera_ingest["cameras"]) == ingest.cameras == CAMERA_NAMES
    assert (camera_ingest["source"], tuple(camera_ingest["opencv_devices"]), camera_ingest["rate_hz"]) == (
        ingest.source, ingest.opencv_devices, ingest.rate_hz)


def test_the_robot_graph_loads_the_installed_cell_file_and_the_sim_graph_none():
    robot = build_graph(GraphOptions(profile="robot"))
    assert cell_params_file(robot).read_text() == SHIPPED.read_text()
    assert cell_params_file(build_graph(GraphOptions(profile="sim"))) is None


def test_the_cell_file_comes_before_the_graphs_own_parameters_so_the_graph_wins():
    spec = build_graph(GraphOptions(profile="robot")).node("executor")
    args = ros_arguments(spec, "graph.yaml", "cell.yaml")
    files = [args[i + 1] for i, a in enumerate(args) if a == "--params-file"]
    assert files == ["cell.yaml", "graph.yaml"]


def test_a_cell_file_naming_a_node_the_graph_lacks_is_refused_naming_the_file_and_node(tmp_path):
    bad = tmp_path / "cell.yaml"
    bad.write_text(yaml.safe_dump({"exectuor": {"ros__parameters": {"velocity_scale": 0.3}}}))
    with pytest.raises(CellParamsError, match=rf"{bad}: no node 'exectuor' in the robot graph"):
        cell_params_file(build_graph(GraphOptions(profile="robot", cell_params=str(bad))))


@pytest.mark.ros
def test_an_edited_cell_file_reaches_the_nodes_of_a_launched_robot_graph(tmp_path, processes, ros_node):
    cell = _shipped()
    cell["executor"]["ros__parameters"]["velocity_scale"] = 0.3
    cell["/**"]["ros__parameters"]["workspace_z_min"] = 0.05
    edited = tmp_path / "my_cell.yaml"
    edited.write_text(yaml.safe_dump(cell))
    processes.start([VENV_BIN / "ssm-vla", "launch", "--profile", "robot", "--cell-params", str(edited),
                     "--duration", "60", "--run-dir", str(tmp_path / "run")])

    def values(node: str, names: list[str]) -> list:
        client = ros_node.create_client(GetParameters, f"/{node}/get_parameters")
        assert spin_until(ros_node, client.service_is_ready, 30), node
        future = client.call_async(GetParameters.Request(names=names))
        assert spin_until(ros_node, future.done, 10), node
        return [v.double_value for v in future.result().values]

    assert wait_for_node(ros_node, "executor", timeout_s=60) and wait_for_node(ros_node, "policy", timeout_s=60)
    assert values("executor", ["velocity_scale", "workspace_z_min"]) == [0.3, 0.05]
    assert values("policy", ["workspace_z_min"]) == [0.05]  # the /** section reaches every node declaring it
