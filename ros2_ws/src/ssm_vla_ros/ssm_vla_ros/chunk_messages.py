"""ActionChunk messages both ways: built from plain rows (the policy, the scripted expert, benchmarks, tests) and
read into a `Chunk` (the executor)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time

from ssm_vla.action_space import get_action_space
from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_ros.node_runtime import to_duration


@dataclass(frozen=True)
class Chunk:
    stamp_s: float  # the observation the chunk was computed from
    action_space: str
    horizon: int
    action_dim: int
    period_s: float
    actions: np.ndarray  # flat, row-major, horizon * action_dim


def chunk_message(rows: np.ndarray, action_space: str, period_s: float, stamp: Time) -> ActionChunk:
    """rows (horizon, dim) in `action_space`, stamped with the observation (here: joint state) they answer."""
    rows = np.asarray(rows, dtype=np.float32)
    space = get_action_space(action_space)
    msg = ActionChunk(action_space=space.name, horizon=rows.shape[0], action_dim=rows.shape[1],
                      control_period=to_duration(period_s), actions=rows.ravel().tolist())
    msg.header.stamp = stamp
    msg.header.frame_id = space.frame
    return msg


def chunk_from_message(msg) -> Chunk:
    """The Chunk of an ssm_vla_msgs/ActionChunk (or anything with its fields), as the executor receives it."""
    stamp, period = msg.header.stamp, msg.control_period
    return Chunk(stamp.sec + stamp.nanosec * 1e-9, msg.action_space, int(msg.horizon), int(msg.action_dim),
                 period.sec + period.nanosec * 1e-9, np.asarray(msg.actions, dtype=float))
