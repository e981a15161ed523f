"""A second process for the interface round-trip tests.

Publishes a deterministically filled instance of every custom message on `roundtrip/<Name>`
(reliable, transient-local, so a late subscriber still gets it) and serves every custom service on
`roundtrip/<Name>`: a request equal to the filled request gets the filled response; anything else
gets an empty response, which the test reports as a mismatch.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

import ssm_vla_msgs.msg as msgs
import ssm_vla_msgs.srv as srvs
from ros_helpers import filled
from ssm_vla_ros.node_runtime import until_shutdown

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def message_types():
    return {name: getattr(msgs, name) for name in dir(msgs) if not name.startswith("_") and hasattr(getattr(msgs, name), "SLOT_TYPES")}


def service_types():
    return {name: getattr(srvs, name) for name in dir(srvs) if not name.startswith("_") and hasattr(getattr(srvs, name), "Request")}


def main(seed: int) -> int:
    rclpy.init()
    node = rclpy.create_node("interface_peer")
    publishers = []
    for name, type_ in message_types().items():
        pub = node.create_publisher(type_, f"roundtrip/{name}", LATCHED)
        pub.publish(filled(type_, seed))
        publishers.append(pub)

    def serve(type_):
        def callback(request, response):
            if request == filled(type_.Request, seed):
                return filled(type_.Response, seed)
            return response

        return callback

    for name, type_ in service_types().items():
        node.create_service(type_, f"roundtrip/{name}", serve(type_))
    node.get_logger().info("interface peer ready")
    with until_shutdown():
        rclpy.spin(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1])))
