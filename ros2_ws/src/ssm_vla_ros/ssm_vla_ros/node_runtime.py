"""What every node of the stack shares: `--help`, parameter declaration, diagnostics, clean exit."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import rclpy
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node

from ssm_vla.config import ConfigError, parameters_of
from ssm_vla.interface import STACK
from ssm_vla_ros import qos

# Which rclpy executor a node spins: "events" (rclpy.experimental's EventsExecutor: callbacks dispatched from C++,
# no wait set rebuilt per wake; 40 % less CPU for the lock-step eval graph, docs/BENCHMARKS.md) or "single"
# (rclpy's SingleThreadedExecutor).
EXECUTOR_ENV = "SSM_VLA_EXECUTOR"
EXECUTORS = ("events", "single")

# What a publish raises once SIGINT/SIGTERM has shut the context down. rclpy exports it nowhere public; this is
# the name rclpy itself uses (not the private extension module).
RCLError = rclpy_implementation.RCLError
T = TypeVar("T")

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def to_seconds(t) -> float:
    """builtin_interfaces Time or Duration as float seconds."""
    return t.sec + t.nanosec * 1e-9


def _sec_nanosec(seconds: float) -> tuple[int, int]:
    # Split before scaling: seconds * 1e9 near 1.8e18 has a 256 ns float spacing, so a stamp would
    # not survive the round trip Time -> float -> Time; the whole seconds are exact, the fraction fits.
    whole = math.floor(seconds)
    nanosec = round((seconds - whole) * 1e9)
    if nanosec == 1_000_000_000:
        whole, nanosec = whole + 1, 0
    return whole, nanosec


def to_time(seconds: float) -> Time:
    """Float seconds as builtin_interfaces/Time (rounded to the nanosecond; to_seconds gives `seconds` back)."""
    sec, nanosec = _sec_nanosec(seconds)
    return Time(sec=sec, nanosec=nanosec)


def to_duration(seconds: float) -> Duration:
    """Float seconds as builtin_interfaces/Duration (rounded to the nanosecond)."""
    sec, nanosec = _sec_nanosec(seconds)
    return Duration(sec=sec, nanosec=nanosec)


class NodeConfigError(ValueError):
    """A node cannot start with the parameters it was given (reported in one line, exit code 2)."""


def declare(node: Node, name: str, default: Any, description: str, read_only: bool = True,
            bounds: tuple[float, float] | None = None, choices: tuple[str, ...] | None = None) -> Any:
    """Declare one parameter with a description and return its value (after overrides).

    Read-only unless the caller says otherwise: the nodes read their parameters once, at start-up, and a
    parameter that accepted `ros2 param set` and went on doing the old thing would lie (a velocity scale
    the arm ignores). A parameter declared with read_only=False must be applied by the node's own
    set-parameters callback.

    `bounds` (inclusive) becomes the descriptor's integer or floating-point range, so `ros2 param describe`
    shows it and ROS itself refuses a value outside it. A refused value (out of range, or of the wrong
    type) is a NodeConfigError naming the parameter: one line and exit code 2."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if bounds is not None:
        low, high = bounds
        if isinstance(default, bool) or not isinstance(default, (int, float)) or not low <= default <= high:
            raise TypeError(f"{name}: bounds {bounds} need a number default inside them, got {default!r}")
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
        descriptor.additional_constraints = f"in [{low:g}, {high:g}]"
    if choices is not None:
        descriptor.additional_constraints = "one of " + ", ".join(map(repr, choices))
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except InvalidParameterValueException as exc:
        limits = f" must be in [{bounds[0]:g}, {bounds[1]:g}]" if bounds is not None else ""
        raise NodeConfigError(f"parameter {name}{limits}: {exc.args[0]}") from None
    except InvalidParameterTypeException as exc:
        raise NodeConfigError(f"parameter {name} takes a {type(default).__name__} (e.g. {default!r}): "
                              f"{exc.args[0]}") from None
    if choices is not None and value not in choices:
        raise NodeConfigError(f"parameter {name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def declare_parameters(node: Node, cls: type[T], where: str = "") -> T:
    """Declare one parameter per field of the parameters dataclass `cls`, each as its field says (default,
    description, range, read-only unless `run_time`), and return `cls` built from the values. A value outside
    the field's choices, or one the dataclass refuses, is a NodeConfigError: one line and exit code 2."""
    values = {}
    for info in parameters_of(cls):
        value = declare(node, info.name, info.default, info.description, read_only=not info.run_time,
                        bounds=info.bounds, choices=info.choices)
        values[info.name] = tuple(value) if isinstance(info.default, list) else value
    try:
        return cls(**values)
    except (ConfigError, ValueError) as exc:
        raise NodeConfigError(f"{where or node.get_name() + ' parameters'}: {exc}") from None


def diagnostic_status(
    level: bytes, name: str, message: str, values: dict[str, Any] | None = None, hardware_id: str = "piper"
) -> DiagnosticStatus:
    """A diagnostic_msgs status; values are shown as strings, as diagnostic viewers expect."""
    return DiagnosticStatus(
        level=level,
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in (values or {}).items()],
    )


class DiagnosticsPublisher:
    """Publishes the statuses a callback returns on /diagnostics at a fixed period (period_s None: only when
    `publish()` is called, for a node that reports on a timer of its own)."""

    def __init__(self, node: Node, collect: Callable[[], list[DiagnosticStatus]], period_s: float | None = 1.0):
        self._node = node
        self._collect = collect
        self._pub = node.create_publisher(DiagnosticArray, STACK.diagnostics, qos.STATUS)
        self._timer = None if period_s is None else node.create_timer(period_s, self.publish)

    def publish(self) -> None:
        msg = DiagnosticArray(status=self._collect())
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)


@contextlib.contextmanager
def until_shutdown(context: rclpy.context.Context | None = None) -> Iterator[None]:
    """Around a spin: SIGINT or SIGTERM ending it is the way out, not an error.

    The signal shuts the context down wherever the spin happens to be: in the wait (KeyboardInterrupt,
    ExternalShutdownException), or under a message take or a wait set being made, which rclpy 7.1 reports as a
    RuntimeError (RCLError "the given context is not valid"). Such an error while the context (default: rclpy's
    global one) is still up is real and goes on up."""
    try:
        yield
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if rclpy.ok(context=context):
            raise


def shut_down(context: rclpy.context.Context | None = None) -> None:
    """Shut the context (default: rclpy's global one) down, if a signal has not done so already.

    rclpy's signal handler shuts the context down from a thread of its own, so it can get there between
    try_shutdown's check and its call; the call then raises RCLError "rcl_shutdown already called", which is no
    error here. (Seen once in 350 SIGINTs of the node executables beside two trainings, RELIABILITY finding 20.)"""
    try:
        rclpy.try_shutdown(context=context)
    except RuntimeError:
        if rclpy.ok(context=context):
            raise


def preload(modules: Sequence[str]) -> bool:
    """Import `modules` with a SIGINT held back until the imports are done; False when one came meanwhile (the
    caller then exits cleanly, before touching ROS).

    A KeyboardInterrupt raised inside an extension module's initialisation can abort the process: torch's c10d
    bindings do not catch it, and `import torch` then ends in std::terminate (SIGABRT, RELIABILITY finding 20).
    A handler that only notes the signal lets the imports finish. (Blocking the signal would not do: a
    process-directed signal goes to any thread that does not block it, and numpy's and rclpy's threads exist.)"""
    signals: list[int] = []
    previous = signal.getsignal(signal.SIGINT)
    if previous != signal.SIG_IGN:  # SIG_IGN: a background job's, which no SIGINT ends before rclpy.init anyway
        signal.signal(signal.SIGINT, lambda signum, _frame: signals.append(signum))
    try:
        for name in modules:
            importlib.import_module(name)
    finally:
        signal.signal(signal.SIGINT, previous)
    return not signals


def run_node(node_factory: Callable[[], Node], description: str, argv: Sequence[str] | None = None,
             heavy_imports: Sequence[str] = ()) -> int:
    """Entry point body of every node executable.

    `--help` prints the description and exits without touching ROS; everything else is passed to
    rclpy (so `--ros-args -p name:=value -r from:=to` works). SIGINT and SIGTERM end the node
    cleanly with exit code 0. `heavy_imports`: modules the node would otherwise import once it is on the graph
    (torch for the policy), imported before it joins it, with a SIGINT held back until they are done (`preload`).
    """
    args = list(sys.argv if argv is None else argv)
    non_ros = rclpy.utilities.remove_ros_args(args)
    parser = argparse.ArgumentParser(
        prog=non_ros[0].rsplit("/", 1)[-1] if non_ros else None,
        description=description,
        epilog="ROS arguments go after --ros-args, e.g. --ros-args -p name:=value -r topic:=other_topic",
    )
    parser.parse_args(non_ros[1:])
    kind = os.environ.get(EXECUTOR_ENV) or EXECUTORS[0]
    if kind not in EXECUTORS:
        print(f"{parser.prog}: error: {EXECUTOR_ENV}={kind!r}: must be one of {', '.join(EXECUTORS)}", file=sys.stderr)
        return 2
    events = kind == "events"
    try:
        if not preload(heavy_imports):
            return 0
    except KeyboardInterrupt:  # one that reached Python just after the imports: still before the node exists
        return 0

    rclpy.init(args=args)
    node = None
    # Made before the node: once the node is on the graph, a SIGINT (a test's, a launch file's) must not land in the
    # executor's constructor, which leaves a half-made executor whose __del__ prints a traceback.
    executor = EventsExecutor() if events else SingleThreadedExecutor()
    try:
        with until_shutdown():
            node = node_factory()
            executor.add_node(node)
            if events:
                # EventsExecutor.spin() does not end on SIGINT in rclpy 7.1 (it spins at 100 % CPU); spin_once
                # raises ExternalShutdownException once the signal has shut the context down.
                while rclpy.ok():
                    executor.spin_once(timeout_sec=0.1)
            else:
                executor.spin()
    except NodeConfigError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        shut_down()
    return 0
