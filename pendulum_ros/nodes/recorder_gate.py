"""The driver's side of the recorder gate: a lockstep driver does not outrun its recorder.

Declares ``record_gate`` (samples the recorder may be behind; 0: off, the default; the composed
graph sets it when it records) and ``record_gate_timeout``, subscribes to the recorder's
``recorder/progress`` and holds a sample back while :class:`~pendulum_ros.loop.driver.RecorderGate`
says so; a held sample goes out when a progress report opens the gate, or from the driver's
lockstep watchdog timer once a silent recorder's timeout has passed (then a warning: the bag
will miss samples, which the recorder counts as lost). In real time the driver never waits:
the gate is off whatever ``record_gate`` says.

Whatever ``record_gate`` says, a lockstep run's sample 0 waits (at most ``record_gate_timeout``)
for a recorder in the graph to report that it is ready (:meth:`DriverRecorderGate.may_start`): a
sample sent before its readers matched the writers on their side is lost with no sequence gap to
count it by. And the progress of any recorder in the namespace is followed, so
the composed graph's end waits for that recorder to write the run's last sample (graph.py,
``DRAIN_LIMIT``): a recorder frozen past the end still gets the publishers' histories (the
writers' 50 ms heartbeat, config/fastdds.xml, triggers the repair) and counts what they no
longer held as lost; when it gets nothing more, the graph's warning names the samples it misses
(msg_docs/recorder.md), where the tail was otherwise lost uncounted.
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
        unit="samples",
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

    def __init__(
        self,
        node: Node,
        dt: float,
        lockstep: bool,
        publish: Callable[[], None],
        stamp_ns: Callable[[], int],
        epoch_ns: Callable[[], int] = lambda: 0,
    ):
        values = declare(node, GATE_PARAMS)
        self.node, self.publish, self.dt = node, publish, dt
        # the next sample's stamp and the run's start [ns], integers: a real-time stamp carries the
        # ROS clock (~1.8e18 ns), which a float in seconds holds only to ~0.2 us
        self._stamp_ns, self._epoch_ns = stamp_ns, epoch_ns
        self.gate = RecorderGate(values["record_gate"] if lockstep else 0, dt, values["record_gate_timeout"])
        self.lockstep = lockstep
        self.held = False
        self.last_ns: int | None = None  # the newest sample that went out
        # any recorder in the namespace, gate or none, real time or lockstep: its progress tells
        # when the bag holds the last sample of the run, so the graph's end waits for it (a
        # recorder frozen past the run's end would otherwise lose the tail without a count)
        node.create_subscription(Clock, PROGRESS, self._on_progress, PROGRESS_QOS, raw=True)
        if self.gate.max_lag:
            create_timer(node, RETRY_PERIOD, self.retry)  # a silent recorder's timeout passes without a report

    @classmethod
    def of(cls, driver) -> DriverRecorderGate:
        """The gate of a :class:`~pendulum_ros.nodes.driver.DriverNode` (``dt`` and its config known;
        its ledger is read when a sample goes out)."""
        stamp, epoch = (lambda: driver.ledger.stamp_ns(driver.k)), (lambda: driver.ledger.epoch_ns)
        return cls(driver, driver.dt, driver.config.lockstep, driver._publish, stamp, epoch)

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

    def may_start(self) -> bool:
        """Lockstep: whether sample 0 may go out now (a recorder in the graph reported that it is
        ready, gate or none: :meth:`RecorderGate.may_start`); real time: always."""
        if not self.lockstep:
            return True
        was = self.gate.start_gave_up
        ok = self.gate.may_start(self.recorder_seen(), time.monotonic())
        if self.gate.start_gave_up and not was:
            self.node.get_logger().warning(
                f"a recorder is in the graph but reported nothing for {self.gate.timeout:g} s: "
                "the run starts without it (its bag may miss the first samples)"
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

    def recorder_seen(self) -> bool:
        """Whether a recorder reported progress or its progress publisher is in the graph now."""
        return self.gate.written_ns is not None or self.node.count_publishers(PROGRESS) > 0

    def drained(self) -> bool:
        """Whether the recorder has written the last sample that went out (True without a recorder,
        or once the driver gave up on a silent one)."""
        if self.gate.gave_up or self.last_ns is None or not self.recorder_seen():
            return True
        return self.gate.caught_up(self.last_ns)

    def behind(self) -> str:
        """What the recorder has not confirmed: for the warning when the graph stops waiting (run
        times: stamps less the driver's epoch)."""
        epoch = self._epoch_ns()
        last = ((self.last_ns or epoch) - epoch) / 1e9
        if self.gate.written_ns is None:
            return f"it reported no sample written; the run's last sample was t = {last:.3f} s"
        written = (self.gate.written_ns - epoch) / 1e9
        missing = round(last / self.dt) - round(written / self.dt)
        return f"it confirmed t = {written:.3f} s of the run's last sample t = {last:.3f} s: {missing} samples"

    def _on_progress(self, raw: bytes) -> None:
        try:
            self.gate.progress(stamp_ns(raw), time.monotonic())
        except CdrError:  # a malformed report is no progress
            return
        self.retry()

    def describe(self) -> str:
        return self.gate.describe()
