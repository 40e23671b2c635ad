"""The measuring processes of ``bench``: ``python -m pendulum_ros bench --worker KIND [--ros-args ...]``.

The harness (:mod:`pendulum_ros.perf.harness`, ROS-free) starts them and reads what
they print: the window markers (``START``, ``END``) and one ``RESULT`` line of JSON.

- ``composed``: the supervisor's composition with a driver probed by
  :class:`BenchProbe` (:func:`bench_driver`) (real time or lockstep);
- ``driver``: the probed driver alone (the five-process graph);
- ``pingpong`` / ``ping`` / ``pong``: the bare two-node floor in one process or two.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Callable

from rclpy.node import Node
from std_msgs.msg import Float64

from ..perf.benchmarks import DONE, END, MEASURE, RESULT, START, LoopTimer
from .common import PUBLISH_QOS, SAMPLE_QOS, create_timer, run_node, run_nodes
from .driver import DriverNode
from .graph import run_graph
from .parameters import Param, declare


def _marker(phase: str) -> None:
    if phase == MEASURE:
        print(START, flush=True)
    elif phase == DONE:
        print(END, flush=True)


# ---------------------------------------------------------------------------- measuring nodes


#: The measurement window of every measuring node (the harness sets both)
WINDOW_PARAMS = (
    Param("bench_window", 30.0, "measurement window", unit="s"),
    Param("bench_warmup", 2.0, "answered samples before the window", unit="s"),
)
RECORDER_PARAM = Param(
    "bench_recorder", False, "a recorder must have matched the driver's publishers before the window"
)


class BenchProbe:
    """The bench's :class:`~pendulum_ros.nodes.driver.DriverProbe`: times each sample of the
    driver from ``joint_states`` out to ``command`` back.

    Real time: the window of ``bench_window`` s starts after ``bench_warmup`` s of
    answered samples and a drain (see :class:`~pendulum_ros.perf.benchmarks.LoopTimer`);
    the driver finishes at its end. Lockstep: wall time from the first sample to the
    last (the ``duration`` parameter ends the run as usual). The driver's exit report
    prints the result (``BENCH_RESULT {json}``) first.
    """

    def attach(self, node: DriverNode) -> None:
        self.node = node
        values = declare(node, (*WINDOW_PARAMS, RECORDER_PARAM))
        self.with_recorder = values["bench_recorder"]
        self.lockstep = node.config.lockstep
        self.timer = LoopTimer(node.dt, values["bench_window"], warmup=values["bench_warmup"], on_phase=self._phase)
        self._perf = time.perf_counter
        self._k_first = self._k_last = -1
        self._lockstep_t0 = math.nan
        self._lockstep_t1 = math.nan

    def _phase(self, phase: str) -> None:
        if phase == MEASURE:
            self._k_first = self.node.k + 1  # the window's first sample (real time: published after the next step)
        elif phase == DONE:
            self._k_last = self.node.k
        _marker(phase)

    def on_publish(self) -> None:
        self.timer.published(self._perf())

    def on_command(self) -> None:
        self.timer.replied(self._perf())

    def allow_tick(self) -> bool:
        node = self.node
        if (
            self.with_recorder
            and self.timer.phase == "warmup"
            and (node.out.js.get_subscription_count() < 2 or node.out.truth.get_subscription_count() < 1)
        ):
            self.timer.hold_warmup()  # DDS discovery of the recorder can take a second under load
        if not self.timer.tick(self._perf()):
            if self.timer.done:
                node.finished = True
            return False
        return True

    def on_start(self) -> None:
        self._lockstep_t0 = time.perf_counter()
        print(START, flush=True)

    def on_advance(self) -> None:
        if self.lockstep and self.node.finished and math.isnan(self._lockstep_t1):
            self._lockstep_t1 = time.perf_counter()
            print(END, flush=True)

    def on_report(self) -> None:
        node = self.node
        if self.lockstep and math.isnan(self._lockstep_t1):
            self._lockstep_t1 = time.perf_counter()
        if self.lockstep:
            res = {
                "wall_s": self._lockstep_t1 - self._lockstep_t0,
                "samples": float(node.k),
                "timeouts": float(node.lockstep_timeouts),
            }
        else:
            res = self.timer.summary()
            res["published_total"] = float(node.k)
            # the samples' stamps (real time: the ROS clock from the driver's epoch), as the bag has them
            res["window_first_ns"] = node.ledger.stamp_ns(self._k_first)  # an int: exact at 1e18 ns
            res["window_last_ns"] = node.ledger.stamp_ns(self._k_last)
        print(RESULT + json.dumps(res), flush=True)


def bench_driver(**kwargs) -> DriverNode:
    """A driver with the bench's probe (what the bench's driver and composed workers run)."""
    return DriverNode(probe=BenchProbe(), **kwargs)


class PingNode(Node):
    """One end of the floor: publishes sample k at the period, times the echo."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bench_ping", **kwargs)
        values = declare(self, (Param("period", 0.001, "loop period", unit="s"), *WINDOW_PARAMS))
        period = values["period"]
        self.timer = LoopTimer(period, values["bench_window"], warmup=values["bench_warmup"], on_phase=_marker)
        self.pub = self.create_publisher(Float64, "bench/ping", PUBLISH_QOS)
        self.create_subscription(Float64, "bench/pong", self._on_pong, SAMPLE_QOS)
        create_timer(self, period, self._tick)  # as the graph times its loop
        self.msg = Float64()
        self.k = 0
        self._perf = time.perf_counter
        self.finished = False

    def _tick(self) -> None:
        if not self.timer.tick(self._perf()):
            if self.timer.done:
                self.finished = True
            return
        self.k += 1
        self.msg.data = float(self.k)
        self.timer.published(self._perf())
        self.pub.publish(self.msg)

    def _on_pong(self, _msg) -> None:
        self.timer.replied(self._perf())


class PongNode(Node):
    """The other end: echoes every ping."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bench_pong", **kwargs)
        self.pub = self.create_publisher(Float64, "bench/pong", PUBLISH_QOS)
        self.create_subscription(Float64, "bench/ping", self.pub.publish, SAMPLE_QOS)


def _driver_exit(node: DriverNode) -> None:
    node.stop_motor()
    print(node.report())


def _ping_exit(node: PingNode) -> None:
    print(RESULT + json.dumps(node.timer.summary()), flush=True)


def _pingpong(args: list[str]) -> int:
    ping: list[PingNode] = []

    def make_ping() -> PingNode:
        ping.append(PingNode())
        return ping[0]

    return run_nodes(
        [PongNode, make_ping],
        args,
        until=lambda: bool(ping) and ping[0].finished,
        on_exit=lambda: ping and _ping_exit(ping[0]),
    )


#: worker kind -> entry (the harness starts ``bench --worker KIND [--ros-args ...]``)
WORKERS: dict[str, Callable[[list[str]], int]] = {
    # the supervisor's own composition, with the probed driver in the driver's role
    "composed": lambda args: run_graph(args, driver=bench_driver),
    "driver": lambda args: run_node(bench_driver, args, until=lambda n: n.finished, on_exit=_driver_exit),
    "pingpong": _pingpong,
    "ping": lambda args: run_node(PingNode, args, until=lambda n: n.finished, on_exit=_ping_exit),
    "pong": lambda args: run_nodes([PongNode], args),
}


def _worker(kind: str, args: list[str]) -> int:
    if kind in WORKERS:
        return WORKERS[kind](args)
    print(f"error: unknown worker {kind!r}", file=sys.stderr)
    return 2
