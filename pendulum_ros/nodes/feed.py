"""The graph's side of the recorder feed (analysis/feed.py): its publisher, its batches, and which
DDS readers are the recorder's.

With the in-process transport and a recorder process (``record:=DIR``), every message the
graph's publishers would have written to DDS for that recorder goes into the feed instead; one
feed message carries every ``FEED_BATCH`` messages or what ``FEED_PERIOD`` collected, after the
drain that delivered them (nodes/intra.py). A reader outside the process that is not the
recorder's (a plot, ``ros2 topic echo``, a test's observer) still gets each message over DDS,
and the recorder drops those copies (nodes/recorder.py). Before the driver exists the graph sends
a feed message with the publisher table and waits until the recorder has acknowledged it.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8MultiArray

from ..analysis.feed import FEED, FeedWriter, read_feed
from ..analysis.recording import PER_SAMPLE, RECORDED
from ..cdr import CdrError
from .common import create_timer

#: Messages per feed message at most (about 55 samples of the linear rig's recorded topics).
#: Each feed message wakes the recorder for a round of takes, a progress report and its executor:
#: with 500 instead of 100 (and ``FEED_PERIOD`` 50 ms instead of 10) its process took 9.2-9.5 %
#: of a core instead of 12.0-13.5 % beside the linear graph, 3.2-3.4 % instead of 5.4-5.9 %
#: beside the rotary one (``bench --only composed_rec --runs 1``, two alternating pairs each)
FEED_BATCH = 500
#: What waits goes out at least this often [s] (a run's end, an idle graph, the rotary rig's rate)
FEED_PERIOD = 0.05
#: The writer's history: 100 feed messages hold about 5,500 samples of the linear rig
FEED_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: How long the graph waits for its recorder to acknowledge the first feed message [s] (a loaded machine)
ACK_TIMEOUT = 30.0


def prefix(gid: Any) -> bytes:
    """The participant part of a DDS endpoint gid (Fast DDS: the GUID prefix, 12 bytes)."""
    return bytes(gid)[:12]


class RecordFeed:
    """The feed's publisher on ``node`` (its own, created first), its writer and timer."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.writer = FeedWriter(RECORDED)
        self.readers = 0  # feed readers matched (recorders)
        self.pub = node.create_publisher(
            UInt8MultiArray, FEED, FEED_QOS, event_callbacks=PublisherEventCallbacks(matched=self._on_matched)
        )
        self.full = node.resolve_topic_name(FEED)
        self._first = 0.0  # steady time of the oldest waiting message
        create_timer(node, FEED_PERIOD, self._due)

    def _on_matched(self, info: Any) -> None:
        self.readers = info.current_count

    def register(self, topic: str, node: Node) -> int | None:
        """A publisher of ``topic`` (relative) in ``node``: its index, None if not recorded."""
        return self.writer.register(topic, node.get_fully_qualified_name())

    def add(self, publisher: int, raw: bytes) -> None:
        writer = self.writer
        if not writer.entries:
            self._first = time.monotonic()
        writer.add(publisher, time.time_ns(), raw)

    def maybe_send(self) -> None:
        """After a drain: send once ``FEED_BATCH`` messages wait."""
        if self.writer.entries >= FEED_BATCH:
            self.send()

    def _due(self) -> None:
        if self.writer.entries and time.monotonic() - self._first >= FEED_PERIOD:
            self.send()

    def send(self, table_only: bool = False) -> None:
        """What waits, as one feed message (``table_only``: the publisher table even without any)."""
        raw = self.writer.encode(force=table_only)
        if raw is not None:
            self.pub.publish(raw)

    def recorder_readers(self, topic: str) -> int:
        """The DDS subscriptions on ``topic`` (resolved) of processes that take the feed."""
        theirs = {prefix(i.endpoint_gid) for i in self.node.get_subscriptions_info_by_topic(self.full)}
        if not theirs:
            return 0
        return sum(prefix(i.endpoint_gid) in theirs for i in self.node.get_subscriptions_info_by_topic(topic))

    def handshake(self, timeout: float = ACK_TIMEOUT) -> str:
        """Before the first sample: until the recorder's feed reader is matched, then the table
        sent and acknowledged; "" or what is missing after ``timeout`` s."""
        end = time.monotonic() + timeout
        while self.pub.get_subscription_count() < 1:
            if time.monotonic() >= end:
                return "no recorder matched on the feed"
            time.sleep(0.01)
        self.send(table_only=True)
        left = Duration(seconds=max(0.1, end - time.monotonic()))
        return "" if self.pub.wait_for_all_acked(left) else "the recorder did not acknowledge the feed"


#: The recorder's feed reader: about 10,000 samples (a frozen recorder, a burst)
FEED_READER_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


class FeedTaker:
    """The recorder's side (``feed:=true``): its feed subscription (the first of the node's, so
    a round of takes meets the feed before the copies), the messages of each feed message as the
    ledger takes them, and which DDS publishers are a feeding graph's (their messages came in the
    feed: a copy over DDS, sent for another reader, is dropped, not recorded twice)."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.recorded = set(node.config.topics)
        node.subscriptions_by_topic[FEED] = node.create_subscription(
            UInt8MultiArray, FEED, lambda raw, info: node._on(FEED, raw, info), FEED_READER_QOS, raw=True
        )
        self.full = node.resolve_topic_name(FEED)
        self.feeders: set[bytes] = set()  # participant prefixes of the feeds' publishers
        self._copy: dict[bytes, bool] = {}  # DDS publisher gid -> it is a feeding graph's
        self._named: set[bytes] = set()
        self.copies = 0  # DDS copies of fed messages dropped
        self.malformed = 0  # feed messages that could not be read
        self.taken = 0  # feed messages

    def summary(self) -> str:
        """The line the recorder logs at the end."""
        bad = f", {self.malformed} malformed" if self.malformed else ""
        return f"recorder feed: {self.taken} feed messages{bad}; {self.copies} DDS copies dropped (fed already)"

    def counts(self) -> dict[str, int]:
        return {"feed_messages": self.taken, "feed_copies_dropped": self.copies, "feed_malformed": self.malformed}

    def _feeder(self, p: bytes) -> None:
        if p not in self.feeders:
            self.feeders.add(p)
            self._copy.clear()  # judged again with the new feeder

    def is_copy(self, topic: str, gid: bytes) -> bool:
        """Whether a DDS message on ``topic`` from ``gid`` came in a feed too (then it is dropped)."""
        if topic not in PER_SAMPLE or not gid:
            return False
        copy = self._copy.get(gid)
        if copy is None:
            if prefix(gid) not in self.feeders:  # a publisher not judged yet: the feeds' publishers now
                for info in self.node.get_publishers_info_by_topic(self.full):
                    self._feeder(prefix(info.endpoint_gid))
            copy = self._copy[gid] = prefix(gid) in self.feeders
        if copy:
            self.copies += 1
        return copy

    def messages(self, topic: str, raw: bytes, gid: bytes, one: tuple) -> Sequence[tuple]:
        """What the ledger takes of a message on ``topic`` from ``gid``: a feed message's messages,
        nothing for a copy of a fed one, else ``one`` (the message itself)."""
        if topic == FEED:
            return self.take(raw, gid)
        return () if self.is_copy(topic, gid) else one

    def take(self, raw: bytes, gid: bytes) -> list[tuple[str, bytes, int, int, bytes]]:
        """The messages of one feed message from ``gid`` as (topic, raw, source ns, seq, gid) for
        the ledger, each publisher a gid of its own (the feed's and its index)."""
        self._feeder(prefix(gid))
        self.taken += 1
        out = []
        try:
            for index, topic, node, seq, source_ns, message in read_feed(raw, RECORDED):
                if topic in self.recorded:
                    own = gid + bytes((index,))
                    if own not in self._named:
                        self._named.add(own)
                        self.node.ledger.name([(own, node)])
                    out.append((topic, message, source_ns, seq, own))
        except CdrError:
            self.malformed += 1
        return out
