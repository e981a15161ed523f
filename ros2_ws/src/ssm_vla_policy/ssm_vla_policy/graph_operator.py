"""What drives a running sim graph from outside: a node of its own, service calls with deadlines, the
instruction topic, the newest episode status and diagnostics. Collection and evaluation both build on it."""

from __future__ import annotations

import threading
import time
from collections import deque

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ssm_vla.interface import STACK
from ssm_vla_msgs.msg import EpisodeStatus
from ssm_vla_msgs.srv import ResetEpisode
from ssm_vla_ros import qos
from ssm_vla_ros.node_runtime import shut_down
from ssm_vla_policy.execution.safety import latched_reason


class OperatorError(RuntimeError):
    """The graph cannot do what was asked (a service missing, a refusal): the reason, for one line."""


class GraphOperator:
    def __init__(self, name: str, service_timeout_s: float = 30.0, stop: threading.Event | None = None,
                 domain_id: int | None = None):
        self.context = rclpy.Context()
        # No rclpy signal handlers: the command that runs the operator owns SIGINT/SIGTERM (it stops the graph
        # it supervises); rclpy's would take the signal from it in any thread and stop nothing.
        rclpy.init(context=self.context, domain_id=domain_id,  # None: ROS_DOMAIN_ID
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node: Node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.service_timeout_s = service_timeout_s
        self.stop = stop or threading.Event()
        self.status: EpisodeStatus | None = None  # the newest
        self.statuses: deque[EpisodeStatus] = deque(maxlen=1000)  # every one, in order, for whoever consumes them
        self.diagnostics: dict[str, DiagnosticStatus] = {}  # newest status by name
        self.reset_client = self.node.create_client(ResetEpisode, STACK.reset_episode_service)
        self.release_client = self.node.create_client(Trigger, STACK.release_estop_service)
        self._instruction = self.node.create_publisher(String, STACK.instruction, qos.STATUS)
        self.node.create_subscription(EpisodeStatus, STACK.episode_status, self._on_status, qos.STATUS_BUFFERED)
        self.node.create_subscription(DiagnosticArray, STACK.diagnostics, self._on_diagnostics, qos.STATUS_BUFFERED)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        shut_down(context=self.context)

    def _on_status(self, msg: EpisodeStatus) -> None:
        self.status = msg
        self.statuses.append(msg)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = status

    def diagnostic_value(self, name: str, key: str, default: str = "") -> str:
        status = self.diagnostics.get(name)
        return {kv.key: kv.value for kv in status.values}.get(key, default) if status else default

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def call(self, client, request, what: str):
        deadline = time.monotonic() + self.service_timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline or self.stop.is_set():
                raise OperatorError(f"{what}: service {client.srv_name} is not available")
            self.spin(0.1)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                raise OperatorError(f"{what}: no answer from {client.srv_name} within {self.service_timeout_s:.0f} s")
            self.spin(0.05)
        return future.result()

    def wait_for_services(self, clients, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        for client in clients:
            while not client.service_is_ready():
                if time.monotonic() > deadline or self.stop.is_set():
                    raise OperatorError(f"the graph did not offer {client.srv_name} within {timeout_s:.0f} s")
                self.spin(0.1)

    def say(self, text: str) -> None:
        self._instruction.publish(String(data=text))

    def release_estop(self) -> str | None:
        """Release the executor's e-stop, as a sim harness does between episodes (a new episode starts from a reset
        scene); the reason it was latched by, or None when it was not."""
        return latched_reason(self.call(self.release_client, Trigger.Request(), "release the e-stop").message)

    def reset(self, tasks, seed: int, variant: str, instructions=()):
        """Start an episode (saying `instructions`, one per task, instead of the suite's); its first EpisodeStatus
        (OperatorError if the sim refuses)."""
        reset = self.call(self.reset_client, ResetEpisode.Request(tasks=list(tasks), seed=seed, variant=variant,
                                                                  instructions=list(instructions)), "reset")
        if not reset.success:
            raise OperatorError(f"the sim refused the episode: {reset.message}")
        return reset.status
