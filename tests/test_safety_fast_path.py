"""The safety layer's one-pass test of a command gives the same verdicts as its rules one by one."""

from __future__ import annotations

import numpy as np
from ssm_vla.robot.description import FIRMWARE_MAX_JOINT_ACCELERATION
from ssm_vla_policy.execution.safety import SafetyConfig, SafetyLayer, WorkspaceBox

DT = 0.005


def _random_commands(layer: SafetyLayer, count: int, seed: int):
    """Commands around every bound: joints near their limit band, speeds, steps and accelerations near their
    caps, the gripper and TCP near their edges, now and then a NaN or an Inf, sometimes a flagged joint."""
    rng = np.random.default_rng(seed)
    arm, config = layer.description.arm, layer.config
    low = np.array([j.lower + config.joint_margin_rad for j in arm])
    high = np.array([j.upper - config.joint_margin_rad for j in arm])
    speed = np.array([layer.description.max_speed(j.name) for j in arm]) * config.velocity_scale
    box = config.workspace
    box_low, box_high = np.array([box.x[0], box.y[0], box.z_min]), np.array([box.x[1], box.y[1], box.z_max])
    for _ in range(count):
        edge = rng.random(6) < 0.1  # a joint right at (or just past) its band
        q = np.where(edge, np.where(rng.random(6) < 0.5, low, high) + rng.normal(0, 1e-3, 6),
                     rng.uniform(low, high))
        velocity = speed * rng.uniform(-1.05, 1.05, 6) * (rng.random(6) < 0.7)
        before = q - velocity * DT
        acceleration = FIRMWARE_MAX_JOINT_ACCELERATION * rng.uniform(-1.2, 1.2, 6) * (rng.random() < 0.5)
        before2 = 2 * before - q + acceleration * DT**2
        gripper = float(rng.uniform(-0.002, layer.description.gripper_max_opening + 0.002))
        tcp = rng.uniform(box_low - 0.01, box_high + 0.01)
        if rng.random() < 0.02:
            [q, before, before2, tcp][rng.integers(4)][rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
        flagged = (int(rng.integers(6)),) if rng.random() < 0.05 else ()
        yield (None if rng.random() < 0.03 else before2), before, q, gripper, DT, tcp, flagged


def test_the_one_pass_test_and_the_rules_give_the_same_violations_on_random_commands():
    for layer in (SafetyLayer(), SafetyLayer(SafetyConfig(velocity_scale=0.3, joint_margin_rad=0.1,
                                                          workspace=WorkspaceBox(x=(0.1, 0.4)))),
                  SafetyLayer(SafetyConfig(max_step_rad=0.01))):  # the step rule binds before the speed rule
        cleared = accepted = 0
        for args in _random_commands(layer, 5_000, seed=7):
            fast = [(v.rule, v.detail) for v in layer.check_command(*args)]
            rules = [(v.rule, v.detail) for v in layer.check_each_rule(*args)]
            assert fast == rules, args
            accepted += not rules
            cleared += layer._clears(*args)
        # not vacuous: most of the commands the rules accept never reach them (the rest: a joint outside its band
        # on its way back in, a flagged joint, no history yet, which only the rules can judge)
        assert accepted > 250 and cleared > 0.6 * accepted, (cleared, accepted)
