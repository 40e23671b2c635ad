"""The recorder's own process: a wait-set loop that takes serialized messages, with their
MessageInfo, straight from the recorder's subscriptions.

An executor costs tens of microseconds per callback, and the EventsExecutor (cheap) cannot
hand a callback its MessageInfo, which the loss accounting needs (sequence numbers). Here one
rcl wait set holds every subscription of the :class:`~pendulum_ros.nodes.recorder.RecorderNode`;
after each wake-up every subscription is drained with ``take_message(raw=True)`` (bytes and
info, about 2.5 us a message here), then the loop sleeps ``BATCH_PERIOD`` so that one wake-up
takes a batch (the reader queues hold 1000 messages a topic). Every ``EXECUTOR_PERIOD`` a
SingleThreadedExecutor runs whatever else the node has (its diagnostics and heartbeat timers,
parameter services; a message it happens to take goes through the same callback).

SIGINT / SIGTERM: the loop keeps taking until no message arrived for ``QUIET`` s (at most
``DRAIN_LIMIT`` s), so what the graph published before it ended is in the bag, then the node
closes the bag. A write error (disk full, read-only, I/O) ends the loop at once: the node has
closed the bag at its last flushed chunk and logged one ERROR line; the process exits 1.
A process that has not ended ``HARD_DEADLINE`` s after the signal is ended by SIGALRM (a hung
rmw call must not leave a recorder behind; the bag is then ``recover``-able).
"""

from __future__ import annotations

import signal
import sys
import time
from typing import Callable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ..params import ConfigError
from .common import init_ros

#: Sleep after a wake-up that took messages, so that the next one takes a batch [s]
BATCH_PERIOD = 0.01
#: The longest single wait, so a stop flag is seen promptly [s]
WAIT_PERIOD = 0.05
#: How often the node's timers and services run [s]
EXECUTOR_PERIOD = 0.05
#: After a stop: drain until nothing came for QUIET s, at most DRAIN_LIMIT s
QUIET = 0.2
DRAIN_LIMIT = 3.0
#: Wall seconds after a stop signal before SIGALRM ends the process
HARD_DEADLINE = 15


class TakeLoop:
    """Takes every message of ``node``'s subscriptions into ``node.take`` (see the module doc)."""

    def __init__(self, node, executor) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.node, self.executor = node, executor
        self.subs = [(topic, sub, sub.msg_type) for topic, sub in node.subscriptions_by_topic.items()]
        self.wait_set = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)
        self._next_executor = 0.0

    def round(self, wait: float) -> int:
        """Wait up to ``wait`` s for a message, take all there are; how many were taken."""
        ws = self.wait_set
        ws.clear_entities()
        for _topic, sub, _t in self.subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(wait * 1e9))
        now, wall = time.monotonic(), time.time_ns()
        taken, take = 0, self.node.take
        for topic, sub, msg_type in self.subs:
            with sub.handle:
                pull = sub.handle.take_message
                got = pull(msg_type, True)
                while got is not None:
                    take(topic, got[0], got[1], now, wall)
                    taken += 1
                    got = pull(msg_type, True)
        self.node.after_batch(now)
        if now >= self._next_executor:
            self._next_executor = now + EXECUTOR_PERIOD
            self.executor.spin_once(timeout_sec=0.0)
        return taken

    def run(self, stop: Callable[[], bool]) -> None:
        """Record until ``stop()`` or a write failure."""
        while not stop() and rclpy.ok() and not self.node.failure:
            if self.round(WAIT_PERIOD):
                time.sleep(BATCH_PERIOD)

    def drain(self, quiet: float = QUIET, limit: float = DRAIN_LIMIT) -> None:
        """Keep taking until nothing arrived for ``quiet`` s (at most ``limit`` s)."""
        end = time.monotonic() + limit
        still = time.monotonic()
        while rclpy.ok() and time.monotonic() < end and not self.node.failure:
            if self.round(0.02):
                still = time.monotonic()
            elif time.monotonic() - still >= quiet:
                return


def run_recorder(make: Callable[[], Node], argv: Sequence[str] | None = None) -> int:
    """``python -m pendulum_ros recorder`` (``make``: the RecorderNode): exit 0 after a clean
    close, 2 on bad input (a bag that cannot be started: exists, read-only, too little space),
    1 after a write failure (one ERROR line, the bag closed at its last good chunk)."""
    if not init_ros(list(sys.argv[1:] if argv is None else argv)):
        return 2
    stopped = [False]

    def on_signal(_sig, _frame) -> None:
        if not stopped[0]:
            signal.alarm(HARD_DEADLINE)
        stopped[0] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        try:
            node = make()
        except (ConfigError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        loop = TakeLoop(node, executor)
        try:
            loop.run(lambda: stopped[0])
        except KeyboardInterrupt:
            pass
        loop.drain()
        return 1 if node.finish() else 0
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
