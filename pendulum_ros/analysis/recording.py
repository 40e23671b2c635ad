"""The recorder's per-message rules, without ROS: losses, bag time stamps, counts, flushes.

:class:`RecordLedger` decides what is written to the bag and with which time; the recorder
node (``pendulum_ros.nodes.recorder``) only converts its subscriptions' ``MessageInfo`` into
plain numbers, reads the clocks and calls the bag writer (design.md: the core decides, the node
moves data; msg_docs/recorder.md describes the behaviour).

- **Losses**: per (topic, publisher gid), a gap in the publication sequence numbers is a
  message DDS did not deliver (``lost``, also counted per topic). On a depth-1 state topic
  (``topics.LATCHED``) it is a value the writer replaced before the reader fetched it, which
  that QoS allows: ``superseded``, not lost. A per-sample publisher's first message with sequence
  number n > 1 tells that n - 1 went out before this recorder got any of them
  (``before_first`` per topic): the recorder joined a running graph, or missed the start.
- **Time stamps** (``stamp_source="rig"``): a ``joint_states`` message is written with its own
  header stamp and remembered (source time -> stamp); any other message with the stamp of the
  last ``joint_states`` published before it (by source time), or, when none is known yet, it
  waits until a later ``joint_states`` arrives. ``stamp_source="wall"``: the source time (the
  wall clock when the message has none). A stamp before the epoch is written as 0.
- **Flushes**: after a write, the bag is due to be flushed when ``flush_period`` has passed
  since the last flush (the caller passes its steady clock in).
- **Publishers**: the messages of each (topic, publisher gid); a per-sample topic (``PER_SAMPLE``)
  on which a new publisher appears while another sent within ``CONCURRENT_WINDOW`` is mixed
  (two graphs in one namespace): :meth:`RecordLedger.mixed`, and in the bag's metadata per topic.
  A publisher that replaced a silent one (a restarted driver) is not.
- **A write failure** (disk full, read-only, I/O): :meth:`RecordLedger.write_failed` with what
  the bag still holds after it was closed at its last good chunk; the rest is ``unwritten``.
"""

from __future__ import annotations

import bisect
import json
import math
from typing import Any, Callable, Iterable, Sequence

from .. import topics
from ..cdr import LITTLE_ENDIAN, CdrError, decode_log_name, stamp_ns


def _recorded_types() -> dict[str, str]:
    # command_stamped is left out: the same u as command, which a bag of the core simulation has
    # too; the controllers' own command_stamped (lqr/, dynamic/) are kept
    types = {t: msgtype for t, msgtype in topics.TYPES.items() if t != topics.COMMAND_STAMPED}
    for command in (topics.LQR_COMMAND, topics.DYNAMIC_COMMAND):
        controller = command.rsplit("/", 1)[0]
        types[f"{controller}/{topics.COMMAND_STAMPED}"] = topics.TYPES[topics.COMMAND_STAMPED]
    types[topics.ROSOUT] = topics.ROSOUT_TYPE  # every node's log lines, lined up with the samples
    return types


#: Every topic the recorder can take (relative name -> message type), in recording order.
RECORDED_TYPES: dict[str, str] = _recorded_types()
#: Their names.
RECORDED: list[str] = list(RECORDED_TYPES)
#: The topics one graph publishes once a sample from one publisher each (not the state topics,
#: not diagnostics and rosout, which every node publishes): a second publisher is a second graph.
PER_SAMPLE: frozenset[str] = frozenset(
    t for t in RECORDED if t not in topics.LATCHED and t not in (topics.DIAGNOSTICS, topics.ROSOUT)
)
#: Two publishers of one topic whose messages came within this many steady seconds of each
#: other are concurrent (a publisher restarted after a pause is not)
CONCURRENT_WINDOW = 1.0

#: joint_states remembered for matching (source time -> stamp): over the maximum, the oldest
#: ``JS_HISTORY_TRIM`` are forgotten (a message older than what is left gets the oldest stamp left).
JS_HISTORY_MAX = 20_000
JS_HISTORY_TRIM = 10_000
#: The bag's clock (:meth:`RecordLedger._is_clock`): a first stamp within this of 0 (lockstep) or
#: of the recorder's ROS clock (real time), later ones at most this far on [ns] (a farther one
#: only when the next goes on from it), and a silent clock publisher handed over after this [s]
FIRST_STAMP_MAX = 1 * 10**9
STAMP_JUMP_MAX = 10 * 10**9
CLOCK_HANDOVER = 1.0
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
    ros_clock
        The recorder's ROS clock [ns] (system time, or /clock with use_sim_time), asked only when
        a clock publisher's first stamp is judged (never per message); None: only stamps from 0.
    namespace
        The recorder's namespace: under one, ``/rosout`` lines of nodes outside it (another
        rig's, the domain shares the topic) are not taken.
    """

    def __init__(
        self,
        recorded: Sequence[str],
        write: Callable[[str, int, bytes], None],
        stamp_source: str = "rig",
        flush_period: float = 1.0,
        now: float = 0.0,
        ros_clock: Callable[[], int] | None = None,
        namespace: str = "/",
    ) -> None:
        self.write = write
        self.ros_clock = ros_clock
        # /rosout is one topic for the whole domain: under a namespace only its nodes' lines
        # (logger names "<ns with dots>.<node>") are this rig's
        self._log_prefix = namespace.strip("/").replace("/", ".") + "." if namespace.strip("/") else ""
        self.wall = stamp_source == "wall"
        self.flush_period = flush_period
        self.received = 0  # messages written
        self.lost = 0
        self.lost_per_topic: dict[str, int] = {}
        self.superseded = 0
        self.before_first: dict[str, int] = {}  # per-sample topic -> messages sent before the first taken
        self.per_topic: dict[str, int] = {t: 0 for t in recorded}
        self.taken: dict[str, int] = {t: 0 for t in recorded}  # messages handed to take (written or not)
        self.t_ns = 0  # stamp of the newest joint_states
        self.samples = 0  # joint_states written
        self._seq: dict[tuple[str, bytes], int] = {}
        self._pubs: dict[tuple[str, bytes], list] = {}  # (topic, gid) -> [messages, steady time of the last]
        self._overlap: dict[str, int] = {}  # per-sample topic -> most publishers seen feeding it at once
        self.window = CONCURRENT_WINDOW
        self.names: dict[bytes, str] = {}  # publisher gid -> its node (the caller looks them up)
        self.unnamed: list[bytes] = []  # gids seen for the first time, not named yet
        self.unwritten_per_topic: dict[str, int] = {}  # taken, not in the bag (a write failure)
        self.write_error = ""  # why the bag stopped before the end of the run ("" when it did not)
        self._last_flush = now
        self._pending: list[tuple[str, int, bytes]] = []
        self._js_src: list[int] = []
        self._clock: bytes | None = None  # the joint_states publisher whose stamps are the bag's time
        self._clock_last: int | None = None
        self._clock_jump: int | None = None  # a far stamp the next one may confirm
        self._clock_seen = -math.inf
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
        if topic == topics.ROSOUT and self._log_prefix and not self._own_line(raw):
            return False  # another namespace's node: another rig's line, not taken
        self.taken[topic] += 1
        if seq:
            self._count_gap(topic, gid, seq)
        if gid:
            self._count_publisher(topic, gid, now)
        written = self.received
        if self.wall:
            self._put(topic, source_ns or wall_ns, raw)
            if topic == topics.JOINT_STATES and is_sample(raw):
                self.t_ns, self.samples = stamp_ns(raw), self.samples + 1
        elif topic == topics.JOINT_STATES and is_sample(raw):
            if self._is_clock(gid, stamp_ns(raw), now):
                self._sample(raw, source_ns)
            else:  # another publisher's, or a stamp from nowhere: at the current sample, not as its clock
                self._put(topic, self.t_ns, raw)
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

    def publishers(self) -> dict[str, list[tuple[str, int]]]:
        """Per topic, (node or gid, messages) of each publisher whose messages were taken."""
        out: dict[str, list[tuple[str, int]]] = {}
        for (topic, gid), (count, _at) in self._pubs.items():
            out.setdefault(topic, []).append((self.names.get(gid) or f"gid {gid.hex()}", count))
        return out

    def unnamed_topics(self) -> set[str]:
        """The topics of the publishers not named yet (:meth:`name`)."""
        return {t for (t, gid) in self._pubs if gid in self.unnamed}

    def name(self, gids: Iterable[tuple[bytes, str]]) -> None:
        """Name publishers: (gid, node) pairs, e.g. from the ROS graph."""
        for gid, node in gids:
            self.names.setdefault(gid, node)
        self.unnamed = [g for g in self.unnamed if g not in self.names]

    def mixed(self) -> dict[str, int]:
        """Per-sample topics that more than one publisher fed concurrently (a new one appeared
        while another had sent within ``CONCURRENT_WINDOW``): topic -> the most at once."""
        return dict(self._overlap)

    def write_failed(self, in_bag: dict[str, int], error: str) -> None:
        """The bag stopped at its last good chunk, holding ``in_bag`` messages per topic, because
        of ``error``: what was taken beyond that, or still waits for its sample, is unwritten."""
        self._pending = []
        for topic, taken in self.taken.items():
            missing = taken - in_bag.get(topic, 0)
            if missing > 0:
                self.unwritten_per_topic[topic] = missing
        self.per_topic = {t: in_bag.get(t, 0) for t in self.per_topic}
        self.received = sum(self.per_topic.values())
        self.write_error = error

    @property
    def unwritten(self) -> int:
        return sum(self.unwritten_per_topic.values())

    def custom_data(self) -> dict[str, str]:
        """The counts for the bag's metadata (``custom_data``)."""
        data = {
            "pendulum_ros.received": str(self.received),
            "pendulum_ros.lost": str(self.lost),
            "pendulum_ros.lost_per_topic": json.dumps(self.lost_per_topic),
            "pendulum_ros.superseded": str(self.superseded),
            "pendulum_ros.before_first_per_topic": json.dumps(self.before_first),
            "pendulum_ros.per_topic": json.dumps(self.per_topic),
            "pendulum_ros.publishers_per_topic": json.dumps({t: len(p) for t, p in self.publishers().items()}),
            "pendulum_ros.publishers": json.dumps(self.publishers()),
        }
        if self.write_error:
            data["pendulum_ros.write_error"] = self.write_error
            data["pendulum_ros.unwritten_per_topic"] = json.dumps(self.unwritten_per_topic)
        return data

    def no_samples(self) -> bool:
        """``joint_states`` is recorded and the bag got none: no driver was heard (another domain
        or namespace, or discovery failed); the closing line says so as a warning."""
        return self.per_topic.get(topics.JOINT_STATES, 1) == 0

    def closing_message(self, path: object) -> str:
        """The log line when the bag at ``path`` is closed (a warning when ``lost``, mixed or
        without a rig sample)."""
        mixed = self.mixed()
        return (
            f"closed {path}: {self.received} messages written, {self.lost} lost"
            + (f" ({_counts(self.lost_per_topic)})" if self.lost else "")
            + (f", {self.superseded} superseded on depth-1 state topics" if self.superseded else "")
            + (
                "; NO joint_states: no driver was heard (check ROS_DOMAIN_ID, the namespace, discovery)"
                if self.no_samples()
                else ""
            )
            + (
                f"; sent before the first message it got of their publisher: {_counts(self.before_first)}"
                " (joined late, or missed the start)"
                if self.before_first
                else ""
            )
            + (f"; MIXED: {describe_publishers(mixed, self.publishers())}" if mixed else "")
        )

    def failure_message(self, path: object, end_ns: int, duration_ns: int, closed: str) -> str:
        """The ERROR line of a write failure, once the bag was closed at its last good chunk
        (its newest message at ``end_ns``, ``duration_ns`` after its first; ``closed``: "" when
        it was closed valid, else why not)."""
        kept = (
            f"the bag is closed valid with {self.received} messages, {duration_ns / 1e9:.3f} s "
            f"(up to rig time {end_ns / 1e9:.3f} s)"
            if not closed
            else closed
        )
        return f"recording {path} failed: {self.write_error}; {kept}; {self.unwritten} messages taken were not written"

    def _count_gap(self, topic: str, gid: bytes, seq: int) -> None:
        key = (topic, gid)
        last = self._seq.get(key)
        if last is None and seq > 1 and topic in PER_SAMPLE:
            self.before_first[topic] = self.before_first.get(topic, 0) + seq - 1
        elif last is not None and seq > last + 1:
            if topic in topics.LATCHED:
                # a depth-1 state topic: the writer replaced a value before this reader
                # fetched it, as its QoS allows; the newest value is never lost
                self.superseded += seq - last - 1
            else:
                self.lost += seq - last - 1
                self.lost_per_topic[topic] = self.lost_per_topic.get(topic, 0) + seq - last - 1
        self._seq[key] = seq

    def _is_clock(self, gid: bytes, stamp: int, now: float) -> bool:
        """Whether a joint_states sample sets the bag's clock: it comes from the clock publisher
        (the one with the most samples; another takes over only once it has more, or once the
        clock publisher was silent for ``CLOCK_HANDOVER`` s: a restarted driver) and its stamp
        advances plausibly (the first within ``FIRST_STAMP_MAX`` of 0, a lockstep run's simulation
        time, or of the recorder's own ROS clock, a real-time run's stamps; then later and at most
        ``STAMP_JUMP_MAX`` on; a farther stamp only when the next one goes on from it, as for a
        recorder that joins a running graph). So a stranger's few joint_states, or a spoofed
        stamp, never become the bag's time (the bag once ended at 2**31-1 s)."""
        if not gid:
            return True
        count = self._pubs[(topics.JOINT_STATES, gid)][0]
        clock = self._clock
        if clock is None or (
            gid != clock
            and (count > self._pubs[(topics.JOINT_STATES, clock)][0] or now - self._clock_seen > CLOCK_HANDOVER)
        ):
            self._clock, self._clock_last, self._clock_jump = gid, None, None
        if gid != self._clock:
            return False
        last, jump = self._clock_last, self._clock_jump
        plausible = self._first_plausible(stamp) if last is None else (last < stamp <= last + STAMP_JUMP_MAX)
        if plausible or (jump is not None and jump < stamp <= jump + STAMP_JUMP_MAX):
            self._clock_last, self._clock_seen, self._clock_jump = stamp, now, None
            return True
        # a far stamp: taken only if the next one goes on from it (a recorder that joined late)
        self._clock_jump = stamp if stamp > (last or 0) else None
        return False

    def _own_line(self, raw: bytes) -> bool:
        """Whether a /rosout line comes from a node in this recorder's namespace (or below)."""
        try:
            return decode_log_name(raw).startswith(self._log_prefix)
        except CdrError:
            return False

    def _first_plausible(self, stamp: int) -> bool:
        """A first clock stamp near 0 (lockstep) or near the recorder's ROS clock (real time)."""
        if 0 <= stamp <= FIRST_STAMP_MAX:
            return True
        return self.ros_clock is not None and abs(stamp - self.ros_clock()) <= FIRST_STAMP_MAX

    def _count_publisher(self, topic: str, gid: bytes, now: float) -> None:
        tally = self._pubs.get((topic, gid))
        if tally is None:
            if topic in PER_SAMPLE:
                live = 1 + sum(1 for (t, _g), (_n, at) in self._pubs.items() if t == topic and now - at <= self.window)
                if live > 1:
                    self._overlap[topic] = max(live, self._overlap.get(topic, 0))
            self._pubs[(topic, gid)] = [1, now]
            if gid not in self.names and gid not in self.unnamed:
                self.unnamed.append(gid)
        else:
            tally[0] += 1
            tally[1] = now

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


def _counts(per_topic: dict[str, int]) -> str:
    return ", ".join(f"{t} {n}" for t, n in per_topic.items())


def describe_publishers(counts: dict[str, int], publishers: dict[str, list[tuple[str, int]]]) -> str:
    """``joint_states from 2 publishers (/driver 3201, /driver 397)``, for each topic of ``counts``."""
    return "; ".join(
        f"{t} from {n} publishers ({', '.join(f'{name} {k}' for name, k in publishers.get(t, []))})"
        for t, n in counts.items()
    )


#: Steady seconds between two warnings while recording (losses, mixed publishers)
WARNING_PERIOD = 1.0


class RecorderAlerts:
    """What the recorder says while recording, at most once every ``period`` steady seconds:
    new losses, and a per-sample topic that a further publisher feeds concurrently."""

    def __init__(self, period: float = WARNING_PERIOD) -> None:
        self.period = period
        self.lost = 0  # losses at the last warning
        self.mixed: dict[str, int] = {}  # concurrent publishers per topic at the last warning
        self.at = -float("inf")

    def due(self, ledger: RecordLedger, path: object, now: float) -> list[str]:
        """The warnings to log now (none most of the time)."""
        if now - self.at < self.period:
            return []
        lines = []
        mixed = {t: n for t, n in ledger.mixed().items() if n > self.mixed.get(t, 1)}
        if mixed:
            self.mixed.update(mixed)
            lines.append(
                f"recording {path}: {describe_publishers(mixed, ledger.publishers())}: two graphs in one "
                "namespace? the bag mixes their messages"
            )
        if ledger.lost > self.lost:
            self.lost = ledger.lost
            lines.append(f"recording {path}: {ledger.lost} messages lost so far ({ledger.lost_per_topic})")
        if lines:
            self.at = now
        return lines


def recorder_status(ledger: RecordLedger, failure: str) -> tuple[int, str]:
    """The recorder's diagnostics level and message: ERROR after a write failure, WARN for mixed
    publishers or losses, else OK."""
    if failure:
        return 2, failure
    mixed = ledger.mixed()
    if mixed:
        return 1, describe_publishers(mixed, ledger.publishers())
    return (1, f"{ledger.lost} messages lost") if ledger.lost else (0, "recording")


def close_recording(
    ledger: RecordLedger, bag: Any, path: object, error: BaseException | None = None
) -> tuple[str, str]:
    """Close ``bag`` (a :class:`~pendulum_ros.analysis.bag.RecordingBag`) with the ledger's counts;
    after a write ``error`` first back to its last flushed chunk. (failure, line): the failure
    ("" when the bag is complete and valid) and the line to log (an ERROR when failed)."""
    from .bag import WRITE_ERRORS, describe_write_error

    if error is None:
        try:
            ledger.drain()
        except WRITE_ERRORS as exc:
            error = exc
    if error is not None:
        bag.fail()
        ledger.write_failed(bag.counts(), describe_write_error(error))
        first, last = bag.time_range
        failure = ledger.failure_message(path, last, last - first, bag.close(ledger.custom_data()))
        return failure, failure
    closed = bag.close(ledger.custom_data())
    if closed:
        failure = f"recording {path} failed at its close: {closed}"
        return failure, failure
    return "", ledger.closing_message(path)
