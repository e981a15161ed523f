"""docs/PARAMETERS.md is what the nodes' parameters dataclasses declare: one source for the nodes and the docs."""

from __future__ import annotations

from pathlib import Path

from ssm_vla.config import parameters_markdown
from ssm_vla_policy.parameters import installed_node_parameters

DOC = Path(__file__).resolve().parents[1] / "docs" / "PARAMETERS.md"


def test_the_parameters_page_is_generated_from_the_declarations():
    generated = parameters_markdown(installed_node_parameters())
    assert generated in DOC.read_text(encoding="utf-8"), "docs/PARAMETERS.md is stale: regenerate with " \
        "`ssm-vla graph --params` (the command is in the page)"


def test_every_node_of_the_graph_has_its_parameters_declared():
    assert set(installed_node_parameters()) == {"piper_sim_bridge", "camera_ingest", "executor", "robot_state",
                                                "recorder", "policy"}
