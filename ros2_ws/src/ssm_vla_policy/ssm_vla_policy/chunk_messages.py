"""ActionChunk messages from plain rows: one way to build them for benchmarks, tests and stand-in policies."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time

from ssm_vla.action_space import get_action_space
from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_policy.node_runtime import to_duration


def chunk_message(rows: np.ndarray, action_space: str, period_s: float, stamp: Time) -> ActionChunk:
    """rows (horizon, dim) in `action_space`, stamped with the observation (here: joint state) they answer."""
    rows = np.asarray(rows, dtype=np.float32)
    space = get_action_space(action_space)
    msg = ActionChunk(action_space=space.name, horizon=rows.shape[0], action_dim=rows.shape[1],
                      control_period=to_duration(period_s), actions=rows.ravel().tolist())
    msg.header.stamp = stamp
    msg.header.frame_id = space.frame
    return msg
