"""Starts a node graph (graph.py) as supervised processes: `ros2 launch` for the pip venv."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TextIO

import yaml

from ssm_vla_policy.ament import ensure_ament_prefix_path, find_config, find_executable
from ssm_vla_policy.graph import Graph, parameters_document, ros_arguments
from ssm_vla_policy.supervisor import ProcessSpec, Supervisor
from ssm_vla_policy.transport import use_large_message_profile


class CellParamsError(ValueError):
    """The robot cell's params file cannot be used (named, with the problem)."""


def cell_params_file(graph: Graph) -> Path | None:
    """The graph's cell params file, found and checked: a mapping of node names (or /**) to {ros__parameters:
    {...}}, the form `--params-file` takes. A bare name is one of ssm_vla_policy's installed config files."""
    if not graph.cell_params:
        return None
    path = Path(graph.cell_params)
    if len(path.parts) == 1 and not path.is_file():
        path = find_config("ssm_vla_policy", graph.cell_params)
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CellParamsError(f"cell params {path}: cannot read it: {exc}") from None
    if not isinstance(document, dict):
        raise CellParamsError(f"cell params {path}: expected node names mapping to ros__parameters, got "
                              f"{type(document).__name__}")
    known = {spec.name for spec in graph.nodes} | {"**"}  # node names with or without the leading /
    for name, section in document.items():
        if str(name).lstrip("/") not in known:
            raise CellParamsError(f"cell params {path}: no node {name!r} in the {graph.profile} graph "
                                  f"(nodes: {', '.join(sorted(spec.name for spec in graph.nodes))}, or /**)")
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise CellParamsError(f"cell params {path}: {name}: expected a ros__parameters mapping")
    return path


def process_specs(graph: Graph, run_dir: Path, environ: dict[str, str] | None = None) -> list[ProcessSpec]:
    """One process per node, resolved like `ros2 run`, parameters passed in params files (the cell's, then
    the graph's own)."""
    env = dict(os.environ if environ is None else environ)
    ensure_ament_prefix_path(env)
    env.setdefault("PYTHONUNBUFFERED", "1")
    use_large_message_profile(env)  # camera frames and Observations over shared memory, unless the user chose
    run_dir.mkdir(parents=True, exist_ok=True)
    params_file = run_dir / "parameters.yaml"
    params_file.write_text(yaml.safe_dump(parameters_document(graph), sort_keys=False), encoding="utf-8")
    cell = cell_params_file(graph)
    return [
        ProcessSpec(
            name=spec.name,
            argv=[str(find_executable(spec.package, spec.executable)),
                  *ros_arguments(spec, str(params_file), str(cell) if cell else None)],
            required=spec.required,
            env=env,
        )
        for spec in graph.nodes
    ]


def supervisor_for(graph: Graph, run_dir: str | Path, echo: TextIO | None = None,
                   domain_id: int | None = None) -> Supervisor:
    """The graph's processes under one supervisor, logging to run_dir/logs; `domain_id`: the ROS domain they run
    on (None: ROS_DOMAIN_ID's)."""
    run_dir = Path(run_dir)
    environ = dict(os.environ, **({"ROS_DOMAIN_ID": str(domain_id)} if domain_id is not None else {}))
    return Supervisor(process_specs(graph, run_dir, environ), log_dir=run_dir / "logs", echo=echo)
