"""Starts a node graph (graph.py) as supervised processes: `ros2 launch` for the pip venv."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TextIO

import yaml

from ssm_vla_policy.ament import ensure_ament_prefix_path, find_executable
from ssm_vla_policy.graph import Graph, parameters_document, ros_arguments
from ssm_vla_policy.supervisor import ProcessSpec, Supervisor
from ssm_vla_policy.transport import use_large_message_profile


def process_specs(graph: Graph, run_dir: Path, environ: dict[str, str] | None = None) -> list[ProcessSpec]:
    """One process per node, resolved like `ros2 run`, parameters passed in a params file."""
    env = dict(os.environ if environ is None else environ)
    ensure_ament_prefix_path(env)
    env.setdefault("PYTHONUNBUFFERED", "1")
    use_large_message_profile(env)  # camera frames and Observations over shared memory, unless the user chose
    run_dir.mkdir(parents=True, exist_ok=True)
    params_file = run_dir / "parameters.yaml"
    params_file.write_text(yaml.safe_dump(parameters_document(graph), sort_keys=False), encoding="utf-8")
    return [
        ProcessSpec(
            name=spec.name,
            argv=[str(find_executable(spec.package, spec.executable)), *ros_arguments(spec, str(params_file))],
            required=spec.required,
            env=env,
        )
        for spec in graph.nodes
    ]


def supervisor_for(graph: Graph, run_dir: str | Path, echo: TextIO | None = None) -> Supervisor:
    run_dir = Path(run_dir)
    return Supervisor(process_specs(graph, run_dir), log_dir=run_dir / "logs", echo=echo)
