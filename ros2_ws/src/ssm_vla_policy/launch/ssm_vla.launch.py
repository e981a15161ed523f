"""Start the SSM-VLA node graph on a real ROS 2 Jazzy install.

    ros2 launch ssm_vla_policy ssm_vla.launch.py profile:=robot checkpoint:=/path/to/run

Every launch argument is a field of ssm_vla_policy.graph.GraphOptions, and the nodes come from
ssm_vla_policy.graph.build_graph: the same description `ssm-vla launch` starts in the pip venv.
"""

import dataclasses

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ssm_vla_policy.graph import GraphOptions, build_graph
from ssm_vla_policy.launcher import cell_params_file


def _text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _parse(field: dataclasses.Field, text: str):
    # graph.py uses postponed annotations, so field.type is the string "bool".
    if field.type in (bool, "bool"):
        if text.lower() not in ("true", "false"):
            raise ValueError(f"launch argument {field.name} must be true or false, got {text!r}")
        return text.lower() == "true"
    if field.type in (int, "int"):
        return int(text)
    if field.type in (float, "float"):
        return float(text)
    return text


def _nodes(context):
    values = {
        f.name: _parse(f, LaunchConfiguration(f.name).perform(context)) for f in dataclasses.fields(GraphOptions)
    }
    graph = build_graph(GraphOptions(**values))
    cell = cell_params_file(graph)  # first: the graph's own parameters win
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            parameters=([str(cell)] if cell else []) + [dict(spec.parameters)],
            remappings=list(spec.remappings),
            output="screen",
            on_exit=Shutdown(reason=f"required node {spec.name} exited") if spec.required else None,
        )
        for spec in graph.nodes
    ]


def generate_launch_description():
    defaults = GraphOptions()
    arguments = [
        DeclareLaunchArgument(f.name, default_value=_text(getattr(defaults, f.name)))
        for f in dataclasses.fields(GraphOptions)
    ]
    return LaunchDescription(arguments + [OpaqueFunction(function=_nodes)])
