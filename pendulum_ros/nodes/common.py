"""Shared node plumbing: QoS, parameter descriptors, validation callbacks, process entry points."""

from __future__ import annotations

import signal
import sys
import time
from typing import Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..params import ConfigError

#: Per-sample data: reliable (lockstep must not lose a sample), shallow.
SAMPLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: Mode and other state topics: the last value reaches late joiners.
STATE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def descriptor(description: str, *, read_only: bool = False, low: float | None = None, high: float | None = None,
               constraints: str = "") -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, read_only=read_only, additional_constraints=constraints)
    if low is not None and high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return d


def choice_validator(node: Node, choices: dict[str, Sequence[str]], extra: Callable | None = None) -> None:
    """Reject set-parameter requests whose value is not one of the allowed choices (old value stays)."""

    def check(params) -> SetParametersResult:
        for p in params:
            if p.name in choices and p.value not in choices[p.name]:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} must be one of {', '.join(choices[p.name])}, got {p.value!r}")
        if extra is not None:
            return extra(params)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)


def run_nodes(factories: Sequence[Callable[[], Node]], args: Sequence[str] | None = None,
              until: Callable[[], bool] | None = None, on_exit: Callable[[], None] | None = None) -> int:
    """Create the nodes in one process and spin them in one executor.

    Exits 0 on Ctrl-C / SIGTERM or when ``until()`` becomes true, 2 on a bad
    configuration (one line on stderr, nothing published). ``on_exit`` runs
    before shutdown (the supervisor zeroes the command there).
    """
    from rclpy.signals import SignalHandlerOptions

    # our own SIGINT/SIGTERM handling: the context stays up until the command is zeroed
    rclpy.init(args=["pendulum_ros", *args] if args is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    stop = {"flag": False}

    def on_term(_sig, _frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    try:
        try:
            for make in factories:
                nodes.append(make())
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        for n in nodes:
            executor.add_node(n)
        try:
            while rclpy.ok() and not stop["flag"] and not (until is not None and until()):
                executor.spin_once(timeout_sec=0.05)
            if until is not None and until() and not stop["flag"]:
                # end of run: deliver what is still in flight (e.g. to the recorder) before closing
                end = time.monotonic() + 0.3
                while rclpy.ok() and time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.02)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return 0
    finally:
        if on_exit is not None:
            try:
                on_exit()
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
        for n in nodes:
            n.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
