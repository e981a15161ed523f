"""Each node executable sits where `ros2 run` looks, and starts and stops cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from conftest import VENV_BIN
from node_executables import NODE_EXECUTABLES
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter
from ros_helpers import spin_until, wait_for_node
from ssm_vla.config import parameters_of
from ssm_vla_policy.parameters import installed_node_parameters

pytestmark = pytest.mark.ros


def ros2_run_path(package: str, executable: str) -> Path | None:
    """What `ros2 run` resolves: <prefix>/lib/<package>/<executable> for a prefix on AMENT_PREFIX_PATH."""
    for prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep):
        marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package
        candidate = Path(prefix) / "lib" / package / executable
        if marker.is_file() and candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


@pytest.mark.parametrize("package,executable", NODE_EXECUTABLES)
def test_executable_is_where_ros2_run_looks(package, executable):
    assert ros2_run_path(package, executable) is not None


@pytest.mark.parametrize("package,executable", NODE_EXECUTABLES)
def test_executable_prints_help_and_exits_cleanly(package, executable):
    done = subprocess.run([ros2_run_path(package, executable), "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout and "--ros-args" in done.stdout


@pytest.mark.parametrize("package,executable", NODE_EXECUTABLES)
def test_node_joins_the_graph_and_exits_zero_on_sigint(package, executable, processes, ros_node):
    name = f"{executable}_under_test"
    proc = processes.start([ros2_run_path(package, executable), "--ros-args", "-r", f"__node:={name}"])
    assert wait_for_node(ros_node, name, timeout_s=30), f"{name} never appeared: {proc.poll()}"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


def test_a_node_spun_by_the_single_threaded_executor_also_exits_zero_on_sigint(processes, ros_node):
    # SSM_VLA_EXECUTOR=single: rclpy's SingleThreadedExecutor instead of the EventsExecutor (node_runtime.run_node)
    name = "robot_state_single_threaded"
    proc = processes.start([ros2_run_path("ssm_vla_policy", "robot_state"), "--ros-args", "-r", f"__node:={name}"],
                           env={**os.environ, "SSM_VLA_EXECUTOR": "single"})
    assert wait_for_node(ros_node, name, timeout_s=30), f"{name} never appeared: {proc.poll()}"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


def test_an_unknown_executor_kind_is_one_line_and_exit_2():
    done = subprocess.run([ros2_run_path("ssm_vla_policy", "robot_state")], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "SSM_VLA_EXECUTOR": "multi"})
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == "robot_state: error: SSM_VLA_EXECUTOR='multi': must be one of events, single"


def test_ssm_vla_cli_is_on_the_venv_path():
    done = subprocess.run([VENV_BIN / "ssm-vla", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0
    for command in ("doctor", "demo", "launch", "graph", "collect", "train", "eval", "bench", "dataset"):
        assert command in done.stdout


def test_interfaces_import_in_a_fresh_interpreter_without_sourcing_anything(tmp_path):
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "ROS_LOG_DIR": str(tmp_path)}
    done = subprocess.run(
        [VENV_BIN / "python", "-c", "import rclpy, ssm_vla_msgs.msg, ssm_vla_msgs.srv; "
         "from rclpy.type_support import check_for_type_support as c; c(ssm_vla_msgs.msg.Observation)"],
        capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr


RUN_TIME_PARAMETERS = {
    "use_sim_time",  # rclpy's own: its time source switches clocks when it changes
    # the sim's fault injection, applied by its set-parameters callback
    "fault_arm_status", "fault_err_code", "fault_ctrl_mode", "fault_angle_limit_joints", "fault_communication_joints",
    "fault_joint_states", "fault_joint_states_joint",
}


RCLPY_OWN = {"use_sim_time", "start_type_description_service"}  # every rclpy node has these
NODE_NAMES = {"policy_node": "policy", "sim_bridge": "piper_sim_bridge", "camera_ingest": "camera_ingest",
              "executor": "executor", "recorder": "recorder", "robot_state": "robot_state"}  # executable -> node name, where they differ


def _call(node, client, request):
    assert spin_until(node, client.service_is_ready, 30), client.srv_name
    future = client.call_async(request)
    assert spin_until(node, future.done, 10), client.srv_name
    return future.result()


@pytest.mark.parametrize("package,executable", NODE_EXECUTABLES)
def test_every_parameter_is_read_only_unless_the_node_applies_it_at_run_time(package, executable, processes, ros_node):
    # A node reads its parameters at start-up: one that took `ros2 param set` and went on as before would lie.
    name = f"{executable}_params"
    processes.start([ros2_run_path(package, executable), "--ros-args", "-r", f"__node:={name}"])
    assert wait_for_node(ros_node, name, timeout_s=30)
    names = _call(ros_node, ros_node.create_client(ListParameters, f"/{name}/list_parameters"),
                  ListParameters.Request()).result.names
    described = _call(ros_node, ros_node.create_client(DescribeParameters, f"/{name}/describe_parameters"),
                      DescribeParameters.Request(names=list(names))).descriptors
    writable = sorted(d.name for d in described if not d.read_only and d.name not in RUN_TIME_PARAMETERS)
    assert writable == [], f"{executable}: writable but read once: {writable}"
    # Declared from one place: the node's parameters dataclass (what docs/PARAMETERS.md is generated from).
    declared = {info.name for info in parameters_of(installed_node_parameters()[NODE_NAMES[executable]])}
    assert set(names) - RCLPY_OWN == declared


def test_setting_a_read_only_parameter_at_run_time_is_refused_with_the_reason(processes, ros_node):
    processes.start([ros2_run_path("ssm_vla_policy", "executor"), "--ros-args", "-r", "__node:=executor_params_set"])
    assert wait_for_node(ros_node, "executor_params_set", timeout_s=30)
    client = ros_node.create_client(SetParameters, "/executor_params_set/set_parameters")
    result = _call(ros_node, client, SetParameters.Request(
        parameters=[Parameter("velocity_scale", value=0.2).to_parameter_msg()])).results[0]
    assert not result.successful and "read-only" in result.reason


def test_a_bounded_parameter_shows_its_range_to_ros2_param_describe(processes, ros_node):
    processes.start([ros2_run_path("ssm_vla_policy", "executor"), "--ros-args", "-r", "__node:=executor_ranges"])
    assert wait_for_node(ros_node, "executor_ranges", timeout_s=30)
    descriptor, = _call(ros_node, ros_node.create_client(DescribeParameters, "/executor_ranges/describe_parameters"),
                        DescribeParameters.Request(names=["velocity_scale"])).descriptors
    span, = descriptor.floating_point_range
    assert (span.from_value, span.to_value) == (0.01, 1.0)


@pytest.mark.parametrize("override,message", [
    ("velocity_scale:=1.5", "parameter velocity_scale must be in [0.01, 1]"),
    ("velocity_scale:=1", "parameter velocity_scale takes a float (e.g. 1.0)"),
    ("frame_buffer:=0", "parameter frame_buffer must be in [1, 10000]"),
])
def test_a_value_ros_refuses_at_start_up_is_one_line_and_exit_2(override, message):
    executable = "camera_ingest" if override.startswith("frame_buffer") else "executor"
    done = subprocess.run([ros2_run_path("ssm_vla_policy", executable), "--ros-args", "-p", override],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_a_run_time_parameter_out_of_its_range_is_refused_and_changes_nothing(processes, ros_node):
    processes.start([ros2_run_path("piper_sim_bridge", "sim_bridge"), "--ros-args", "-r", "__node:=bridge_ranges"])
    assert wait_for_node(ros_node, "bridge_ranges", timeout_s=30)
    result, = _call(ros_node, ros_node.create_client(SetParameters, "/bridge_ranges/set_parameters"),
                    SetParameters.Request(parameters=[Parameter("fault_arm_status", value=300).to_parameter_msg()])
                    ).results
    assert not result.successful and "out of range" in result.reason
    value, = _call(ros_node, ros_node.create_client(GetParameters, "/bridge_ranges/get_parameters"),
                   GetParameters.Request(names=["fault_arm_status"])).values
    assert value.integer_value == 0
