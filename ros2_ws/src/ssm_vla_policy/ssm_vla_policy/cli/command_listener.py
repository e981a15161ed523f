"""The driver side of `ssm-vla bench executor`: a process that only receives joint_ctrl_single.

It stands where the Piper driver stands, so the command stream's period is measured as the driver
sees it. `bench executor` starts it under the same real-time priority as the executor (`chrt`),
because every thread of a ROS process (DDS receive threads included) takes part in delivering a
message. Arrival times (monotonic seconds) are written to a JSON file when it is stopped (SIGINT).
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from sensor_msgs.msg import JointState

from ssm_vla.interface import DRIVER
from ssm_vla_policy.execution.control_loop import freeze_startup_objects
from ssm_vla_ros import qos
from ssm_vla_ros.node_runtime import shut_down, until_shutdown


def main(argv: list[str] | None = None) -> int:
    out = (argv or sys.argv)[1]
    rclpy.init()
    node = rclpy.create_node("ssm_vla_bench_driver_side")
    arrivals: list[float] = []
    node.create_subscription(JointState, DRIVER.joint_command, lambda _: arrivals.append(time.monotonic()), qos.DRIVER_FEEDBACK_BUFFERED)
    freeze_startup_objects()  # as the executor does: a collection here would read as jitter of the stream
    try:
        with until_shutdown():
            rclpy.spin(node)
    finally:
        with open(out, "w", encoding="utf-8") as f:
            json.dump(arrivals, f)
        node.destroy_node()
        shut_down()
    return 0


if __name__ == "__main__":
    sys.exit(main())
