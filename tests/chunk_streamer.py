"""A stand-in policy process: streams joint_absolute chunks that swing joint1 at a steady speed.

Run as `python chunk_streamer.py SPEED_RAD_S`; it sends a 1 s chunk (10 rows) every 0.1 s, each
leading on from the newest joint state, until it is killed.
"""

from __future__ import annotations

import sys

import numpy as np
import rclpy
from sensor_msgs.msg import JointState

from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_ros.chunk_messages import chunk_message
from ssm_vla_ros.node_runtime import until_shutdown

PERIOD_S, HORIZON = 0.1, 10


def main() -> None:
    speed = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("chunk_streamer", parameter_overrides=[
        rclpy.parameter.Parameter("use_sim_time", value=True)])
    latest: list[JointState] = []

    def on_state(msg: JointState) -> None:
        latest[:] = [msg]

    node.create_subscription(JointState, "joint_states_single", on_state, 50)
    pub = node.create_publisher(ActionChunk, "action_chunk", 10)

    def send() -> None:
        if not latest:
            return
        state = latest[0]
        index = {n: i for i, n in enumerate(state.name)}
        q = np.array([state.position[index[n]] for n in DRIVER_JOINT_NAMES])
        rows = np.tile(q, (HORIZON, 1))
        rows[:, 0] += speed * PERIOD_S * np.arange(1, HORIZON + 1)
        pub.publish(chunk_message(rows, "joint_absolute@1", PERIOD_S, state.header.stamp))

    node.create_timer(PERIOD_S, send)
    with until_shutdown():
        rclpy.spin(node)


if __name__ == "__main__":
    main()
