"""The recorder feed: the composed graph's per-sample messages to its recorder process in batches.

With the in-process transport (nodes/intra.py) nothing of a sample's chain needs DDS inside the
graph's process; only its recorder did, one DDS write and one take per message (about 9,000
messages per second at 1 kHz). With a feed the graph hands its recorder one message every few
samples instead: a ``std_msgs/UInt8MultiArray`` whose data holds, in publish order, each
message's topic, publisher, sequence number, source time and serialized bytes, exactly what the
recorder took from DDS per message before (``RecordLedger.take``'s arguments).

Layout of the data (little endian)::

    u8 version (1)
    u8 n_publishers, then per publisher: u8 topic index (``RECORDED``), u8 name length, name (UTF-8)
    entries to the end: u8 publisher index, u32 sequence number, i64 source time [ns],
                        u32 length, the message's serialized bytes (CDR)

Each feed message carries the whole publisher table, so one lost on the way (a recorder frozen
past the writer's history) leaves the next one readable; the sequence numbers count per
publisher from 1, so the ledger counts what was lost per topic, as it does from DDS's.
"""

from __future__ import annotations

import struct
from typing import Iterator, Sequence

from ..cdr import CdrError

#: The feed's topic (relative: one per namespace; hidden from ``ros2 topic list`` by its underscore)
FEED = "_recorder_feed"
VERSION = 1
#: A std_msgs/UInt8MultiArray with an empty layout: CDR header, dim count 0, data_offset 0
_PREFIX = b"\x00\x01\x00\x00" + struct.pack("<II", 0, 0)
_ENTRY = struct.Struct("<BIqI")
_LEN = struct.Struct("<I")


class FeedWriter:
    """Collects the messages of a sample's chain; :meth:`encode` makes one feed message of them.

    ``topics``: the topic names the indices refer to (the recorder's ``RECORDED``).
    """

    def __init__(self, topics: Sequence[str]) -> None:
        self.index = {t: i for i, t in enumerate(topics)}
        self.table: list[tuple[int, bytes]] = []  # (topic index, node name) per publisher
        self._seq: list[int] = []
        self._parts: list[bytes] = []
        self._head = b""
        self.entries = 0  # messages waiting for encode
        self.sent = 0  # messages encoded so far

    def register(self, topic: str, node: str) -> int | None:
        """A publisher of ``topic`` (relative name) in node ``node``; its index (None: the
        recorder does not take that topic, so the feed does not carry it)."""
        if topic not in self.index or len(self.table) >= 255:
            return None
        name = node.encode()[:255]
        self.table.append((self.index[topic], name))
        self._seq.append(0)
        self._head = bytes((VERSION, len(self.table))) + b"".join(bytes((t, len(n))) + n for t, n in self.table)
        return len(self.table) - 1

    def add(self, publisher: int, source_ns: int, raw: bytes) -> None:
        """One message of publisher ``publisher`` (:meth:`register`), published at ``source_ns``."""
        seq = self._seq[publisher] + 1
        self._seq[publisher] = seq
        self._parts.append(_ENTRY.pack(publisher, seq, source_ns, len(raw)))
        self._parts.append(raw)
        self.entries += 1

    def encode(self, force: bool = False) -> bytes | None:
        """The waiting messages as one serialized UInt8MultiArray (None when none wait, unless
        ``force``: then the publisher table alone)."""
        if not self.entries and not force:
            return None
        data = self._head + b"".join(self._parts)
        self._parts = []
        self.sent += self.entries
        self.entries = 0
        return _PREFIX + _LEN.pack(len(data)) + data


def read_feed(raw: bytes, topics: Sequence[str]) -> Iterator[tuple[int, str, str, int, int, bytes]]:
    """The messages of one feed message: (publisher index, topic, publisher's node, sequence
    number, source time [ns], serialized bytes) in publish order. CdrError when it is not a feed
    of this version, or ends inside a message (the messages before are yielded)."""
    try:
        (size,) = _LEN.unpack_from(raw, 12)
        end = 16 + size
        if raw[:12] != _PREFIX or end > len(raw) or raw[16] != VERSION:
            raise CdrError("not a recorder feed message of version 1")
        n, off = raw[17], 18
        table: list[tuple[str, str]] = []
        for _ in range(n):
            topic, length = raw[off], raw[off + 1]
            table.append((topics[topic], raw[off + 2 : off + 2 + length].decode()))
            off += 2 + length
        unpack, step = _ENTRY.unpack_from, _ENTRY.size
        while off < end:
            publisher, seq, source_ns, length = unpack(raw, off)
            off += step
            if off + length > end:
                raise CdrError("a recorder feed message ends inside a message")
            topic, node = table[publisher]
            yield publisher, topic, node, seq, source_ns, raw[off : off + length]
            off += length
    except (IndexError, struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f"malformed recorder feed message: {exc}") from exc
