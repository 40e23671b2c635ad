"""Publishers of the conveniences: per-sample topics that no node of the loop reads.

``command``, ``lqr/command``, ``dynamic/command`` (Float64 twins of the ``command_stamped``
topics), ``reference`` (the supervisor's reference of each sample), ``sim/ground_truth`` and, in
lockstep, ``clock`` are for people, plots, bags and tests (msg_docs/topics.md: protocol and
conveniences). :class:`OnDemand` publishes them only while someone subscribes (a recorder, a
plot, ``ros2 topic echo``, a test's observer), so a graph nobody watches does not pay for them.
"""

from __future__ import annotations

import time
from typing import Any, Iterable, Sequence
from weakref import WeakKeyDictionary

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node

#: Each node's convenience publishers (gone with the node), for :func:`wait_matched`
_BY_NODE: WeakKeyDictionary[Node, list[OnDemand]] = WeakKeyDictionary()


class OnDemand:
    """One convenience publisher: :meth:`wanted` while a subscription is matched.

    The matched count comes from the publisher's ``matched`` event, so a watched topic costs one
    attribute test per sample. While the count is 0 the middleware is asked too, every
    ``POLL_EVERY`` calls (the first call too), and at once by :meth:`poll` (:func:`wait_matched`,
    :func:`~pendulum_ros.nodes.intra.rematch` before a run's first sample): a reader matched before
    the run gets every message; one that matches during it, its first message at most
    ``POLL_EVERY`` samples after the middleware knew of it, however late the event arrives. An ask
    takes about 2 us and the middleware's lock: six topics asking every sample were a tenth of a
    lockstep sample's graph time, and with the in-process transport the ask waits until the
    sample's chain is done (:meth:`~pendulum_ros.nodes.intra.Bus.later`), so no middleware lock
    is taken between a sample and its command.

    With a recorder feed (nodes/feed.py) a recorded topic is always wanted: each message goes
    into the feed, and to DDS only while a reader other than the recorder's is matched.
    """

    #: With a feed: the recorder's readers among the matched are counted again this often [messages]
    RECOUNT_EVERY = 1000
    #: While no reader is matched, the middleware is asked every this many calls of :meth:`wanted`
    POLL_EVERY = 8

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: Any, fed: bool = True) -> None:
        from .intra import after_sample, bus_of

        self.matched = 0
        self.topic = topic
        self.later = after_sample(node.context)  # with the in-process transport: after the sample's chain
        bus = bus_of(node.context)
        self.feed = bus.feed if bus is not None else None
        self.fed = self.feed.register(topic, node) if self.feed is not None and fed else None  # index in the feed
        self.theirs = 0  # of the matched, the readers of processes that take the feed
        self._recount = 0
        self._skip = self.POLL_EVERY - 1  # the first call asks
        _BY_NODE.setdefault(node, []).append(self)  # for wait_matched
        if bus is not None:
            bus.senders.append(self)  # for rematch
        self.pub = node.create_publisher(
            msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(matched=self._on_matched)
        )

    def _on_matched(self, info: Any) -> None:
        self._set_matched(info.current_count)

    def _set_matched(self, count: int) -> None:
        if count != self.matched:
            self.matched = count
            self._count_theirs()

    def _count_theirs(self) -> None:
        if self.fed is not None:
            self.theirs = self.feed.recorder_readers(self.pub.topic_name) if self.matched else 0

    def _outside_now(self) -> bool:
        """A reader that does not take the feed is matched."""
        return self._recounted(self.matched - self.theirs > 0)

    def _recounted(self, outside: bool) -> bool:
        """``outside``; while it holds with a feed, the recorder's readers are counted again now
        and then (the graph may learn of a reader's process after its match: the recorder's
        copies then cost a DDS write each), after the sample's chain: asking the ROS graph takes
        longer than a sample's chain, and on the chain it made late answers."""
        if outside and self.fed is not None:
            self._recount += 1
            if self._recount >= self.RECOUNT_EVERY:
                self._recount = 0
                self.later(self._count_theirs)
        return outside

    def wanted(self) -> bool:
        """Someone subscribes (or the recorder's feed takes the topic): build and :meth:`publish` it."""
        if self.matched > 0 or self.fed is not None:
            return True
        self._skip += 1
        if self._skip >= self.POLL_EVERY:
            self._skip = 0
            self.later(self.poll)  # after the sample's chain; at once when no drain is due
        return self.matched > 0

    def poll(self) -> bool:
        """:meth:`wanted`, with the middleware asked now."""
        self._skip = 0
        self._set_matched(self.pub.get_subscription_count())
        return self.matched > 0 or self.fed is not None

    def publish(self, raw: bytes) -> None:
        if self.fed is None:
            self.later(self.pub.publish, raw)
            return
        # after the drain, as a DDS write would be: the recorder orders a latched topic's messages
        # (over DDS) and the fed ones by their source times
        self.later(self.feed.add, self.fed, raw)
        if self._outside_now():
            self.later(self.pub.publish, raw)

    def get_subscription_count(self) -> int:
        return self.pub.get_subscription_count()


class BusPublisher(OnDemand):
    """A publisher of the loop's protocol with the in-process transport (nodes/intra.py): each
    message goes to the readers of this process over the bus, and to DDS (after the drain that
    delivers it: :meth:`~pendulum_ros.nodes.intra.Bus.later`) while a reader outside the process
    is matched (every message of a ``latched`` topic: a late joiner outside gets the last value,
    as with DDS alone). The matched count includes the in-process DDS subscriptions (the bus
    knows how many); while no reader outside is known, the middleware is asked every
    ``POLL_EVERY`` messages after the sample's chain, and at once by :func:`wait_matched`, by a count
    (:meth:`get_subscription_count`) and by :func:`~pendulum_ros.nodes.intra.rematch`, which the
    driver calls before a run's first sample: a reader already matched then gets every message
    from the first on. With a recorder feed (nodes/feed.py) each message of a recorded topic that
    is not latched also goes into the feed, and the recorder's readers do not count as outside."""

    def __init__(self, node: Node, bus: Any, msg_type: Any, topic: str, qos: Any, latched: bool = False) -> None:
        # latched: over DDS to every reader, the recorder's too (transient local: the last value on joining)
        super().__init__(node, msg_type, topic, qos, fed=not latched)
        self.bus, self.latched, self.full = bus, latched, node.resolve_topic_name(topic)
        self.readers = bus.readers_of(self.full)
        bus.publishers[self.full] = bus.publishers.get(self.full, 0) + 1

    def get_subscription_count(self) -> int:
        """The DDS subscriptions matched, in-process ones too (as with ``transport:=dds``); the
        middleware's answer also tells :meth:`publish` whether a reader outside is matched now."""
        self._set_matched(self.pub.get_subscription_count())
        return self.matched + self.bus.local_readers(self.full)

    def _outside_now(self) -> bool:
        return self._recounted(self.bus.outside(self.full, self.matched) - self.theirs > 0)

    def wanted(self) -> bool:
        """A reader outside the process (other than the recorder's, which takes the feed) is
        matched, as last known (:meth:`poll` asks)."""
        return self._outside_now()

    def poll(self) -> bool:
        """:meth:`wanted`, with the middleware asked now."""
        self._skip = 0
        self._set_matched(self.pub.get_subscription_count())
        return self._outside_now()

    def publish(self, raw: bytes) -> None:
        bus = self.bus
        bus.publish(self.readers, raw)
        if self.fed is not None:  # after the drain, in order with the DDS writes (OnDemand.publish)
            bus.later(self.feed.add, self.fed, raw)
        if self.latched:
            bus.latch(self.full, raw)
            bus.later(self.pub.publish, raw)
        elif self._outside_now():
            bus.later(self.pub.publish, raw)
        else:
            self._skip += 1
            if self._skip >= self.POLL_EVERY:
                self._skip = 0
                bus.later(self._publish_if_outside, raw)  # the ask after the chain, as the write would be

    def _publish_if_outside(self, raw: bytes) -> None:
        if self.poll():
            self.pub.publish(raw)


def sample_publisher(node: Node, msg_type: Any, topic: str, qos: Any, latched: bool = False) -> Any:
    """A publisher of the loop's protocol: rclpy's, or a :class:`BusPublisher` in a graph with the
    in-process transport. ``latched``: a transient-local topic (mode, reference)."""
    from .intra import bus_of

    bus = bus_of(node.context)
    if bus is None:
        return node.create_publisher(msg_type, topic, qos)
    return BusPublisher(node, bus, msg_type, topic, qos, latched)


def _dropped(_raw: bytes) -> None:
    """A DDS copy of what the bus delivered already."""


def state_subscription(node: Node, msg_type: Any, topic: str, callback: Any, qos: Any, raw: bool = True) -> Any:
    """A subscription to a latched state topic of the loop (mode, reference, driver status);
    ``raw``: the callback takes bytes, else a message. With the in-process transport the bus
    delivers it (in order with the samples) and the DDS subscription, kept for the graph's
    counts, drops what it gets (copies of this process's messages)."""
    from .intra import bus_of

    bus = bus_of(node.context)
    if bus is None:
        return node.create_subscription(msg_type, topic, callback, qos, raw=raw)
    bus.subscribe(node.resolve_topic_name(topic), callback if raw else _typed(msg_type, callback))
    return node.create_subscription(msg_type, topic, _dropped, qos, raw=True)


def _typed(msg_type: Any, callback: Any) -> Any:
    """``callback`` of a message, fed the bytes the bus carries."""
    from rclpy.serialization import deserialize_message

    return lambda raw: callback(deserialize_message(raw, msg_type))


def wait_matched(nodes: Iterable[Node], topics: Sequence[str], timeout: float) -> list[str]:
    """Until every convenience publisher of ``nodes`` on one of ``topics`` (relative names) has
    a matched reader, at most ``timeout`` s (discovery runs on the middleware's threads, no
    spinning needed); the topics still without one. A recorder matched on its side can still be
    unknown to a writer under load: the first samples of that topic would not be published."""
    end = time.monotonic() + timeout
    waiting = [d for n in nodes for d in _BY_NODE.get(n, ()) if d.topic in topics]
    while waiting and time.monotonic() < end:
        waiting = [d for d in waiting if not d.poll()]
        if waiting:
            time.sleep(0.01)
    return sorted({d.topic for d in waiting})
