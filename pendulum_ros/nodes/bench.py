"""The measuring processes of ``bench``: ``python -m pendulum_ros bench --worker KIND [--ros-args ...]``.

The harness (:mod:`pendulum_ros.perf.harness`, ROS-free) starts them and reads what
they print: the window markers (``START``, ``END``) and one ``RESULT`` line of JSON.

- ``composed``: the supervisor's composition with :class:`BenchDriverNode` in place of
  the driver (real time or lockstep);
- ``driver``: :class:`BenchDriverNode` alone (the five-process graph);
- ``pingpong`` / ``ping`` / ``pong``: the bare two-node floor in one process or two.
"""

from __future__ import annotations

import json
import math
import sys
import time

from rclpy.node import Node
from std_msgs.msg import Float64

from ..perf.benchmarks import DONE, END, MEASURE, RESULT, START, LoopTimer
from .common import PUBLISH_QOS, SAMPLE_QOS, descriptor, run_nodes
from .driver import DriverNode


def _marker(phase: str) -> None:
    if phase == MEASURE:
        print(START, flush=True)
    elif phase == DONE:
        print(END, flush=True)


# ---------------------------------------------------------------------------- measuring nodes


class BenchDriverNode(DriverNode):
    """The driver, timing each sample from ``joint_states`` out to ``command`` back.

    Real time: the window of ``bench_window`` s starts after ``bench_warmup`` s of
    answered samples and a drain (see :class:`~pendulum_ros.perf.benchmarks.LoopTimer`);
    the node finishes at its end. Lockstep: wall time from the first sample to the
    last (the ``duration`` parameter ends the run as usual).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        window = self.declare_parameter(
            "bench_window", 30.0, descriptor("measurement window [s]", read_only=True)
        ).value
        warmup = self.declare_parameter(
            "bench_warmup", 2.0, descriptor("answered samples before the window [s]", read_only=True)
        ).value
        self.with_recorder = self.declare_parameter(
            "bench_recorder",
            False,
            descriptor("a recorder must have matched the driver's publishers before the window", read_only=True),
        ).value
        self.timer = LoopTimer(self.dt, window, warmup=warmup, on_phase=self._phase)
        self._perf = time.perf_counter
        self._k_first = self._k_last = -1
        self._lockstep_t0 = math.nan
        self._lockstep_t1 = math.nan
        self._cpu0 = time.process_time()

    def _phase(self, phase: str) -> None:
        if phase == MEASURE:
            self._k_first = self.k + 1  # the window's first sample (real time: published after the next step)
        elif phase == DONE:
            self._k_last = self.k
        _marker(phase)

    def _publish(self) -> None:
        self.timer.published(self._perf())
        super()._publish()

    def _on_command(self, msg) -> None:
        self.timer.replied(self._perf())
        super()._on_command(msg)

    def _realtime_tick(self) -> None:
        if self.finished:
            return
        if (
            self.with_recorder
            and self.timer.phase == "warmup"
            and (self.pub_js.get_subscription_count() < 2 or self.pub_truth.get_subscription_count() < 1)
        ):
            self.timer.hold_warmup()  # DDS discovery of the recorder can take a second under load
        if not self.timer.tick(self._perf()):
            if self.timer.done:
                self.finished = True
            return
        super()._realtime_tick()

    def _start_when_connected(self) -> None:
        was = self._ready
        super()._start_when_connected()
        if self._ready and not was:
            self._lockstep_t0 = time.perf_counter()
            print(START, flush=True)

    def _advance(self, u: float) -> None:
        super()._advance(u)
        if self.lockstep and self.finished and math.isnan(self._lockstep_t1):
            self._lockstep_t1 = time.perf_counter()
            print(END, flush=True)

    def report(self) -> str:
        if self.lockstep and math.isnan(self._lockstep_t1):
            self._lockstep_t1 = time.perf_counter()
        if self.lockstep:
            res = {
                "wall_s": self._lockstep_t1 - self._lockstep_t0,
                "samples": float(self.k),
                "timeouts": float(self.lockstep_timeouts),
            }
        else:
            res = self.timer.summary()
            res["published_total"] = float(self.k)
            res["window_first_ns"] = float(round(self._k_first * self.dt * 1e9))
            res["window_last_ns"] = float(round(self._k_last * self.dt * 1e9))
        print(RESULT + json.dumps(res), flush=True)
        return super().report()


class PingNode(Node):
    """One end of the floor: publishes sample k at the period, times the echo."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bench_ping", **kwargs)
        period = self.declare_parameter("period", 0.001, descriptor("loop period [s]", read_only=True)).value
        window = self.declare_parameter(
            "bench_window", 30.0, descriptor("measurement window [s]", read_only=True)
        ).value
        warmup = self.declare_parameter(
            "bench_warmup", 2.0, descriptor("answered samples before the window [s]", read_only=True)
        ).value
        self.timer = LoopTimer(period, window, warmup=warmup, on_phase=_marker)
        self.pub = self.create_publisher(Float64, "bench/ping", PUBLISH_QOS)
        self.create_subscription(Float64, "bench/pong", self._on_pong, SAMPLE_QOS)
        self.create_timer(period, self._tick)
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


def _worker(kind: str, args: list[str]) -> int:
    holder: dict[str, Node] = {}

    def make(cls):
        def build() -> Node:
            holder[cls.__name__] = cls()
            return holder[cls.__name__]

        return build

    def finished() -> bool:
        n = holder.get("PingNode") or holder.get("BenchDriverNode")
        return bool(n is not None and n.finished)

    def on_exit() -> None:
        ping = holder.get("PingNode")
        if ping is not None:
            print(RESULT + json.dumps(ping.timer.summary()), flush=True)
        drv = holder.get("BenchDriverNode")
        if drv is not None:
            drv.stop_motor()
            print(drv.report())

    if kind == "composed":
        # the supervisor's own composition, with the measuring driver in place of the driver
        from . import driver, supervisor

        driver.DriverNode = BenchDriverNode  # type: ignore[misc]
        return supervisor.main(args)
    if kind == "driver":
        return run_nodes([make(BenchDriverNode)], args, until=finished, on_exit=on_exit)
    if kind == "pingpong":
        return run_nodes([make(PongNode), make(PingNode)], args, until=finished, on_exit=on_exit)
    if kind == "ping":
        return run_nodes([make(PingNode)], args, until=finished, on_exit=on_exit)
    if kind == "pong":
        return run_nodes([make(PongNode)], args)
    print(f"error: unknown worker {kind!r}", file=sys.stderr)
    return 2
