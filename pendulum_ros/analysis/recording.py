"""The recorder's per-message rules, without ROS: losses, bag time stamps, counts, flushes.

:class:`RecordLedger` decides what is written to the bag and with which time; the recorder
node (``pendulum_ros.nodes.recorder``) only converts its subscriptions' ``MessageInfo`` into
plain numbers, reads the clocks and calls the bag writer (design.md: the core decides, the node
moves data; msg_docs/recorder.md describes the behaviour).

- **Losses**: per (topic, publisher gid), a gap in the publication sequence numbers is a
  message DDS did not deliver (``lost``, also counted per topic). On a depth-1 state topic
  (``topics.LATCHED``) it is a value the writer replaced before the reader fetched it, which
  that QoS allows: ``superseded``, not lost.
- **Time stamps** (``stamp_source="rig"``): a ``joint_states`` message is written with its own
  header stamp and remembered (source time -> stamp); any other message with the stamp of the
  last ``joint_states`` published before it (by source time), or, when none is known yet, it
  waits until a later ``joint_states`` arrives. ``stamp_source="wall"``: the source time (the
  wall clock when the message has none). A stamp before the epoch is written as 0.
- **Flushes**: after a write, the bag is due to be flushed when ``flush_period`` has passed
  since the last flush (the caller passes its steady clock in).
"""

from __future__ import annotations

import bisect
import json
from typing import Callable, Sequence

from .. import topics
from ..cdr import LITTLE_ENDIAN, stamp_ns


def _recorded_types() -> dict[str, str]:
    # command_stamped is left out: the same u as command, which a bag of the core simulation has
    # too; the controllers' own command_stamped (lqr/, dynamic/) are kept
    types = {t: msgtype for t, msgtype in topics.TYPES.items() if t != topics.COMMAND_STAMPED}
    for command in (topics.LQR_COMMAND, topics.DYNAMIC_COMMAND):
        controller = command.rsplit("/", 1)[0]
        types[f"{controller}/{topics.COMMAND_STAMPED}"] = topics.TYPES[topics.COMMAND_STAMPED]
    return types


#: Every topic the recorder can take (relative name -> message type), in recording order.
RECORDED_TYPES: dict[str, str] = _recorded_types()
#: Their names.
RECORDED: list[str] = list(RECORDED_TYPES)

#: joint_states remembered for matching (source time -> stamp): over the maximum, the oldest
#: ``JS_HISTORY_TRIM`` are forgotten (a message older than what is left gets the oldest stamp left).
JS_HISTORY_MAX = 20_000
JS_HISTORY_TRIM = 10_000
#: Messages waiting for a later joint_states: over this, no joint_states is coming, and they
#: are all written with the current stamp rather than held in memory forever.
PENDING_MAX = 100_000


#: The recorder's progress (rosgraph_msgs/Clock, reliable, depth 1): the stamp of the newest
#: ``joint_states`` it has written. A lockstep driver with ``record_gate`` waits for it.
PROGRESS = "recorder/progress"
#: Progress goes out when this many joint_states were written since the last report ...
PROGRESS_SAMPLES = 20
#: ... or this long after it (steady s) when anything was written, and at least this often anyway
PROGRESS_PERIOD = 0.005
PROGRESS_HEARTBEAT = 0.25


class ProgressReport:
    """When the recorder tells a waiting driver how far it has written (``PROGRESS``).

    :meth:`due` after each batch of writes: the newest ``joint_states`` stamp is reported once
    ``samples`` more were written, or ``period`` steady seconds after the last report if it
    moved at all (so a driver waiting on a recorder that caught up hears it within a few ms),
    and every ``heartbeat`` seconds regardless (the driver knows the recorder is alive). Nothing
    is reported before the recorder is ``ready`` (its joint_states reader is matched).
    """

    def __init__(
        self, samples: int = PROGRESS_SAMPLES, period: float = PROGRESS_PERIOD, heartbeat: float = PROGRESS_HEARTBEAT
    ) -> None:
        self.samples, self.period, self.heartbeat = samples, period, heartbeat
        self.ready = False
        self.reported = -1  # joint_states count at the last report
        self.at = -float("inf")  # steady time of the last report

    def due(self, written: int, now: float) -> bool:
        """``written`` joint_states so far, at steady ``now``: True when a report goes out now."""
        if not self.ready:
            return False
        moved = written != self.reported
        if (
            moved and (written - self.reported >= self.samples or now - self.at >= self.period)
        ) or now - self.at >= self.heartbeat:
            self.reported, self.at = written, now
            return True
        return False


def is_sample(raw: bytes) -> bool:
    """A joint_states whose stamp can be read (little-endian CDR with a full header stamp)."""
    return len(raw) >= 12 and raw[:2] == LITTLE_ENDIAN


class RecordLedger:
    """What the recorder writes, with which bag time, and what it lost.

    Parameters
    ----------
    recorded
        The relative topic names recorded (the keys of ``per_topic``).
    write
        ``write(topic, t_ns, raw)``: puts one message in the bag at time ``t_ns`` (>= 0).
    stamp_source
        ``"wall"``: each message at its source time; anything else: at the rig time of the
        ``joint_states`` sample it belongs to.
    flush_period
        Steady seconds between two flushes of the bag (see :meth:`take`).
    now
        The caller's steady clock at creation [s] (the first flush is due ``flush_period`` later).
    """

    def __init__(
        self,
        recorded: Sequence[str],
        write: Callable[[str, int, bytes], None],
        stamp_source: str = "rig",
        flush_period: float = 1.0,
        now: float = 0.0,
    ) -> None:
        self.write = write
        self.wall = stamp_source == "wall"
        self.flush_period = flush_period
        self.received = 0  # messages written
        self.lost = 0
        self.lost_per_topic: dict[str, int] = {}
        self.superseded = 0
        self.per_topic: dict[str, int] = {t: 0 for t in recorded}
        self.t_ns = 0  # stamp of the newest joint_states
        self.samples = 0  # joint_states written
        self._seq: dict[tuple[str, bytes], int] = {}
        self._last_flush = now
        self._pending: list[tuple[str, int, bytes]] = []
        self._js_src: list[int] = []
        self._js_stamp: list[int] = []

    def take(
        self,
        topic: str,
        raw: bytes,
        source_ns: int = 0,
        seq: int = 0,
        gid: bytes = b"",
        now: float = 0.0,
        wall_ns: int = 0,
    ) -> bool:
        """One received message: count it, write it (or keep it until its sample is known).

        ``source_ns``, ``seq`` and ``gid`` are the publisher's source timestamp, publication
        sequence number and gid (0 / b"" when unknown: no loss accounting); ``now`` the steady
        clock [s], ``wall_ns`` the wall clock [ns]. True when the caller should flush the bag
        now: something was written and ``flush_period`` has passed since the last flush.
        """
        if seq:
            self._count_gap(topic, gid, seq)
        written = self.received
        if self.wall:
            self._put(topic, source_ns or wall_ns, raw)
            if topic == topics.JOINT_STATES and is_sample(raw):
                self.t_ns, self.samples = stamp_ns(raw), self.samples + 1
        elif topic == topics.JOINT_STATES and is_sample(raw):
            self._sample(raw, source_ns)
        elif self._js_src and source_ns < self._js_src[-1]:
            self._put(topic, self._sample_of(source_ns), raw)
        else:
            # published after the newest joint_states seen: wait for the next one
            self._pending.append((topic, source_ns, raw))
            if len(self._pending) > PENDING_MAX:
                self.drain()
        if self.received != written and now - self._last_flush >= self.flush_period:
            self._last_flush = now
            return True
        return False

    def drain(self) -> None:
        """Write every waiting message with the newest joint_states stamp (end of run)."""
        for topic, _src, raw in self._pending:
            self._put(topic, self.t_ns, raw)
        self._pending = []

    def custom_data(self) -> dict[str, str]:
        """The counts for the bag's metadata (``custom_data``)."""
        return {
            "pendulum_ros.received": str(self.received),
            "pendulum_ros.lost": str(self.lost),
            "pendulum_ros.lost_per_topic": json.dumps(self.lost_per_topic),
            "pendulum_ros.superseded": str(self.superseded),
            "pendulum_ros.per_topic": json.dumps(self.per_topic),
        }

    def closing_message(self, path: object) -> str:
        """The log line when the bag at ``path`` is closed (a warning when ``lost``)."""
        return (
            f"closed {path}: {self.received} messages written, {self.lost} lost"
            + (f" ({', '.join(f'{t} {n}' for t, n in self.lost_per_topic.items())})" if self.lost else "")
            + (f", {self.superseded} superseded on depth-1 state topics" if self.superseded else "")
        )

    def _count_gap(self, topic: str, gid: bytes, seq: int) -> None:
        key = (topic, gid)
        last = self._seq.get(key)
        if last is not None and seq > last + 1:
            if topic in topics.LATCHED:
                # a depth-1 state topic: the writer replaced a value before this reader
                # fetched it, as its QoS allows; the newest value is never lost
                self.superseded += seq - last - 1
            else:
                self.lost += seq - last - 1
                self.lost_per_topic[topic] = self.lost_per_topic.get(topic, 0) + seq - last - 1
        self._seq[key] = seq

    def _sample(self, raw: bytes, src: int) -> None:
        """A joint_states: written at its own stamp, remembered, and the waiting messages
        published before it written with their samples' stamps."""
        self.t_ns = stamp_ns(raw)
        self._js_src.append(src)
        self._js_stamp.append(self.t_ns)
        if len(self._js_src) > JS_HISTORY_MAX:
            del self._js_src[:JS_HISTORY_TRIM], self._js_stamp[:JS_HISTORY_TRIM]
        self._put(topics.JOINT_STATES, self.t_ns, raw)
        self.samples += 1
        if self._pending:
            still = []
            for item in self._pending:
                if item[1] < src:
                    self._put(item[0], self._sample_of(item[1]), item[2])
                else:
                    still.append(item)
            self._pending = still

    def _sample_of(self, src: int) -> int:
        """Stamp of the last joint_states published before source time ``src`` (the oldest
        remembered when ``src`` is older)."""
        i = bisect.bisect_left(self._js_src, src) - 1
        return self._js_stamp[i] if i >= 0 else (self._js_stamp[0] if self._js_stamp else 0)

    def _put(self, topic: str, t: int, raw: bytes) -> None:
        # a stamp before the epoch (a broken or hostile publisher) is not a bag time
        self.write(topic, t if t >= 0 else 0, raw)
        self.received += 1
        self.per_topic[topic] += 1
