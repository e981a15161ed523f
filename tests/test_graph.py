"""One description of the node graph, read by both the launch file and the supervisor."""

from __future__ import annotations

import runpy
import sys
import types
from pathlib import Path

import pytest

from ssm_vla_policy.ament import find_executable
from ssm_vla_policy.graph import GraphOptions, build_graph, parameters_document, ros_arguments
from ssm_vla_policy.launcher import cell_params_file

LAUNCH_FILE = Path(__file__).resolve().parents[1] / "ros2_ws/src/ssm_vla_policy/launch/ssm_vla.launch.py"


def names(graph):
    return [spec.name for spec in graph.nodes]


def test_sim_graph_starts_the_bridge_first_and_the_policy_last():
    assert names(build_graph(GraphOptions(profile="sim"))) == ["piper_sim_bridge", "camera_ingest", "executor",
                                                              "robot_state", "policy"]


def test_robot_graph_leaves_the_arm_to_the_real_driver():
    assert names(build_graph(GraphOptions(profile="robot"))) == ["camera_ingest", "executor", "robot_state", "policy"]


def test_the_robot_model_is_optional_and_never_stops_the_graph():
    assert "robot_state" not in names(build_graph(GraphOptions(robot_model=False)))
    assert build_graph(GraphOptions(profile="robot")).node("robot_state").required is False


def test_the_executor_combines_chunks_its_own_way_unless_an_aggregation_is_asked_for():
    assert "aggregation" not in build_graph(GraphOptions(profile="sim")).node("executor").parameters
    graph = build_graph(GraphOptions(profile="sim", aggregation="temporal_ensemble"))
    assert graph.node("executor").parameters["aggregation"] == "temporal_ensemble"


def test_record_adds_the_recorder_with_its_output_directory():
    graph = build_graph(GraphOptions(profile="robot", record=True, bag_dir="/data/bags"))
    assert graph.node("recorder").parameters == {"output_dir": "/data/bags", "compression": "zstd"}


def test_stock_driver_launch_sends_executor_commands_to_joint_states():
    graph = build_graph(GraphOptions(profile="robot", stock_driver_launch=True))
    assert graph.node("executor").remappings == (("joint_ctrl_single", "/joint_states"),)
    assert all(not spec.remappings for spec in graph.nodes if spec.name != "executor")


def test_the_executor_cycles_on_its_control_thread_except_in_lock_step():
    def executor(**options):
        return build_graph(GraphOptions(**options)).node("executor").parameters

    assert executor(profile="sim")["cycle_trigger"] == "timer"
    assert executor(profile="sim", timing_mode="lockstep")["cycle_trigger"] == "joint_state"
    assert executor(profile="robot") == {"cycle_trigger": "timer", "realtime_priority": 50}


def test_policy_options_become_policy_parameters():
    graph = build_graph(GraphOptions(profile="robot", checkpoint="/ckpt", device="cuda:0",
                                     instruction="put the pink ball into the box"))
    assert graph.node("policy").parameters == {
        "checkpoint": "/ckpt", "device": "cuda:0", "instruction": "put the pink ball into the box",
        "replan_every": 0, "publish_visual_cot": False, "threads": 0, "flow_noise": "zero"}


def test_in_lockstep_the_bridge_and_the_policy_agree_on_what_an_inference_costs():
    graph = build_graph(GraphOptions(timing_mode="lockstep", checkpoint="/ckpt", policy_latency_s=0.03,
                                     camera_size=128))
    assert graph.node("piper_sim_bridge").parameters["lockstep_policy_latency_s"] == 0.03
    assert graph.node("piper_sim_bridge").parameters["lockstep_wait_for"] == "joint_command,action_chunk,chunk_receipt,episode"
    policy = graph.node("policy").parameters
    assert (policy["lockstep_latency_s"], policy["camera_size"]) == (0.03, 128)
    realtime = build_graph(GraphOptions(checkpoint="/ckpt"))
    assert "lockstep_latency_s" not in realtime.node("policy").parameters


def test_lockstep_takes_every_race_between_topics_out_of_the_graph():
    graph = build_graph(GraphOptions(timing_mode="lockstep", checkpoint="/ckpt", policy_latency_s=0.05))
    assert graph.node("camera_ingest").parameters["state_slop_s"] < 1e-5  # the frames' own tick, not the one before
    assert graph.node("executor").parameters["lockstep_chunk_delay_s"] == pytest.approx(0.06)  # latency + 2 ticks
    expert = build_graph(GraphOptions(timing_mode="lockstep", expert_policy=True))
    assert expert.node("executor").parameters["lockstep_chunk_delay_s"] == pytest.approx(0.01)
    realtime = build_graph(GraphOptions(checkpoint="/ckpt"))
    assert "lockstep_chunk_delay_s" not in realtime.node("executor").parameters
    assert "state_slop_s" not in realtime.node("camera_ingest").parameters


def test_camera_size_sets_the_frames_camera_ingest_publishes():
    assert build_graph(GraphOptions(camera_size=128)).node("camera_ingest").parameters == {
        "use_sim_time": True, "output_width": 128, "output_height": 128}
    assert "output_width" not in build_graph(GraphOptions()).node("camera_ingest").parameters
    with pytest.raises(ValueError, match="camera_size must be >= 0"):
        build_graph(GraphOptions(camera_size=-1))


def test_unknown_profile_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="sim, robot"):
        build_graph(GraphOptions(profile="mars"))


@pytest.mark.parametrize("profile", ["sim", "robot"])
def test_every_node_of_every_profile_has_an_installed_executable(profile):
    for spec in build_graph(GraphOptions(profile=profile, record=True)).nodes:
        assert find_executable(spec.package, spec.executable).is_file()


def test_ros_arguments_name_the_node_pass_parameters_and_remap():
    spec = build_graph(GraphOptions(profile="robot", stock_driver_launch=True)).node("executor")
    assert ros_arguments(spec, "/p.yaml") == ["--ros-args", "-r", "__node:=executor", "--params-file", "/p.yaml",
                                              "-r", "joint_ctrl_single:=/joint_states"]
    policy = build_graph().node("policy")
    assert ros_arguments(policy, "/p.yaml")[3:] == ["--params-file", "/p.yaml"]


def test_parameters_document_is_in_ros2_params_file_form():
    doc = parameters_document(build_graph(GraphOptions(profile="robot")))
    assert doc["policy"]["ros__parameters"]["device"] == "cpu"
    assert "camera_ingest" not in doc  # nodes without parameters are left out


def test_in_simulation_every_node_but_the_bridge_runs_on_sim_time():
    graph = build_graph(GraphOptions(profile="sim", record=True))
    assert {s.name for s in graph.nodes if s.parameters.get("use_sim_time")} == {
        "camera_ingest", "executor", "robot_state", "recorder", "policy"}
    assert "use_sim_time" not in graph.node("piper_sim_bridge").parameters  # it is the clock


def test_only_the_simulated_arm_is_enabled_by_the_executor():
    assert build_graph(GraphOptions(profile="sim")).node("executor").parameters["auto_enable"] is True
    assert "auto_enable" not in build_graph(GraphOptions(profile="robot")).node("executor").parameters


def test_on_the_robot_nodes_run_on_wall_time():
    graph = build_graph(GraphOptions(profile="robot", record=True))
    assert not any("use_sim_time" in s.parameters for s in graph.nodes)


def test_the_timing_mode_reaches_the_bridge_and_a_bad_one_is_refused():
    assert build_graph(GraphOptions(timing_mode="lockstep")).node("piper_sim_bridge").parameters["timing_mode"] == "lockstep"
    with pytest.raises(ValueError, match="realtime or lockstep"):
        build_graph(GraphOptions(timing_mode="fast"))


def test_lockstep_waits_for_the_policy_only_when_one_answers():
    def waits(**options):
        return build_graph(GraphOptions(timing_mode="lockstep", **options)).node("piper_sim_bridge").parameters[
            "lockstep_wait_for"]

    assert waits() == "joint_command"
    # The executor confirms each chunk, and the policy node each episode and subtask start.
    assert waits(checkpoint="runs/vla") == "joint_command,action_chunk,chunk_receipt,episode"
    assert waits(expert_policy=True) == "joint_command,action_chunk,chunk_receipt"


def test_the_expert_policy_replaces_the_policy_node_in_the_sim():
    graph = build_graph(GraphOptions(expert_policy=True, action_space="joint_absolute@1"))
    assert "policy" not in [spec.name for spec in graph.nodes]
    bridge = graph.node("piper_sim_bridge").parameters
    assert bridge["expert_policy"] is True and bridge["expert_action_space"] == "joint_absolute@1"
    with pytest.raises(ValueError, match="sim profile"):
        build_graph(GraphOptions(profile="robot", expert_policy=True))


class _Recorder:
    """Stands in for a launch action class, keeping its constructor arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Configuration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


@pytest.fixture
def launch_stubs(monkeypatch):
    """Minimal `launch` / `launch_ros` modules, since the pip environment has no launch system."""
    modules = {
        "launch": types.SimpleNamespace(LaunchDescription=lambda actions: list(actions)),
        "launch.actions": types.SimpleNamespace(
            DeclareLaunchArgument=type("DeclareLaunchArgument", (_Recorder,), {}),
            OpaqueFunction=type("OpaqueFunction", (_Recorder,), {}),
            Shutdown=type("Shutdown", (_Recorder,), {}),
        ),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=_Configuration),
        "launch_ros.actions": types.SimpleNamespace(Node=type("Node", (_Recorder,), {})),
        "launch_ros": types.SimpleNamespace(),
    }
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)


def test_launch_file_starts_exactly_the_graph_with_its_options(launch_stubs):
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    arguments = {a.args[0]: a.kwargs["default_value"] for a in description[:-1]}
    assert arguments["profile"] == "sim" and arguments["record"] == "false"

    context = dict(arguments, profile="robot", stock_driver_launch="true", checkpoint="/ckpt")
    nodes = description[-1].kwargs["function"](context)

    expected = build_graph(GraphOptions(profile="robot", stock_driver_launch=True, checkpoint="/ckpt"))
    assert [(n.kwargs["package"], n.kwargs["executable"], n.kwargs["name"]) for n in nodes] == [
        (s.package, s.executable, s.name) for s in expected.nodes]
    cell = str(cell_params_file(expected))  # the robot cell's file first, so the graph's own parameters win
    assert [n.kwargs["parameters"] for n in nodes] == [[cell, s.parameters] for s in expected.nodes]
    assert [n.kwargs["remappings"] for n in nodes] == [list(s.remappings) for s in expected.nodes]
    # a required node's exit stops the launch; the others' (the robot model for viewers) does not
    assert [n.kwargs["on_exit"] is not None for n in nodes] == [s.required for s in expected.nodes]
    assert not all(s.required for s in expected.nodes)


def test_launch_file_refuses_a_malformed_boolean(launch_stubs):
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    context = {a.args[0]: a.kwargs["default_value"] for a in description[:-1]}
    context["record"] = "yes please"
    with pytest.raises(ValueError, match="record must be true or false"):
        description[-1].kwargs["function"](context)


def test_launch_file_passes_an_integer_option_as_an_integer(launch_stubs):
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    context = {a.args[0]: a.kwargs["default_value"] for a in description[:-1]}
    context["camera_size"] = "128"
    nodes = description[-1].kwargs["function"](context)
    ingest = next(n for n in nodes if n.kwargs["name"] == "camera_ingest")
    assert ingest.kwargs["parameters"][-1]["output_width"] == 128
