"""The in-process transport of the composed graph (``transport:=intra``): the nodes of one process
hand each other their serialized messages directly, and DDS carries a topic only while a reader
outside the process is matched (the recorder process, a plot, ``ros2 topic echo``).

:class:`Bus` is keyed by the resolved topic name. A publish queues ``(callback, bytes)`` for every
in-process reader of the topic; the process's executor runs :meth:`Bus.drain`, which delivers the
queue in publish order (a callback's own publishes go to the end of the queue, never into a nested
call), at most ``BATCH`` messages per run, so a lockstep chain that never ends by itself still lets
the executor run its timers and services in between. Who runs the drain (``drive``):

- ``task``: the first publish into an empty queue schedules one executor task (the
  EventsExecutor has no guard conditions; ``create_task`` is its cheapest wake-up here);
- ``inline`` (the default): a timer callback of the process (``nodes/common.py`` ``create_timer``)
  drains right after it returns, without an executor round trip; a publish outside a timer (a
  service, a DDS callback) or a batch left over schedules a task as above.

What leaves the process waits until the in-process readers had their messages: a DDS copy for
readers outside (the recorder, ``topic echo``) and a log line go to the bus's outbox with
:meth:`Bus.later`, written at the end of the drain. So a real-time sample's chain, driver to
estimator to controllers to supervisor and back, runs without the middleware's writes in between
(each a few tens of microseconds to a reader in another process, and an INFO line about a
millisecond); the driver has its command before they start. Readers outside get every message, in
publish order, a chain later.

The in-process readers keep their DDS subscriptions (publisher counts, ``ros2 topic info`` and the
exclusive-input rule see the same graph as with ``transport:=dds``; a foreign publisher in another
process still arrives over DDS and is judged, nodes/exclusive.py). What reaches such a subscription
from a publisher of this process is a copy of what the bus delivered, and is dropped.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Callable

#: Messages one drain delivers before it lets the executor run something else
BATCH = 64
#: The ways of running the drain (module docstring)
DRIVES = ("inline", "task")
#: Where a context keeps its bus
_KEY = "_pendulum_ros_bus"


class Bus:
    """The in-process readers of each topic, and the queue of what was published to them."""

    def __init__(self, drive: str = "inline", batch: int = BATCH, local_ignored: bool = False) -> None:
        if drive not in DRIVES:
            raise ValueError(f"in-process transport: drive must be one of {', '.join(DRIVES)}, got {drive!r}")
        self.drive, self.batch = drive, batch
        #: the process's participant ignores its own endpoints (config/fastdds_intra.xml): no DDS
        #: copies come back, and a DDS count holds only the endpoints of other processes
        self.local_ignored = local_ignored
        self.readers: dict[str, list[Callable[[bytes], None]]] = {}
        self.latched: dict[str, bytes] = {}  # the last message of a latched (transient local) topic
        self.dds_readers: dict[str, int] = {}  # in-process DDS subscriptions per topic (not readers outside)
        self.publishers: dict[str, int] = {}  # in-process publishers per topic (BusPublisher)
        self.senders: list[Any] = []  # those publishers and the conveniences (OnDemand), for rematch()
        self.inputs: list[Any] = []  # the exclusive inputs (nodes/exclusive.py), for rematch()
        self.feed: Any = None  # the recorder feed (nodes/feed.py) of a graph with a recorder process
        self.queue: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self.outbox: deque[tuple[Callable[..., Any], tuple]] = deque()  # work for after the drain (later)
        self.executor: Any = None  # set by start(); until then publishes only queue
        self.pending = False  # a drain is due (scheduled, or the running timer callback drains after it)
        self.delivered = 0
        self.tasks = 0  # executor tasks scheduled (the cost of the drive)
        self.failure: BaseException | None = None  # a reader's exception in a drain task, not raised yet

    def subscribe(self, topic: str, callback: Callable[[bytes], None], dds: bool = True) -> None:
        """``callback(raw)`` for every message published to ``topic`` (resolved) in this process;
        ``dds``: the reader keeps a DDS subscription on the topic too (counted, for :meth:`outside`)."""
        self.readers.setdefault(topic, []).append(callback)
        if dds:
            self.dds_readers[topic] = self.dds_readers.get(topic, 0) + 1
        if topic in self.latched:  # a late joiner of a latched topic gets its last value
            self.queue.append((callback, self.latched[topic]))
            self._due()

    def readers_of(self, topic: str) -> list[Callable[[bytes], None]]:
        """The (live) list of in-process readers of ``topic``."""
        return self.readers.setdefault(topic, [])

    def outside(self, topic: str, matched: int) -> int:
        """Readers outside the process among a publisher's ``matched`` DDS subscriptions."""
        return matched if self.local_ignored else matched - self.dds_readers.get(topic, 0)

    def local_readers(self, topic: str) -> int:
        """The in-process DDS subscriptions a publisher's matched count leaves out (local endpoints ignored)."""
        return self.dds_readers.get(topic, 0) if self.local_ignored else 0

    def publish(self, readers: list[Callable[[bytes], None]], raw: bytes) -> None:
        """Queue ``raw`` for ``readers`` (:meth:`readers_of`); delivered by the next drain."""
        if readers:
            append = self.queue.append
            for callback in readers:
                append((callback, raw))
            if not self.pending:
                self._due()

    def later(self, fn: Callable[..., Any], *args: Any) -> None:
        """``fn(*args)`` at the end of the drain that delivers what was published before it (a DDS
        write for readers outside, a log line), in the order asked; at once when no drain is due
        (nothing of this process waits to be delivered, e.g. on the way out)."""
        if self.pending:
            self.outbox.append((fn, args))
        else:
            fn(*args)

    def flush(self) -> None:
        """Run what :meth:`later` put off, in order; then the recorder feed's batch, once full."""
        outbox = self.outbox
        while outbox:
            fn, args = outbox.popleft()
            fn(*args)
        if self.feed is not None:
            self.feed.maybe_send()

    def latch(self, topic: str, raw: bytes) -> None:
        self.latched[topic] = raw

    def _due(self) -> None:
        if self.pending:
            return
        self.pending = True
        if self.executor is not None:
            self.tasks += 1
            self.executor.create_task(self._drain_task)

    def start(self, executor: Any) -> None:
        """The executor that runs the drains from now on (what was queued before goes first)."""
        self.executor = executor
        if self.queue:
            self.pending = False
            self._due()

    def drain(self) -> None:
        """Deliver at most ``batch`` queued messages in publish order, then :meth:`flush` the
        outbox; what is left is scheduled."""
        queue, left = self.queue, self.batch
        try:
            while queue and left:
                callback, raw = queue.popleft()
                left -= 1
                callback(raw)
        finally:
            self.delivered += self.batch - left
            try:
                self.flush()
            finally:
                self.pending = False
                if queue:
                    self._due()

    def _drain_task(self) -> None:
        """:meth:`drain` as an executor task. rclpy's EventsExecutor ends the process with a
        segmentation fault when a task raises (rclpy 9.1.2, ``test_intra.py``), before the driver
        could stop the motor, so a reader's exception is kept instead: the next drain is not run,
        and :meth:`raise_failure` raises it from the spin loop, where it ends the run as an
        exception in a timer or a DDS callback does."""
        if self.failure is not None:
            self.pending = False
            return
        try:
            self.drain()
        except BaseException as exc:  # noqa: BLE001 - kept and raised by raise_failure
            self.failure = exc

    def raise_failure(self) -> None:
        """Raise a reader's exception kept by a drain task (once)."""
        if self.failure is not None:
            exc, self.failure = self.failure, None
            raise exc

    def after(self, callback: Callable[[], None]) -> Callable[[], None]:
        """``callback`` as a timer callback that drains what it published right after it (``inline``)."""

        def tick() -> None:
            if self.pending:  # a drain is scheduled already: it delivers this tick's messages too
                callback()
                return
            self.pending = True
            try:
                callback()
            finally:
                self.drain()

        return tick


def rematch(bus: Bus) -> None:
    """Before a run's first sample: each publisher asks the middleware whether a reader outside
    is matched (between two polls it sends nothing to DDS; nodes/outputs.py), and each
    exclusive input looks its publisher up (a graph query, else in sample 0's chain)."""
    for sender in bus.senders:
        sender.poll()
    for exclusive in bus.inputs:
        exclusive.poll()


def activate(context: Any, drive: str = "inline", batch: int | None = None, local_ignored: bool = False) -> Bus:
    """Give ``context`` (the graph's) a bus: the nodes created in it from now on use it."""
    bus = Bus(drive, batch or BATCH, local_ignored)
    context.__dict__[_KEY] = bus
    return bus


def deactivate(context: Any) -> None:
    """``context`` has no bus (its nodes talk over DDS only)."""
    context.__dict__.pop(_KEY, None)


def _now(fn: Callable[..., Any], *args: Any) -> None:
    fn(*args)


def after_sample(context: Any) -> Callable[..., None]:
    """``later(fn, *args)`` for the nodes of ``context``: :meth:`Bus.later` with the in-process
    transport, else ``fn(*args)`` at once (over DDS the loop's messages went out already)."""
    bus = bus_of(context)
    return bus.later if bus is not None else _now


def bus_of(context: Any) -> Bus | None:
    """The bus of ``context`` (None: the nodes of that context talk over DDS only)."""
    return context.__dict__.get(_KEY) if context is not None else None
