"""The nodes' parameters, declared once: a parameters dataclass per node, whose fields mirror the configs they set."""

from __future__ import annotations

import dataclasses

import pytest
from ssm_vla.config import ConfigError, param, parameters_of
from ssm_vla_policy.execution.executor_core import ExecutorConfig
from ssm_vla_policy.execution.safety import SafetyConfig, WorkspaceBox
from ssm_vla_policy.parameters import ExecutorParameters, PolicyParameters


def info(cls, name):
    return next(i for i in parameters_of(cls) if i.name == name)


def test_a_mirrored_parameter_has_the_configs_default_range_and_description():
    mirrored, source = info(ExecutorParameters, "velocity_scale"), dataclasses.fields(SafetyConfig)
    velocity = next(f for f in source if f.name == "velocity_scale")
    assert (mirrored.default, mirrored.bounds, mirrored.description) == (
        velocity.default, velocity.metadata["bounds"], velocity.metadata["doc"])


def test_the_executor_and_the_policy_declare_the_same_workspace_box():
    for name in ("workspace_x", "workspace_y", "workspace_z_min", "workspace_z_max"):
        assert info(ExecutorParameters, name) == info(PolicyParameters, name)
    assert ExecutorParameters().workspace() == WorkspaceBox() == PolicyParameters().workspace()


def test_the_default_parameters_give_the_default_executor_config():
    assert ExecutorParameters().executor_config() == ExecutorConfig()


def test_a_field_without_a_description_is_not_a_parameter():
    @dataclasses.dataclass(frozen=True)
    class Undocumented:
        rate_hz: float = param(10.0)

    with pytest.raises(TypeError, match="Undocumented.rate_hz has no description"):
        parameters_of(Undocumented)


def test_a_value_outside_a_fields_choices_is_refused_by_name():
    with pytest.raises(ConfigError, match="aggregation must be one of 'replace', 'temporal_ensemble', 'first_k'"):
        ExecutorConfig(aggregation="average")


@pytest.mark.parametrize("values, message", [
    ({"command_rate_hz": 100.0}, "command_rate_hz 100 needs cycle_trigger timer"),
    ({"cycle_trigger": "timer", "lockstep_chunk_delay_s": 0.06}, "lockstep_chunk_delay_s needs cycle_trigger"),
])
def test_executor_parameters_that_contradict_each_other_are_refused(values, message):
    with pytest.raises(ValueError, match=message):
        ExecutorParameters(**values)


def test_only_the_sims_fault_parameters_are_set_at_run_time():
    from piper_sim_bridge.parameters import SimBridgeParameters
    from ssm_vla_policy.parameters import NODE_PARAMETERS

    for cls in NODE_PARAMETERS.values():
        assert not any(i.run_time for i in parameters_of(cls)), cls.__name__
    assert {i.name for i in parameters_of(SimBridgeParameters) if i.run_time} == {
        "fault_arm_status", "fault_err_code", "fault_ctrl_mode", "fault_angle_limit_joints",
        "fault_communication_joints", "fault_joint_states", "fault_joint_states_joint"}
