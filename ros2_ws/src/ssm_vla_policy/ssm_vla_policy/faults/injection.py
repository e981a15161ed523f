"""The fault injector: a node between the (simulated) driver and cameras and the stack, and a chunk source.

The runner starts the sim bridge with the camera streams a fault needs remapped under `fault_proxy/`;
this node relays them to the topics the stack reads, and while a fault is active it drops, freezes or
re-stamps what it relays, as a failing cable or camera would. Joint-state faults are the bridge's own
(its fault_joint_states parameters, set from here): a relayed state would come a process hop late, and
on a busy machine that lateness alone trips the executor's 50 ms state watchdog. This node also sends
bad action chunks beside the policy's, and records the executor's joint commands and the measured arm for
the CommandMonitor. Its executor spins in a thread of its own, so the relay never waits for the runner.
"""

from __future__ import annotations

import copy
import threading
import time

import numpy as np
import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import CameraInfo, Image, JointState
from ssm_vla.interface import CAMERA_NAMES, DRIVER, DRIVER_JOINT_NAMES, STACK, JointStateError, camera_topic, \
    joint_positions

from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_ros import qos
from ssm_vla_policy.faults.command_monitor import CommandMonitor, unseen_commands
from ssm_vla_ros.node_runtime import shut_down, to_seconds, to_time

PROXY_NAMESPACE = "fault_proxy"
CHUNK_FAULT_RATE_HZ = 10.0  # bad chunks, as often as a policy replans
BRIDGE_NODE = "piper_sim_bridge"
# the stack's fault kinds -> the bridge's fault_joint_states values
DRIVER_STATE_FAULTS = {"drop_joint_states": "drop", "nan_joint_state": "nan", "joint_state_missing_joint": "missing_joint"}
PARAMETER_TIMEOUT_S = 5.0


def relayed_topics(streams: tuple[str, ...]) -> list[tuple[str, type, object]]:
    """(topic, type, QoS) of the camera streams the injector stands between (camera names). Only those a fault
    needs: every relayed message costs a hop through this process."""
    unknown = set(streams) - set(CAMERA_NAMES)
    if unknown:
        raise ValueError(f"the injector relays camera streams only ({', '.join(CAMERA_NAMES)}); got {sorted(unknown)}")
    topics: list[tuple[str, type, object]] = []
    for camera in CAMERA_NAMES:
        if camera in streams:
            topics += [(camera_topic(camera, "rgb"), Image, qos.SENSOR_DATA),
                       (camera_topic(camera, "depth"), Image, qos.SENSOR_DATA),
                       (camera_topic(camera, "rgb_info"), CameraInfo, qos.SENSOR_DATA),
                       (camera_topic(camera, "depth_info"), CameraInfo, qos.SENSOR_DATA)]
    return topics


def proxy_remappings(streams: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """The bridge's remappings: it publishes these streams under fault_proxy/, the injector relays them on."""
    return tuple((topic, f"{PROXY_NAMESPACE}/{topic}") for topic, _, _ in relayed_topics(streams))


def _shift(stamp, offset_s: float):
    return to_time(max(0.0, to_seconds(stamp) + offset_s))


class FaultInjector:
    def __init__(self, monitor: CommandMonitor, streams: tuple[str, ...] = (), domain_id: int | None = None):
        self.monitor = monitor
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("fault_injector", context=self.context,
                                      parameter_overrides=[Parameter("use_sim_time", value=True)])
        self._lock = threading.Lock()
        self.fault = ""  # the active fault kind ("" none)
        self.target = ""
        self.params: dict = {}
        self._frozen: dict[str, Image] = {}  # topic -> the frame a frozen camera repeats
        self.relayed = self.dropped = self.corrupted = 0
        self.chunks_sent = 0
        self.latest_chunk: ActionChunk | None = None  # the policy's newest, for floods and as a template
        self._publishers = {}
        for topic, kind, profile in relayed_topics(streams):
            self._publishers[topic] = self.node.create_publisher(kind, topic, profile)
            self.node.create_subscription(kind, f"{PROXY_NAMESPACE}/{topic}",
                                          lambda msg, topic=topic: self._relay(topic, msg), profile)
        self._chunk_pub = self.node.create_publisher(ActionChunk, STACK.action_chunk, qos.COMMANDS)
        self.node.create_subscription(ActionChunk, STACK.action_chunk, self._on_chunk, qos.COMMANDS)
        self._last_sequence = 0  # the executor's publication sequence number of the newest command
        self.node.create_subscription(JointState, DRIVER.joint_command, self._on_command, qos.AUDIT)
        self.node.create_subscription(JointState, DRIVER.joint_states, self._on_measured, qos.AUDIT)
        self._parameters = self.node.create_client(SetParameters, f"/{BRIDGE_NODE}/set_parameters")
        self._chunk_timer = None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, name="fault-injector", daemon=True)
        self._spinner.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutting down under a callback
                if self.context.ok():
                    raise

    def close(self) -> None:
        shut_down(context=self.context)
        self._spinner.join(2.0)
        self.node.destroy_node()

    # -- faults ----------------------------------------------------------------------------------------
    def start(self, fault: str, target: str = "", params: dict | None = None) -> None:
        with self._lock:
            self.fault, self.target, self.params = fault, target, dict(params or {})
            self._frozen = {}
        if fault.startswith("chunk_"):
            rate = float(self.params.get("rate_hz", CHUNK_FAULT_RATE_HZ))
            # on the wall clock: a flood is a rate of messages, whatever sim time does
            self._chunk_timer = self.node.create_timer(1.0 / rate, self._send_bad_chunk,
                                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def clear(self) -> None:
        with self._lock:
            self.fault, self.target, self.params, self._frozen = "", "", {}, {}
        if self._chunk_timer is not None:
            self.node.destroy_timer(self._chunk_timer)
            self._chunk_timer = None

    def set_driver_fault(self, fault: str, joint: str = "") -> None:
        """Start (a key of DRIVER_STATE_FAULTS) or clear ("") the bridge's joint-state fault; returns once the
        bridge has it. RuntimeError when it does not answer or refuses."""
        value = DRIVER_STATE_FAULTS[fault] if fault else ""
        # the bridge applies one request's parameters one at a time: the joint first, then the fault on it
        parameters = [Parameter("fault_joint_states_joint", value=joint).to_parameter_msg()] if joint else []
        parameters.append(Parameter("fault_joint_states", value=value).to_parameter_msg())
        if not self._parameters.wait_for_service(timeout_sec=PARAMETER_TIMEOUT_S):
            raise RuntimeError(f"{BRIDGE_NODE} offers no set_parameters service: cannot inject {fault or 'clear'}")
        done = threading.Event()
        future = self._parameters.call_async(SetParameters.Request(parameters=parameters))
        future.add_done_callback(lambda _: done.set())
        if not done.wait(PARAMETER_TIMEOUT_S) or future.result() is None:
            raise RuntimeError(f"{BRIDGE_NODE} did not answer setting fault_joint_states={value!r} within "
                               f"{PARAMETER_TIMEOUT_S:g} s")
        refused = [r.reason for r in future.result().results if not r.successful]
        if refused:
            raise RuntimeError(f"{BRIDGE_NODE} refused fault_joint_states={value!r}: {'; '.join(refused)}")

    # -- the relay -------------------------------------------------------------------------------------
    def _relay(self, topic: str, msg) -> None:
        with self._lock:
            out = self._apply(topic, msg)
        if out is None:
            self.dropped += 1
            return
        self.relayed += 1
        self._publishers[topic].publish(out)

    def _on_measured(self, msg: JointState) -> None:
        """The driver's state as the stack gets it, for the monitor: the measured arm, with the driver's stamp."""
        try:
            positions = joint_positions(msg, DRIVER_JOINT_NAMES)
        except JointStateError:  # a faulted state (NaN, a joint left out): the stack gets no measurement
            return
        self.monitor.add_measured(time.monotonic(), positions, to_seconds(msg.header.stamp))

    def _apply(self, topic: str, msg):
        """What the stack gets instead of `msg` under the active fault (None: nothing)."""
        fault, target = self.fault, self.target
        camera = topic.startswith(f"cameras/{target}/") if target else False
        if fault == "drop_camera" and camera:
            return None
        if fault == "freeze_camera" and camera and isinstance(msg, Image):
            frozen = self._frozen.setdefault(topic, msg)
            if frozen is msg:
                return msg
            # the same picture, with the new frame's stamp
            repeat = Image(header=msg.header, height=frozen.height, width=frozen.width, encoding=frozen.encoding,
                           is_bigendian=frozen.is_bigendian, step=frozen.step, data=frozen.data)
            self.corrupted += 1
            return repeat
        if fault == "camera_stamps_back" and camera:
            msg.header.stamp = _shift(msg.header.stamp, float(self.params.get("offset_s", -0.5)))
            self.corrupted += 1
            return msg
        return msg

    # -- chunks ----------------------------------------------------------------------------------------
    def _on_chunk(self, msg: ActionChunk) -> None:
        if msg.header.frame_id != "fault_injector":
            self.latest_chunk = msg

    def _send_bad_chunk(self) -> None:
        template = self.latest_chunk
        if template is None:
            return
        with self._lock:
            fault, params = self.fault, self.params
        msg = copy.deepcopy(template)
        actions = np.asarray(msg.actions, dtype=float)
        if fault == "chunk_flood":
            self._chunk_pub.publish(template)  # the policy's own newest chunk, again and again
            self.chunks_sent += 1
            return
        msg.header.frame_id = "fault_injector"  # so this node does not take it for the policy's
        if fault == "chunk_nan":
            actions[::3] = float("nan")
        elif fault == "chunk_huge":
            actions = np.full_like(actions, 1000.0)
        elif fault == "chunk_wrong_space":
            if self.chunks_sent % 2:
                msg.action_space = "no_such_space@1"
            else:
                actions = actions[:-1]  # horizon * action_dim no longer matches
        elif fault in ("chunk_stale", "chunk_future"):
            msg.header.stamp = _shift(self.node.get_clock().now().to_msg(), float(params.get("offset_s", 0.0)))
        msg.actions = actions.tolist()
        self._chunk_pub.publish(msg)
        self.chunks_sent += 1

    # -- the executor's output -------------------------------------------------------------------------
    def _on_command(self, msg: JointState, info: dict) -> None:
        stamp = to_seconds(msg.header.stamp) if msg.header.stamp.sec or msg.header.stamp.nanosec else None
        sequence = info.get("publication_sequence_number") or 0
        lost, unseen = unseen_commands(sequence, self._last_sequence)
        self._last_sequence = sequence
        self.monitor.add(time.monotonic(), msg.position, stamp, lost_before=lost, unseen_at_start=unseen)
