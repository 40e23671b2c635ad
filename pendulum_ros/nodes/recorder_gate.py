"""The driver's side of the recorder gate: a lockstep driver does not outrun its recorder.

Declares ``record_gate`` (samples the recorder may be behind; 0: off, the default; the composed
graph sets it when it records) and ``record_gate_timeout``, subscribes to the recorder's
``recorder/progress`` and holds a sample back while :class:`~pendulum_ros.loop.driver.RecorderGate`
says so; a held sample goes out when a progress report opens the gate, or from the driver's
lockstep watchdog timer once a silent recorder's timeout has passed (then a warning: the bag
will miss samples, which the recorder counts as lost). In real time the driver never waits:
the gate is off whatever ``record_gate`` says.
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from ..analysis.recording import PROGRESS
from ..cdr import CdrError, stamp_ns
from ..loop.driver import RecorderGate
from .common import create_timer
from .parameters import Param, declare
from .recorder import PROGRESS_QOS

#: What the composed graph gives a lockstep driver when it records: the reader queues and the
#: publishers' histories hold 1000 samples, so 200 leaves room for the recorder's batches
COMPOSED_GATE = 200
#: How often a held sample is looked at again without a progress report [s]
RETRY_PERIOD = 0.05

GATE_PARAMS = (
    Param(
        "record_gate",
        0,
        "lockstep: hold a sample while the recorder has written joint_states more than this many samples "
        "older (0: no gate; the composed graph sets it when it records)",
        low=0,
        high=900,
    ),
    Param(
        "record_gate_timeout",
        10.0,
        "lockstep: stop waiting for a recorder silent for this long (the bag then misses samples)",
        "s",
        0.1,
        600.0,
    ),
)


class DriverRecorderGate:
    """``publish()`` of the driver's sample, now or once the recorder has caught up."""

    def __init__(self, node: Node, dt: float, lockstep: bool, publish: Callable[[], None], stamp: Callable[[], float]):
        values = declare(node, GATE_PARAMS)
        self.node, self.publish, self.stamp = node, publish, stamp
        self.gate = RecorderGate(values["record_gate"] if lockstep else 0, dt, values["record_gate_timeout"])
        self.held = False
        self.last_ns: int | None = None  # the newest sample that went out
        # a recorder beside the graph (record_gate > 0): its progress also tells when the bag
        # holds the last sample of the run (real time too, where the driver never waits)
        self.watching = values["record_gate"] > 0
        if self.watching:
            node.create_subscription(Clock, PROGRESS, self._on_progress, PROGRESS_QOS, raw=True)
            create_timer(node, RETRY_PERIOD, self.retry)  # a silent recorder's timeout passes without a report

    @classmethod
    def of(cls, driver) -> DriverRecorderGate:
        """The gate of a :class:`~pendulum_ros.nodes.driver.DriverNode` (``dt`` and its config known;
        its ledger is read when a sample goes out)."""
        return cls(driver, driver.dt, driver.config.lockstep, driver._publish, lambda: driver.ledger.stamp(driver.k))

    def _stamp_ns(self) -> int:
        return int(round(self.stamp() * 1e9))

    def open(self) -> bool:
        """Whether the next sample may go out now (the start: the recorder reported it is ready)."""
        was = self.gate.gave_up
        ok = self.gate.may_publish(self._stamp_ns(), time.monotonic())
        if self.gate.gave_up and not was:
            self.node.get_logger().warning(
                f"recorder silent for {self.gate.timeout:g} s: no longer waiting for it; "
                "the bag will miss samples (the recorder counts them as lost)"
            )
        return ok

    def publish_or_hold(self) -> None:
        """The next sample, if the gate is open; else it waits for :meth:`retry`."""
        if self.open():
            self._go()
        else:
            self.held = True

    def retry(self) -> None:
        """A held sample goes out if the gate is open now (progress came, or the timeout passed)."""
        if self.held and self.open():
            self.held = False
            self._go()

    def _go(self) -> None:
        self.last_ns = self._stamp_ns()
        self.publish()

    def drained(self) -> bool:
        """Whether the recorder has written the last sample that went out (True without a recorder,
        or once the driver gave up on a silent one)."""
        return not self.watching or self.gate.gave_up or self.last_ns is None or self.gate.caught_up(self.last_ns)

    def _on_progress(self, raw: bytes) -> None:
        try:
            self.gate.progress(stamp_ns(raw), time.monotonic())
        except CdrError:  # a malformed report is no progress
            return
        self.retry()

    def describe(self) -> str:
        return self.gate.describe()
